#!/usr/bin/env node
// A stand-in for the gateway, for developing and testing the dashboard without it.
//
// Serves web/dist like the gateway does, the REST API under /api/v1 with canned data shaped per
// gateway/api/include/feeder/api/service.hpp, and the WebSocket /api/v1/stream. Six simulated
// dispensers dose in a few seconds. Not part of the production build (nothing in src/ imports it).
//
//   node dev/mock-server.mjs [--port 8088] [--host 127.0.0.1] [--dist ./dist]
//
// Tokens: demo-admin, demo-operator, demo-viewer, demo-integration.
// Test hooks (mock only, no auth, outside /api/v1):
//   POST /mock/fault?dispenser=b1[&code=motor_stall]   raise a unit fault and an alarm event
//   POST /mock/clear?dispenser=b1                        clear it
//   POST /mock/reset                                     back to the canned data
import http from 'node:http';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { WebSocketServer } from 'ws';

const here = path.dirname(fileURLToPath(import.meta.url));
const args = process.argv.slice(2);
function arg(name, dflt) {
  const i = args.indexOf(`--${name}`);
  return i >= 0 && i + 1 < args.length ? args[i + 1] : dflt;
}
const PORT = Number(arg('port', process.env.PORT ?? 8088));
const HOST = arg('host', '127.0.0.1');
const DIST = path.resolve(arg('dist', path.join(here, '..', 'dist')));
const TZ = 'Asia/Ho_Chi_Minh';
const DOSE_SECONDS = Number(arg('dose-seconds', 4));

const TOKENS = {
  'demo-admin': { user: 'admin', role: 'admin' },
  'demo-operator': { user: 'operator', role: 'operator' },
  'demo-viewer': { user: 'viewer', role: 'viewer' },
  'demo-integration': { user: 'farm-erp', role: 'integration' },
};
const CAN = {
  read: ['viewer', 'operator', 'admin', 'integration'],
  ingest: ['operator', 'admin', 'integration'],
  operate: ['operator', 'admin'],
  admin: ['admin'],
};

// ---- time helpers ---------------------------------------------------------------------------
const dayFmt = new Intl.DateTimeFormat('en-CA', { timeZone: TZ, year: 'numeric', month: '2-digit', day: '2-digit' });
const hmFmt = new Intl.DateTimeFormat('en-GB', { timeZone: TZ, hour: '2-digit', minute: '2-digit', hourCycle: 'h23' });
const localDay = (t) => dayFmt.format(new Date(t));
const localHm = (t) => hmFmt.format(new Date(t));
const iso = (t) => new Date(t).toISOString().replace(/\.\d{3}Z$/, 'Z');
// The UTC instant of a farm-local "YYYY-MM-DD" + "HH:MM" (the farm is UTC+7 all year).
const localToUtc = (day, hm) => Date.parse(`${day}T${hm}:00+07:00`);
const addDays = (day, n) => {
  const t = Date.parse(`${day}T12:00:00Z`) + n * 86400e3;
  return new Date(t).toISOString().slice(0, 10);
};

// ---- the canned farm ------------------------------------------------------------------------
let S; // the whole state, rebuilt by reset()

