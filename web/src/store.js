// The dashboard's shared state: who is signed in, the farm model (ponds, zones, dispensers with
// live state), the active alarms, and the live stream that keeps them current.
import { API_BASE, api, getToken, items, setReachHandler, setToken } from './api.js';
import { localeTag, t } from './i18n/index.js';
import { LiveStream } from './stream.js';

const listeners = new Map(); // topic -> Set<fn>

// on('dispenser', fn) -> unsubscribe. Topics: session, farm, dispenser, pond, zone, dose,
// dose_progress, event, meal, alarms, stream.
export function on(topic, fn) {
  if (!listeners.has(topic)) listeners.set(topic, new Set());
  listeners.get(topic).add(fn);
  return () => listeners.get(topic).delete(fn);
}
export function emit(topic, data) {
  for (const fn of [...(listeners.get(topic) || [])]) {
    try {
      fn(data);
    } catch (e) {
      console.error(`listener of ${topic}`, e);
    }
  }
}

export const state = {
  token: '',
  me: null, // {user, role}
  roleKnown: false,
  farm: null,
  ponds: new Map(),
  zones: new Map(),
  dispensers: new Map(),
  alarms: new Map(), // id -> Event (warning/alarm, active and not acknowledged)
  streamStatus: 'offline',
  stream: null,
  clockOffsetMs: 0, // the farm clock (GET /farm `now`) minus this browser's
  lastContactMs: 0, // farm clock of the gateway's last word (a stream message or an HTTP answer)
  gatewayLost: null, // {sinceMs}: the stream is down and the API does not answer; the data on screen is stale
};

// ---- roles ----------------------------------------------------------------------------------
// What a role may do, as gateway/api/include/feeder/api/api.hpp's Permission.
const PERMS = {
  read: ['viewer', 'operator', 'admin', 'integration'],
  ingest: ['operator', 'admin', 'integration'], // POST /doses, /observations
  operate: ['operator', 'admin'], // pause/resume, stop-all, overrides, refill, ack, commissioning
  admin: ['admin'], // farm, ponds (meal times), dispensers, users
};
export function can(perm) {
  return Boolean(state.me && PERMS[perm] && PERMS[perm].includes(state.me.role));
}

// ---- farm model -----------------------------------------------------------------------------
function putPond(p) {
  const old = state.ponds.get(p.id);
  const pond = { ...old, ...p };
  if (Array.isArray(p.zones)) {
    for (const z of p.zones) state.zones.set(z.id, { ...state.zones.get(z.id), ...z, pond: z.pond || p.id });
    pond.zoneIds = p.zones.map((z) => z.id);
  } else if (old) {
    pond.zoneIds = old.zoneIds;
  }
  delete pond.zones;
  state.ponds.set(p.id, pond);
  return pond;
}
// Answers of writes (PATCH /ponds, PUT /zones/.../override, refill) applied before the stream echoes them.
export function pondChanged(p) {
  if (p && p.id) emit('pond', putPond(p));
}
export function zoneChanged(z) {
  if (!z || !z.id) return;
  const zz = { ...state.zones.get(z.id), ...z };
  state.zones.set(z.id, zz);
  emit('zone', zz);
}
export function dispenserChanged(d) {
  if (d && d.id) unitState(d);
}
export function pondZones(pondId) {
  const p = state.ponds.get(pondId);
  const ids = (p && p.zoneIds) || [...state.zones.values()].filter((z) => z.pond === pondId).map((z) => z.id);
  return ids.map((id) => state.zones.get(id)).filter(Boolean);
}
export function pondDispensers(pondId) {
  return [...state.dispensers.values()].filter((d) => d.pond === pondId);
}
export const ponds = () => [...state.ponds.values()];
export const dispensers = () => [...state.dispensers.values()];
export const zones = () => [...state.zones.values()];
export const pondName = (id) => (state.ponds.get(id) || {}).name || id || '—';
export const zoneName = (id) => (state.zones.get(id) || {}).name || id || '—';

