#!/usr/bin/env node
// Browser test of the dashboard against a running gateway (tests/e2e/run_e2e.sh starts one on SITL units).
//
//   FEEDER_URL=http://127.0.0.1:8080 FEEDER_SHOTS=/tmp/shots node tests/e2e.mjs
//
// Environment:
//   FEEDER_URL              gateway base URL, serving web/dist at / and the API at /api/v1 (required)
//   FEEDER_SHOTS            folder for the screenshots (default: a new temporary folder)
//   FEEDER_FAULT_CMD        shell command that makes a unit fault (run at the alarm step; the step
//                           is skipped when unset). FEEDER_URL is in its environment.
//   FEEDER_OPERATOR_TOKEN   default demo-operator;  FEEDER_VIEWER_TOKEN  default demo-viewer;
//   FEEDER_ADMIN_TOKEN      default demo-admin (set it to "" to skip the admin step)
//   FEEDER_UNITS            dispensers expected on the map (default 7: six and the blank one)
//   FEEDER_DOSE_G           grams of the manual dose (default 10)
//   FEEDER_DOSE_TIMEOUT_S   how long the dose may take (default 120)
//   FEEDER_ALARM_TIMEOUT_S  how long the alarm may take to show (default 60)
//   FEEDER_BLANK            the blank dispenser to commission (default d-a-new)
//   FEEDER_HANDS            feeder-sitl's --hands socket of the blank unit's line (the step that
//                           commissions it is skipped when unset); FEEDER_HANDS_JS the path of
//                           tests/e2e/hands.mjs, which plays the hands (run_e2e.sh sets both).
//                           FEEDER_HANDS_BY=demo: someone else's hands play (make demo runs
//                           hands.mjs): the test only reads the tray through the socket and
//                           presses Next once the prompt's mass is on it. Against make demo:
//                           FEEDER_HANDS=../build/demo/hands-a.sock FEEDER_HANDS_JS=../tests/e2e/hands.mjs
//                           FEEDER_HANDS_BY=demo (the step is skipped once d-a-new is configured)
//   FEEDER_COMMISSION_TIMEOUT_S  how long the commissioning may take (default 300; 0 skips it). It
//                           runs short settings: masses 0, 100, 250 g held 15 s, trial doses 60 and
//                           30 g, one 25 g verification dose.
//   FEEDER_E2E_STOP_ALL     0 skips the stop-all step (it stops every unit, then resumes every pond)
//   FEEDER_GATEWAY_KILL_CMD / FEEDER_GATEWAY_START_CMD  shell commands that kill the gateway (SIGKILL) and
//                           start it again on the same address and data (run_e2e.sh sets both): the
//                           stale-data banner step is skipped when unset
//   FEEDER_CHROMIUM         browser binary (default /usr/bin/chromium)
//
// Prints one line per step and closes with "e2e: N passed, N failed, N skipped"; exits 1 on a failure.
import { chromium } from 'playwright-core';
import { exec } from 'node:child_process';
import { createHmac, timingSafeEqual } from 'node:crypto';
import http from 'node:http';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { pathToFileURL } from 'node:url';
import { englishLeft, layoutProblems } from './layout-check.mjs';
import { checkPages, chooseLanguage, englishValues } from './screens.mjs';

const BASE = (process.env.FEEDER_URL || '').replace(/\/+$/, '');
if (!BASE) {
  console.error('e2e: set FEEDER_URL to the gateway base URL (e.g. http://127.0.0.1:8080)');
  process.exit(2);
}
const ORIGIN = new URL(BASE).origin;
const SHOTS = process.env.FEEDER_SHOTS || fs.mkdtempSync(path.join(os.tmpdir(), 'feeder-shots-'));
fs.mkdirSync(SHOTS, { recursive: true });
const OPERATOR = process.env.FEEDER_OPERATOR_TOKEN || 'demo-operator';
const VIEWER = process.env.FEEDER_VIEWER_TOKEN || 'demo-viewer';
const ADMIN = process.env.FEEDER_ADMIN_TOKEN ?? 'demo-admin';
const COMMISSION_TIMEOUT = Number(process.env.FEEDER_COMMISSION_TIMEOUT_S ?? 300) * 1000;
const BLANK = process.env.FEEDER_BLANK || 'd-a-new';
const HANDS = process.env.FEEDER_HANDS || '';
const HANDS_JS = process.env.FEEDER_HANDS_JS || '';
const HANDS_BY_DEMO = process.env.FEEDER_HANDS_BY === 'demo';
const UNITS = Number(process.env.FEEDER_UNITS || 7);
const DOSE_G = Number(process.env.FEEDER_DOSE_G || 10);
const DOSE_TIMEOUT = Number(process.env.FEEDER_DOSE_TIMEOUT_S || 120) * 1000;
const ALARM_TIMEOUT = Number(process.env.FEEDER_ALARM_TIMEOUT_S || 60) * 1000;
const FAULT_CMD = process.env.FEEDER_FAULT_CMD || '';
const GW_KILL = process.env.FEEDER_GATEWAY_KILL_CMD || '';
const GW_START = process.env.FEEDER_GATEWAY_START_CMD || '';
const PAGES = ['map', 'today', 'live', 'history', 'alarms', 'actions', 'commissioning'];
const WIDTHS = [390, 1280];
const FINAL = ['delivered', 'aborted', 'failed', 'lost'];

const results = [];
const ctx = {}; // what later steps need of earlier ones
class Skip extends Error {}

async function step(name, fn, { needs = [] } = {}) {
  const missing = needs.filter((k) => ctx[k] === undefined);
  const t0 = Date.now();
  if (missing.length) {
    results.push({ name, status: 'skipped' });
    console.log(`SKIP  ${name} (needs ${missing.join(', ')})`);
    return;
  }
  try {
    const note = await fn();
    results.push({ name, status: 'passed' });
    console.log(`PASS  ${name} (${((Date.now() - t0) / 1000).toFixed(1)} s)${note ? ` — ${note}` : ''}`);
  } catch (e) {
    if (e instanceof Skip) {
      results.push({ name, status: 'skipped' });
      console.log(`SKIP  ${name} — ${e.message}`);
      return;
    }
    results.push({ name, status: 'failed' });
    console.log(`FAIL  ${name} (${((Date.now() - t0) / 1000).toFixed(1)} s) — ${e.message.split('\n')[0]}`);
    if (process.env.FEEDER_E2E_VERBOSE) console.log(e.stack);
    try {
      await page.screenshot({ path: path.join(SHOTS, `failure-${slug(name)}.png`), fullPage: true });
    } catch {
      // the page may be gone
    }
  }
}
const slug = (s) => s.toLowerCase().replace(/[^a-z0-9]+/g, '-').replace(/^-|-$/g, '');
function assert(cond, msg) {
  if (!cond) throw new Error(msg);
}
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
function sh(cmd, timeout = 60000) {
  return new Promise((resolve, reject) => exec(cmd, { env: { ...process.env, FEEDER_URL: BASE }, timeout }, (err, out, errOut) => {
    if (err) reject(new Error(`${cmd} failed: ${err.message} ${errOut}`));
    else resolve(out);
  }));
}
async function apiGet(p, token = OPERATOR) {
  const r = await fetch(`${BASE}/api/v1${p}`, { headers: { Authorization: `Bearer ${token}` } });
  if (!r.ok) throw new Error(`GET ${p}: ${r.status}`);
  return r.json();
}
async function apiPost(p, body, token = OPERATOR) {
  const r = await fetch(`${BASE}/api/v1${p}`, { method: 'POST', headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
  const text = await r.text();
  if (!r.ok) throw new Error(`POST ${p}: ${r.status} ${text.slice(0, 200)}`);
  return text ? JSON.parse(text) : null;
}
// HH:MM of a farm clock instant in the farm's zone
const hhmm = (ms, timeZone) => new Intl.DateTimeFormat('en-GB', { timeZone, hour: '2-digit', minute: '2-digit', hourCycle: 'h23' }).format(new Date(ms));

// ---- browser --------------------------------------------------------------------------------
const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), 'feeder-e2e-profile-'));
const context = await chromium.launchPersistentContext(userDataDir, {
  executablePath: process.env.FEEDER_CHROMIUM || '/usr/bin/chromium',
  headless: true,
  args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking', '--disable-component-update', '--disable-sync'],
  viewport: { width: 1280, height: 900 },
  acceptDownloads: true,
});
const page = context.pages()[0] || (await context.newPage());
page.setDefaultTimeout(15000);
const foreign = new Set();
const pageErrors = [];
page.on('request', (r) => {
  const u = r.url();
  if (u.startsWith('data:') || u.startsWith('blob:')) return;
  const o = new URL(u);
  const sameHost = o.host === new URL(ORIGIN).host;
  if (!sameHost) foreign.add(u);
});
page.on('pageerror', (e) => pageErrors.push(String(e)));
page.on('console', (m) => {
  if (m.type() === 'error' && !/Failed to load resource|WebSocket/.test(m.text())) pageErrors.push(`console: ${m.text()}`);
});

const tid = (id) => page.getByTestId(id);
async function go(hash) {
  await page.goto(`${BASE}/#/${hash}`);
}
async function signIn(token, role) {
  await go('signin');
  await tid('signin-token').waitFor();
  await tid('signin-token').fill(token);
  await tid('signin-submit').click();
  await tid('page-map').waitFor({ timeout: 20000 });
  const shown = await tid('role').getAttribute('data-role');
  assert(shown === role, `the header shows role "${shown}", expected "${role}"`);
}
async function waitLive() {
  await page.waitForFunction(() => document.querySelector('[data-testid="live-badge"]')?.dataset.status === 'live', null, { timeout: 20000 });
}
async function shoot(name, width) {
  await page.setViewportSize({ width, height: width < 500 ? 844 : 900 });
  await sleep(350); // charts follow the width
  if (!(await page.locator('dialog[open]').count())) await page.evaluate(() => window.scrollTo(0, 0));
  await page.screenshot({ path: path.join(SHOTS, `${name}-${width}.png`), fullPage: true });
}
async function shootPages(prefix, pages) {
  for (const width of WIDTHS) {
    await page.setViewportSize({ width, height: width < 500 ? 844 : 900 });
    for (const p of pages) {
      await go(p);
      await tid(`page-${p}`).waitFor();
      await page.waitForLoadState('networkidle').catch(() => {});
      await sleep(400);
      await page.screenshot({ path: path.join(SHOTS, `${prefix}-${p}-${width}.png`), fullPage: true });
    }
  }
  await page.setViewportSize({ width: 1280, height: 900 });
}

// ---- steps ----------------------------------------------------------------------------------
console.log(`e2e against ${BASE}, screenshots in ${SHOTS}`);

