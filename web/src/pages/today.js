// Today: each meal's plan per zone and dispenser against what was delivered, held meals with
// their reason, and the refill requests (GET /plans?pond=&date=, /meals?date=, /doses).
import { api, items } from '../api.js';
import { refillButton } from '../dialogs.js';
import { field, grams, h, pct, problemText, replace, select } from '../dom.js';
import { fmtNumber, t, tCode } from '../i18n/index.js';
import { farmToday, fmtDay, fmtTime, on, pondName, ponds, state, zoneName } from '../store.js';

// Every page of a list call (bounded).
export async function all(path, query, maxPages = 20) {
  const out = [];
  let cursor;
  for (let i = 0; i < maxPages; i++) {
    const r = await api('GET', path, { query: { ...query, limit: 500, cursor } });
    out.push(...items(r));
    cursor = r && r.next_cursor;
    if (!cursor) break;
  }
  return out;
}

const STATUS_CLASS = { done: 'ok', short: 'warn', stopped: 'bad', running: 'info', pending: 'muted', planned: 'muted', held: 'warn', reduced: 'warn', skipped: 'warn', missed: 'bad' };
// What an ended meal's reason starts with (the gateway's reason says the rest, with the grams).
const REASON_LEAD = new Set(['held', 'skipped', 'missed']);
const ENDED = ['done', 'short', 'stopped'];

function mealCard(pondId, m, run, doses) {
  const status = run ? run.status : m.status;
  const planned = run && run.planned_g != null ? run.planned_g : m.total_g;
  const delivered = run ? run.delivered_g : null;
  const byDisp = new Map();
  const byZone = new Map();
  for (const d of doses) {
    if (d.delivered_g == null) continue;
    byDisp.set(d.dispenser, (byDisp.get(d.dispenser) || 0) + d.delivered_g);
    byZone.set(d.zone, (byZone.get(d.zone) || 0) + d.delivered_g);
  }
  // Delivered counts once the meal started (a pending run's 0 g says nothing yet).
  const started = run && (run.started_at || ['running', ...ENDED].includes(run.status) || Number(run.delivered_g) > 0);
  const shownDelivered = started ? delivered : null;
  const frac = planned > 0 && shownDelivered != null ? shownDelivered / planned : 0;
  // the run's own word once it exists (how it ended), the plan's before
  const reason = (run && run.reason) || m.reason;
  // the grams not delivered, shown when the meal did not deliver its plan
  const shortG = run && ['short', 'stopped'].includes(run.status) && Number(run.short_g) > 0 ? Number(run.short_g) : null;
  // fed by the line's bridges while the gateway was away (issue 20): the doses say who started them
  const byLine = doses.some((d) => d.started_by === 'line') || /fed by the line/.test(String((run && run.reason) || ''));
  return h('article', { class: ['meal', `meal-${status}`], testid: `meal-${pondId}-${m.meal}`, 'data-status': status },
    h('div', { class: 'meal-head' },
      h('strong', { class: 'meal-time' }, m.time || (run && run.time) || ''),
      h('span', { class: 'muted' }, tCode('mealName', m.meal)),
      h('span', { class: ['chip', `chip-${STATUS_CLASS[status] || 'muted'}`], testid: `meal-status-${pondId}-${m.meal}`, 'data-status': status }, tCode('mealStatus', status)),
      m.status && run && m.status !== 'planned' && m.status !== run.status ? h('span', { class: 'chip chip-warn' }, tCode('mealStatus', m.status)) : null,
      shortG != null ? h('span', { class: ['chip', `chip-${STATUS_CLASS[status]}`], testid: `meal-short-${pondId}-${m.meal}`, 'data-short-g': shortG }, t('today.short', { mass: grams(shortG) })) : null,
      byLine ? h('span', { class: 'chip chip-info', testid: `meal-line-${pondId}-${m.meal}`, title: t('today.byLineTitle') }, t('today.byLine')) : null,
      h('span', { class: 'spacer' }),
      h('span', { class: 'meal-total', testid: `meal-total-${pondId}-${m.meal}` }, shownDelivered != null ? t('today.deliveredOf', { delivered: grams(shownDelivered), planned: grams(planned) }) : t('today.planned', { planned: grams(planned) }))),
    reason ? h('p', { class: ['meal-reason', STATUS_CLASS[status] === 'warn' || STATUS_CLASS[status] === 'bad' ? STATUS_CLASS[status] : 'muted'], testid: `meal-reason-${pondId}-${m.meal}` }, REASON_LEAD.has(status) ? `${t(`today.lead.${status}`)} ` : null, h('span', { lang: 'en' }, reason)) : null,
    shownDelivered != null ? h('div', { class: 'bar progress-bar', 'data-pct': Math.round(frac * 100) }, h('div', { class: 'bar-fill', style: { width: `${Math.min(1, frac) * 100}%` } }), h('span', { class: 'bar-text' }, pct(frac * 100))) : null,
    run && (run.started_at || run.finished_at) ? h('p', { class: 'muted small' }, [t('today.started', { time: fmtTime(run.started_at) }), run.finished_at ? t('today.finished', { time: fmtTime(run.finished_at) }) : null].filter(Boolean).join(' · ')) : null,
    h('div', { class: 'meal-tables' },
      h('div', { class: 'table-wrap' }, h('table', { class: 'table compact' },
        h('thead', {}, h('tr', {}, h('th', {}, t('common.zone')), h('th', { class: 'num' }, t('today.share')), h('th', { class: 'num' }, t('today.plan')), h('th', { class: 'num' }, t('today.delivered')))),
        h('tbody', {}, (m.zones || []).map((z) => h('tr', {},
          h('td', {}, zoneName(z.zone)), h('td', { class: 'num', testid: `share-${pondId}-${m.meal}-${z.zone}` }, pct((z.weight || 0) * 100)), h('td', { class: 'num' }, grams(z.mass_g)),
          h('td', { class: 'num' }, byZone.has(z.zone) ? grams(byZone.get(z.zone)) : '—')))))),
      h('div', { class: 'table-wrap' }, h('table', { class: 'table compact' },
        h('thead', {}, h('tr', {}, h('th', {}, t('common.dispenser')), h('th', { class: 'num' }, t('today.plan')), h('th', { class: 'num' }, t('today.doses')), h('th', { class: 'num' }, t('today.delivered')))),
        h('tbody', {}, (m.dispensers || []).map((d) => h('tr', { testid: `plan-row-${pondId}-${m.meal}-${d.dispenser}` },
          h('td', {}, d.dispenser), h('td', { class: 'num' }, grams(d.mass_g)),
          h('td', { class: 'num' }, fmtNumber((d.doses || []).length)),
          h('td', { class: 'num' }, byDisp.has(d.dispenser) ? grams(byDisp.get(d.dispenser)) : '—'))))))));
}