function makeState() {
  const now = Date.now();
  const today = localDay(now);
  const meals = () => [
    { id: 'm1', time: '06:00', share: 0.25 },
    { id: 'm2', time: '10:00', share: 0.25 },
    { id: 'm3', time: '14:00', share: 0.25 },
    { id: 'm4', time: '18:00', share: 0.25 },
  ];
  const ponds = [
    {
      id: 'pond-a', name: 'Pond A', area_m2: 1000, paused: false,
      stock: { count: 90000, abw_g: 12.4, sampled_on: addDays(today, -3), growth_g_day: 0.21 },
      meals: meals(),
      conditions: { do_mg_l: 5.6, temperature_c: 29.1, at: iso(now - 600e3) },
    },
    {
      id: 'pond-b', name: 'Pond B', area_m2: 900, paused: false,
      stock: { count: 70000, abw_g: 9.8, sampled_on: addDays(today, -2), growth_g_day: 0.18 },
      meals: meals(),
      conditions: { do_mg_l: 3.9, temperature_c: 30.4, at: iso(now - 420e3) },
    },
  ];
  const zones = [
    zone('pond-a-z1', 'pond-a', 'A north', { x: 0, y: 0, w: 14, h: 25 }, 0.42, ['pond-a-z2']),
    zone('pond-a-z2', 'pond-a', 'A middle', { x: 14, y: 0, w: 13, h: 25 }, 0.35, ['pond-a-z1', 'pond-a-z3']),
    zone('pond-a-z3', 'pond-a', 'A south', { x: 27, y: 0, w: 13, h: 25 }, 0.23, ['pond-a-z2']),
    zone('pond-b-z1', 'pond-b', 'B inlet', { x: 0, y: 0, w: 30, h: 12 }, 0.5, ['pond-b-z2', 'pond-b-z3']),
    zone('pond-b-z2', 'pond-b', 'B west', { x: 0, y: 12, w: 15, h: 18 }, 0.3, ['pond-b-z1', 'pond-b-z3']),
    zone('pond-b-z3', 'pond-b', 'B east', { x: 15, y: 12, w: 15, h: 18 }, 0.2, ['pond-b-z1', 'pond-b-z2']),
  ];
  const disp = (id, pond, zoneId, unit, x, y, hopper, extra = {}) => ({
    id, pond, zone: zoneId, bus: 'rs485-1', unit_id: unit, position_m: { x, y },
    hopper_capacity_g: 12000, controller: 'fuzzy', enabled: true,
    state: {
      online: true, mode: 'ready', dose_state: 'idle', faults: [], hopper_g: hopper, mass_g: 0,
      flow_g_s: 0, dose_id: null, progress_pct: 0, updated_at: iso(now), ...extra,
    },
  });
  const dispensers = [
    disp('a1', 'pond-a', 'pond-a-z1', 1, 7, 12.5, 9400),
    disp('a2', 'pond-a', 'pond-a-z2', 2, 20.5, 12.5, 7600),
    disp('a3', 'pond-a', 'pond-a-z3', 3, 33.5, 12.5, 180),
    disp('b1', 'pond-b', 'pond-b-z1', 4, 15, 6, 8800),
    disp('b2', 'pond-b', 'pond-b-z2', 5, 7.5, 21, 6100, { online: false }),
    disp('b3', 'pond-b', 'pond-b-z3', 6, 22.5, 21, 10200),
  ];
  const st = {
    today, ponds, zones, dispensers, doses: [], meals: [], events: [], observations: [], jobs: [],
    ids: { dose: 1000, event: 1, obs: 1, job: 1 }, requests: new Map(), running: new Map(),
  };
  // History: the last 7 days of meals (today's meals whose time has passed).
  for (let d = -7; d <= 0; d++) {
    const day = addDays(today, d);
    for (const p of ponds) {
      for (const m of p.meals) {
        const at = localToUtc(day, m.time);
        const run = {
          id: `${p.id}:${day}:${m.id}`, pond: p.id, meal: m.id, date: day, time: m.time,
          status: 'pending', reason: null, planned_g: 0, delivered_g: 0, doses: [],
          started_at: null, finished_at: null,
        };
        const plan = planMeal(st, p, m);
        run.planned_g = plan.total_g;
        if (p.id === 'pond-b' && m.id === 'm2' && d === 0) {
          run.status = 'held';
          run.reason = 'dissolved oxygen 3.4 mg/l below 3.5 mg/l';
        } else if (at < now - 30 * 60e3) {
          run.status = 'done';
          run.started_at = iso(at);
          for (const pd of plan.dispensers) {
            const dsp = st.dispensers.find((x) => x.id === pd.dispenser);
            const seed = hash(`${run.id}${pd.dispenser}`);
            const target = pd.mass_g;
            const failed = seed % 37 === 0;
            const delivered = failed ? null : round1(target * (0.985 + (seed % 30) / 1000));
            const dose = {
              id: ++st.ids.dose, pond: p.id, zone: dsp.zone, dispenser: dsp.id, meal: run.id,
              target_g: target, delivered_g: delivered, error_g: delivered == null ? null : round1(delivered - target),
              controller: dsp.controller, status: failed ? 'failed' : 'delivered', fault: failed ? 'no_flow' : null,
              requested_by: 'planner', created_at: iso(at), started_at: iso(at + 2e3),
              finished_at: iso(at + 2e3 + target * 12), _day: day,
            };
            st.doses.push(dose);
            run.doses.push(dose.id);
            run.delivered_g = round1(run.delivered_g + (delivered ?? 0));
          }
          run.finished_at = iso(at + 9 * 60e3);
        } else if (d < 0) {
          run.status = 'missed';
        }
        if (d === 0 || run.status !== 'missed') st.meals.push(run);
      }
    }
  }
  st.doses.sort((a, b) => b.created_at.localeCompare(a.created_at) || b.id - a.id);
  const ev = (minsAgo, severity, kind, text, extra = {}) => st.events.unshift({
    id: st.ids.event++, at: iso(now - minsAgo * 60e3), severity, kind, pond: null, dispenser: null,
    dose: null, text, active: false, acked_by: null, acked_at: null, ...extra,
  });
  ev(300, 'info', 'meal_done', 'Meal m1 of Pond A done: 9.3 kg delivered', { pond: 'pond-a' });
  ev(200, 'warning', 'hopper_low', 'Dispenser a3: hopper at 180 g (1.5 %)', { pond: 'pond-a', dispenser: 'a3', active: true });
  ev(150, 'warning', 'meal_held', 'Meal m2 of Pond B held: dissolved oxygen 3.4 mg/l below 3.5 mg/l', { pond: 'pond-b' });
  ev(45, 'alarm', 'unit_offline', 'Dispenser b2 does not answer on rs485-1', { pond: 'pond-b', dispenser: 'b2', active: true });
  st.observations.push(
    { id: st.ids.obs++, pond: 'pond-a', zone: 'pond-a-z1', kind: 'tray_leftover_pct', value: 8, at: iso(now - 5 * 3600e3), source: 'dashboard', by: 'operator' },
    { id: st.ids.obs++, pond: 'pond-b', zone: null, kind: 'do_mg_l', value: 3.9, at: iso(now - 420e3), source: 'probe', by: 'farm-erp' },
  );
  st.jobs.push({
    id: st.ids.job++, dispenser: 'a2', state: 'applied',
    steps: [50, 100, 200, 500].map((m) => ({ mass_g: m, state: 'done' })),
    fit: { rms_g: 0.62, p95_g: 1.31 }, created_at: iso(now - 3 * 86400e3), by: 'operator',
  });
  return st;
}

function zone(id, pond, name, rect_m, weight, neighbours) {
  return {
    id, pond, name, rect_m, neighbours, weight, weight_source: 'estimate', override: null,
    density_index: round1(weight * 3 * 100) / 100, _estimate: weight,
  };
}
function hash(s) {
  let h = 2166136261;
  for (const c of s) h = Math.imul(h ^ c.charCodeAt(0), 16777619) >>> 0;
  return h;
}
const round1 = (x) => Math.round(x * 10) / 10;

function dailyRation(p) {
  const biomass = p.stock.count * p.stock.abw_g;
  return Math.round(biomass * 0.03);
}
function planMeal(st, p, m) {
  const total = Math.round(dailyRation(p) * m.share);
  const zs = st.zones.filter((z) => z.pond === p.id);
  const zones = zs.map((z) => ({ zone: z.id, weight: z.weight, mass_g: Math.round(total * z.weight) }));
  const dispensers = [];
  for (const zz of zones) {
    const ds = st.dispensers.filter((d) => d.zone === zz.zone);
    for (const d of ds) {
      const mass = Math.round(zz.mass_g / ds.length);
      const doses = [];
      for (let left = mass; left > 0; left -= 2000) doses.push(Math.min(2000, left));
      dispensers.push({ dispenser: d.id, zone: d.zone, mass_g: mass, doses });
    }
  }
  return { total_g: total, zones, dispensers };
}
function reweigh(pondId) {
  const zs = S.zones.filter((z) => z.pond === pondId);
  const rel = zs.map((z) => (z.override ? z.override.weight : z._estimate));
  const sum = rel.reduce((a, b) => a + b, 0) || 1;
  zs.forEach((z, i) => { z.weight = Math.round((rel[i] / sum) * 1000) / 1000; });
  return zs;
}

