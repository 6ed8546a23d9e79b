// History: doses with filters and paging (next_cursor), feed per zone and day (uPlot), the FCR
// table, and the CSV export (fetched with the token as a blob, then saved).
import uPlot from 'uplot';
import { api, download, items } from '../api.js';
import { busy, clearProblems, field, grams, h, problemText, replace, select, showProblem, toast } from '../dom.js';
import { fmtNumber, t, tCode } from '../i18n/index.js';
import { can, dispensers, farmDay, farmLocalToUtcMs, farmNow, farmToday, fmtDay, fmtTime, on, pondName, ponds, state, zoneName, zones } from '../store.js';

const STATUSES = ['', 'pending', 'sent', 'running', 'delivered', 'aborted', 'failed', 'lost'];
const PALETTE = ['#1971c2', '#e8590c', '#2b8a3e', '#9c36b5', '#c92a2a', '#0c8599', '#5f3dc4', '#a61e4d', '#364fc7', '#5c940d'];

// the columns' catalogue keys (history.col.<name>)
const COLS = ['dose', 'created', 'pond', 'zone', 'unit', 'meal', 'target', 'delivered', 'error', 'ctrl', 'status', 'by'];
const colLabel = (i) => t(`history.col.${COLS[i]}`);
const NUM = new Set([0, 6, 7, 8]);

// The meal runs of the days shown (GET /meals?date=), by run id: the meal column names the meal
// ("11:30 midday"), not the run's number.
const runs = new Map(); // run id -> MealRun
const daysAsked = new Set(); // "pond|day" asked already
async function learnRuns(doses) {
  const want = new Set();
  for (const d of doses) {
    if (d.meal == null || runs.has(String(d.meal))) continue;
    const day = d.created_at ? farmDay(new Date(d.created_at)) : '';
    if (day && !daysAsked.has(`${d.pond}|${day}`)) want.add(`${d.pond}|${day}`);
  }
  await Promise.all([...want].slice(0, 31).map(async (k) => {
    daysAsked.add(k);
    const [pond, date] = k.split('|');
    try {
      const r = await api('GET', '/meals', { query: { pond, date, limit: 500 } });
      for (const m of items(r)) runs.set(String(m.id), m);
    } catch {
      daysAsked.delete(k); // asked again with the next page
    }
  }));
}
function mealCell(d) {
  if (d.meal == null) return h('span', { class: 'chip chip-info' }, t('history.manual'));
  const run = runs.get(String(d.meal));
  // a run id "pond:day:meal" names the meal itself; a bare number needs its run
  const label = run ? [run.time, run.meal && tCode('mealName', run.meal)].filter(Boolean).join(' ') : typeof d.meal === 'number' ? t('history.mealRun', { id: d.meal }) : tCode('mealName', String(d.meal).split(':').pop());
  return h('span', { title: run && run.date ? t('history.mealRunOf', { id: d.meal, day: fmtDay(run.date) }) : t('history.mealRun', { id: d.meal }), testid: 'history-meal' }, label);
}
// The dosing error of a delivered dose (what the controller missed by), "+0.3 g", never "-0 g"; a
// dose that did not finish has no error: what it did not deliver is shown as short instead.
export function errorText(d) {
  if (d.status !== 'delivered' || d.error_g == null || !Number.isFinite(Number(d.error_g))) return '—';
  const v = Math.round(Number(d.error_g) * 10) / 10;
  if (v === 0) return `${fmtNumber(0)} g`;
  return `${v > 0 ? '+' : '−'}${grams(Math.abs(v))}`;
}
function shortText(d) {
  if (!['aborted', 'failed', 'lost'].includes(d.status) || d.target_g == null) return null;
  const short = Number(d.target_g) - (Number(d.delivered_g) || 0);
  return short > 0.05 ? t('today.short', { mass: grams(short) }) : null;
}