// GET /farm as service.hpp has it is {name, timezone, ...}; the gateway also answers with them
// under `farm` (the config file's shape), and with its farm clock: `now` (RFC 3339) and
// `local_date`. Both shapes are read; the clock's offset from this browser's is kept, so "today"
// is the farm's day also on a simulated clock (--start-time; a --time-scale clock drifts from
// it between two loads of the farm).
function normalizeFarm(farm) {
  const inner = farm && typeof farm.farm === 'object' && farm.farm ? farm.farm : {};
  const out = { ...farm, name: farm.name ?? inner.name, timezone: farm.timezone ?? inner.timezone };
  const now = Date.parse(farm.now || '');
  state.clockOffsetMs = Number.isFinite(now) ? now - Date.now() : 0;
  return out;
}
// The farm's clock as this browser best knows it (ms since the epoch).
export const farmNow = () => Date.now() + (state.clockOffsetMs || 0);

export async function loadFarm(given) {
  const farm = normalizeFarm(given || (await api('GET', '/farm')));
  state.farm = farm;
  state.ponds.clear();
  state.zones.clear();
  for (const p of farm.ponds || []) putPond(p);
  if (!farm.ponds) for (const p of await api('GET', '/ponds').then(items)) putPond(p);
  state.dispensers.clear();
  for (const d of farm.dispensers || []) state.dispensers.set(d.id, { ...d, state: normalize(d.state || {}) });
  emit('farm', farm);
  return farm;
}

export async function loadAlarms() {
  try {
    const r = await api('GET', '/events', { query: { active: 'true', limit: 500 } });
    state.alarms.clear();
    for (const e of items(r)) putEvent(e, false);
    emit('alarms', state.alarms);
  } catch (e) {
    console.warn('alarms', e);
  }
}
function putEvent(e, notify = true) {
  const open = e.severity !== 'info' && e.active !== false && !e.acked_by;
  const had = state.alarms.has(e.id);
  if (open) state.alarms.set(e.id, e);
  else state.alarms.delete(e.id);
  if (notify && (open || had)) emit('alarms', state.alarms);
}
// An event as a list (GET /events) shows it: the open-alarm count follows alarms that were cleared
// meanwhile (the stream does not repeat an event when it is cleared).
export function eventSeen(e) {
  if (e && e.id !== undefined && (state.alarms.has(e.id) || e.severity !== 'info')) putEvent(e);
}
export function eventChanged(e) {
  putEvent(e);
  emit('event', e);
  // An info event may be an alarm clearing (unit_online after unit_offline): the stream does not
  // resend the cleared alarm, so the open alarms are asked again (once per burst of events).
  if (e && e.severity === 'info' && state.alarms.size) {
    clearTimeout(alarmReload);
    alarmReload = setTimeout(() => { if (state.me) loadAlarms(); }, 500);
  }
}
let alarmReload = null;

// Targets of doses seen on the stream (dose id -> grams), for the progress bars.
const doseTargets = new Map();
export const doseTarget = (id) => (id === undefined || id === null ? undefined : doseTargets.get(id));
export function rememberDose(dose) {
  if (dose && dose.id !== undefined && dose.target_g !== undefined) doseTargets.set(dose.id, dose.target_g);
}

// Unit enums as protocol/feeder-registers.json names them; a number from the registers is mapped.
const MODES = ['not_configured', 'ready', 'dosing', 'recording', 'stopped'];
const DOSE_STATES = ['idle', 'tare', 'fill', 'settle', 'release', 'retare', 'recover'];
function normalize(s) {
  const out = { ...s };
  if (typeof out.mode === 'number') out.mode = MODES[out.mode] ?? String(out.mode);
  if (typeof out.dose_state === 'number') out.dose_state = DOSE_STATES[out.dose_state] ?? String(out.dose_state);
  if (out.faults !== undefined && !Array.isArray(out.faults)) out.faults = out.faults ? [String(out.faults)] : [];
  return out;
}