// ---- output shapes --------------------------------------------------------------------------
const strip = (o) => JSON.parse(JSON.stringify(o, (k, v) => (k.startsWith('_') ? undefined : v)));
const pondOut = (p) => strip({ ...p, zones: S.zones.filter((z) => z.pond === p.id) });
const farmOut = () => strip({
  name: 'Demo shrimp farm', timezone: TZ,
  policies: { max_dose_g: 2000, hold_below_do_mg_l: 3.5, downtime: 'skip' },
  feeding_table: [{ abw_g: 5, rate_pct: 4.5 }, { abw_g: 10, rate_pct: 3.5 }, { abw_g: 15, rate_pct: 3.0 }],
  ponds: S.ponds.map(pondOut), dispensers: S.dispensers,
});

// ---- the live stream ------------------------------------------------------------------------
const wss = new WebSocketServer({ noServer: true });
function broadcast(type, data) {
  const msg = JSON.stringify({ type, data: strip(data) });
  for (const c of wss.clients) if (c.readyState === 1) c.send(msg);
}
const unitState = (d) => ({ dispenser: d.id, ...d.state });

// ---- doses ----------------------------------------------------------------------------------
function startDose(d, target, controller, who, meal = null) {
  const now = Date.now();
  const dose = {
    id: ++S.ids.dose, pond: d.pond, zone: d.zone, dispenser: d.id, meal, target_g: target,
    delivered_g: null, error_g: null, controller: controller || d.controller, status: 'running', fault: null,
    requested_by: who.user, created_at: iso(now), started_at: iso(now), finished_at: null, _day: localDay(now),
  };
  S.doses.unshift(dose);
  Object.assign(d.state, { mode: 'dosing', dose_state: 'tare', dose_id: dose.id, mass_g: 0, progress_pct: 0, flow_g_s: 0, updated_at: iso(now) });
  broadcast('dose', dose);
  broadcast('unit_state', unitState(d));
  const t0 = now + 500; // tare
  const rate = target / DOSE_SECONDS;
  const timer = setInterval(() => {
    const t = Date.now();
    if (t < t0) return;
    const el = (t - t0) / 1000;
    const mass = Math.min(target * 1.004, rate * el * (1 - 0.15 * Math.exp(-el)));
    const s = d.state;
    s.dose_state = mass >= target ? 'settle' : 'fill';
    s.mass_g = round1(mass);
    s.flow_g_s = mass >= target ? 0 : round1(rate);
    s.progress_pct = Math.min(100, round1((mass / target) * 100));
    s.updated_at = iso(t);
    broadcast('dose_progress', {
      dispenser: d.id, dose_id: dose.id, target_g: target, mass_g: s.mass_g, progress_pct: s.progress_pct,
      flow_g_s: s.flow_g_s, dose_state: s.dose_state, at: iso(t),
    });
    if (mass >= target) finishDose(d, dose, 'delivered', null);
  }, 200);
  S.running.set(d.id, timer);
  return dose;
}
function finishDose(d, dose, status, fault) {
  clearInterval(S.running.get(d.id));
  S.running.delete(d.id);
  const now = Date.now();
  dose.status = status;
  dose.fault = fault;
  dose.delivered_g = round1(d.state.mass_g);
  dose.error_g = round1(dose.delivered_g - dose.target_g);
  dose.finished_at = iso(now);
  d.state.hopper_g = Math.max(0, round1(d.state.hopper_g - dose.delivered_g));
  Object.assign(d.state, { mode: status === 'aborted' ? 'stopped' : 'ready', dose_state: 'idle', flow_g_s: 0, progress_pct: status === 'delivered' ? 100 : d.state.progress_pct, updated_at: iso(now) });
  broadcast('dose', dose);
  broadcast('unit_state', unitState(d));
}

function addEvent(e) {
  const ev = { id: S.ids.event++, at: iso(Date.now()), pond: null, dispenser: null, dose: null, active: false, acked_by: null, acked_at: null, ...e };
  S.events.unshift(ev);
  broadcast('event', ev);
  return ev;
}

// ---- HTTP plumbing --------------------------------------------------------------------------
class Problem extends Error {
  constructor(status, title, detail, errors) {
    super(detail);
    Object.assign(this, { status, title, detail, errors });
  }
}
const bad = (pointer, detail) => new Problem(400, 'Invalid request', detail, [{ pointer, detail }]);
const notFound = (detail) => new Problem(404, 'Not found', detail);
const conflict = (detail) => new Problem(409, 'Conflict', detail);

function send(res, status, body, type = 'application/json') {
  const text = typeof body === 'string' ? body : JSON.stringify(body);
  res.writeHead(status, { 'content-type': type, 'cache-control': 'no-store', 'content-length': Buffer.byteLength(text) });
  res.end(text);
}
function sendProblem(res, p, instance) {
  const body = { type: 'about:blank', title: p.title, status: p.status, detail: p.detail, instance };
  if (p.errors) body.errors = p.errors;
  send(res, p.status, body, 'application/problem+json');
}