await step('sign-in page renders', async () => {
  await go('signin');
  await tid('signin-token').waitFor();
  const problems = [];
  for (const w of WIDTHS) {
    await shoot('signin', w);
    problems.push(...(await page.evaluate(layoutProblems)).map((x) => `${w} px: ${x}`));
  }
  // ... and in Vietnamese, chosen on the sign-in page itself
  await chooseLanguage(page, 'vi');
  for (const w of WIDTHS) {
    await shoot('signin-vi', w);
    problems.push(...(await page.evaluate(layoutProblems)).map((x) => `vi ${w} px: ${x}`));
  }
  problems.push(...(await page.evaluate(englishLeft, englishValues('vi'))).map((x) => `vi: English left: ${x}`));
  await chooseLanguage(page, 'en');
  await page.setViewportSize({ width: 1280, height: 900 });
  assert(!problems.length, problems.slice(0, 5).join(' | '));
});

await step('a wrong token is refused with a message', async () => {
  await go('signin');
  await tid('signin-token').fill('not-a-token');
  await tid('signin-submit').click();
  await tid('form-error').waitFor();
  assert(await page.locator('[data-testid="page-map"]').count() === 0, 'signed in with a wrong token');
  const said = await tid('form-error').textContent();
  assert(said.includes('Token refused'), `the refusal reads "${said}", not the catalogue's "Token refused"`);
});

await step('sign in as operator', async () => {
  await signIn(OPERATOR, 'operator');
  await waitLive();
  ctx.operator = true;
  return `badge: ${await tid('live-badge').textContent()}`;
});

await step(`the map shows ${UNITS} units`, async () => {
  await go('map');
  const units = page.locator('svg g.unit[data-testid^="dispenser-"]');
  await page.waitForFunction((n) => document.querySelectorAll('svg g.unit[data-testid^="dispenser-"]').length >= n, UNITS, { timeout: 15000 });
  const n = await units.count();
  assert(n === UNITS, `${n} units on the map, expected ${UNITS}`);
  const states = await units.evaluateAll((els) => els.map((e) => `${e.dataset.id}:${e.dataset.state}`));
  const idle = states.find((s) => s.endsWith(':idle'));
  assert(idle, `no idle unit to dose with (${states.join(', ')})`);
  ctx.unit = idle.split(':')[0];
  assert(await page.locator('[data-testid^="zone-"] rect').count() > 0, 'no zones drawn');
  return states.join(' ');
}, { needs: ['operator'] });

// Issue 14, finding 5: hopper levels were "—" everywhere until a refill was recorded, and the plan assumed full
// hoppers. The map asks for the levels it does not know (a first-run prompt listing each unit, with its Refill
// button); a refill recorded there reaches the unit, and the level shows. After the manual dose (below), the
// unit's own estimate has gone down by what it delivered.
await step('the map asks for unknown hopper levels; a refill recorded there shows the level', async () => {
  await go('map');
  await tid(`unit-card-${ctx.unit}`).waitFor();
  const before = await apiGet(`/dispensers/${encodeURIComponent(ctx.unit)}`);
  const cap = Number(before.hopper_capacity_g);
  const known = before.state && before.state.hopper_g != null;
  if (!known) await tid(`hopper-unknown-${ctx.unit}`).waitFor();
  else assert(await tid(`hopper-unknown-${ctx.unit}`).count() === 0, `the prompt lists ${ctx.unit}, whose hopper holds ${before.state.hopper_g} g`);
  const listed = await page.locator('[data-testid^="hopper-unknown-"]').count();
  const open = known ? tid(`refill-open-${ctx.unit}`) : tid(`hopper-prompt-refill-${ctx.unit}`);
  await open.click();
  await tid('refill-dialog').waitFor();
  const resp = page.waitForResponse((r) => r.url().endsWith(`/api/v1/dispensers/${ctx.unit}/refill`));
  await tid('refill-submit').click(); // blank: filled to the top
  const r = await resp;
  assert(r.ok(), `POST .../refill answered ${r.status()}`);
  await tid('refill-dialog').waitFor({ state: 'detached' });
  await tid(`hopper-unknown-${ctx.unit}`).waitFor({ state: 'detached' });
  const evs = ((await apiGet('/events?limit=100')).items || []).filter((e) => e.kind === 'refilled' && e.dispenser === ctx.unit);
  assert(evs.some((e) => /the unit was told/.test(e.text)), `the refill did not reach the unit: ${evs.map((e) => e.text).join(' | ') || 'no refilled event'}`);
  const until = Date.now() + 10000;
  let pctShown;
  for (;;) {
    pctShown = Number(await tid(`hopper-${ctx.unit}`).getAttribute('data-pct'));
    if (pctShown === 100) break;
    assert(Date.now() < until, `the hopper of ${ctx.unit} shows ${pctShown} % after a refill to the top`);
    await sleep(200);
  }
  const label = await tid(`hopper-${ctx.unit}`).getAttribute('aria-label');
  assert(!label.includes('—'), `the hopper reads "${label}"`);
  ctx.hopper = { before: (await apiGet(`/dispensers/${encodeURIComponent(ctx.unit)}`)).state.hopper_g, cap };
  return `${known ? 'known already' : `${listed} unit(s) prompted`}; ${ctx.unit} refilled: "${label}"`;
}, { needs: ['unit'] });

await step('a bad dose shows the API error next to the field', async () => {
  await go(`live?d=${encodeURIComponent(ctx.unit)}`);
  await tid('dose-open').click();
  await tid('dose-dialog').waitFor();
  await tid('dose-target').fill('-5');
  const resp = page.waitForResponse((r) => r.url().includes('/api/v1/doses') && r.request().method() === 'POST');
  await tid('dose-submit').click();
  const r = await resp;
  assert(r.status() >= 400 && r.status() < 500, `POST /doses with -5 g answered ${r.status()}`);
  await tid('dose-dialog').getByTestId('form-error').waitFor();
  const problem = await r.json().catch(() => ({}));
  const pointed = (problem.errors || []).some((e) => e.pointer === '/target_g');
  if (pointed) await tid('field-error-target_g').waitFor();
  // Issue 14, finding 4: the old error goes once the value is corrected (it stayed after -5 -> 25 g)
  await tid('dose-target').fill('25');
  assert(await tid('dose-dialog').getByTestId('form-error').count() === 0, 'the error of -5 g still shows after correcting it to 25 g');
  assert(await tid('field-error-target_g').count() === 0, 'the field error of -5 g still shows after correcting it');
  // ... and warns of the hopper only when its content is known (it said "holds only —")
  const unit = await apiGet(`/dispensers/${encodeURIComponent(ctx.unit)}`);
  const hopper = unit.state ? unit.state.hopper_g : null;
  const warned = await tid('dose-hopper-warning').count();
  assert(hopper == null ? warned === 0 : warned === (25 > hopper ? 1 : 0), `hopper ${hopper} g: ${warned} hopper warning(s) for 25 g`);
  const summary = await tid('dose-summary').textContent();
  assert(!summary.includes('—'), `the summary shows an unknown value: "${summary}"`);
  await tid('dose-cancel').click();
  return `${r.status()} ${problem.title || ''}${pointed ? ', shown at target_g' : ''}; cleared at 25 g; hopper ${hopper ?? 'unknown'}, ${warned} warning`;
}, { needs: ['unit'] });

await step('a manual dose runs to completion on the live page', async () => {
  await go(`live?d=${encodeURIComponent(ctx.unit)}`);
  await tid('page-live').waitFor();
  await tid('dose-open').click();
  await tid('dose-dialog').waitFor();
  await tid('dose-target').fill(String(DOSE_G));
  const posts = [];
  const onResp = (r) => {
    if (r.url().includes('/api/v1/doses') && r.request().method() === 'POST') posts.push(r);
  };
  page.on('response', onResp);
  await shoot('operator-dose-dialog', 390);
  await page.setViewportSize({ width: 1280, height: 900 });
  await tid('dose-submit').dblclick(); // a double click doses once
  await tid('dose-dialog').waitFor({ state: 'detached', timeout: 15000 });
  await sleep(300);
  page.off('response', onResp);
  assert(posts.length >= 1, 'no POST /doses');
  const bodies = await Promise.all(posts.map((p) => p.json()));
  // {dose, created} (the mock) or the Dose itself, 201 when made and 200 for a repeated request_id
  const created = bodies.filter((b, i) => b.created === true || (b.created === undefined && posts[i].status() === 201));
  const ids = new Set(bodies.map((b) => (b.dose || b).id));
  assert(ids.size === 1 && created.length === 1, `the double click made ${ids.size} doses (${created.length} created)`);
  ctx.doseId = [...ids][0];
  const seen = new Set();
  const deadline = Date.now() + DOSE_TIMEOUT;
  let status = '';
  let shot = false;
  while (Date.now() < deadline) {
    const [pct, st] = await page.evaluate(() => [
      document.querySelector('[data-testid="live-progress"]')?.dataset.pct,
      document.querySelector('[data-testid="live-status"]')?.dataset.status,
    ]);
    if (pct !== undefined) seen.add(Number(pct));
    status = st;
    if (!shot && st === 'running' && Number(pct) > 20) {
      shot = true;
      for (const w of WIDTHS) await shoot('operator-live-running', w);
      await page.setViewportSize({ width: 1280, height: 900 });
    }
    if (FINAL.includes(st)) break;
    await sleep(100);
  }
  assert(status === 'delivered', `the dose ended "${status || 'not at all'}" within ${DOSE_TIMEOUT / 1000} s`);
  const finalPct = Number(await tid('live-progress').getAttribute('data-pct'));
  assert(finalPct >= 99, `progress stopped at ${finalPct} %`);
  const mid = [...seen].filter((v) => v > 0 && v < 100);
  const points = await page.evaluate(() => document.querySelectorAll('[data-testid="live-chart"] canvas').length);
  assert(points > 0, 'no chart drawn');
  for (const w of WIDTHS) await shoot('operator-live-done', w);
  await page.setViewportSize({ width: 1280, height: 900 });
  return `dose #${ctx.doseId}, progress seen ${mid.length ? `${Math.min(...mid)}..${Math.max(...mid)} %` : '(too fast to sample)'} then 100 %`;
}, { needs: ['unit'] });

await step('the dose is in the history', async () => {
  await go(`history?dispenser=${encodeURIComponent(ctx.unit)}`);
  const row = page.locator(`[data-testid="history-row"][data-dose-id="${ctx.doseId}"]`);
  await row.waitFor({ timeout: 15000 });
  const st = await row.getAttribute('data-status');
  assert(st === 'delivered', `history says ${st}`);
  return `row #${ctx.doseId} ${st}`;
}, { needs: ['doseId'] });

