// Live dose: the tray's mass against time while a dose runs on the selected dispenser (uPlot),
// fed by dose_progress and unit_state messages; the final status comes from the dose message
// (or GET /doses/{id} when the unit turns idle without one).
import uPlot from 'uplot';
import { api } from '../api.js';
import { doseButton } from '../dialogs.js';
import { field, grams, h, pct, replace, select } from '../dom.js';
import { fmtNumber, t, tCode } from '../i18n/index.js';
import { blockingFaults, dispensers, doseTarget, fmtTime, KIND_LABEL, on, pondName, rememberDose, state, stoppedNote, unitKind, zoneName } from '../store.js';

const FINAL = new Set(['delivered', 'aborted', 'failed', 'lost']);

export function render({ params, navigate }) {
  const list = dispensers();
  const initial = params.d && state.dispensers.has(params.d) ? params.d
    : (list.find((d) => unitKind(d) === 'feeding') || list[0] || {}).id;
  const sel = select({ name: 'dispenser', testid: 'live-dispenser' }, list.map((d) => ({ value: d.id, label: `${d.id} · ${pondName(d.pond)} / ${zoneName(d.zone)}` })), initial);
  sel.addEventListener('change', () => navigate('live', { d: sel.value }));

  const info = h('div', { class: 'live-info', testid: 'live-info' });
  const chartBox = h('div', { class: 'chart', testid: 'live-chart' });
  const empty = h('p', { class: 'chart-empty muted', testid: 'live-empty' }, t('live.empty'));
  const actions = h('div', { class: 'actions-inline' });
  const el = h('section', { class: 'page page-live', testid: 'page-live' },
    h('div', { class: 'page-head' }, h('h1', {}, t('nav.live'))),
    h('div', { class: 'card' },
      h('div', { class: 'filters' }, field(t('common.dispenser'), sel), actions),
      info,
      h('div', { class: 'chart-wrap' }, chartBox, empty)));

  const id = sel.value;
  // The dose on screen: {id, target_g, status, delivered_g, started}.
  let dose = null;
  let xs = [];
  let ms = [];
  let t0 = 0;
  let plot = null;
  let raf = null;

  const reset = (doseId, target) => {
    dose = { id: doseId, target_g: target ?? doseTarget(doseId), status: 'running', delivered_g: null };
    xs = [];
    ms = [];
    t0 = 0;
    draw();
    if (doseId !== undefined && doseId !== null && dose.target_g === undefined) fetchDose(doseId);
  };
  const fetchDose = async (doseId) => {
    try {
      const r = await api('GET', `/doses/${encodeURIComponent(doseId)}`);
      rememberDose(r);
      if (!dose || dose.id !== r.id) return;
      dose.target_g = r.target_g;
      dose.started_at = r.started_at;
      if (FINAL.has(r.status) || dose.status !== 'running') {
        dose.status = r.status;
        dose.delivered_g = r.delivered_g;
        dose.fault = r.fault;
        dose.reason = r.reason;
      }
      draw();
    } catch {
      // The next message will tell.
    }
  };
  // x is the time the message arrived: the units' own stamps may be whole seconds only.
  const push = (mass) => {
    if (mass === undefined || mass === null || !dose) return;
    const nowMs = Date.now();
    if (!t0) t0 = nowMs;
    const x = Math.max(0, (nowMs - t0) / 1000);
    if (xs.length && x < xs[xs.length - 1]) return;
    xs.push(x);
    ms.push(Number(mass));
    draw();
  };

  function ensurePlot() {
    if (plot) return plot;
    const width = Math.max(280, chartBox.clientWidth || 600);
    plot = new uPlot({
      width,
      height: Math.round(Math.min(360, Math.max(220, width * 0.45))),
      scales: { x: { time: false }, y: { range: (u, min, max) => [0, Math.max(max, (dose && dose.target_g) || 0) * 1.1 || 1] } },
      axes: [{ label: t('live.axisSeconds'), size: 40, values: (u, vals) => vals.map((v) => fmtNumber(v, 1)) }, { label: t('live.axisGrams'), size: 56, values: (u, vals) => vals.map((v) => fmtNumber(v, 1)) }],
      legend: { live: true },
      cursor: { drag: { x: false, y: false } },
      series: [
        { label: 't', value: (u, v) => (v == null ? '—' : `${fmtNumber(v, 1, 1)} s`) },
        { label: t('live.seriesMass'), stroke: '#1971c2', width: 2, fill: 'rgba(25,113,194,0.08)', value: (u, v) => (v == null ? '—' : grams(v)) },
        { label: t('live.seriesTarget'), stroke: '#2b8a3e', width: 1.5, dash: [6, 4], points: { show: false }, value: (u, v) => (v == null ? '—' : grams(v)) },
      ],
    }, [[], [], []], chartBox);
    return plot;
  }
  function draw() {
    if (raf) return;
    raf = requestAnimationFrame(() => {
      raf = null;
      renderInfo();
      const has = xs.length > 0;
      empty.hidden = has;
      chartBox.hidden = !has;
      if (!has) return;
      const p = ensurePlot();
      const tgt = dose && dose.target_g != null ? xs.map(() => dose.target_g) : xs.map(() => null);
      p.setData([xs.slice(), ms.slice(), tgt]);
    });
  }

  function renderInfo() {
    const d = state.dispensers.get(id);
    if (!d) {
      replace(info, h('p', { class: 'muted' }, t('live.noDispenser')));
      return;
    }
    const kind = unitKind(d);
    const s = d.state || {};
    const status = dose ? dose.status : 'idle';
    const target = dose && dose.target_g;
    const mass = dose && FINAL.has(status) && dose.delivered_g != null ? dose.delivered_g : ms.length ? ms[ms.length - 1] : s.mass_g;
    const prog = dose && FINAL.has(status) && status === 'delivered' ? 100
      : target ? Math.min(100, (100 * (Number(mass) || 0)) / target) : Number(s.progress_pct) || 0;
    replace(info,
      h('div', { class: 'live-stats' },
        h('div', { class: 'stat' }, h('span', { class: 'stat-label' }, t('live.unit')), h('span', { class: ['chip', `kind-${kind}`], testid: 'live-unit-state' }, KIND_LABEL[kind])),
        h('div', { class: 'stat' }, h('span', { class: 'stat-label' }, t('live.dose')), h('span', { testid: 'live-dose-id', 'data-dose-id': dose && dose.id != null ? dose.id : '' }, dose && dose.id != null ? `#${dose.id}` : '—')),
        h('div', { class: 'stat' }, h('span', { class: 'stat-label' }, t('live.status')),
          h('span', { class: ['chip', `status-${status}`], testid: 'live-status', 'data-status': status }, status === 'delivered' ? t('live.doneDelivered') : tCode('doseStatus', status))),
        h('div', { class: 'stat' }, h('span', { class: 'stat-label' }, t('live.mass')), h('span', { class: 'stat-big', testid: 'live-mass' }, grams(mass))),
        h('div', { class: 'stat' }, h('span', { class: 'stat-label' }, t('live.target')), h('span', {}, grams(target))),
        h('div', { class: 'stat' }, h('span', { class: 'stat-label' }, t('live.flow')), h('span', {}, s.flow_g_s != null && status === 'running' ? `${fmtNumber(s.flow_g_s, 1, 1)} g/s` : '—')),
        h('div', { class: 'stat' }, h('span', { class: 'stat-label' }, t('live.hopper')), h('span', {}, grams(s.hopper_g)))),
      h('div', { class: 'bar progress-bar big', testid: 'live-progress', 'data-pct': Math.round(prog), role: 'progressbar', 'aria-valuenow': String(Math.round(prog)), 'aria-valuemin': '0', 'aria-valuemax': '100' },
        h('div', { class: 'bar-fill', style: { width: `${prog}%` } }),
        h('span', { class: 'bar-text' }, `${pct(prog)}${s.dose_state && status === 'running' ? ` · ${tCode('doseState', s.dose_state)}` : ''}`)),
      // a dose a stop-all ended is not a fault of the unit: an operator stopped it
      dose && dose.fault === 'stopped' ? h('p', { class: 'stopped-note', testid: 'live-dose-stopped' }, t('live.stopped'), dose.reason ? [': ', h('span', { lang: 'en' }, dose.reason)] : null) : null,
      dose && dose.fault && dose.fault !== 'stopped' ? h('p', { class: 'faults', testid: 'live-dose-fault' }, t('live.fault', { fault: tCode('fault', dose.fault) }), dose.reason ? [' (', h('span', { lang: 'en' }, dose.reason), ')'] : null) : null,
      blockingFaults(s).length ? h('p', { class: 'faults' }, t('live.unitFault', { faults: blockingFaults(s).map((f) => tCode('fault', f)).join(', ') })) : null,
      kind === 'stopped' ? h('p', { class: 'stopped-note', testid: 'live-unit-stopped' }, stoppedNote()) : null,
      h('p', { class: 'muted small' }, t('live.updated', { time: fmtTime(s.updated_at, { seconds: true }) })));
  }

  replace(actions, doseButton(id, { label: t('dose.openManual'), testid: 'dose-open', onDone: (d) => { if (d.dispenser === id) { reset(d.id, d.target_g); if (FINAL.has(d.status)) dose.status = d.status; } } }));

  // What the dispenser is doing now.
  const d0 = state.dispensers.get(id);
  if (d0 && d0.state && d0.state.dose_id != null) {
    reset(d0.state.dose_id);
    if (unitKind(d0) !== 'feeding') {
      dose.status = 'ended';
      fetchDose(d0.state.dose_id);
    } else {
      push(d0.state.mass_g);
    }
  } else {
    draw();
  }

  let checkTimer = null;
  const offs = [
    on('dose_progress', (p) => {
      if (p.dispenser !== id) return;
      if (!dose || (p.dose_id !== undefined && p.dose_id !== dose.id)) reset(p.dose_id, p.target_g);
      if (p.target_g !== undefined) dose.target_g = p.target_g;
      if (!FINAL.has(dose.status)) dose.status = 'running';
      push(p.delivered_g);
    }),
    on('dispenser', (d) => {
      if (d.id !== id) return;
      const s = d.state || {};
      const feeding = unitKind(d) === 'feeding';
      if (feeding && s.dose_id != null && (!dose || dose.id !== s.dose_id)) reset(s.dose_id);
      if (dose && feeding && !FINAL.has(dose.status) && s.mass_g !== undefined) {
        const last = ms.length ? ms[ms.length - 1] : null;
        if (last !== s.mass_g) push(s.mass_g);
      }
      // Idle again without a dose message: ask for the result.
      if (dose && !feeding && dose.status === 'running' && dose.id != null) {
        clearTimeout(checkTimer);
        checkTimer = setTimeout(() => fetchDose(dose.id), 800);
      }
      draw();
    }),
    on('dose', (r) => {
      if (r.dispenser !== id) return;
      if (!dose || dose.id !== r.id) {
        if (FINAL.has(r.status)) return; // an older dose finishing
        reset(r.id, r.target_g);
      }
      dose.target_g = r.target_g ?? dose.target_g;
      dose.status = FINAL.has(r.status) ? r.status : 'running';
      dose.fault = r.fault;
      dose.reason = r.reason;
      if (FINAL.has(r.status)) {
        dose.delivered_g = r.delivered_g;
        if (r.delivered_g != null) push(r.delivered_g);
      }
      draw();
    }),
  ];
  const ro = new ResizeObserver(() => {
    if (!plot) return;
    const w = Math.max(280, chartBox.clientWidth);
    plot.setSize({ width: w, height: Math.round(Math.min(360, Math.max(220, w * 0.45))) });
  });
  ro.observe(el);
  return {
    el,
    destroy() {
      offs.forEach((f) => f());
      ro.disconnect();
      clearTimeout(checkTimer);
      if (raf) cancelAnimationFrame(raf);
      if (plot) plot.destroy();
    },
  };
}