function page(items, q) {
  const limit = Math.max(1, Math.min(500, Number(q.get('limit') || 50)));
  const start = Number(q.get('cursor') || 0);
  const slice = items.slice(start, start + limit);
  return { items: slice.map(strip), next_cursor: start + limit < items.length ? String(start + limit) : null };
}
function inRange(t, day, q) {
  const from = q.get('from');
  const to = q.get('to');
  const cmp = (bound, isFrom) => {
    if (!bound) return true;
    if (/^\d{4}-\d{2}-\d{2}$/.test(bound)) return isFrom ? day >= bound : day <= bound;
    return isFrom ? t >= bound : t <= bound;
  };
  return cmp(from, true) && cmp(to, false);
}
function checkDateParam(q, name) {
  const v = q.get(name);
  if (v && !/^\d{4}-\d{2}-\d{2}$/.test(v) && Number.isNaN(Date.parse(v))) {
    throw new Problem(400, 'Invalid request', `${name} must be YYYY-MM-DD or RFC 3339`, [{ parameter: name, detail: 'not a date' }]);
  }
}

async function readBody(req) {
  const chunks = [];
  for await (const c of req) chunks.push(c);
  const text = Buffer.concat(chunks).toString('utf8');
  if (!text) return {};
  try {
    return JSON.parse(text);
  } catch {
    throw new Problem(400, 'Invalid request', 'the body is not JSON');
  }
}

function auth(req) {
  const h = req.headers.authorization || '';
  const m = /^Bearer\s+(.+)$/i.exec(h);
  const who = m && TOKENS[m[1].trim()];
  if (!who) throw new Problem(401, 'Unauthorized', m ? 'the token is not known' : 'an Authorization: Bearer token is required');
  return who;
}
function need(who, perm) {
  if (!CAN[perm].includes(who.role)) throw new Problem(403, 'Forbidden', `the ${who.role} role may not do this`);
}
const findPond = (id) => S.ponds.find((p) => p.id === id) || (() => { throw notFound(`no pond ${id}`); })();
const findZone = (id) => S.zones.find((z) => z.id === id) || (() => { throw notFound(`no zone ${id}`); })();
const findDisp = (id) => S.dispensers.find((d) => d.id === id) || (() => { throw notFound(`no dispenser ${id}`); })();

// ---- routes ---------------------------------------------------------------------------------
const routes = [];
const route = (method, pattern, perm, fn) => {
  const re = new RegExp(`^/api/v1${pattern.replace(/\{(\w+)\}/g, '(?<$1>[^/]+)')}$`);
  routes.push({ method, re, perm, fn, key: `${method} ${pattern}` });
};
// Query parameters each route accepts (as gateway/api/openapi.json): any other is a 400, so the
// tests catch a dashboard that sends one the gateway would refuse.
const LIST = ['limit', 'cursor'];
const QUERY = {
  'GET /zones': ['pond'],
  'GET /plans': ['pond', 'date'],
  'GET /meals': ['pond', 'date', 'status', ...LIST],
  'GET /doses': ['pond', 'zone', 'dispenser', 'status', 'meal', 'from', 'to', ...LIST],
  'GET /observations': ['pond', 'zone', 'kind', 'from', 'to', ...LIST],
  'GET /events': ['pond', 'dispenser', 'kind', 'active', 'from', 'to', ...LIST],
  'GET /audit': ['from', 'to', ...LIST],
  'GET /calibration-jobs': ['dispenser', 'status', ...LIST],
  'GET /reports/feed': ['from', 'to', 'pond', 'group'],
  'GET /reports/fcr': ['pond'],
  'GET /export/doses.csv': ['from', 'to', 'pond'],
};
// Body members each write accepts (additionalProperties: false) and the required ones.
const BODY = {
  'PATCH /ponds/{pond}': [['name', 'area_m2', 'stock', 'meals'], []],
  'POST /ponds/{pond}/pause': [['reason'], []],
  'POST /ponds/{pond}/resume': [['reason'], []],
  'PUT /zones/{zone}/override': [['weight', 'until'], ['weight']],
  'POST /dispensers/{id}/refill': [['mass_g'], []],
  'POST /doses': [['dispenser', 'target_g', 'controller', 'request_id'], ['dispenser', 'target_g']],
  'POST /stop-all': [['reason'], ['reason']],
  'POST /observations': [['pond', 'zone', 'kind', 'value', 'at', 'source'], ['pond', 'kind', 'value']],
  'POST /calibration-jobs': [['dispenser', 'masses_g'], ['dispenser', 'masses_g']],
  'POST /calibration-jobs/{id}/actions': [['action'], ['action']],
};
function checkRequest(r, q, body) {
  const allowed = QUERY[r.key] || [];
  for (const k of q.keys()) {
    if (!allowed.includes(k)) throw new Problem(400, 'Invalid request', `unknown query parameter ${k}`, [{ parameter: k, detail: 'not accepted here' }]);
  }
  const spec = BODY[r.key];
  if (!spec) return;
  const errors = [];
  for (const k of Object.keys(body)) if (!spec[0].includes(k)) errors.push({ pointer: `/${k}`, detail: 'unknown member' });
  for (const k of spec[1]) if (body[k] === undefined) errors.push({ pointer: `/${k}`, detail: 'required' });
  if (errors.length) throw new Problem(400, 'Invalid request', `${errors[0].pointer.slice(1)}: ${errors[0].detail}`, errors);
}