// Issue 14, finding 6: a manual dose counts in the pond's day total (it stayed 381 g after a 25.1 g dose).
await step('a manual dose counts in the day\'s total on Today', async () => {
  const auth = { headers: { Authorization: `Bearer ${OPERATOR}` } };
  const dose = await (await fetch(`${BASE}/api/v1/doses/${ctx.doseId}`, auth)).json();
  await go(`today?pond=${encodeURIComponent(dose.pond)}`);
  const total = tid(`today-delivered-${dose.pond}`);
  await total.waitFor({ timeout: 15000 });
  const shown = Number(await total.getAttribute('data-delivered-g'));
  const date = await tid('today-date').inputValue(); // the farm's today, as the page reads it
  const plan = await (await fetch(`${BASE}/api/v1/plans?pond=${encodeURIComponent(dose.pond)}&date=${date}`, auth)).json();
  const fed = plan.delivered || {};
  assert(Number(fed.manual_g) >= Number(dose.delivered_g) - 1e-6, `Plan.delivered.manual_g ${fed.manual_g} g leaves out the ${dose.delivered_g} g manual dose`);
  // read after the page: a meal may have delivered meanwhile, never less
  assert(shown >= Number(dose.delivered_g) - 1e-6 && shown <= Number(fed.total_g) + 0.05, `Today shows ${shown} g: the manual dose is ${dose.delivered_g} g, the gateway's day total ${fed.total_g} g`);
  const text = await total.textContent();
  assert(/by hand/.test(text), `the total does not say what was fed by hand: "${text}"`);
  return `${text.trim()}`;
}, { needs: ['doseId'] });

await step('after the dose the unit\'s own hopper estimate is down by what it delivered, on the map', async () => {
  const dose = await apiGet(`/doses/${ctx.doseId}`);
  const until = Date.now() + 15000;
  let now;
  for (;;) {
    now = Number((await apiGet(`/dispensers/${encodeURIComponent(ctx.unit)}`)).state.hopper_g);
    const drop = ctx.hopper.before - now;
    if (drop >= Number(dose.delivered_g) * 0.5) break;
    assert(Date.now() < until, `${ctx.unit}'s hopper reads ${now} g after delivering ${dose.delivered_g} g from ${ctx.hopper.before} g`);
    await sleep(300);
  }
  const drop = ctx.hopper.before - now;
  assert(drop <= Number(dose.delivered_g) * 1.5 + 1, `${ctx.unit}'s hopper went down ${drop.toFixed(1)} g for a ${dose.delivered_g} g dose`);
  await go('map');
  const want = Math.round((now / ctx.hopper.cap) * 100);
  await page.waitForFunction(([u, p]) => Number(document.querySelector(`[data-testid="hopper-${u}"]`)?.dataset.pct) === p, [ctx.unit, want], { timeout: 10000 });
  return `${ctx.hopper.before} → ${now} g (${dose.delivered_g} g delivered), map ${want} %`;
}, { needs: ['doseId', 'hopper'] });

await step('history pages with next_cursor and downloads the CSV', async () => {
  await go('history');
  await tid('history-row').first().waitFor();
  const before = await tid('history-row').count();
  if (await tid('history-more').isVisible()) {
    await tid('history-more').click();
    await page.waitForFunction((n) => document.querySelectorAll('[data-testid="history-row"]').length > n, before);
  }
  const after = await tid('history-row').count();
  const [dl] = await Promise.all([page.waitForEvent('download'), tid('history-csv').click()]);
  const file = path.join(SHOTS, 'doses.csv');
  await dl.saveAs(file);
  const text = fs.readFileSync(file, 'utf8');
  assert(text.split('\n')[0].includes(','), 'the CSV has no header line');
  return `${before} → ${after} rows, CSV ${text.split('\n').filter(Boolean).length - 1} lines`;
}, { needs: ['operator'] });

// ---- a webhook receiver on loopback (issue 14 item 4) ---------------------------------------------
// It checks each POST as gateway/api/openapi.json's WebhookPayload says a receiver must: HMAC-SHA256 with the
// endpoint's secret over X-Feeder-Timestamp, a dot and the body's exact bytes, "sha256=<hex>", compared in
// constant time; the timestamp within 300 s of this clock. It answers 204 to a good one and 401 to a bad one.
const HOOK_SECRET = `e2e-${crypto.randomUUID()}`;
const hookSeen = []; // {type, delivery, event, valid, why}
const receiver = http.createServer((req, res) => {
  const chunks = [];
  req.on('data', (c) => chunks.push(c));
  req.on('end', () => {
    const raw = Buffer.concat(chunks);
    const ts = String(req.headers['x-feeder-timestamp'] || '');
    const sig = String(req.headers['x-feeder-signature'] || '');
    const want = `sha256=${createHmac('sha256', HOOK_SECRET).update(`${ts}.`).update(raw).digest('hex')}`;
    let why = '';
    if (sig.length !== want.length || !timingSafeEqual(Buffer.from(sig), Buffer.from(want))) why = `signature ${sig.slice(0, 20)}… is not the HMAC of the body`;
    else if (!/^\d+$/.test(ts) || Math.abs(Date.now() / 1000 - Number(ts)) > 300) why = `timestamp ${ts} is more than 300 s off`;
    let body = null;
    try {
      body = JSON.parse(raw.toString('utf8'));
    } catch {
      why = why || 'the body is not JSON';
    }
    hookSeen.push({ type: req.headers['x-feeder-event'], delivery: req.headers['x-feeder-delivery'], body, valid: !why, why });
    res.writeHead(why ? 401 : 204).end();
  });
});
await new Promise((resolve) => receiver.listen(0, '127.0.0.1', resolve));
const HOOK_URL = `http://127.0.0.1:${receiver.address().port}/feeder-hook`;
async function hookWait(pred, what, timeoutMs) {
  const until = Date.now() + timeoutMs;
  for (;;) {
    const hit = hookSeen.find(pred);
    if (hit) return hit;
    assert(Date.now() < until, `the receiver got no ${what} within ${timeoutMs / 1000} s (${hookSeen.map((x) => `${x.type}${x.valid ? '' : ` invalid: ${x.why}`}`).join(', ') || 'nothing'})`);
    await sleep(250);
  }
}

// A second tab signed in as admin (a tab keeps its own token): the admin screens, while the operator's tab goes on.
let adminPage = null;
async function adminTab() {
  if (adminPage) return adminPage;
  const p = await context.newPage();
  p.setDefaultTimeout(15000);
  p.on('pageerror', (e) => pageErrors.push(`admin tab: ${e}`));
  await p.goto(`${BASE}/#/signin`);
  await p.getByTestId('signin-token').fill(ADMIN);
  await p.getByTestId('signin-submit').click();
  await p.getByTestId('page-map').waitFor({ timeout: 20000 });
  assert(await p.getByTestId('role').getAttribute('data-role') === 'admin', 'the admin tab is not signed in as admin');
  adminPage = p;
  return p;
}
// The admin tab in front while `fn` uses it, then the operator's again: a tab behind another renders no frames
// (no media-query change, no animation frame), and the operator's steps measure layouts and click.
async function asAdmin(fn) {
  const p = await adminTab();
  await p.bringToFront();
  try {
    return await fn(p);
  } finally {
    await page.bringToFront();
  }
}

await step('admin: a webhook endpoint added on the webhook panel answers its test with a valid signature', async () => {
  if (!ADMIN) throw new Skip('FEEDER_ADMIN_TOKEN is empty');
  return asAdmin(async (p) => {
  await p.goto(`${BASE}/#/actions`);
  await p.getByTestId('webhook-form').waitFor();
  await p.getByTestId('webhook-id').fill('e2e-hook');
  await p.getByTestId('webhook-url').fill(HOOK_URL);
  await p.getByTestId('webhook-secret').fill(HOOK_SECRET);
  // the panel's default events: alarm.raised, alarm.cleared, alarm.acknowledged
  const events = await p.getByTestId('webhook-events').inputValue();
  assert(/alarm\.raised/.test(events) && /alarm\.cleared/.test(events), `the panel's events are "${events}"`);
  const resp = p.waitForResponse((r) => r.url().endsWith('/api/v1/webhooks') && r.request().method() === 'POST');
  await p.getByTestId('webhook-add').click();
  const r = await resp;
  assert(r.status() === 201, `POST /webhooks answered ${r.status()} ${(await r.text()).slice(0, 200)}`);
  await p.getByTestId('webhook-e2e-hook').waitFor();
  assert(!(await p.getByTestId('webhook-list').textContent()).includes(HOOK_SECRET), 'the secret is shown on the panel');
  await p.getByTestId('webhook-test-e2e-hook').click();
  const ping = await hookWait((x) => x.type === 'ping', 'ping', 20000);
  assert(ping.valid, `the ping's ${ping.why}`);
  ctx.hook = 'e2e-hook';
  return `${HOOK_URL}: ping ${ping.delivery} signed and in time`;
  });
}, { needs: ['operator'] });

await step('an injected fault raises an alarm, and it can be acknowledged', async () => {
  if (!FAULT_CMD) throw new Skip('FEEDER_FAULT_CMD is not set');
  await go('alarms');
  await tid('page-alarms').waitFor();
  await page.waitForLoadState('networkidle').catch(() => {});
  const before = new Set(await page.locator('[data-testid="alarm-row"]').evaluateAll((els) => els.map((e) => e.dataset.eventId)));
  // every event raised so far, listed or not yet (an alarm raised at start, d-a-new's, may not be drawn yet): the
  // fault's alarm is one raised after this
  for (const e of (await apiGet('/events?limit=500')).items || []) before.add(String(e.id));
  await new Promise((resolve, reject) => exec(FAULT_CMD, { env: { ...process.env, FEEDER_URL: BASE }, timeout: 60000 }, (err, out, errOut) => {
    if (err) reject(new Error(`FEEDER_FAULT_CMD failed: ${err.message} ${errOut}`));
    else resolve(out);
  }));
  const handle = await page.waitForFunction((seen) => {
    const rows = [...document.querySelectorAll('[data-testid="alarm-row"]')];
    const r = rows.find((e) => !seen.includes(e.dataset.eventId) && e.dataset.severity === 'alarm');
    return r ? r.dataset.eventId : null;
  }, [...before], { timeout: ALARM_TIMEOUT });
  const id = await handle.jsonValue();
  const count = Number(await tid('alarm-count').textContent());
  assert(count >= 1, 'the nav shows no open alarm');
  let hookNote = '';
  if (ctx.hook) {
    // the same alarm reached the receiver, signed (issue 14 item 4: an alarm reaches a person not at the screen)
    const hit = await hookWait((x) => x.type === 'alarm.raised' && x.body && x.body.event && String(x.body.event.id) === String(id), `alarm.raised for #${id}`, 20000);
    assert(hit.valid, `alarm.raised of #${id}: ${hit.why}`);
    assert(hit.body.event.severity === 'alarm' && hit.body.event.active === true, `alarm.raised carries ${JSON.stringify(hit.body.event).slice(0, 200)}`);
    hookNote = `; webhook ${hit.delivery} signed`;
  }
  await tid(`ack-${id}`).click();
  await page.locator(`[data-testid="alarm-row"][data-event-id="${id}"][data-acked="true"]`).waitFor();
  ctx.alarm = id;
  return `alarm #${id} shown live, acknowledged${hookNote}`;
}, { needs: ['operator'] });

