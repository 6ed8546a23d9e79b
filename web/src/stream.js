// The live WebSocket /api/v1/stream?access_token=: frames of messages {type, data}, reconnecting with
// exponential backoff (0.5 s doubling to 15 s, with jitter) whenever the socket closes. Since protocol v2 a
// frame is a batch (openapi.json StreamFrame: {type: "batch", v, snapshot, messages}); each of its messages
// is handed on in order, one at a time, so the pages see the same per-unit updates as with a frame a message.
import { API_BASE } from './api.js';

export class LiveStream {
  constructor({ token, onMessage, onStatus, onAuthFailure }) {
    this.token = token;
    this.onMessage = onMessage;
    this.onStatus = onStatus;
    this.onAuthFailure = onAuthFailure || (() => {});
    this.ws = null;
    this.attempt = 0;
    this.timer = null;
    this.stopped = false;
    this.status = 'connecting';
    this.openedAt = 0;
    this.failuresBeforeMessage = 0;
  }

  url() {
    const proto = location.protocol === 'https:' ? 'wss:' : 'ws:';
    return `${proto}//${location.host}${API_BASE}/stream?access_token=${encodeURIComponent(this.token)}`;
  }

  setStatus(s) {
    if (s === this.status) return;
    this.status = s;
    this.onStatus(s);
  }

  start() {
    this.stopped = false;
    this.onStatus(this.status);
    this.connect();
  }

  connect() {
    clearTimeout(this.timer);
    let ws;
    try {
      ws = new WebSocket(this.url());
    } catch {
      this.schedule();
      return;
    }
    this.ws = ws;
    let gotMessage = false;
    ws.onopen = () => {
      this.openedAt = Date.now();
    };
    ws.onmessage = (ev) => {
      if (!gotMessage) {
        gotMessage = true;
        this.attempt = 0;
        this.failuresBeforeMessage = 0;
      }
      this.setStatus('live');
      let msg;
      try {
        msg = JSON.parse(ev.data);
      } catch {
        return;
      }
      if (msg && msg.type === 'batch' && Array.isArray(msg.messages)) {
        for (const m of msg.messages) if (m && typeof m.type === 'string') this.onMessage(m);
      } else if (msg && typeof msg.type === 'string') {
        this.onMessage(msg);
      }
    };
    ws.onclose = (ev) => {
      if (this.ws !== ws) return;
      this.ws = null;
      if (this.stopped) return;
      // A socket refused before it ever spoke, three times in a row, may be a revoked token:
      // let the app check with a REST call (a WebSocket never shows the HTTP status).
      if (!gotMessage && ++this.failuresBeforeMessage >= 3) this.onAuthFailure(ev);
      this.schedule();
    };
    ws.onerror = () => {
      // onclose follows and reconnects.
    };
  }

  schedule() {
    if (this.stopped) return;
    this.setStatus('reconnecting');
    const base = Math.min(15000, 500 * 2 ** this.attempt);
    this.attempt = Math.min(this.attempt + 1, 10);
    const delay = base / 2 + Math.random() * (base / 2);
    this.timer = setTimeout(() => this.connect(), delay);
  }

  // Reconnect now (e.g. when the page becomes visible again or the network comes back).
  nudge() {
    if (this.stopped || this.ws) return;
    this.attempt = 0;
    this.connect();
  }

  stop() {
    this.stopped = true;
    clearTimeout(this.timer);
    if (this.ws) {
      const ws = this.ws;
      this.ws = null;
      ws.close(1000, 'sign-out');
    }
  }
}