route('GET', '/whoami', 'read', ({ who }) => ({ user: who.user, role: who.role }));
route('GET', '/farm', 'read', () => farmOut());
route('PATCH', '/farm', 'admin', ({ body }) => {
  if (body.name !== undefined && (typeof body.name !== 'string' || !body.name.trim())) throw bad('/name', 'name must be a non-empty string');
  return farmOut();
});
route('GET', '/ponds', 'read', () => S.ponds.map(pondOut));
route('GET', '/ponds/{pond}', 'read', ({ p }) => pondOut(findPond(p.pond)));
route('PATCH', '/ponds/{pond}', 'admin', ({ p, body }) => {
  const pond = findPond(p.pond);
  if (body.meals !== undefined) {
    if (!Array.isArray(body.meals) || body.meals.length === 0) throw bad('/meals', 'meals must be a non-empty list');
    const errors = [];
    body.meals.forEach((m, i) => {
      if (typeof m.time !== 'string' || !/^([01]\d|2[0-3]):[0-5]\d$/.test(m.time)) errors.push({ pointer: `/meals/${i}/time`, detail: 'time must be HH:MM (00:00..23:59)' });
      if (typeof m.share !== 'number' || !(m.share > 0) || m.share > 1) errors.push({ pointer: `/meals/${i}/share`, detail: 'share must be a number in (0, 1]' });
    });
    const times = body.meals.map((m) => m.time);
    if (!errors.length && new Set(times).size !== times.length) errors.push({ pointer: '/meals', detail: 'two meals at the same time' });
    const sum = body.meals.reduce((a, m) => a + (Number(m.share) || 0), 0);
    if (!errors.length && Math.abs(sum - 1) > 0.001) errors.push({ pointer: '/meals', detail: `the shares add up to ${round1(sum * 100)} %, not 100 %` });
    if (errors.length) throw new Problem(400, 'Invalid request', errors[0].detail, errors);
    pond.meals = body.meals.map((m, i) => ({ id: m.id || `m${i + 1}`, time: m.time, share: m.share })).sort((a, b) => a.time.localeCompare(b.time));
  }
  if (body.name !== undefined) {
    if (typeof body.name !== 'string' || !body.name.trim()) throw bad('/name', 'name must be a non-empty string');
    pond.name = body.name;
  }
  broadcast('pond', pondOut(pond));
  return pondOut(pond);
});
for (const action of ['pause', 'resume']) {
  route('POST', `/ponds/{pond}/${action}`, 'operate', ({ p, who, body }) => {
    const pond = findPond(p.pond);
    pond.paused = action === 'pause';
    addEvent({ severity: 'info', kind: `pond_${action}d`, pond: pond.id, text: `${pond.name} ${action}d by ${who.user}${body.reason ? `: ${body.reason}` : ''}` });
    broadcast('pond', pondOut(pond));
    return pondOut(pond);
  });
}
route('GET', '/zones', 'read', ({ q }) => S.zones.filter((z) => !q.get('pond') || z.pond === q.get('pond')).map(strip));
route('GET', '/zones/{zone}', 'read', ({ p }) => strip(findZone(p.zone)));
route('PUT', '/zones/{zone}/override', 'operate', ({ p, body, who }) => {
  const z = findZone(p.zone);
  if (typeof body.weight !== 'number' || !(body.weight >= 0) || body.weight > 100) throw bad('/weight', 'weight must be a number from 0 to 100 (relative)');
  if (body.until != null && Number.isNaN(Date.parse(body.until))) throw bad('/until', 'until must be an RFC 3339 time');
  z.override = { weight: body.weight, until: body.until ?? null, by: who.user };
  z.weight_source = 'override';
  for (const zz of reweigh(z.pond)) broadcast('zone', zz);
  return strip(z);
});
route('DELETE', '/zones/{zone}/override', 'operate', ({ p }) => {
  const z = findZone(p.zone);
  z.override = null;
  z.weight_source = 'estimate';
  for (const zz of reweigh(z.pond)) broadcast('zone', zz);
  return strip(z);
});
route('GET', '/dispensers', 'read', () => S.dispensers.map(strip));
route('GET', '/dispensers/{id}', 'read', ({ p }) => strip(findDisp(p.id)));
route('POST', '/dispensers/{id}/refill', 'operate', ({ p, body }) => {
  const d = findDisp(p.id);
  if (body.mass_g !== undefined && (typeof body.mass_g !== 'number' || body.mass_g <= 0)) throw bad('/mass_g', 'mass_g must be a positive number of grams');
  d.state.hopper_g = Math.min(d.hopper_capacity_g, body.mass_g === undefined ? d.hopper_capacity_g : d.state.hopper_g + body.mass_g);
  d.state.updated_at = iso(Date.now());
  for (const e of S.events) if (e.dispenser === d.id && e.kind === 'hopper_low') e.active = false;
  broadcast('unit_state', unitState(d));
  return strip(d);
});

route('GET', '/plans', 'read', ({ q }) => {
  const pondId = q.get('pond');
  if (!pondId) throw new Problem(400, 'Invalid request', 'pond is required', [{ parameter: 'pond', detail: 'required' }]);
  const pond = findPond(pondId);
  const date = q.get('date') || localDay(Date.now());
  checkDateParam(q, 'date');
  const meals = pond.meals.map((m) => {
    const pl = planMeal(S, pond, m);
    const run = S.meals.find((r) => r.pond === pond.id && r.date === date && r.meal === m.id);
    const held = run && run.status === 'held';
    return { meal: m.id, time: m.time, status: held ? 'held' : 'planned', reason: held ? run.reason : null, ...pl };
  });
  const refill_requests = [];
  for (const d of S.dispensers.filter((x) => x.pond === pond.id)) {
    let need = 0;
    for (const m of meals) {
      const md = m.dispensers.find((x) => x.dispenser === d.id);
      need += md ? md.mass_g : 0;
      if (need > d.state.hopper_g) {
        refill_requests.push({ dispenser: d.id, needed_g: round1(need - d.state.hopper_g), hopper_g: d.state.hopper_g, before_meal: m.meal });
        break;
      }
    }
  }
  return {
    pond: pond.id, date, daily_ration_g: dailyRation(pond),
    factors: { rate_pct: 3.0, temperature: 1.0, tray: 0.95, water_quality: pond.conditions.do_mg_l < 4 ? 0.9 : 1.0 },
    reasons: pond.conditions.do_mg_l < 4 ? ['dissolved oxygen low: meals reduced 10 %'] : [],
    meals, refill_requests,
  };
});
route('GET', '/meals', 'read', ({ q }) => {
  checkDateParam(q, 'date');
  const date = q.get('date');
  const items = S.meals.filter((r) => (!date || r.date === date) && (!q.get('pond') || r.pond === q.get('pond')) && (!q.get('status') || r.status === q.get('status')));
  return page(items, q);
});