await step(`the blank ${BLANK} is commissioned from the dashboard to a verified dose`, async () => {
  if (!COMMISSION_TIMEOUT) throw new Skip('FEEDER_COMMISSION_TIMEOUT_S=0');
  if (!HANDS || !HANDS_JS) throw new Skip('FEEDER_HANDS / FEEDER_HANDS_JS are not set (no hands to place the masses)');
  const { handsCommand, playPrompt } = await import(pathToFileURL(HANDS_JS).href);
  // from the map: the blank unit's card leads to the commissioning page
  await go('map');
  await tid(`unit-card-${BLANK}`).waitFor();
  if (!(await tid(`commission-open-${BLANK}`).count())) throw new Skip(`${BLANK} is not blank (configured already)`);
  await tid(`commission-open-${BLANK}`).click();
  await tid('page-commissioning').waitFor();
  await tid(`needs-${BLANK}`).waitFor({ timeout: 20000 });
  await tid(`commission-pick-${BLANK}`).click();
  assert(await tid('commission-dispenser').inputValue() === BLANK, 'Commission did not choose the blank unit');
  await tid('commission-masses').fill('0, 100, 250');
  await tid('commission-advanced').locator('summary').click();
  await tid('commission-hold').fill('15');
  await tid('commission-trials-input').fill('60, 30');
  await tid('commission-verify-input').fill('25');
  // a refused request shows its problem on the form, at the field it names
  await tid('commission-hold').fill('5');
  const bad = page.waitForResponse((r) => r.url().endsWith('/api/v1/commissioning-jobs') && r.request().method() === 'POST');
  await tid('commission-start').click();
  const br = await bad;
  assert(br.status() === 400, `hold_s 5 (below the minimum 10) answered ${br.status()}`);
  await tid('commission-form').getByTestId('form-error').waitFor();
  const badProblem = await br.json().catch(() => ({}));
  if ((badProblem.errors || []).some((e) => e.pointer === '/hold_s')) await tid('field-error-hold_s').waitFor();
  await tid('commission-hold').fill('15');
  for (const w of WIDTHS) await shoot('operator-commissioning-start', w);
  await page.setViewportSize({ width: 1280, height: 900 });
  const created = page.waitForResponse((r) => r.url().endsWith('/api/v1/commissioning-jobs') && r.request().method() === 'POST');
  await tid('commission-start').click();
  const cr = await created;
  assert(cr.status() === 201, `POST /commissioning-jobs answered ${cr.status()} ${(await cr.text()).slice(0, 200)}`);
  const job = await cr.json();
  ctx.commissionJob = job.id;
  await page.locator(`[data-testid="commission-state"]`).waitFor();
  // a second job on the same line is refused (one at a time per line): 409, shown on the form
  const again = page.waitForResponse((r) => r.url().endsWith('/api/v1/commissioning-jobs') && r.request().method() === 'POST');
  await tid('commission-dispenser').selectOption(BLANK);
  await tid('commission-start').click();
  const ar = await again;
  assert(ar.status() === 409, `a second job for ${BLANK} answered ${ar.status()}`);
  await tid('commission-form').getByTestId('form-error').waitFor();
  const deadline = Date.now() + COMMISSION_TIMEOUT;
  const acts = [];
  const shot = new Set();
  let st = '';
  const answer = async (action) => {
    const resp = page.waitForResponse((r) => /\/api\/v1\/commissioning-jobs\/[^/]+\/actions$/.test(r.url()) && r.request().method() === 'POST');
    await tid(`commission-${action}`).click();
    const r = await resp;
    assert(r.ok(), `POST .../actions {${action}} answered ${r.status()} ${(await r.text()).slice(0, 200)}`);
    // the buttons go until the job has moved on: the same prompt is never answered twice
    await tid(`commission-${action}`).waitFor({ state: 'detached', timeout: 10000 });
  };
  while (Date.now() < deadline) {
    st = await tid('commission-state').getAttribute('data-state');
    if (!['running', 'waiting'].includes(st)) break;
    const prompt = await page.evaluate(() => {
      const p = document.querySelector('[data-testid="commission-prompt"]');
      const has = (id) => Boolean(document.querySelector(`[data-testid="commission-${id}"]`));
      return p ? { kind: p.dataset.kind, mass_g: p.dataset.massG === '' ? undefined : Number(p.dataset.massG), next: has('next'), accept: has('accept') } : null;
    });
    if (prompt && (prompt.kind === 'place' || prompt.kind === 'fill_hopper') && prompt.next) {
      let sent = [];
      if (HANDS_BY_DEMO) {
        // the demo's hands act on the prompt: the tray tells when they have
        const until = Date.now() + 15000;
        for (;;) {
          const t = await handsCommand(HANDS, `tray ${job.unit_id}`);
          if (prompt.kind !== 'place' || Math.abs(t.calibration_g - (prompt.mass_g || 0)) < 0.01) break;
          assert(Date.now() < until, `the demo's hands did not put ${prompt.mass_g} g on the tray (it holds ${t.calibration_g} g)`);
          await sleep(250);
        }
        if (prompt.kind === 'fill_hopper') await sleep(3000); // the refill, and its POST /refill
        sent.push('by the demo');
      } else {
        sent = await playPrompt(HANDS, job.unit_id, prompt);
      }
      if (prompt.kind === 'fill_hopper' && !HANDS_BY_DEMO) {
        const rr = await fetch(`${BASE}/api/v1/dispensers/${encodeURIComponent(BLANK)}/refill`, { method: 'POST', headers: { Authorization: `Bearer ${OPERATOR}`, 'Content-Type': 'application/json' }, body: '{}' });
        sent.push(`refill ${rr.status}`);
      }
      if (prompt.kind === 'place' && prompt.mass_g > 0 && !shot.has('place')) {
        shot.add('place');
        for (const w of WIDTHS) await shoot('operator-commissioning-place', w);
        await page.setViewportSize({ width: 1280, height: 900 });
      }
      await answer('next');
      acts.push(`${prompt.kind}${prompt.mass_g !== undefined ? ` ${prompt.mass_g}` : ''}`);
    } else if (prompt && prompt.kind === 'review' && prompt.accept) {
      const which = await tid('commission-review').getAttribute('data-step');
      if (!shot.has(which)) {
        shot.add(which);
        if (which === 'calibration') {
          const rms = await tid('commission-rms').textContent();
          assert(/\d/.test(rms), `no RMS shown at the calibration review (${rms})`);
        } else {
          const k = await tid('commission-k').textContent();
          assert(/\d/.test(k), `no K shown at the step test review (${k})`);
        }
        await sleep(300); // the plot is drawn on the next frame
        for (const w of WIDTHS) await shoot(`operator-commissioning-review-${which}`, w);
        await page.setViewportSize({ width: 1280, height: 900 });
      }
      await answer('accept');
      acts.push(`accept ${which}`);
    } else {
      await sleep(300);
    }
  }
  if (st !== 'done') {
    const err = await page.locator('[data-testid="commission-error"]').textContent().catch(() => '');
    throw new Error(`job #${job.id} ended "${st}" (${acts.join(', ')})${err ? `: ${err}` : ''}${Date.now() >= deadline ? ` — not done within ${COMMISSION_TIMEOUT / 1000} s` : ''}`);
  }
  await tid('commission-verified').waitFor();
  const rows = await tid('commission-verify-row').evaluateAll((els) => els.map((e) => Number(e.dataset.errorG)));
  assert(rows.length >= 1 && rows.every((e) => Number.isFinite(e)), `no verification dose shown (${rows})`);
  await tid('commission-report').waitFor({ timeout: 15000 });
  assert(await tid('commission-step-done').getAttribute('data-status') === 'done', 'the stepper does not show Done');
  await sleep(300);
  for (const w of WIDTHS) await shoot('operator-commissioning-done', w);
  await page.setViewportSize({ width: 1280, height: 900 });
  // the unit is configured now: it leaves the list of those that need it
  await tid(`needs-${BLANK}`).waitFor({ state: 'detached', timeout: 30000 }).catch(() => {});
  ctx.commissioned = job.id;
  return `job #${job.id}: ${acts.join(', ')}; verification error ${rows.map((e) => `${e.toFixed(2)} g`).join(', ')}`;
}, { needs: ['operator'] });

// The alarm cleared (its units answer again once it was acknowledged): alarm.cleared reaches the receiver,
// signed, and the panel lists the endpoint's deliveries as delivered.
await step('the cleared alarm reaches the webhook receiver too; the panel lists the deliveries', async () => {
  const hit = await hookWait((x) => x.type === 'alarm.cleared' && x.body && x.body.event && String(x.body.event.id) === String(ctx.alarm), `alarm.cleared for #${ctx.alarm}`, 90000);
  assert(hit.valid, `alarm.cleared of #${ctx.alarm}: ${hit.why}`);
  assert(hit.body.event.active === false, `alarm.cleared carries an active event: ${JSON.stringify(hit.body.event).slice(0, 200)}`);
  const bad = hookSeen.filter((x) => !x.valid);
  assert(!bad.length, `${bad.length} delivery(ies) failed the check: ${bad.map((x) => `${x.type} ${x.why}`).join('; ')}`);
  const n = await asAdmin(async (p) => {
    await p.goto(`${BASE}/#/actions`);
    await p.getByTestId(`webhook-show-${ctx.hook}`).click();
    await p.locator(`[data-testid="webhook-deliveries-${ctx.hook}"] li[data-outcome="delivered"]`).first().waitFor();
    return p.locator(`[data-testid="webhook-deliveries-${ctx.hook}"] li[data-outcome="delivered"]`).count();
  });
  return `${hit.delivery} signed; ${hookSeen.length} deliveries received (${[...new Set(hookSeen.map((x) => x.type))].join(', ')}), ${n} listed delivered`;
}, { needs: ['hook', 'alarm'] });