// ---- live messages --------------------------------------------------------------------------
// unit_state data: openapi.json's Dispenser, its live state in `state` (DispenserState).
function unitState(data) {
  const id = data.id;
  if (id === undefined) return;
  const d = state.dispensers.get(id) || { id, state: {} };
  const { state: s, ...rest } = data;
  Object.assign(d, rest);
  d.state = normalize({ ...d.state, ...(s || {}) });
  state.dispensers.set(id, d);
  emit('dispenser', d);
}
// dose_progress data: openapi.json's DoseProgress {dose_id, dispenser, pond, zone, target_g, delivered_g,
// progress_pct, dose_state, elapsed_s, at}; those names only.
function doseProgress(data) {
  const d = state.dispensers.get(data.dispenser);
  const p = { ...data };
  if (p.dose_id !== undefined && p.target_g !== undefined) doseTargets.set(p.dose_id, p.target_g);
  if (d) {
    const s = { ...d.state };
    // the feed delivered so far is what is on the tray: shown as the unit's mass until its next unit_state
    if (p.delivered_g !== undefined) s.mass_g = p.delivered_g;
    for (const k of ['progress_pct', 'dose_state', 'dose_id']) if (p[k] !== undefined) s[k] = p[k];
    if (s.mode === undefined || s.mode === 'ready') s.mode = 'dosing';
    d.state = normalize(s);
    emit('dispenser', d);
  }
  emit('dose_progress', p);
}

function onMessage({ type, data }) {
  lastMessageMs = Date.now();
  state.lastContactMs = farmNow();
  if (!data || typeof data !== 'object') return;
  switch (type) {
    case 'unit_state':
      unitState(data);
      break;
    case 'dose_progress':
      doseProgress(data);
      break;
    case 'dose':
      if (data.id !== undefined && data.target_g !== undefined) doseTargets.set(data.id, data.target_g);
      emit('dose', data);
      break;
    case 'event':
      eventChanged(data);
      break;
    case 'meal':
      emit('meal', data);
      break;
    case 'pond':
      emit('pond', putPond(data));
      break;
    case 'zone': {
      const z = { ...state.zones.get(data.id), ...data };
      state.zones.set(z.id, z);
      emit('zone', z);
      break;
    }
    default:
      break;
  }
}

function startStream() {
  stopStream();
  state.stream = new LiveStream({
    token: state.token,
    onMessage,
    onStatus: (s) => {
      const wasLive = state.streamStatus === 'live';
      state.streamStatus = s;
      emit('stream', s);
      // After a gap, the REST state may have moved on (events missed while away).
      if (s === 'live' && !wasLive && state.streamEverLive) loadAlarms();
      if (s === 'live') state.streamEverLive = true;
      // a dropped stream: is the gateway gone, or only the socket? A live one while lost: is it back?
      if (s !== 'live' || state.gatewayLost) probe();
    },
    onAuthFailure: () => {
      // A REST call tells whether the token still holds; a 401 signs out (api.js handler).
      api('GET', '/farm').catch(() => {});
    },
  });
  state.stream.start();
  clearInterval(watchTimer);
  lastMessageMs = Date.now();
  watchTimer = setInterval(watch, 1000);
}
function stopStream() {
  clearInterval(watchTimer);
  watchTimer = null;
  setLost(null);
  if (state.stream) state.stream.stop();
  state.stream = null;
  state.streamStatus = 'offline';
  state.streamEverLive = false;
}

// ---- is the gateway there? ---------------------------------------------------------------------
// The data on screen is stale once the stream has dropped and the API does not answer either: a
// probe of /healthz that gets no HTTP answer within PROBE_MS, sent at once when the socket closes
// (a gateway killed: its socket closes with it) and every second until it answers. A link that
// hangs never closes its socket: a stream silent for SILENT_MS (a quiet farm may be silent too) is
// probed every SILENT_PROBE_MS. It is clear again when the stream is live and the API answers; the
// farm is read again then, since it moved on meanwhile.
const SILENT_MS = 3000;
const SILENT_PROBE_MS = 5000;
const PROBE_MS = 2500;
let lastMessageMs = 0;
let lastProbeMs = 0;
let watchTimer = null;
let probing = null;
function setLost(lost) {
  if (!lost === !state.gatewayLost) return;
  state.gatewayLost = lost;
  emit('gateway', lost);
}
function watch() {
  if (!state.stream) return;
  const silent = Date.now() - lastMessageMs > SILENT_MS;
  if (state.streamStatus !== 'live' || state.gatewayLost) probe();
  else if (silent && Date.now() - lastProbeMs >= SILENT_PROBE_MS) probe();
}
export function probe() {
  if (probing || !state.stream) return probing;
  lastProbeMs = Date.now();
  const ctl = new AbortController();
  const timer = setTimeout(() => ctl.abort(), PROBE_MS);
  // the body is read to its end: an unread one keeps its connection busy, and a browser has only six per host
  probing = fetch(`${API_BASE}/healthz`, { cache: 'no-store', signal: ctl.signal })
    .then(async (r) => {
      await r.text();
      return r.status !== 502 && r.status !== 504;
    })
    .catch(() => false)
    .then(async (answered) => {
      clearTimeout(timer);
      if (!state.stream) return;
      if (!answered) {
        gatewayUnreachable();
        return;
      }
      if (!state.gatewayLost) {
        state.lastContactMs = farmNow();
        return;
      }
      // back: reconnect the stream at once (its backoff may be at 15 s), and clear once it is live
      if (state.streamStatus !== 'live') {
        state.stream.nudge();
        return;
      }
      try {
        await loadFarm();
        await loadAlarms();
      } catch {
        return; // not quite back: the next probe tells
      }
      setLost(null);
    })
    .finally(() => {
      probing = null;
    });
  return probing;
}
function gatewayUnreachable() {
  const silent = Date.now() - lastMessageMs > SILENT_MS;
  // an API call that failed while the stream still speaks is a network blip, not a lost gateway
  if (state.streamStatus === 'live' && !silent) return;
  if (!state.gatewayLost) setLost({ sinceMs: state.lastContactMs || farmNow() });
}
setReachHandler((answered) => {
  if (answered && !state.gatewayLost) state.lastContactMs = farmNow();
  else if (!answered && state.stream) probe();
});