route('GET', '/doses', 'read', ({ q }) => {
  checkDateParam(q, 'from');
  checkDateParam(q, 'to');
  const f = (k, v) => !q.get(k) || q.get(k) === v;
  const items = S.doses.filter((d) => f('pond', d.pond) && f('zone', d.zone) && f('dispenser', d.dispenser) && f('status', d.status)
    && f('meal', d.meal ?? '') && inRange(d.created_at, d._day, q));
  return page(items, q);
});
route('GET', '/doses/{id}', 'read', ({ p }) => {
  const d = S.doses.find((x) => String(x.id) === p.id);
  if (!d) throw notFound(`no dose ${p.id}`);
  return strip(d);
});
route('POST', '/doses', 'ingest', ({ body, who, res }) => {
  if (body.request_id !== undefined && typeof body.request_id !== 'string') throw bad('/request_id', 'request_id must be a string');
  if (body.request_id && S.requests.has(body.request_id)) {
    return { status: 200, body: { dose: strip(S.requests.get(body.request_id)), created: false } };
  }
  const errors = [];
  if (typeof body.dispenser !== 'string' || !S.dispensers.some((d) => d.id === body.dispenser)) errors.push({ pointer: '/dispenser', detail: 'no such dispenser' });
  if (typeof body.target_g !== 'number' || !(body.target_g >= 0.1) || body.target_g > 2000) errors.push({ pointer: '/target_g', detail: 'target_g must be a number of grams from 0.1 to 2000' });
  if (body.controller != null && !['p', 'fuzzy', 'str'].includes(body.controller)) errors.push({ pointer: '/controller', detail: 'controller must be p, fuzzy or str' });
  if (errors.length) throw new Problem(400, 'Invalid request', errors[0].detail, errors);
  const d = findDisp(body.dispenser);
  if (!d.state.online) throw conflict(`dispenser ${d.id} is offline`);
  if (d.state.faults.length) throw conflict(`dispenser ${d.id} has an active fault (${d.state.faults.join(', ')})`);
  if (S.running.has(d.id)) throw conflict(`dispenser ${d.id} is dosing`);
  if (findPond(d.pond).paused) throw conflict(`${findPond(d.pond).name} is paused`);
  if (d.state.hopper_g < body.target_g) throw conflict(`the hopper of ${d.id} holds ${d.state.hopper_g} g, less than ${body.target_g} g`);
  const dose = startDose(d, body.target_g, body.controller, who);
  if (body.request_id) S.requests.set(body.request_id, dose);
  void res;
  return { status: 201, body: { dose: strip(dose), created: true } };
});
route('POST', '/stop-all', 'operate', ({ body, who }) => {
  if (typeof body.reason !== 'string' || !body.reason.trim()) throw bad('/reason', 'say why everything is stopped');
  const stopped = [];
  for (const d of S.dispensers) {
    if (S.running.has(d.id)) {
      const dose = S.doses.find((x) => x.id === d.state.dose_id);
      finishDose(d, dose, 'aborted', 'stopped');
      stopped.push(d.id);
    }
  }
  for (const p of S.ponds) {
    p.paused = true;
    broadcast('pond', pondOut(p));
  }
  addEvent({ severity: 'alarm', kind: 'stop_all', text: `Stop-all by ${who.user}${body.reason ? `: ${body.reason}` : ''}`, active: true });
  return { stopped, paused: S.ponds.map((p) => p.id) };
});

const OBS_KINDS = { tray_leftover_pct: [0, 100], shrimp_count: [0, 1e7], activity_index: [0, 10], do_mg_l: [0, 20], temperature_c: [0, 45] };
route('GET', '/observations', 'read', ({ q }) => page(S.observations.filter((o) => (!q.get('pond') || o.pond === q.get('pond')) && (!q.get('kind') || o.kind === q.get('kind'))).slice().reverse(), q));
route('POST', '/observations', 'ingest', ({ body, who }) => {
  const errors = [];
  if (!S.ponds.some((p) => p.id === body.pond)) errors.push({ pointer: '/pond', detail: 'no such pond' });
  if (body.zone != null && !S.zones.some((z) => z.id === body.zone && z.pond === body.pond)) errors.push({ pointer: '/zone', detail: 'no such zone in this pond' });
  const range = OBS_KINDS[body.kind];
  if (!range) errors.push({ pointer: '/kind', detail: `kind must be one of ${Object.keys(OBS_KINDS).join(', ')}` });
  else if (typeof body.value !== 'number' || body.value < range[0] || body.value > range[1]) errors.push({ pointer: '/value', detail: `value must be a number from ${range[0]} to ${range[1]}` });
  if (errors.length) throw new Problem(400, 'Invalid request', errors[0].detail, errors);
  const o = { id: S.ids.obs++, pond: body.pond, zone: body.zone ?? null, kind: body.kind, value: body.value, at: body.at || iso(Date.now()), source: 'api', by: who.user };
  S.observations.push(o);
  const pond = findPond(body.pond);
  if (body.kind === 'do_mg_l') pond.conditions = { ...pond.conditions, do_mg_l: body.value, at: o.at };
  if (body.kind === 'temperature_c') pond.conditions = { ...pond.conditions, temperature_c: body.value, at: o.at };
  if (body.kind === 'do_mg_l' || body.kind === 'temperature_c') broadcast('pond', pondOut(pond));
  return { status: 201, body: o };
});

route('GET', '/events', 'read', ({ q }) => {
  const active = q.get('active');
  const items = S.events.filter((e) => (!q.get('pond') || e.pond === q.get('pond')) && (!q.get('kind') || e.kind === q.get('kind'))
    && (!q.get('dispenser') || e.dispenser === q.get('dispenser'))
    && (active !== 'true' || (e.active && !e.acked_by)) && inRange(e.at, localDay(e.at), q));
  return page(items, q);
});
route('POST', '/events/{id}/ack', 'operate', ({ p, who }) => {
  const e = S.events.find((x) => String(x.id) === p.id);
  if (!e) throw notFound(`no event ${p.id}`);
  if (!e.acked_by) Object.assign(e, { acked_by: who.user, acked_at: iso(Date.now()) });
  broadcast('event', e);
  return strip(e);
});
route('GET', '/audit', 'admin', ({ q }) => page([], q));