// Issue 14 items 5 and 6: every page in English, Vietnamese and Spanish at 390 and 1280 px, the language
// chosen in the header as a user would. Each page is screenshot (operator-<lang>-<page>-<width>.png) and
// checked in the page (tests/layout-check.mjs): no visible element with text is wider than its box (unless
// it scrolls by design, or ends in an ellipsis with its whole text in a title), no zone label is wider than
// its zone, the page is not wider than the window, no two siblings in the flow (cards, chips, buttons,
// fields, labels) intersect, no toast covers a card; in vi and es no English catalogue message shows (text
// nodes, options, titles, placeholders, aria-labels; the gateway's own English is marked lang="en").
await step('every page in English, Vietnamese and Spanish at 390 and 1280 px: no clipped text, no overlap, no English left', async () => {
  const problems = [];
  let shots = 0;
  try {
    for (const lang of ['en', 'vi', 'es']) {
      await go('map');
      await tid('page-map').waitFor();
      await chooseLanguage(page, lang);
      const r = await checkPages(page, { base: BASE, shots: SHOTS, prefix: 'operator', lang, pages: PAGES, widths: WIDTHS });
      shots += r.shots;
      problems.push(...r.problems);
      if (lang === 'en') {
        // one rounding: a zone's share on the map is the one of Today's plan (37 % against 38 % before)
        await go('map');
        await tid('page-map').waitFor();
        const onMap = await page.locator('[data-testid^="zone-pct-"]').evaluateAll((els) => els.map((e) => [e.dataset.testid.slice(9), e.dataset.pct]));
        await go('today');
        await page.locator('[data-testid^="share-"]').first().waitFor();
        const onToday = await page.locator('[data-testid^="share-"]').evaluateAll((els) => els.map((e) => [e.dataset.testid, e.textContent.trim()]));
        for (const [zone, p] of onMap) {
          const cell = onToday.find(([id]) => id.endsWith(`-${zone}`));
          if (cell && cell[1] !== p) problems.push(`zone ${zone}: ${p} on the map, ${cell[1]} on Today`);
        }
      }
      if (lang === 'vi') {
        // kept for this user: a reload stays in Vietnamese
        await page.reload();
        await tid('page-commissioning').or(tid('page-map')).first().waitFor({ timeout: 20000 });
        const kept = await page.evaluate(() => document.documentElement.lang);
        if (kept !== 'vi') problems.push(`the language after a reload is "${kept}", not vi`);
      }
    }
  } finally {
    await page.setViewportSize({ width: 1280, height: 900 });
    await go('map');
    await tid('page-map').waitFor();
    await chooseLanguage(page, 'en'); // the later steps read English words
  }
  assert(!problems.length, `${problems.length} problem(s): ${problems.slice(0, 8).join(' | ')}`);
  return `${shots} screenshots (en, vi, es × ${WIDTHS.join(' and ')} px × ${PAGES.length} pages), none clipped, overlapping or with English left`;
}, { needs: ['operator'] });

await step('the stream badge survives a reload (token kept in the tab)', async () => {
  await page.reload();
  await tid('page-map').or(tid(`page-${PAGES[PAGES.length - 1]}`)).first().waitFor({ timeout: 20000 });
  await waitLive();
  assert(await tid('signin-token').count() === 0, 'asked to sign in again after a reload');
}, { needs: ['operator'] });

// Issue 14, finding 3 and issue 20 item 5: the gateway killed while a page is open. Within 5 s a banner says
// the data is stale since HH:MM (the farm's zone) and what the units do without the gateway, the live values
// are greyed and Stop all is unavailable with its reason; all of it goes once the gateway is back.
await step('the gateway killed shows the stale banner within 5 s; it clears after the restart', async () => {
  if (!GW_KILL || !GW_START) throw new Skip('FEEDER_GATEWAY_KILL_CMD / FEEDER_GATEWAY_START_CMD are not set');
  await go('map');
  await tid('page-map').waitFor();
  await waitLive();
  assert(await tid('stale-banner').isHidden(), 'the stale banner shows while the gateway answers');
  const farm = await apiGet('/farm');
  const clock0 = { farm: Date.parse(farm.now), real: Date.now() };
  const tKill = Date.now();
  await sh(GW_KILL);
  await tid('stale-banner').waitFor({ state: 'visible', timeout: 5000 });
  const took = Date.now() - tKill;
  assert(took <= 5000, `the banner came ${took} ms after the kill`);
  const since = (await tid('stale-since').textContent()).trim();
  const m = /lost since (\d\d:\d\d)/.exec(since);
  assert(m, `the banner does not say "lost since HH:MM": "${since}"`);
  // the last word came at most a few seconds before the kill, read in the farm's zone
  const atKill = clock0.farm + (tKill - clock0.real);
  const ok = [atKill, atKill - 5000].map((t) => hhmm(t, farm.timezone));
  assert(ok.includes(m[1]), `lost since ${m[1]}, the farm clock (${farm.timezone}) read ${ok[0]} at the kill`);
  const what = await tid('stale-what').innerText();
  for (const t of ['Held meals stay held', 'finishes or aborts at the unit', 'Stop all is unavailable'])
    assert(what.includes(t), `the banner does not say "${t}": ${what}`);
  const lh = farm.line_handover;
  assert(lh && what.includes(Number(lh.ahead_min) > 0 ? `fed by the bridges once ${lh.grace_min} min` : 'not handed to the lines'),
    `the banner does not say what this gateway's handover (${JSON.stringify(lh)}) does: ${what}`);
  assert(await page.evaluate(() => document.body.dataset.stale) === 'true', 'the page is not marked stale');
  const grey = await page.locator('.unit-card').first().evaluate((e) => getComputedStyle(e).filter);
  assert(/grayscale/.test(grey), `a unit card is not greyed (filter ${grey})`);
  assert(await tid('stop-all').isDisabled(), 'Stop all is still usable without the gateway');
  assert(/unavailable/i.test(await tid('stop-all').textContent()), 'Stop all does not say it is unavailable');
  assert(await tid('live-badge').getAttribute('data-status') === 'lost', 'the badge does not say the gateway is lost');
  for (const w of WIDTHS) await shoot('operator-stale-map', w);
  await page.setViewportSize({ width: 1280, height: 900 });
  await sh(GW_START);
  const tStart = Date.now();
  await tid('stale-banner').waitFor({ state: 'hidden', timeout: 60000 });
  const back = Date.now() - tStart;
  await waitLive();
  assert(await page.evaluate(() => document.body.dataset.stale) === 'false', 'the page is still marked stale');
  assert(!(await tid('stop-all').isDisabled()), 'Stop all is still unavailable with the gateway back');
  // the units report to the new gateway before the next steps dose
  const until = Date.now() + 60000;
  for (;;) {
    const ds = await apiGet('/dispensers').catch(() => []);
    if (ds.filter((d) => d.state && d.state.online).length >= UNITS) break;
    assert(Date.now() < until, 'the units did not come back online within 60 s of the restart');
    await sleep(500);
  }
  return `banner ${took} ms after the kill, "${since}"; cleared ${(back / 1000).toFixed(1)} s after the restart`;
}, { needs: ['operator'] });

// The planner's split of a day's decigrams over the meals' shares (gateway/planner/src/plan.cpp split_by_shares):
// floors, then the remainders' largest first, one decigram each.
function splitByShares(totalDg, shares) {
  const out = shares.map((sh) => Math.floor(totalDg * sh + 1e-9));
  let given = out.reduce((a, b) => a + b, 0);
  const rema = shares.map((sh, i) => [totalDg * sh - out[i], i]).sort((a, b) => (a[0] !== b[0] ? b[0] - a[0] : a[1] - b[1]));
  for (let k = 0; given < totalDg && k < rema.length; ++k, ++given) out[rema[k][1]] += 1;
  return out;
}
// farm-local YYYY-MM-DDTHH:MM of an instant (what a datetime-local field holds)
const farmLocal = (ms, timeZone) => new Intl.DateTimeFormat('sv-SE', { timeZone, year: 'numeric', month: '2-digit', day: '2-digit', hour: '2-digit', minute: '2-digit', hourCycle: 'h23' }).format(new Date(ms)).replace(' ', 'T');
async function mealRun(pond, date, meal, time) {
  return ((await apiGet(`/meals?pond=${encodeURIComponent(pond)}&date=${date}`)).items || []).find((m) => m.meal === meal && m.time === time);
}

// Issue 14, finding 10 (the admin screens the API has): the farm's make-up rule chosen on the dashboard, and
// the write in the audit log. The rule is read back from GET /farm: the make-up step computes with it.
await step('admin: the make-up rule is set on the dashboard; the audit log shows the write', async () => {
  if (!ADMIN) throw new Skip('FEEDER_ADMIN_TOKEN is empty');
  return asAdmin(async (p) => {
  await p.goto(`${BASE}/#/actions`);
  await p.getByTestId('policy-form').waitFor();
  await p.getByTestId('policy-make-up').selectOption('next_meal');
  const resp = p.waitForResponse((r) => r.url().endsWith('/api/v1/farm') && r.request().method() === 'PATCH');
  await p.getByTestId('policy-save').click();
  const r = await resp;
  assert(r.ok(), `PATCH /farm answered ${r.status()} ${(await r.text()).slice(0, 200)}`);
  const pol = (await apiGet('/farm')).policies || {};
  assert(pol.make_up === 'next_meal', `the farm's make_up is ${pol.make_up} after saving next_meal`);
  await p.getByTestId('audit-refresh').click();
  await p.locator('[data-testid="audit-row"][data-path="/api/v1/farm"]').first().waitFor();
  ctx.policies = pol;
  for (const w of WIDTHS) {
    await p.setViewportSize({ width: w, height: w < 500 ? 844 : 900 });
    await sleep(300);
    await p.screenshot({ path: path.join(SHOTS, `admin-policies-audit-${w}.png`), fullPage: true });
  }
  await p.setViewportSize({ width: 1280, height: 900 });
  return `make_up ${pol.make_up}, at most ${pol.make_up_max_pct} % of a meal; PATCH /api/v1/farm in the audit log`;
  });
}, { needs: ['operator'] });

