#!/usr/bin/env node
// Small waits on the gateway's API for tests/e2e/run_e2e.sh (node's fetch, so the harness needs
// nothing beyond node):
//   wait.mjs online URL N TIMEOUT_S           until N dispensers report state.online
//   wait.mjs alarm  URL KIND ACKED TIMEOUT_S  until an event of KIND with severity alarm exists
//                                             (ACKED=1: and is acknowledged); prints its id
//   wait.mjs resume URL PID TIMEOUT_S         the fault's undo: once process PID is stopped
//                                             (SIGSTOP), waits for an acknowledged unit_offline
//                                             alarm (at most TIMEOUT_S), then sends PID SIGCONT
// Token: FEEDER_VIEWER_TOKEN (default demo-viewer). Exit 0 when seen, 1 at the timeout.
import fs from 'node:fs';

const [what, base, a, b, c] = process.argv.slice(2);
const token = process.env.FEEDER_VIEWER_TOKEN || 'demo-viewer';
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
async function get(p) {
  const r = await fetch(`${base.replace(/\/+$/, '')}/api/v1${p}`, { headers: { Authorization: `Bearer ${token}` } });
  if (!r.ok) throw new Error(`GET ${p}: ${r.status}`);
  return r.json();
}
async function online(n) {
  const ds = await get('/dispensers');
  const up = ds.filter((d) => d.state && d.state.online).length;
  return up >= n ? `${up} online` : null;
}
async function alarm(kind, acked) {
  const ev = await get(`/events?kind=${encodeURIComponent(kind)}&limit=50`);
  const hit = (ev.items || []).find((e) => e.severity === 'alarm' && (!acked || e.acked_at || e.acked_by));
  return hit ? String(hit.id) : null;
}
async function until(check, timeoutS) {
  const deadline = Date.now() + timeoutS * 1000;
  let last = '';
  for (;;) {
    try {
      const r = await check();
      if (r) return r;
    } catch (e) {
      last = e.message;
    }
    if (Date.now() > deadline) throw new Error(`not seen within ${timeoutS} s${last ? ` (${last})` : ''}`);
    await sleep(250);
  }
}
function stopped(pid) { // true: stopped, false: running, null: gone
  try {
    return fs.readFileSync(`/proc/${pid}/stat`, 'utf8').replace(/^.*\) /s, '')[0] === 'T';
  } catch {
    return null;
  }
}

try {
  if (!base) throw new Error('no URL');
  if (what === 'online') {
    console.log(await until(() => online(Number(a)), Number(b)));
  } else if (what === 'alarm') {
    console.log(await until(() => alarm(a, b === '1'), Number(c)));
  } else if (what === 'resume') {
    const pid = Number(a);
    for (let s = stopped(pid); s !== true; s = stopped(pid)) {
      if (s === null) process.exit(0); // gone: nothing to resume
      await sleep(200);
    }
    await until(() => alarm('unit_offline', true), Number(b)).catch(() => {});
    try {
      process.kill(pid, 'SIGCONT');
    } catch {
      // gone meanwhile
    }
  } else {
    console.error('usage: wait.mjs online URL N TIMEOUT_S | alarm URL KIND ACKED TIMEOUT_S | resume URL PID TIMEOUT_S');
    process.exit(2);
  }
} catch (e) {
  console.error(`wait.mjs ${what}: ${e.message}`);
  process.exit(1);
}