route('GET', '/calibration-jobs', 'read', ({ q }) => page(S.jobs.filter((j) => !q.get('dispenser') || j.dispenser === q.get('dispenser')).slice().reverse(), q));
route('GET', '/calibration-jobs/{id}', 'read', ({ p }) => {
  const j = S.jobs.find((x) => String(x.id) === p.id);
  if (!j) throw notFound(`no calibration job ${p.id}`);
  return strip(j);
});
route('POST', '/calibration-jobs', 'operate', ({ body, who }) => {
  const errors = [];
  if (!S.dispensers.some((d) => d.id === body.dispenser)) errors.push({ pointer: '/dispenser', detail: 'no such dispenser' });
  if (!Array.isArray(body.masses_g) || body.masses_g.length < 2) errors.push({ pointer: '/masses_g', detail: 'give at least two known masses' });
  else body.masses_g.forEach((m, i) => { if (typeof m !== 'number' || m <= 0 || m > 2000) errors.push({ pointer: `/masses_g/${i}`, detail: 'each mass must be from 0 to 2000 g' }); });
  if (errors.length) throw new Problem(400, 'Invalid request', errors[0].detail, errors);
  if (S.jobs.some((j) => j.dispenser === body.dispenser && ['created', 'recording', 'fitted'].includes(j.state))) throw conflict(`a calibration of ${body.dispenser} is already open`);
  const j = { id: S.ids.job++, dispenser: body.dispenser, state: 'created', steps: body.masses_g.map((m) => ({ mass_g: m, state: 'pending' })), fit: null, created_at: iso(Date.now()), by: who.user };
  S.jobs.push(j);
  return { status: 201, body: j };
});
route('POST', '/calibration-jobs/{id}/actions', 'operate', ({ p, body }) => {
  const j = S.jobs.find((x) => String(x.id) === p.id);
  if (!j) throw notFound(`no calibration job ${p.id}`);
  const open = ['created', 'recording', 'fitted'].includes(j.state);
  switch (body.action) {
    case 'next': {
      if (!['created', 'recording'].includes(j.state)) throw conflict(`the job is ${j.state}`);
      const s = j.steps.find((x) => x.state !== 'done');
      if (!s) throw conflict('every step is recorded: fit next');
      s.state = 'done';
      j.state = 'recording';
      break;
    }
    case 'fit':
      if (j.steps.some((x) => x.state !== 'done')) throw conflict('record every step before fitting');
      if (j.state !== 'recording') throw conflict(`the job is ${j.state}`);
      j.state = 'fitted';
      j.fit = { rms_g: round1(0.4 + (hash(String(j.id)) % 10) / 10) , p95_g: round1(1.1 + (hash(String(j.id)) % 7) / 10) };
      break;
    case 'apply':
      if (j.state !== 'fitted') throw conflict('fit before applying');
      j.state = 'applied';
      break;
    case 'cancel':
      if (!open) throw conflict(`the job is ${j.state}`);
      j.state = 'failed';
      break;
    default:
      throw bad('/action', 'action must be next, fit, apply or cancel');
  }
  return strip(j);
});