// Issue 14, findings 1 and 2: a stop-all while a scheduled meal runs. The last pond's midday meal is moved to
// the coming farm minute and the next one (evening) a minute after it (admin, PATCH /ponds/{id}); the stop-all
// dialog is open with its reason before the meal starts, and confirmed once one of the meal's doses runs. The
// meal ends `stopped` with its grams short, the units that were dosing read "Stopped by operator" with no fault,
// and every pond is resumed from the map (before the next meal, which makes up the shortfall: a later step).
await step('stop-all mid-meal: the meal reads stopped with its grams short, its units "Stopped by operator"; every pond resumes', async () => {
  if (process.env.FEEDER_E2E_STOP_ALL === '0') throw new Skip('FEEDER_E2E_STOP_ALL=0');
  const farm = await apiGet('/farm');
  const pond = farm.ponds[farm.ponds.length - 1];
  const meals = (pond.meals || []).map((m) => ({ ...m }));
  let ia = meals.findIndex((m) => m.id === 'midday');
  if (ia < 1) ia = 1;
  if (ia + 1 >= meals.length) throw new Skip(`${pond.id} has no two meals after its first`);
  const tA = Date.parse(farm.now) + 95000;
  meals[ia].time = hhmm(tA, farm.timezone);
  meals[ia + 1].time = hhmm(tA + 60000, farm.timezone);
  const a = meals[ia];
  const b = meals[ia + 1];
  const pr = await fetch(`${BASE}/api/v1/ponds/${encodeURIComponent(pond.id)}`, { method: 'PATCH', headers: { Authorization: `Bearer ${ADMIN}`, 'Content-Type': 'application/json' }, body: JSON.stringify({ meals }) });
  assert(pr.ok, `PATCH /ponds/${pond.id} answered ${pr.status} ${(await pr.text()).slice(0, 200)}`);
  const date = farm.local_date;
  await go('actions');
  await tid('page-actions').waitFor();
  await tid('stop-all').click();
  await tid('stop-all-dialog').waitFor();
  await tid('stop-all-confirm').click();
  await tid('field-error-reason').waitFor(); // a reason is required
  await tid('stop-all-reason').fill('e2e: stop mid-meal');
  // one of the meal's doses running (the dialog is closed whatever happens: a dialog left open blocks the later steps)
  const until = Date.now() + 150000;
  let run;
  let running = [];
  try {
  for (;;) {
    run = await mealRun(pond.id, date, a.id, a.time);
    if (run && run.status === 'running' && (run.doses || []).length) {
      const ds = await Promise.all(run.doses.map((id) => apiGet(`/doses/${id}`)));
      running = ds.filter((d) => d.status === 'running');
      if (running.length) break;
    }
    assert(!run || ['pending', 'running'].includes(run.status), `the ${a.time} ${a.id} meal of ${pond.id} ended ${run && run.status} before a dose was seen running`);
    assert(Date.now() < until, `no dose of the ${a.time} ${a.id} meal of ${pond.id} ran within 150 s (${run ? run.status : 'no run'})`);
    await sleep(250);
  }
  } catch (e) {
    await page.keyboard.press('Escape').catch(() => {});
    throw e;
  }
  const resp = page.waitForResponse((r) => r.url().endsWith('/api/v1/stop-all'));
  await tid('stop-all-confirm').click();
  const r = await resp;
  assert(r.status() === 200, `POST /stop-all answered ${r.status()}`);
  await tid('stop-all-dialog').waitFor({ state: 'detached' });
  await go('map');
  await page.waitForFunction(() => {
    const ps = [...document.querySelectorAll('[data-testid^="pond-"][data-paused]')];
    return ps.length > 0 && ps.every((p) => p.dataset.paused === 'true');
  }, null, { timeout: 15000 });
  const ids = await page.locator('[data-testid^="pond-"][data-paused]').evaluateAll((els) => els.map((e) => e.dataset.testid.slice(5)));
  const resumeAll = async () => {
    for (const id of ids) {
      if (await tid(`resume-${id}`).count()) await tid(`resume-${id}`).click();
      await page.locator(`[data-testid="pond-${id}"][data-paused="false"]`).waitFor();
    }
  };
  const units = [...new Set(running.map((d) => d.dispenser))];
  try {
    for (const u of units) {
      await page.locator(`[data-testid="dispenser-${u}"][data-state="stopped"]`).waitFor({ timeout: 30000 });
      const chip = (await tid(`unit-state-${u}`).textContent()).trim();
      assert(chip === 'Stopped by operator', `${u} reads "${chip}" after the stop-all`);
      await tid(`unit-stopped-${u}`).waitFor();
      assert(await tid(`faults-${u}`).count() === 0, `${u} shows a fault after the stop-all`);
    }
    for (const w of WIDTHS) await shoot('operator-map-stopped-by-operator', w);
    await page.setViewportSize({ width: 1280, height: 900 });
  } finally {
    await resumeAll();
  }
  // the dose dialog of a stopped unit, its pond resumed: no "faulted", no warning (it doses: the next dose re-arms it)
  await tid(`dose-open-${units[0]}`).click();
  await tid('dose-dialog').waitFor();
  const note = await tid('dose-summary').textContent();
  assert(!/faulted/.test(note), `the dose dialog calls the stopped unit faulted: "${note}"`);
  assert(await tid('dose-warning').count() === 0, `the dose dialog warns of a stopped unit: "${note}"`);
  await tid('dose-cancel').click();
  // the meal ends stopped, with what it did not deliver
  const endBy = Date.now() + 30000;
  while (!run || ['pending', 'running'].includes(run.status)) {
    assert(Date.now() < endBy, `the meal run ${run && run.id} is still ${run && run.status} 30 s after the stop-all`);
    await sleep(300);
    run = await mealRun(pond.id, date, a.id, a.time);
  }
  assert(run.status === 'stopped', `the ${a.time} ${a.id} meal ended ${run.status}: ${run.reason}`);
  assert(Number(run.short_g) > 0, `the stopped meal has short_g ${run.short_g}`);
  // what the make-up rule will give the next meal, from the farm's policy and the day as it stands now
  // (gateway/planner: capped at make_up_max_pct of that meal and by the day's ration left; nothing when the
  // trays had feed left)
  const plan = await apiGet(`/plans?pond=${encodeURIComponent(pond.id)}&date=${date}`);
  const pol = ctx.policies || farm.policies || {};
  const perMeal = splitByShares(Math.round(Number(plan.daily_ration_g) * 10), meals.map((m) => Number(m.share)));
  const mealG = perMeal[ia + 1] / 10;
  const laterG = perMeal.slice(ia + 1).reduce((x, y) => x + y, 0) / 10;
  const rationLeft = Number(plan.daily_ration_g) - Number((plan.delivered || {}).total_g || 0) - laterG;
  const tray = plan.factors && plan.factors.tray ? Number(plan.factors.tray.value ?? plan.factors.tray) : 1;
  const maxPct = Number(pol.make_up_max_pct ?? 50);
  const asked = Number(run.short_g);
  const expected = pol.make_up === 'none' || !pol.make_up || tray < 1 ? 0
    : Math.floor(Math.min(asked, Math.max(0, Math.min(mealG * maxPct / 100, rationLeft))) * 10 + 1e-9) / 10;
  ctx.midMeal = { pond: pond.id, date, a, b, runA: run, units, expected, asked, mealG, rationLeft, maxPct };
  ctx.mealRun = { pond: pond.id, label: `${a.time} ${a.id}`, id: run.id };
  // Today shows it stopped, with the grams short
  await go(`today?pond=${encodeURIComponent(pond.id)}`);
  const chip = page.locator(`[data-testid="meal-status-${pond.id}-${a.id}"]`);
  await page.locator(`[data-testid="meal-status-${pond.id}-${a.id}"][data-status="stopped"]`).waitFor();
  const short = Number(await tid(`meal-short-${pond.id}-${a.id}`).getAttribute('data-short-g'));
  assert(Math.abs(short - asked) < 0.05, `Today shows ${short} g short, the run ${asked} g`);
  const shownShort = await tid(`meal-short-${pond.id}-${a.id}`).textContent();
  assert(/\d/.test(shownShort), `the short chip reads "${shownShort}"`);
  for (const w of WIDTHS) await shoot('operator-today-meal-stopped', w);
  await page.setViewportSize({ width: 1280, height: 900 });
  return `${pond.id} ${a.time} ${a.id}: ${(await chip.textContent()).trim()}, ${shownShort.trim()} (${run.delivered_g} of ${run.planned_g} g); ${units.join(', ')} stopped by operator; ponds ${ids.join(', ')} resumed; make-up expected at ${b.time}: ${expected} g of ${asked} g`;
}, { needs: ['operator'] });

// Issue 14, finding 9: a pause with an end time resumes by itself, and the map shows it. The first pond (not the
// make-up one), until the next farm minute at least 20 s away (the field takes minutes).
await step('a pause with an end time resumes by itself, shown on the map', async () => {
  const farm = await apiGet('/farm');
  const pond = farm.ponds[0].id;
  const untilMs = Math.ceil((Date.parse(farm.now) + 20000) / 60000) * 60000;
  const local = farmLocal(untilMs, farm.timezone);
  await go('map');
  await tid(`pause-${pond}`).click();
  await tid('pause-dialog').waitFor();
  await tid('pause-reason').fill('e2e: pause until');
  await tid('pause-until').fill(local);
  const resp = page.waitForResponse((r) => r.url().endsWith(`/api/v1/ponds/${pond}/pause`));
  await tid('pause-confirm').click();
  const r = await resp;
  assert(r.ok(), `POST .../pause with until ${local} answered ${r.status()} ${(await r.text()).slice(0, 200)}`);
  const sent = JSON.parse(r.request().postData() || '{}');
  assert(sent.until === local, `the pause was sent with until ${JSON.stringify(sent.until)}, not ${local}`);
  await page.locator(`[data-testid="pond-${pond}"][data-paused="true"]`).waitFor();
  const chip = (await tid(`paused-${pond}`).textContent()).trim();
  assert(chip.includes(local.slice(11)), `the map's chip reads "${chip}", not "until ${local.slice(11)}"`);
  await page.locator(`[data-testid="pond-${pond}"][data-paused="false"]`).waitFor({ timeout: untilMs - Date.parse(farm.now) + 20000 });
  const now = Date.parse((await apiGet('/farm')).now);
  assert(now >= untilMs - 1000, `the pond resumed at ${new Date(now).toISOString()}, before its end ${new Date(untilMs).toISOString()}`);
  assert(await tid(`paused-${pond}`).count() === 0, 'the paused chip stays after the resume');
  const evs = ((await apiGet('/events?limit=100')).items || []).filter((e) => e.kind === 'pond_resumed' && e.pond === pond);
  assert(evs.some((e) => /scheduler/.test(e.text)), `no pond_resumed by the scheduler: ${evs.map((e) => e.text).join(' | ') || 'none'}`);
  return `${pond} paused until ${local} (${farm.timezone}), chip "${chip}"; resumed by itself ${((now - untilMs) / 1000).toFixed(1)} s after`;
}, { needs: ['operator'] });