function doseRow(d) {
  const short = shortText(d);
  const cells = [
    `#${d.id}`,
    fmtTime(d.created_at, { date: 'always' }),
    pondName(d.pond),
    zoneName(d.zone),
    d.dispenser,
    mealCell(d),
    grams(d.target_g),
    grams(d.delivered_g),
    h('span', { testid: 'history-error', 'data-error': errorText(d) }, errorText(d)),
    d.controller || '—',
    // the reason (a bridge's refusal, why a dose is lost) in words, under the status: a phone has no hover
    [h('span', { class: ['chip', `status-${d.status}`] }, tCode('doseStatus', d.status)), d.fault ? h('span', { class: 'muted small' }, ` ${d.fault === 'stopped' ? t('history.stoppedByOperator') : tCode('fault', d.fault)}`) : null,
      short ? h('div', { class: 'muted small', testid: 'history-short' }, short) : null,
      d.reason ? h('div', { class: 'muted small', testid: 'history-reason', lang: 'en' }, d.reason) : null],
    // who started it: the line's bridge while the gateway was away (issue 20), else the gateway for the requester
    d.started_by === 'line' ? h('span', { class: 'chip chip-info', testid: 'history-line', title: t('history.byLineTitle') }, t('today.byLine')) : d.requested_by ? h('span', { translate: 'no' }, d.requested_by) : '—',
  ];
  return h('tr', { testid: 'history-row', 'data-dose-id': d.id, 'data-status': d.status, class: `status-row-${d.status}` },
    cells.map((c, i) => h('td', { class: NUM.has(i) ? 'num' : '', 'data-label': colLabel(i) }, c)));
}

function feedChart(box, rows) {
  box.replaceChildren();
  if (!rows.length) {
    box.append(h('p', { class: 'muted' }, t('history.noFeed')));
    return null;
  }
  const days = [...new Set(rows.map((r) => r.day))].sort();
  const keys = [...new Set(rows.map((r) => r.zone || r.pond))];
  const xs = days.map((d) => Date.parse(`${d}T12:00:00Z`) / 1000);
  const series = keys.map((k) => days.map((d) => {
    const r = rows.find((x) => x.day === d && (x.zone || x.pond) === k);
    return r ? Math.round(r.delivered_g) / 1000 : null;
  }));
  // zones of several ponds may share a name ("Inlet third"): the pond goes first then
  const manyPonds = new Set(rows.map((r) => r.pond)).size > 1;
  const seriesLabel = (k) => {
    const r = rows.find((x) => (x.zone || x.pond) === k);
    if (!r || !r.zone) return pondName(k);
    return manyPonds ? `${pondName(r.pond)} · ${zoneName(k)}` : zoneName(k);
  };
  const width = Math.max(280, box.clientWidth || 600);
  const plot = new uPlot({
    width,
    height: Math.round(Math.min(320, Math.max(220, width * 0.42))),
    // fixed to the days shown, half a day either side (the points sit at noon): left to itself,
    // uPlot spans a single day's point over 1,000 days
    // y from 0 to just above the largest day (a floor of 1 kg squeezed a pond's zones into its bottom fifth)
    scales: { x: { time: true, auto: false, min: xs[0] - 43200, max: xs[xs.length - 1] + 43200 }, y: { range: (u, min, max) => [0, max > 0 ? max * 1.15 : 0.1] } },
    axes: [
      // a tick per day shown (up to two weeks), so a short period does not repeat one date
      { values: (u, vals) => vals.map((v) => fmtDay(new Date(v * 1000).toISOString().slice(0, 10), { year: false })), space: 50, ...(xs.length <= 14 ? { splits: () => xs } : {}) },
      { label: t('history.kgPerDay'), size: 50, values: (u, vals) => vals.map((v) => fmtNumber(v, 2)) },
    ],
    series: [
      { label: t('history.day'), value: (u, v) => (v == null ? '—' : fmtDay(new Date(v * 1000).toISOString().slice(0, 10))) },
      ...keys.map((k, i) => ({
        label: seriesLabel(k),
        stroke: PALETTE[i % PALETTE.length], width: 2, points: { show: true, size: 6 },
        value: (u, v) => (v == null ? '—' : `${fmtNumber(v, 2, 2)} kg`),
      })),
    ],
  }, [xs, ...series], box);
  // the farm's today is not over: its point is what was fed so far, not a drop
  if (days[days.length - 1] === farmToday()) box.append(h('p', { class: 'muted small', testid: 'feed-partial' }, t('history.partial', { day: fmtDay(days[days.length - 1]) })));
  return plot;
}