route('GET', '/reports/feed', 'read', ({ q }) => {
  checkDateParam(q, 'from');
  checkDateParam(q, 'to');
  const group = q.get('group') || 'pond';
  if (!['pond', 'zone'].includes(group)) throw new Problem(400, 'Invalid request', 'group must be pond or zone', [{ parameter: 'group', detail: 'pond or zone' }]);
  const acc = new Map();
  for (const d of S.doses) {
    if (d.delivered_g == null || !inRange(d.created_at, d._day, q) || (q.get('pond') && d.pond !== q.get('pond'))) continue;
    const key = `${d._day}|${d.pond}|${group === 'zone' ? d.zone : ''}`;
    const r = acc.get(key) || { day: d._day, pond: d.pond, ...(group === 'zone' ? { zone: d.zone } : {}), delivered_g: 0, doses: 0 };
    r.delivered_g = round1(r.delivered_g + d.delivered_g);
    r.doses++;
    acc.set(key, r);
  }
  return { items: [...acc.values()].sort((a, b) => a.day.localeCompare(b.day) || a.pond.localeCompare(b.pond)) };
});
route('GET', '/reports/fcr', 'read', ({ q }) => ({
  items: S.ponds.filter((p) => !q.get('pond') || p.id === q.get('pond')).map((p) => {
    const feed = S.doses.filter((d) => d.pond === p.id).reduce((a, d) => a + (d.delivered_g ?? 0), 0);
    const gain = Math.round(p.stock.count * p.stock.growth_g_day * 7);
    return { pond: p.id, from: addDays(S.today, -7), to: S.today, feed_g: round1(feed), biomass_gain_g: gain, fcr: gain ? Math.round((feed / gain) * 100) / 100 : null };
  }).concat(q.get('pond') ? [] : [{ pond: 'pond-b', from: addDays(S.today, -35), to: addDays(S.today, -28), feed_g: 0, biomass_gain_g: 0, fcr: null }]),
}));
route('GET', '/export/doses.csv', 'read', ({ q }) => {
  const cols = ['id', 'pond', 'zone', 'dispenser', 'meal', 'target_g', 'delivered_g', 'error_g', 'controller', 'status', 'fault', 'requested_by', 'created_at', 'started_at', 'finished_at'];
  const rows = S.doses.filter((d) => inRange(d.created_at, d._day, q) && (!q.get('pond') || d.pond === q.get('pond')));
  const cell = (v) => (v == null ? '' : /[",\n]/.test(String(v)) ? `"${String(v).replace(/"/g, '""')}"` : String(v));
  return { raw: `${cols.join(',')}\n${rows.map((d) => cols.map((c) => cell(d[c])).join(',')).join('\n')}\n`, type: 'text/csv; charset=utf-8', headers: { 'content-disposition': 'attachment; filename="doses.csv"' } };
});
route('GET', '/users', 'admin', () => Object.values(TOKENS).map((t) => ({ name: t.user, role: t.role, created_at: iso(Date.now() - 30 * 86400e3) })));
route('GET', '/healthz', null, () => ({ status: 'ok', checks: { store: 'ok', dds: 'ok', buses: { 'rs485-1': 'ok' } } }));

// ---- mock-only hooks ------------------------------------------------------------------------
function mockHook(url, res) {
  const q = url.searchParams;
  if (url.pathname === '/mock/reset') {
    for (const t of S.running.values()) clearInterval(t);
    S = makeState();
    for (const c of wss.clients) c.close(1012, 'reset');
    return send(res, 200, { ok: true });
  }
  const d = S.dispensers.find((x) => x.id === (q.get('dispenser') || 'b1'));
  if (!d) return send(res, 404, { error: 'no such dispenser' });
  if (url.pathname === '/mock/fault') {
    const code = q.get('code') || 'motor_stall';
    if (S.running.has(d.id)) finishDose(d, S.doses.find((x) => x.id === d.state.dose_id), 'aborted', code);
    d.state.faults = [code];
    d.state.updated_at = iso(Date.now());
    broadcast('unit_state', unitState(d));
    const ev = addEvent({ severity: 'alarm', kind: 'unit_fault', pond: d.pond, dispenser: d.id, text: `Dispenser ${d.id}: ${code.replace(/_/g, ' ')}`, active: true });
    return send(res, 200, { ok: true, event: ev });
  }
  if (url.pathname === '/mock/clear') {
    d.state.faults = [];
    broadcast('unit_state', unitState(d));
    for (const e of S.events) if (e.dispenser === d.id && e.kind === 'unit_fault') e.active = false;
    return send(res, 200, { ok: true });
  }
  return send(res, 404, { error: 'no such hook' });
}

// ---- static files (what the gateway does with web/dist) -------------------------------------
const TYPES = { '.html': 'text/html; charset=utf-8', '.js': 'text/javascript', '.css': 'text/css', '.svg': 'image/svg+xml', '.png': 'image/png', '.ico': 'image/x-icon', '.json': 'application/json', '.webmanifest': 'application/manifest+json' };
function serveStatic(url, res) {
  let rel = decodeURIComponent(url.pathname);
  if (rel === '/' || !path.extname(rel)) rel = '/index.html';
  const file = path.join(DIST, path.normalize(rel));
  if (!file.startsWith(DIST)) return send(res, 403, 'forbidden', 'text/plain');
  fs.readFile(file, (err, data) => {
    if (err) return send(res, 404, rel === '/index.html' ? 'web/dist is not built: run npm run build' : 'not found', 'text/plain');
    res.writeHead(200, {
      'content-type': TYPES[path.extname(file)] || 'application/octet-stream',
      'cache-control': rel.startsWith('/assets/') ? 'public, max-age=31536000, immutable' : 'no-cache',
    });
    res.end(data);
  });
}

// ---- server ---------------------------------------------------------------------------------
S = makeState();
const server = http.createServer(async (req, res) => {
  const url = new URL(req.url, 'http://localhost');
  try {
    if (url.pathname.startsWith('/mock/') && req.method === 'POST') return mockHook(url, res);
    if (!url.pathname.startsWith('/api/')) return serveStatic(url, res);
    const candidates = routes.filter((r) => r.re.test(url.pathname));
    if (!candidates.length) throw notFound(`no route ${url.pathname}`);
    const r = candidates.find((c) => c.method === req.method);
    if (!r) throw new Problem(405, 'Method not allowed', `${req.method} is not allowed on ${url.pathname}`);
    let who = null;
    if (r.perm) {
      who = auth(req);
      need(who, r.perm);
    }
    const body = ['POST', 'PUT', 'PATCH'].includes(req.method) ? await readBody(req) : {};
    if (body === null || typeof body !== 'object' || Array.isArray(body)) throw new Problem(400, 'Invalid request', 'the body must be a JSON object');
    checkRequest(r, url.searchParams, body);
    const out = r.fn({ p: r.re.exec(url.pathname).groups || {}, q: url.searchParams, body, who, req, res });
    if (out && out.raw !== undefined) {
      res.writeHead(200, { 'content-type': out.type, ...out.headers });
      return res.end(out.raw);
    }
    if (out && out.status && out.body) return send(res, out.status, out.body);
    return send(res, 200, out ?? {});
  } catch (e) {
    if (e instanceof Problem) return sendProblem(res, e, url.pathname);
    console.error(e);
    return sendProblem(res, new Problem(500, 'Internal error', String(e.message || e)), url.pathname);
  }
});
server.on('upgrade', (req, socket, head) => {
  const url = new URL(req.url, 'http://localhost');
  if (url.pathname !== '/api/v1/stream') return socket.destroy();
  const who = TOKENS[url.searchParams.get('access_token') || ''];
  if (!who) {
    socket.write('HTTP/1.1 401 Unauthorized\r\nContent-Type: application/problem+json\r\nConnection: close\r\n\r\n{"title":"Unauthorized","detail":"access_token is not known"}');
    return socket.destroy();
  }
  wss.handleUpgrade(req, socket, head, (ws) => {
    // The snapshot: every dispenser (as a Dispenser object) and every pond.
    for (const d of S.dispensers) ws.send(JSON.stringify({ type: 'unit_state', data: strip(d) }));
    for (const p of S.ponds) ws.send(JSON.stringify({ type: 'pond', data: pondOut(p) }));
  });
});
// Idle units report now and then, like the bridge's periodic state.
setInterval(() => {
  for (const d of S.dispensers) {
    if (S.running.has(d.id) || !d.state.online) continue;
    d.state.updated_at = iso(Date.now());
    broadcast('unit_state', unitState(d));
  }
}, 5000).unref();

server.listen(PORT, HOST, () => {
  const a = server.address();
  console.log(`mock gateway listening on http://${HOST}:${a.port} (dist: ${DIST})`);
});
for (const sig of ['SIGINT', 'SIGTERM']) process.on(sig, () => process.exit(0));