function refills(plan) {
  const rr = plan.refill_requests || [];
  if (!rr.length) return null;
  return h('div', { class: 'refills', testid: `refills-${plan.pond}` },
    h('h3', {}, t('today.refills')),
    h('ul', { class: 'refill-list' }, rr.map((r) => h('li', { class: 'refill-item', testid: `refill-row-${r.dispenser}` },
      h('strong', {}, r.dispenser),
      h('span', {}, t(r.before_meal ? 'today.needsBefore' : 'today.needs', { mass: `+${grams(r.needed_g)}`, meal: r.before_meal ? tCode('mealName', r.before_meal) : '' })),
      h('span', { class: 'muted small' }, t('today.hopper', { mass: grams(r.hopper_g) })),
      h('span', { class: 'spacer' }),
      state.dispensers.has(r.dispenser) ? refillButton(state.dispensers.get(r.dispenser), { testid: `refill-open-${r.dispenser}` }) : null))));
}

async function pondSection(pondId, date) {
  const [plan, runs, doses] = await Promise.all([
    api('GET', '/plans', { query: { pond: pondId, date } }),
    all('/meals', { pond: pondId, date }),
    all('/doses', { pond: pondId, from: date, to: date }, 5).catch(() => []),
  ]);
  // a factor is a number, or {value, reason} as the gateway gives it (the reasons are listed below)
  const f = Object.fromEntries(Object.entries(plan.factors || {}).map(([k, v]) => {
    const n = Number(v && typeof v === 'object' ? v.value : v);
    return [k, v == null || !Number.isFinite(n) ? null : Math.round(n * 100) / 100];
  }));
  const factorText = [
    f.rate_pct != null ? t('today.factorRate', { value: fmtNumber(f.rate_pct, 2) }) : null,
    f.temperature != null ? t('today.factorTemperature', { value: fmtNumber(f.temperature, 2) }) : null,
    f.tray != null ? t('today.factorTray', { value: fmtNumber(f.tray, 2) }) : null,
    f.water_quality != null ? t('today.factorWater', { value: fmtNumber(f.water_quality, 2) }) : null,
  ].filter(Boolean).join(' · ');
  const planMeals = plan.meals || [];
  // Runs of meals the plan no longer lists (edited times) still show.
  const extra = runs.filter((r) => !planMeals.some((m) => m.meal === r.meal)).map((r) => ({ meal: r.meal, time: r.time, status: r.status, total_g: r.planned_g, zones: [], dispensers: [] }));
  const list = [...planMeals, ...extra].sort((a, b) => String(a.time).localeCompare(String(b.time)));
  // The day's total is the gateway's (Plan.delivered): every dose of the pond's day, meal or manual. An older
  // gateway without it: every dose listed for the day, not only the meals' (a manual dose is feed too).
  const fed = plan.delivered || {
    total_g: doses.reduce((a, d) => a + (Number(d.delivered_g) || 0), 0),
    manual_g: doses.filter((d) => d.meal == null).reduce((a, d) => a + (Number(d.delivered_g) || 0), 0),
  };
  const delivered = Number(fed.total_g) || 0;
  return h('section', { class: 'card today-pond', testid: `today-${pondId}` },
    h('div', { class: 'card-head' },
      h('h2', {}, pondName(pondId)),
      h('span', { class: 'muted small', testid: `today-delivered-${pondId}`, 'data-delivered-g': delivered },
        Number(fed.manual_g) > 0 ? t('today.rationManual', { ration: grams(plan.daily_ration_g), delivered: grams(delivered), manual: grams(fed.manual_g) }) : t('today.ration', { ration: grams(plan.daily_ration_g), delivered: grams(delivered) })),
      state.ponds.get(pondId) && state.ponds.get(pondId).paused ? h('span', { class: 'chip chip-warn' }, t('common.paused')) : null),
    factorText ? h('p', { class: 'muted small' }, factorText) : null,
    (plan.reasons || []).length ? h('ul', { class: 'reasons', lang: 'en' }, plan.reasons.map((r) => h('li', {}, r))) : null,
    refills(plan),
    h('div', { class: 'meals' }, list.map((m) => {
      const run = runs.find((r) => r.meal === m.meal);
      return mealCard(pondId, m, run, run ? doses.filter((d) => d.meal === run.id || (run.doses || []).includes(d.id)) : []);
    })));
}