// A stock sampling (POST /ponds/{id}/samplings {count, abw_g}): cast-net count and average body weight,
// taken now. Two of a pond give an FCR.
function samplingForm(onDone) {
  if (!can('ingest')) return null;
  const pondSel = select({ name: 'pond', testid: 'sampling-pond' }, ponds().map((p) => ({ value: p.id, label: p.name || p.id })));
  const count = h('input', { name: 'count', type: 'number', min: '1', step: '1', inputmode: 'numeric', required: true, testid: 'sampling-count', placeholder: t('history.countPlaceholder') });
  const abw = h('input', { name: 'abw_g', type: 'number', min: '0.01', max: '200', step: 'any', inputmode: 'decimal', required: true, testid: 'sampling-abw', placeholder: t('history.abwPlaceholder') });
  const at = h('input', { name: 'at', type: 'datetime-local', testid: 'sampling-at' });
  // what the field means, in the language's words and the farm's zone (the field shows the browser's format)
  const atWords = h('span', { class: 'field-hint', testid: 'sampling-at-words' }, t('history.atNow'));
  at.addEventListener('input', () => {
    const ms = farmLocalToUtcMs(at.value);
    atWords.textContent = Number.isFinite(ms) ? t('common.farmTimeAt', { time: fmtTime(new Date(ms).toISOString(), { date: 'always' }) }) : t('history.atNow');
  });
  const submit = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'sampling-submit' }, t('history.recordSampling'));
  const form = h('form', {
    class: 'form sampling-form', testid: 'sampling-form', novalidate: true,
    onsubmit: (e) => {
      e.preventDefault();
      const body = { count: count.value === '' ? null : Number(count.value), abw_g: abw.value === '' ? null : Number(abw.value) };
      if (at.value) body.at = new Date(farmLocalToUtcMs(at.value)).toISOString(); // read in the farm's zone, not the browser's
      busy(submit, async () => {
        await api('POST', `/ponds/${encodeURIComponent(pondSel.value)}/samplings`, { body });
        toast(t('history.samplingDone', { pond: pondName(pondSel.value) }), 'ok');
        count.value = '';
        abw.value = '';
        onDone();
      }, form);
    },
  },
  h('h3', {}, t('history.newSampling')),
  h('div', { class: 'form-grid' }, field(t('common.pond'), pondSel), field(t('history.count'), count), field(t('history.abw'), abw), field(t('history.takenAt'), at, atWords)),
  h('div', { class: 'actions' }, submit));
  const edited = () => clearProblems(form);
  count.addEventListener('input', edited);
  at.addEventListener('input', edited);
  abw.addEventListener('input', edited);
  return form;
}