// ---- session --------------------------------------------------------------------------------
// Validates a token (GET /farm), learns the role (GET /whoami), loads the farm, starts the stream.
export async function signIn(token) {
  const farm = await api('GET', '/farm', { token, quiet401: true });
  let me;
  let roleKnown = true;
  try {
    me = await api('GET', '/whoami', { token, quiet401: true });
  } catch (e) {
    if (e.status === 401) throw e;
    // No /whoami on this gateway: show read-only pages (what a viewer may do).
    me = { user: '', role: 'viewer' };
    roleKnown = false;
  }
  setToken(token);
  state.token = token;
  state.me = { user: me.user || me.name || '', role: me.role || 'viewer' };
  state.roleKnown = roleKnown;
  await loadFarm(farm);
  await loadAlarms();
  startStream();
  emit('session', state.me);
  return state.me;
}

export function signOut() {
  stopStream();
  setToken('');
  Object.assign(state, { token: '', me: null, farm: null, roleKnown: false });
  state.ponds.clear();
  state.zones.clear();
  state.dispensers.clear();
  state.alarms.clear();
  emit('session', null);
}

export const storedToken = getToken;

document.addEventListener('visibilitychange', () => {
  if (document.visibilityState === 'visible' && state.stream) state.stream.nudge();
});
window.addEventListener('online', () => state.stream && state.stream.nudge());

// ---- derived unit state ---------------------------------------------------------------------
// One of feeding / idle / stopped / faulted / offline / empty (the map's colours). `stopped` is the
// unit's mode after a stop-all caught its dose (the only emergency stop there is: the bridges'
// broadcast, on an operator's POST /stop-all). The firmware says it is cleared by the next accepted
// dose, so the unit is ready: no re-arm. time_unsynced is a notice, not a fault (the gateway doses
// such a unit).
export const EMPTY_FRACTION = 0.05;
export const NOTICE_FAULTS = new Set(['time_unsynced']);
export const blockingFaults = (s) => ((s && s.faults) || []).filter((f) => !NOTICE_FAULTS.has(f));
export function unitKind(d) {
  const s = (d && d.state) || {};
  if (s.online === false || d.enabled === false) return 'offline';
  if (blockingFaults(s).length || s.mode === 'not_configured') return 'faulted';
  const dosing = s.mode === 'dosing' || (s.dose_state && s.dose_state !== 'idle');
  if (dosing) return 'feeding';
  if (s.mode === 'stopped') return 'stopped';
  const cap = Number(d.hopper_capacity_g) || 0;
  if (s.hopper_g !== undefined && s.hopper_g !== null && (Number(s.hopper_g) <= 0 || (cap > 0 && Number(s.hopper_g) / cap < EMPTY_FRACTION))) return 'empty';
  return 'idle';
}
// The words of a state in the language in use (KIND_LABEL.idle), read when drawn: a language change redraws.
export const KIND_LABEL = new Proxy({}, { get: (_, kind) => t(`kind.${String(kind)}`) });
export const stoppedNote = () => t('unit.stoppedNote');