// Issue 14, finding 1: the shortfall of the stopped meal is made up at the next meal as the farm's rule says
// (the grams the rule gives, computed above from the policy and the day), shown on Today; the units the stop
// left "Stopped by operator" are re-armed by that meal's doses (the firmware clears the stop with the next
// accepted dose): they leave the stopped state.
await step('the next meal makes up the stopped meal\'s shortfall by the farm\'s rule; the stopped units are re-armed', async () => {
  const m = ctx.midMeal;
  const until = Date.now() + 120000;
  let run;
  for (;;) {
    run = await mealRun(m.pond, m.date, m.b.id, m.b.time);
    if (run && run.status !== 'pending') break;
    assert(Date.now() < until, `the ${m.b.time} ${m.b.id} meal of ${m.pond} did not start within 120 s (${run ? run.status : 'no run'})`);
    await sleep(500);
  }
  assert(['running', 'done', 'short'].includes(run.status), `the ${m.b.time} ${m.b.id} meal ${run.status}: ${run.reason}`);
  const reason = String(run.reason || '');
  const said = /\+(\d+(?:\.\d)?) g make-up/.exec(reason);
  if (m.expected > 0) {
    assert(said, `the next meal's reason says no make-up ("${reason}"), the rule gives +${m.expected} g`);
    assert(Math.abs(Number(said[1]) - m.expected) < 0.11, `the next meal made up ${said[1]} g; the rule (${ctx.policies && ctx.policies.make_up}, at most ${m.maxPct} % of ${m.mealG} g, ration left ${m.rationLeft.toFixed(1)} g) gives ${m.expected} g of ${m.asked} g short`);
  } else {
    assert(!said && /not made up/.test(reason), `the rule gives no make-up, the reason says "${reason}"`);
  }
  await go(`today?pond=${encodeURIComponent(m.pond)}`);
  const box = tid(`meal-reason-${m.pond}-${m.b.id}`);
  await box.waitFor();
  const shown = await box.textContent();
  assert(m.expected > 0 ? shown.includes(`+${m.expected.toFixed(1)} g make-up`) : /not made up/.test(shown), `Today's reason of ${m.b.id} reads "${shown}"`);
  for (const w of WIDTHS) await shoot('operator-today-make-up', w);
  await page.setViewportSize({ width: 1280, height: 900 });
  // the meal runs to its end, make-up included
  const endBy = Date.now() + 120000;
  while (['pending', 'running'].includes(run.status)) {
    assert(Date.now() < endBy, `the ${m.b.time} ${m.b.id} meal is still ${run.status} after 120 s`);
    await sleep(500);
    run = await mealRun(m.pond, m.date, m.b.id, m.b.time);
  }
  assert(run.status === 'done', `the ${m.b.time} ${m.b.id} meal with its make-up ended ${run.status}: ${run.reason}`);
  // re-armed: the stopped units that this meal dosed delivered, and left "stopped"
  const doses = await Promise.all((run.doses || []).map((id) => apiGet(`/doses/${id}`)));
  const rearm = m.units.filter((u) => doses.some((d) => d.dispenser === u));
  for (const u of rearm) {
    const mine = doses.filter((d) => d.dispenser === u);
    assert(mine.every((d) => d.status === 'delivered'), `${u}'s doses of the next meal: ${mine.map((d) => `#${d.id} ${d.status}`).join(', ')}`);
  }
  await go('map');
  for (const u of rearm) {
    await page.waitForFunction((uid) => {
      const el = document.querySelector(`[data-testid="dispenser-${uid}"]`);
      return el && !['stopped', 'feeding'].includes(el.dataset.state);
    }, u, { timeout: 30000 });
  }
  return `${m.b.time} ${m.b.id}: ${run.status}, ${run.delivered_g} of ${run.planned_g} g, "${said ? said[0] : 'no make-up'}" (the rule: ${m.expected} g); re-armed ${rearm.join(', ') || 'none dosed'}`;
}, { needs: ['midMeal'] });

// Issue 14, finding 9: a pause is confirmed with its reason (it paused at one click, reason "paused from the dashboard").
await step('pause asks for a confirmation and a reason; the pond resumes', async () => {
  await go('map');
  const first = page.locator('[data-testid^="pause-"]').first();
  await first.waitFor();
  const pond = (await first.getAttribute('data-testid')).slice('pause-'.length);
  await first.click();
  await tid('pause-dialog').waitFor();
  assert(await page.locator(`[data-testid="pond-${pond}"][data-paused="true"]`).count() === 0, 'the pond paused before the confirmation');
  await tid('pause-confirm').click();
  await tid('field-error-reason').waitFor(); // a reason is required
  await tid('pause-reason').fill('e2e: net check');
  const resp = page.waitForResponse((r) => r.url().endsWith(`/api/v1/ponds/${pond}/pause`));
  await tid('pause-confirm').click();
  const r = await resp;
  assert(r.ok(), `POST .../pause answered ${r.status()}`);
  const sent = JSON.parse(r.request().postData() || '{}');
  assert(sent.reason === 'e2e: net check', `the pause was sent with reason ${JSON.stringify(sent.reason)}`);
  await page.locator(`[data-testid="pond-${pond}"][data-paused="true"]`).waitFor();
  // issue 14 finding 8: its toast pushes the cards down instead of covering them, at both widths,
  // and a page change takes it away
  await tid('toast-warn').waitFor();
  const covered = [];
  for (const w of WIDTHS) {
    await page.setViewportSize({ width: w, height: w < 500 ? 844 : 900 });
    await sleep(300);
    covered.push(...(await page.evaluate(layoutProblems)).map((x) => `${w} px: ${x}`));
    await page.screenshot({ path: path.join(SHOTS, `operator-map-toast-${w}.png`), fullPage: true });
  }
  await page.setViewportSize({ width: 1280, height: 900 });
  assert(!covered.length, `with a toast: ${covered.slice(0, 4).join(' | ')}`);
  await go('today');
  await tid('page-today').waitFor();
  assert(await page.locator('.toast').count() === 0, 'a toast of the map stayed on Today');
  await go('map');
  await tid(`resume-${pond}`).click();
  await page.locator(`[data-testid="pond-${pond}"][data-paused="false"]`).waitFor();
  return `${pond} paused with its reason (its toast covers no card, and goes with the page), resumed`;
}, { needs: ['operator'] });

// Issue 14, finding 9: acknowledge all; an alarm cleared before anyone acknowledged it stands out.
await step('alarms: cleared but unacknowledged ones stand out; acknowledge all', async () => {
  await go('alarms');
  await tid('page-alarms').waitFor();
  await page.waitForLoadState('networkidle').catch(() => {});
  const events = (await apiGet('/events?limit=100')).items || [];
  const clearedUnacked = events.filter((e) => e.severity !== 'info' && !e.active && !e.acked_by).map((e) => String(e.id));
  // the list is drawn once GET /events answers (networkidle may come first on a busy machine)
  await page.waitForFunction((ids) => ids.every((id) => document.querySelector(`[data-testid="alarm-row"][data-event-id="${id}"]`)), clearedUnacked, { timeout: 10000 }).catch(() => {});
  const marked = await page.locator('[data-testid="alarm-row"][data-cleared-unacked="true"]').evaluateAll((els) => els.map((e) => e.dataset.eventId));
  assert(clearedUnacked.every((id) => marked.includes(id)) && marked.every((id) => clearedUnacked.includes(id)),
    `cleared-unacknowledged: the API has ${clearedUnacked.join(',') || 'none'}, the page marks ${marked.join(',') || 'none'}`);
  if (marked.length) {
    const bg = await page.locator(`[data-testid="alarm-row"][data-event-id="${marked[0]}"]`).evaluate((e) => getComputedStyle(e).backgroundColor);
    assert(bg !== 'rgba(0, 0, 0, 0)' && bg !== 'rgb(255, 255, 255)', `a cleared-unacknowledged row does not stand out (background ${bg})`);
    await tid(`cleared-unacked-${marked[0]}`).waitFor();
  }
  const open = await page.locator('[data-testid="alarm-row"][data-acked="false"]').count();
  if (!open) throw new Skip('no unacknowledged alarm to acknowledge');
  for (const w of WIDTHS) await shoot('operator-alarms-unacked', w);
  await page.setViewportSize({ width: 1280, height: 900 });
  await tid('ack-all').click();
  await tid('ack-all-confirm').waitFor();
  await tid('ack-all-confirm-ok').click();
  await page.waitForFunction(() => document.querySelectorAll('[data-testid="alarm-row"][data-acked="false"]').length === 0, null, { timeout: 20000 });
  const after = ((await apiGet('/events?limit=100')).items || []).filter((e) => e.severity !== 'info' && !e.acked_by);
  const shownIds = new Set(await page.locator('[data-testid="alarm-row"]').evaluateAll((els) => els.map((e) => e.dataset.eventId)));
  const left = after.filter((e) => shownIds.has(String(e.id)));
  assert(!left.length, `still unacknowledged at the gateway: ${left.map((e) => e.id).join(', ')}`);
  return `${marked.length} cleared-unacknowledged marked; ${open} acknowledged at once`;
}, { needs: ['operator'] });

// Issue 14, finding 7: a sampling entered from the dashboard yields an FCR (there was no way to enter one).
await step('two samplings entered on History yield the FCR the gateway computes', async () => {
  const farm = await apiGet('/farm');
  const pond = farm.ponds[0].id;
  const today = farm.local_date;
  await go(`history?pond=${encodeURIComponent(pond)}`);
  await tid('sampling-form').waitFor();
  const enter = async (count, abw, at) => {
    await tid('sampling-pond').selectOption(pond);
    await tid('sampling-count').fill(String(count));
    await tid('sampling-abw').fill(String(abw));
    await tid('sampling-at').fill(at);
    const resp = page.waitForResponse((r) => r.url().endsWith(`/api/v1/ponds/${pond}/samplings`));
    await tid('sampling-submit').click();
    const r = await resp;
    assert(r.status() === 201, `POST .../samplings answered ${r.status()} ${(await r.text()).slice(0, 200)}`);
    return r;
  };
  // before the test's doses (the farm clock started at 08:00), then now: the feed between is the test's doses
  const r1 = await enter(1000, 5, `${today}T07:00`);
  const at1 = JSON.parse(r1.request().postData()).at;
  const offset = Number(farm.utc_offset_min);
  const expected = new Date(Date.parse(`${today}T07:00:00Z`) - offset * 60000).toISOString();
  assert(Date.parse(at1) === Date.parse(expected), `07:00 farm time was sent as ${at1}, expected ${expected} (${farm.timezone})`);
  await enter(1000, 5.2, '');
  const fcr = ((await apiGet(`/reports/fcr?pond=${encodeURIComponent(pond)}`)).items || []).filter((x) => x.pond === pond).pop();
  assert(fcr && fcr.fcr != null, `the gateway has no FCR for ${pond}: ${JSON.stringify(fcr)}`);
  const cell = page.locator(`[data-testid="fcr-${pond}"]`).last();
  await page.waitForFunction(([p, v]) => [...document.querySelectorAll(`[data-testid="fcr-${p}"]`)].some((e) => e.textContent.trim() === v), [pond, Number(fcr.fcr).toFixed(2)], { timeout: 10000 });
  const shown = (await cell.textContent()).trim();
  for (const w of WIDTHS) await shoot('operator-history-fcr', w);
  await page.setViewportSize({ width: 1280, height: 900 });
  return `FCR ${shown} (feed ${fcr.feed_g} g over ${fcr.biomass_gain_g} g gained)`;
}, { needs: ['operator'] });

// Issue 14, finding 7: the meal column names the meal, errors are never "-0 g", an aborted dose has no error.
await step('history names meals, shows no -0 g and no error for a dose that did not finish', async () => {
  await go('history');
  await tid('history-row').first().waitFor();
  const rows = await tid('history-row').evaluateAll((els) => els.map((e) => ({
    id: e.dataset.doseId, status: e.dataset.status,
    meal: e.querySelector('[data-testid="history-meal"]')?.textContent || '',
    error: e.querySelector('[data-testid="history-error"]')?.textContent || '',
  })));
  const asRun = rows.filter((r) => /run #|^meal run/.test(r.meal));
  assert(!asRun.length, `a meal shows as a run number: ${asRun.map((r) => r.meal).join(', ')}`);
  const named = rows.filter((r) => r.meal);
  assert(named.every((r) => /^\d\d:\d\d \S+/.test(r.meal)), `a meal is not shown as "HH:MM name": ${named.map((r) => r.meal).join(', ')}`);
  if (ctx.mealRun) assert(named.some((r) => r.meal === ctx.mealRun.label), `the meal run ${ctx.mealRun.id} is not shown as "${ctx.mealRun.label}" (${named.map((r) => r.meal).join(', ') || 'no meal doses'})`);
  assert(!rows.some((r) => /^[-−]0(\.0)? g$/.test(r.error)), 'an error shows as -0 g');
  const bad = rows.filter((r) => r.status !== 'delivered' && r.error !== '—');
  assert(!bad.length, `doses that did not finish show an error: ${bad.map((r) => `#${r.id} ${r.status} ${r.error}`).join(', ')}`);
  return `${rows.length} rows, ${named.length} meal doses (${named[0] ? named[0].meal : 'none'}), ${rows.filter((r) => r.status !== 'delivered').length} not delivered without an error`;
}, { needs: ['operator'] });

// Rolling back a first commissioning: the unit's previous configuration is its blank factory
// image, which a unit may refuse (409). The page must show either outcome: the job rolled back
// (and the unit blank again), or the refusal with its reason, kept on screen.
await step('Roll back (confirmed) rolls the job back or shows why the unit refused', async () => {
  await go(`commissioning?job=${ctx.commissioned}`);
  await tid('commission-rollback').click();
  await tid('commission-confirm-rollback').waitFor();
  const resp = page.waitForResponse((r) => /\/api\/v1\/commissioning-jobs\/[^/]+\/actions$/.test(r.url()) && r.request().method() === 'POST');
  await tid('commission-confirm-rollback-ok').click();
  const r = await resp;
  if (r.ok()) {
    await page.locator('[data-testid="commission-state"][data-state="rolled_back"]').waitFor();
    await tid('commission-rolled-back').waitFor();
    await tid(`needs-${BLANK}`).waitFor({ timeout: 30000 });
    return `job #${ctx.commissioned} rolled back; ${BLANK} needs commissioning again`;
  }
  assert(r.status() === 409, `POST .../actions {rollback} answered ${r.status()}`);
  const problem = await r.json().catch(() => ({}));
  const shown = tid('commission-detail').getByTestId('form-error');
  await shown.waitFor();
  const text = await shown.textContent();
  assert(problem.detail && text.includes(problem.detail.slice(0, 40)), `the refusal is not shown with its reason (${text})`);
  assert(await page.locator('[data-testid="commission-state"][data-state="done"]').count() === 1, 'the job is no longer done after a refused roll back');
  await shoot('operator-commissioning-rollback-refused', 390);
  await page.setViewportSize({ width: 1280, height: 900 });
  return `409 shown: ${problem.detail}`;
}, { needs: ['commissioned'] });

await step('a job aborted (confirmed) at its first prompt shows its error and cleanup', async () => {
  await go(`commissioning?d=${encodeURIComponent(BLANK)}`);
  await tid('commission-form').waitFor();
  await tid('commission-dispenser').selectOption(BLANK);
  await tid('commission-masses').fill('0, 100');
  const created = page.waitForResponse((r) => r.url().endsWith('/api/v1/commissioning-jobs') && r.request().method() === 'POST');
  await tid('commission-start').click();
  const cr = await created;
  assert(cr.status() === 201, `POST /commissioning-jobs answered ${cr.status()}`);
  const job = await cr.json();
  await tid('commission-prompt').waitFor({ timeout: 30000 });
  await tid('commission-abort').click();
  await tid('commission-confirm-abort-ok').click();
  await page.locator('[data-testid="commission-state"][data-state="aborted"]').waitFor({ timeout: 30000 });
  const err = (await tid('commission-error').innerText()).replace(/\s*\n\s*/g, '; ');
  await tid('commission-cleanup').waitFor();
  assert(await tid('commission-abort').count() === 0, 'an aborted job still offers Abort');
  await shoot('operator-commissioning-aborted', 390);
  await page.setViewportSize({ width: 1280, height: 900 });
  return `job #${job.id}: ${err}`;
}, { needs: ['commissioned'] });

await step('admin: meal times can be edited, and a bad share is shown at its field', async () => {
  if (!ADMIN) throw new Skip('FEEDER_ADMIN_TOKEN is empty');
  await go('map');
  await tid('signout').click();
  await signIn(ADMIN, 'admin');
  await go('actions');
  const form = page.locator('[data-testid^="meals-form-"]').first();
  await form.waitFor();
  const share = form.locator('[data-testid*="meal-share-"]').first();
  const was = await share.inputValue();
  await share.fill('0');
  const resp = page.waitForResponse((r) => /\/api\/v1\/ponds\/[^/]+$/.test(r.url()) && r.request().method() === 'PATCH');
  await form.locator('[data-testid^="meals-save-"]').click();
  const r = await resp;
  assert(r.status() === 400 || r.status() === 422, `a zero share was answered ${r.status()}`);
  await form.getByTestId('form-error').waitFor();
  const atField = await form.locator('[data-testid^="field-error-meals"]').count();
  await share.fill(was);
  for (const w of WIDTHS) await shoot('admin-actions', w);
  await page.setViewportSize({ width: 1280, height: 900 });
  ctx.admin = true;
  return `${r.status()}, ${atField} field message(s)`;
}, { needs: ['operator'] });

await step('sign out, then sign in as viewer', async () => {
  await go('map');
  await tid('signout').click();
  await tid('signin-token').waitFor();
  const stored = await page.evaluate(() => sessionStorage.getItem('feeder.token'));
  assert(!stored, 'the token is still stored after signing out');
  await signIn(VIEWER, 'viewer');
  ctx.viewer = true;
}, { needs: ['operator'] });

await step('the viewer sees no dose button nor any other action', async () => {
  const found = [];
  for (const p of ['map', 'live', 'today', 'alarms', 'commissioning']) {
    await go(p);
    await tid(`page-${p}`).waitFor();
    await page.waitForLoadState('networkidle').catch(() => {});
    await sleep(300);
    const n = await page.locator('[data-testid^="dose-open"], [data-testid="dose-submit"], [data-testid="stop-all"], [data-testid^="ack-"], [data-testid^="refill-open"], [data-testid^="pause-"], [data-testid="commission-start"], [data-testid^="commission-pick-"], [data-testid="commission-next"], [data-testid="commission-accept"], [data-testid="commission-abort"], [data-testid="commission-rollback"]').count();
    if (n) found.push(`${p}:${n}`);
  }
  assert(await tid('nav-actions').count() === 0, 'the viewer has an Actions page in the nav');
  assert(!found.length, `action buttons shown to a viewer (${found.join(', ')})`);
  await shootPages('viewer', ['map', 'live', 'commissioning']);
}, { needs: ['viewer'] });

// Issue 14 item 5: the language is kept per user on this browser (localStorage feeder.lang.<user>): the
// viewer's Vietnamese does not become the operator's, and comes back when the viewer signs in again.
await step('the language is kept per user', async () => {
  await go('map');
  await tid('page-map').waitFor();
  await chooseLanguage(page, 'vi');
  const lang = () => page.evaluate(() => document.documentElement.lang);
  await tid('signout').click();
  await signIn(OPERATOR, 'operator');
  const operatorLang = await lang();
  assert(operatorLang === 'en', `the operator, who chose English, reads "${operatorLang}" after the viewer chose Vietnamese`);
  await tid('signout').click();
  await signIn(VIEWER, 'viewer');
  const viewerLang = await lang();
  assert(viewerLang === 'vi', `the viewer reads "${viewerLang}" after choosing Vietnamese`);
  await shoot('viewer-vi-map', 390);
  await page.setViewportSize({ width: 1280, height: 900 });
  return 'operator en, viewer vi';
}, { needs: ['viewer'] });

await step('POST /doses with the viewer token is refused with 403', async () => {
  const r = await fetch(`${BASE}/api/v1/doses`, {
    method: 'POST',
    headers: { Authorization: `Bearer ${VIEWER}`, 'Content-Type': 'application/json' },
    body: JSON.stringify({ dispenser: ctx.unit || 'a1', target_g: DOSE_G, request_id: crypto.randomUUID() }),
  });
  const type = r.headers.get('content-type') || '';
  assert(r.status === 403, `answered ${r.status}`);
  return `403 ${type}`;
});

await step('POST /commissioning-jobs with the viewer token is refused with 403', async () => {
  const r = await fetch(`${BASE}/api/v1/commissioning-jobs`, {
    method: 'POST',
    headers: { Authorization: `Bearer ${VIEWER}`, 'Content-Type': 'application/json' },
    body: JSON.stringify({ dispenser: BLANK }),
  });
  assert(r.status === 403, `answered ${r.status}`);
  return '403';
});

await step('no request left the machine', async () => {
  assert(foreign.size === 0, `requests to other hosts: ${[...foreign].slice(0, 5).join(', ')}`);
});

await step('no script errors in the page', async () => {
  assert(pageErrors.length === 0, pageErrors.slice(0, 3).join(' | '));
});

await context.close();
fs.rmSync(userDataDir, { recursive: true, force: true });
const n = (s) => results.filter((r) => r.status === s).length;
console.log(`screenshots: ${SHOTS}`);
console.log(`e2e: ${n('passed')} passed, ${n('failed')} failed, ${n('skipped')} skipped`);
process.exit(n('failed') ? 1 : 0);