export function render({ params, navigate }) {
  const all = t('common.all');
  const pondSel = select({ name: 'pond', testid: 'filter-pond' }, [{ value: '', label: all }, ...ponds().map((p) => ({ value: p.id, label: p.name || p.id }))], params.pond);
  const zoneSel = select({ name: 'zone', testid: 'filter-zone' }, [{ value: '', label: all }, ...zones().map((z) => ({ value: z.id, label: z.name || z.id }))], params.zone);
  const dispSel = select({ name: 'dispenser', testid: 'filter-dispenser' }, [{ value: '', label: all }, ...dispensers().map((d) => d.id)], params.dispenser);
  const statusSel = select({ name: 'status', testid: 'filter-status' }, STATUSES.map((s) => ({ value: s, label: s ? tCode('doseStatus', s) : all })), params.status);
  const week = farmDay(new Date(farmNow() - 6 * 86400e3));
  const from = h('input', { type: 'date', name: 'from', testid: 'filter-from', value: params.from ?? week });
  const to = h('input', { type: 'date', name: 'to', testid: 'filter-to', value: params.to ?? farmToday() });
  const apply = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'history-apply' }, t('history.apply'));
  const csv = h('button', { type: 'button', class: 'btn', testid: 'history-csv' }, t('history.csv'));
  const filters = () => ({ pond: pondSel.value, zone: zoneSel.value, dispenser: dispSel.value, status: statusSel.value, from: from.value, to: to.value });
  const form = h('form', {
    class: 'filters', testid: 'history-filters', novalidate: true,
    onsubmit: (e) => {
      e.preventDefault();
      const f = filters();
      navigate('history', f);
    },
  }, field(t('common.pond'), pondSel), field(t('common.zone'), zoneSel), field(t('common.dispenser'), dispSel), field(t('history.col.status'), statusSel), field(t('history.from'), from), field(t('history.to'), to),
  h('div', { class: 'filter-buttons' }, apply, csv));
  csv.addEventListener('click', () => busy(csv, async () => {
    const f = filters();
    await download('/export/doses.csv', { from: f.from, to: f.to, pond: f.pond }, `doses${f.pond ? `-${f.pond}` : ''}${f.from ? `-${f.from}` : ''}${f.to ? `-${f.to}` : ''}.csv`);
  }, form));

  const tbody = h('tbody', { testid: 'history-rows' });
  const more = h('button', { type: 'button', class: 'btn', testid: 'history-more', hidden: true }, t('common.loadMore'));
  const count = h('span', { class: 'muted small', testid: 'history-count' });
  const table = h('div', { class: 'table-wrap' }, h('table', { class: 'table history-table stack' },
    h('thead', {}, h('tr', {}, COLS.map((c, i) => h('th', { class: NUM.has(i) ? 'num' : '' }, colLabel(i))))),
    tbody));
  const chartBox = h('div', { class: 'chart', testid: 'feed-chart' });
  const fcrBody = h('tbody', { testid: 'fcr-rows' });
  const el = h('section', { class: 'page page-history', testid: 'page-history' },
    h('div', { class: 'page-head' }, h('h1', {}, t('nav.history')), h('span', { class: 'muted small' }, state.farm && state.farm.timezone ? t('common.farmTime', { zone: state.farm.timezone }) : '')),
    h('div', { class: 'card' }, form),
    h('div', { class: 'card' }, h('div', { class: 'card-head' }, h('h2', {}, t('history.doses')), count), table, h('div', { class: 'actions' }, more)),
    h('div', { class: 'grid-2' },
      h('div', { class: 'card' }, h('h2', {}, t('history.feedChart')), chartBox),
      h('div', { class: 'card' }, h('h2', {}, t('history.fcrTitle')),
        h('p', { class: 'muted small' }, t('history.fcrExplain')),
        h('div', { class: 'table-wrap' }, h('table', { class: 'table compact' },
          h('thead', {}, h('tr', {}, h('th', {}, t('common.pond')), h('th', {}, t('history.period')), h('th', { class: 'num' }, t('history.feed')), h('th', { class: 'num' }, t('history.gain')), h('th', { class: 'num' }, 'FCR'))),
          fcrBody)),
        samplingForm(() => loadFcr()))));

  let cursor = null;
  let shown = 0;
  const q = filters();
  const loadPage = async () => {
    const r = await api('GET', '/doses', { query: { ...q, limit: 50, cursor: cursor || undefined } });
    const rows = items(r);
    await learnRuns(rows);
    tbody.append(...rows.map(doseRow));
    shown += rows.length;
    cursor = r.next_cursor || null;
    more.hidden = !cursor;
    count.textContent = t(cursor ? 'history.shownMore' : 'history.shown', { count: shown, n: fmtNumber(shown) });
    if (!shown) tbody.append(h('tr', {}, h('td', { colspan: '12', class: 'muted' }, t('history.noDoses'))));
  };
  more.addEventListener('click', () => busy(more, loadPage));
  loadPage().catch((e) => showProblem(form, e));

  let plot = null;
  api('GET', '/reports/feed', { query: { group: 'zone', from: q.from, to: q.to, pond: q.pond || undefined } })
    .then((r) => { plot = feedChart(chartBox, items(r).filter((x) => !q.zone || x.zone === q.zone)); })
    .catch((e) => replace(chartBox, h('p', { class: 'form-error' }, problemText(e))));
  const loadFcr = () => api('GET', '/reports/fcr', { query: { pond: q.pond || undefined } })
    .then((r) => replace(fcrBody, !items(r).length ? h('tr', {}, h('td', { colspan: '5', class: 'muted' }, t('history.noFcr'))) : items(r).map((x) => h('tr', { testid: 'fcr-row', 'data-pond': x.pond },
      h('td', {}, pondName(x.pond)), h('td', {}, `${x.from ? fmtDay(String(x.from).slice(0, 10)) : '?'} – ${x.to ? fmtDay(String(x.to).slice(0, 10)) : '?'}`), h('td', { class: 'num' }, grams(x.feed_g)),
      h('td', { class: 'num' }, grams(x.biomass_gain_g)),
      h('td', { class: 'num', testid: `fcr-${x.pond}`, 'data-fcr': x.fcr == null ? '' : x.fcr, title: x.reason || '' }, x.fcr == null ? (x.reason ? h('span', { lang: 'en' }, `— (${x.reason})`) : '—') : fmtNumber(x.fcr, 2, 2))))))
    .catch((e) => replace(fcrBody, h('tr', {}, h('td', { colspan: '5', class: 'form-error' }, problemText(e)))));
  loadFcr();

  // A dose that ends while the page is open updates its row (or appears on top when it matches).
  const off = on('dose', (d) => {
    const row = tbody.querySelector(`tr[data-dose-id="${CSS.escape(String(d.id))}"]`);
    if (row) row.replaceWith(doseRow(d));
  });
  const ro = new ResizeObserver(() => {
    if (plot) plot.setSize({ width: Math.max(280, chartBox.clientWidth), height: Math.round(Math.min(320, Math.max(220, chartBox.clientWidth * 0.42))) });
  });
  ro.observe(chartBox);
  return { el, destroy: () => { off(); ro.disconnect(); if (plot) plot.destroy(); } };
}