// "YYYY-MM-DD" of now in the farm's time zone.
export function farmToday() {
  return farmDay(new Date(farmNow()));
}
export function farmDay(date) {
  try {
    return new Intl.DateTimeFormat('en-CA', { timeZone: tz(), year: 'numeric', month: '2-digit', day: '2-digit' }).format(date);
  } catch {
    return new Date(date).toISOString().slice(0, 10);
  }
}
export function tz() {
  const t = state.farm && state.farm.timezone;
  try {
    if (t) new Intl.DateTimeFormat('en', { timeZone: t });
    return t || undefined;
  } catch {
    return undefined;
  }
}
// "YYYY-MM-DDTHH:MM" (a datetime-local field) read as the farm's wall clock, to ms since the epoch: the
// zone's offset at that instant, found by formatting a guess in the zone (twice, for a DST change).
export function farmLocalToUtcMs(local) {
  const m = /^(\d{4})-(\d{2})-(\d{2})T(\d{2}):(\d{2})(?::(\d{2}))?$/.exec(local || '');
  if (!m) return NaN;
  const wall = Date.UTC(+m[1], +m[2] - 1, +m[3], +m[4], +m[5], +(m[6] || 0));
  const zone = tz();
  if (!zone) return wall - new Date(wall).getTimezoneOffset() * -60000;
  const offsetAt = (t) => {
    const p = Object.fromEntries(new Intl.DateTimeFormat('en-US', { timeZone: zone, hourCycle: 'h23', year: 'numeric', month: '2-digit', day: '2-digit', hour: '2-digit', minute: '2-digit', second: '2-digit' })
      .formatToParts(new Date(t)).map((x) => [x.type, x.value]));
    return Date.UTC(+p.year, +p.month - 1, +p.day, +p.hour % 24, +p.minute, +p.second) - t;
  };
  let t = wall - offsetAt(wall);
  t = wall - offsetAt(t);
  return t;
}
// A time as the farm reads it, always in the farm's zone and the language's words: "14:05:09" today,
// "12 Dec 14:05" ("12 thg 12 14:05") otherwise.
export function fmtTime(isoString, { seconds = false, date = 'auto' } = {}) {
  if (!isoString) return '—';
  const d = new Date(isoString);
  if (Number.isNaN(d.getTime())) return String(isoString);
  const zone = tz();
  const sameDay = farmDay(d) === farmToday();
  const opts = { timeZone: zone, hour: '2-digit', minute: '2-digit', hourCycle: 'h23' };
  if (seconds) opts.second = '2-digit';
  if (date === 'always' || (date === 'auto' && !sameDay)) Object.assign(opts, { day: 'numeric', month: 'short' });
  try {
    return new Intl.DateTimeFormat(localeTag(), opts).format(d);
  } catch {
    return d.toISOString();
  }
}
// A farm day "YYYY-MM-DD" in the language's words ("25 Dec 2026", "25 thg 12, 2026"): the day itself,
// not an instant, so no zone moves it.
export function fmtDay(day, { year = true, weekday = false } = {}) {
  const m = /^(\d{4})-(\d{2})-(\d{2})$/.exec(day || '');
  if (!m) return day ? String(day) : '—';
  const opts = { timeZone: 'UTC', day: 'numeric', month: 'short' };
  if (year) opts.year = 'numeric';
  if (weekday) opts.weekday = 'short';
  return new Intl.DateTimeFormat(localeTag(), opts).format(new Date(Date.UTC(+m[1], +m[2] - 1, +m[3])));
}
// A datetime-local value "YYYY-MM-DDTHH:MM" of an instant on the farm's wall clock (what its field shows).
export function farmLocalValue(ms) {
  const p = Object.fromEntries(new Intl.DateTimeFormat('en-CA', { timeZone: tz(), hourCycle: 'h23', year: 'numeric', month: '2-digit', day: '2-digit', hour: '2-digit', minute: '2-digit' })
    .formatToParts(new Date(ms)).map((x) => [x.type, x.value]));
  return `${p.year}-${p.month}-${p.day}T${p.hour}:${p.minute}`;
}