export function render({ params, navigate }) {
  const date = h('input', { type: 'date', name: 'date', value: params.date || farmToday(), testid: 'today-date' });
  const pondSel = select({ name: 'pond', testid: 'today-pond' }, [{ value: '', label: t('today.allPonds') }, ...ponds().map((p) => ({ value: p.id, label: p.name || p.id }))], params.pond || '');
  // the day in the language's words beside its field (the field itself follows the browser's format)
  const dayWords = h('span', { class: 'field-hint', testid: 'today-date-words' });
  const sayDay = () => { dayWords.textContent = date.value ? fmtDay(date.value, { weekday: true }) : ''; };
  sayDay();
  const body = h('div', { class: 'today-body', testid: 'today-body' });
  const el = h('section', { class: 'page page-today', testid: 'page-today' },
    h('div', { class: 'page-head' }, h('h1', {}, t('nav.today')), h('span', { class: 'muted small' }, state.farm && state.farm.timezone ? t('common.farmTime', { zone: state.farm.timezone }) : '')),
    h('form', { class: 'filters', onsubmit: (e) => e.preventDefault() }, field(t('common.date'), date, dayWords), field(t('common.pond'), pondSel)),
    body);
  let seq = 0;
  const load = async () => {
    const my = ++seq;
    const ids = pondSel.value ? [pondSel.value] : ponds().map((p) => p.id);
    if (!body.firstChild) body.append(h('p', { class: 'muted' }, t('common.loading')));
    const sections = await Promise.all(ids.map((id) => pondSection(id, date.value).catch((e) =>
      h('section', { class: 'card' }, h('h2', {}, pondName(id)), h('p', { class: 'form-error', role: 'alert' }, problemText(e))))));
    if (my !== seq) return;
    replace(body, sections.length ? sections : h('p', { class: 'muted' }, t('map.noPonds')));
  };
  const change = () => navigate('today', { date: date.value === farmToday() ? '' : date.value, pond: pondSel.value });
  date.addEventListener('change', () => { sayDay(); change(); });
  pondSel.addEventListener('change', change);
  load();
  let timer = null;
  const soon = () => {
    clearTimeout(timer);
    timer = setTimeout(load, 1500);
  };
  const offs = [
    on('meal', (m) => { if (!m.date || m.date === date.value) soon(); }),
    on('dose', (d) => { if (['delivered', 'aborted', 'failed', 'lost'].includes(d.status)) soon(); }),
    on('pond', soon),
    on('zone', soon),
    on('gateway', (lost) => { if (!lost) soon(); }), // back: what the lines fed meanwhile
  ];
  return { el, destroy: () => { offs.forEach((f) => f()); clearTimeout(timer); } };
}
