// Commissioning: take a blank dispenser to a calibrated, verified one. Start a job, follow its
// steps (calibration with known masses, the step test, trial doses, verification), answer its
// prompts (place a mass, fill the hopper, review a fit), read its report; abort or roll back.
import uPlot from 'uplot';
import { api, items } from '../api.js';
import { busy, clearProblems, confirmDialog, field, grams, h, pct, replace, select, showProblem } from '../dom.js';
import { fmtNumber, localeTag, t, tCode } from '../i18n/index.js';
import { can, dispensers, fmtTime, on, pondName, state, zoneName } from '../store.js';

// The steps as the job reports them (`step`), in order; the operator's words are `step.<id>`.
const STEPS = ['calibration', 'identification', 'trial_doses', 'verification', 'done'].map((id) => ({ id }));
const OPEN = new Set(['running', 'waiting']);
const STATE_CHIP = { running: 'chip-info', waiting: 'chip-warn', done: 'chip-ok', failed: 'chip-bad', aborted: 'chip-bad', rolled_back: 'chip-muted' };
const DEFAULTS = { masses: '0, 100, 250, 500', hold: 60, trials: '250, 100, 500, 250, 100', verify: '25, 100' };
const POLL_MS = 1000;

const numbers = (text) => String(text).split(/[\s,;]+/).filter(Boolean).map(Number);
const fixed = (v, digits = 2, unit = '') => (v === null || v === undefined || Number.isNaN(Number(v)) ? '—' : `${fmtNumber(v, digits, digits)}${unit}`);
const g3 = (v) => fixed(v, 3, ' g');
const needsCommissioning = (d) => d && d.state && d.state.mode === 'not_configured';

const optionLabel = (d) => `${d.id}${needsCommissioning(d) ? ` (${t('commission.notConfigured')})` : ''} · ${pondName(d.pond)} / ${zoneName(d.zone)}`;

// What the operator has to do now, in big clear words.
function promptWords(p) {
  if (p.kind === 'place') {
    const m = Number(p.mass_g) || 0;
    return m > 0 ? t('commission.promptPlace', { mass: grams(m) }) : t('commission.promptEmpty');
  }
  if (p.kind === 'fill_hopper') return t('commission.promptFill');
  if (p.kind === 'review') return t(p.step === 'identification' ? 'commission.promptReviewStep' : 'commission.promptReviewCal');
  return p.text || ''; // i18n-ignore: the gateway's own prompt
}

// ---- figures ------------------------------------------------------------------------------------
const stat = (label, value, testid) => h('div', { class: 'stat' }, h('span', { class: 'stat-label' }, label), h('span', { class: 'stat-big', testid }, value));

function calibrationFigures(c) {
  if (!c) return null;
  const best = c.best || {};
  const paper = c.paper || {};
  return h('div', { class: 'fit', testid: 'commission-fit-calibration' },
    stat(t('commission.rmsBest'), g3(best.rmse_g), 'commission-rms'),
    stat(t('commission.p95Best'), g3(best.heldout_p95_g), 'commission-p95'),
    stat(t('commission.rmsPaper'), g3(paper.rmse_g)),
    stat(t('commission.p95Paper'), g3(paper.heldout_p95_g)),
    stat(t('commission.noise'), g3(c.noise_g)),
    stat(t('commission.records'), `${fmtNumber(c.records)} / ${fmtNumber(c.held_out)}`),
    h('p', { class: 'muted small' }, verdict(best.heldout_p95_g)));
}
function verdict(p95) {
  if (p95 === null || p95 === undefined) return '';
  if (p95 <= 1) return t('commission.verdictGood');
  if (p95 <= 3) return t('commission.verdictUsable');
  return t('commission.verdictPoor');
}
function identificationFigures(i) {
  if (!i) return null;
  return h('div', { class: 'fit', testid: 'commission-fit-identification' },
    stat(t('commission.gainK'), fixed(i.k_g_s, 2, ' g/s'), 'commission-k'),
    stat(t('commission.timeConstant'), fixed(i.t_s, 2, ' s'), 'commission-t'),
    stat(t('commission.deadTime'), fixed(i.dead_time_s, 2, ' s')),
    stat(t('commission.deadZone'), fixed(i.deadzone_duty, 3, ` ${t('commission.duty')}`)),
    stat(t('commission.motorLag'), fixed(i.motor_tau_s, 2, ' s')),
    stat(t('commission.beltDelay'), fixed(i.transport_s, 2, ' s')),
    stat(t('commission.gPerCount'), fixed(i.g_per_count, 4, ' g')),
    stat(t('commission.pGain'), fixed(i.kp_duty_per_g, 4, ` ${t('commission.duty')}/g`)),
    stat(t('commission.fitRms'), g3(i.rmse_g)),
    i.samples !== undefined ? stat(t('commission.samples'), fmtNumber(i.samples)) : null);
}

// Fitted against measured (uPlot); {t_s[], measured_g[], fitted_g[]}. Returns {el, plot}.
function fitPlot(data, title, testid) {
  const box = h('div', { class: 'chart', testid });
  const wrap = h('div', { class: 'chart-wrap' }, h('h3', {}, title), box);
  if (!data || !Array.isArray(data.t_s) || !data.t_s.length) return { el: null, plot: null };
  const width = () => Math.max(260, box.clientWidth || wrap.clientWidth || 560);
  const opts = {
    width: 560,
    height: 240,
    scales: { x: { time: false } },
    axes: [{ label: 's' }, { label: 'g', size: 50 }],
    series: [
      { label: 't', value: (u, v) => (v == null ? '—' : `${fmtNumber(v, 1, 1)} s`) },
      { label: t('commission.measured'), stroke: 'rgba(24, 100, 171, 0.45)', width: 4, points: { show: false }, value: (u, v) => (v == null ? '—' : `${fmtNumber(v, 1, 1)} g`) },
      { label: t('commission.fitted'), stroke: '#e8590c', width: 1.5, dash: [6, 3], points: { show: false }, value: (u, v) => (v == null ? '—' : `${fmtNumber(v, 1, 1)} g`) },
    ],
  };
  let plot = null;
  // drawn once the box is in the page (its width known)
  requestAnimationFrame(() => {
    if (!box.isConnected) return;
    plot = new uPlot({ ...opts, width: width(), height: Math.round(Math.min(300, Math.max(200, width() * 0.4))) }, [data.t_s, data.measured_g, data.fitted_g], box);
    holder.plot = plot;
  });
  const holder = { el: wrap, plot: null, resize: () => { if (holder.plot) holder.plot.setSize({ width: width(), height: Math.round(Math.min(300, Math.max(200, width() * 0.4))) }); } };
  return holder;
}

function doseTable(rows, testid, rowTestid) {
  if (!Array.isArray(rows) || !rows.length) return null;
  return h('div', { class: 'table-wrap' }, h('table', { class: 'table compact', testid },
    h('thead', {}, h('tr', {}, h('th', {}, '#'), h('th', { class: 'num' }, t('live.target')), h('th', { class: 'num' }, t('commission.reported')), h('th', { class: 'num' }, t('history.col.error')))),
    h('tbody', {}, rows.map((r, i) => {
      const err = r.error_g ?? (r.reported_g !== undefined && r.target_g !== undefined ? r.reported_g - r.target_g : null);
      return h('tr', { testid: rowTestid, 'data-error-g': err ?? '' },
        h('td', {}, String(i + 1)), h('td', { class: 'num' }, grams(r.target_g)), h('td', { class: 'num' }, fixed(r.reported_g, 2, ' g')),
        h('td', { class: 'num' }, err === null ? '—' : `${err >= 0 ? '+' : ''}${fmtNumber(err, 2, 2)} g`));
    }))));
}

const coeffs = (arr) => (Array.isArray(arr) ? arr.map((x) => new Intl.NumberFormat(localeTag(), { maximumSignificantDigits: 4 }).format(Number(x))).join('; ') : '—');
const kv = (rows) => h('dl', { class: 'kv' }, rows.filter(Boolean).map(([k, v]) => [h('dt', {}, k), h('dd', {}, v)]));

function reportView(rep, plots) {
  const c = rep.calibration || {};
  const i = rep.identification || {};
  const tr = rep.trials || {};
  const calPlot = fitPlot(rep.plot && rep.plot.calibration, t('commission.plotCalibration'), 'commission-plot-calibration');
  const stepPlot = fitPlot(rep.plot && rep.plot.step, t('commission.plotStep'), 'commission-plot-step');
  plots.push(calPlot, stepPlot);
  return h('div', { class: 'report', testid: 'commission-report' },
    h('h3', {}, t('commission.report')),
    h('h4', {}, t('step.calibration')),
    kv([
      [t('commission.linearScale'), t('commission.linearScaleValue', { scale: fixed(c.lin_counts_per_g, 3), offset: fixed(c.lin_offset_counts, 0) })],
      [t('commission.paperModel'), coeffs(c.paper_c)],
      [t('commission.bestModel'), coeffs(c.best_p)],
      [t('commission.residualBest'), t('commission.residualValue', { rms: g3((c.best || {}).rmse_g), p95: g3((c.best || {}).heldout_p95_g) })],
      [t('commission.residualPaper'), t('commission.residualValue', { rms: g3((c.paper || {}).rmse_g), p95: g3((c.paper || {}).heldout_p95_g) })],
      [t('commission.recordsShort'), t('commission.recordsValue', { records: fmtNumber(c.records), held: fmtNumber(c.held_out), noise: g3(c.noise_g) })],
    ]),
    calPlot.el,
    h('h4', {}, t('step.identification')),
    kv([
      ['K, T', `${fixed(i.k_g_s, 2, ' g/s')}; ${fixed(i.t_s, 2, ' s')}`],
      [t('commission.deadTimeZone'), `${fixed(i.dead_time_s, 2, ' s')}; ${fixed(i.deadzone_duty, 3, ` ${t('commission.duty')}`)}`],
      [t('commission.motorBelt'), `${fixed(i.motor_tau_s, 2, ' s')}; ${fixed(i.transport_s, 2, ' s')}`],
      [t('commission.countGain'), `${fixed(i.g_per_count, 4, ' g')}; ${fixed(i.kp_duty_per_g, 4, ` ${t('commission.duty')}/g`)}`],
      [t('commission.fitRms'), g3(i.rmse_g)],
    ]),
    stepPlot.el,
    h('h4', {}, t('step.trial_doses')),
    doseTable(tr.trial_doses, 'commission-trials', 'commission-trial-row'),
    kv([
      tr.reference_offset_g !== undefined ? [t('commission.referenceOffset'), fixed(tr.reference_offset_g, 2, ' g')] : null,
      tr.after_s !== undefined ? [t('commission.afterFlow'), fixed(tr.after_s, 2, ' s')] : null,
      tr.fuzzy_training_points !== undefined ? [t('commission.fuzzyPoints'), fmtNumber(tr.fuzzy_training_points)] : null,
    ]),
    h('h4', {}, t('step.verification')),
    doseTable(rep.verification, 'commission-report-verification', 'commission-report-verify-row'),
    rep.final_generation !== undefined ? h('p', { class: 'muted small' }, t('commission.generationActive', { generation: rep.final_generation })) : null);
}

// ---- the page -----------------------------------------------------------------------------------
export function render({ params, navigate }) {
  const operator = can('operate');
  let selected = params.job || '';
  let poll = null;
  let shown = null; // the job on screen
  let refused = null; // {id, sig, err}: a refused action's problem stays until the job moves on
  let answered = null; // {id, sig}: an answer sent; its buttons stay away until the job moves on
  let plots = [];
  let gone = false;
  const keys = {}; // section -> the key it was drawn with

  // ---- dispensers that need it -------------------------------------------------------------
  const needsBody = h('div', { testid: 'commission-needed' });
  let dispSel = null;
  let openJobs = new Map(); // dispenser -> its running job's id
  const drawNeeds = () => {
    // not configured, or configured part-way by a job still running (its calibration is committed first)
    const need = dispensers().filter((d) => needsCommissioning(d) || openJobs.has(d.id));
    const key = need.map((d) => `${d.id}:${openJobs.get(d.id) || ''}`).join(',');
    if (keys.needs === key) return;
    keys.needs = key;
    if (dispSel) {
      for (const o of dispSel.options) {
        const d = state.dispensers.get(o.value);
        if (d) o.textContent = optionLabel(d);
      }
    }
    replace(needsBody, need.length
      ? h('ul', { class: 'pond-list' }, need.map((d) => h('li', { class: 'pond-line', testid: `needs-${d.id}` },
        h('strong', {}, d.id), h('span', { class: 'muted small' }, `${pondName(d.pond)} / ${zoneName(d.zone)} · ${t('commission.busUnit', { bus: d.bus || '', unit: d.unit_id ?? '?' })}`),
        openJobs.has(d.id)
          ? h('a', { class: 'chip chip-info', href: `#/commissioning?job=${openJobs.get(d.id)}` }, t('commission.beingCommissioned', { id: openJobs.get(d.id) }))
          : h('span', { class: 'chip chip-warn' }, t('commission.notConfigured')),
        h('span', { class: 'spacer' }),
        operator && !openJobs.has(d.id) ? h('button', {
          type: 'button', class: 'btn btn-small', testid: `commission-pick-${d.id}`,
          onclick: () => { if (dispSel) { dispSel.value = d.id; dispSel.focus(); } },
        }, t('commission.commission')) : null)))
      : h('p', { class: 'muted' }, t('commission.allConfigured')));
  };

  // ---- start form --------------------------------------------------------------------------
  const startPanel = () => {
    if (!operator) return h('section', { class: 'card' }, h('h2', {}, t('commission.new')), h('p', { class: 'muted', testid: 'commission-readonly' }, t('commission.readOnly')));
    const all = dispensers();
    const first = params.d || (all.find(needsCommissioning) || all[0] || {}).id;
    dispSel = select({ name: 'dispenser', testid: 'commission-dispenser' }, all.map((d) => ({ value: d.id, label: optionLabel(d) })), first);
    const masses = h('input', { name: 'masses_g', type: 'text', testid: 'commission-masses', value: DEFAULTS.masses, inputmode: 'decimal', autocomplete: 'off', 'data-pointer': '/masses_g' });
    const hold = h('input', { name: 'hold_s', type: 'number', testid: 'commission-hold', value: DEFAULTS.hold, min: 10, max: 600, step: 1 });
    const pipeline = select({ name: 'pipeline', testid: 'commission-pipeline' }, [{ value: 'best', label: t('commission.pipelineBest') }, { value: 'paper', label: t('commission.pipelinePaper') }], 'best');
    const trials = h('input', { name: 'trial_targets_g', type: 'text', testid: 'commission-trials-input', value: DEFAULTS.trials, inputmode: 'decimal', autocomplete: 'off', 'data-pointer': '/trial_targets_g' });
    const verify = h('input', { name: 'verify_targets_g', type: 'text', testid: 'commission-verify-input', value: DEFAULTS.verify, inputmode: 'decimal', autocomplete: 'off', 'data-pointer': '/verify_targets_g' });
    const start = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'commission-start' }, t('commission.start'));
    const form = h('form', {
      class: 'form', testid: 'commission-form', novalidate: true,
      onsubmit: (e) => {
        e.preventDefault();
        busy(start, async () => {
          const body = {
            dispenser: dispSel.value,
            masses_g: numbers(masses.value),
            hold_s: Number(hold.value),
            pipeline: pipeline.value,
            trial_targets_g: numbers(trials.value),
            verify_targets_g: numbers(verify.value),
          };
          const job = await api('POST', '/commissioning-jobs', { body });
          selected = String(job.id);
          navigate('commissioning', { job: selected });
        }, form);
      },
    },
    h('div', { class: 'form-grid' },
      field(t('common.dispenser'), dispSel),
      field(t('commission.masses'), masses, t('commission.massesHint'))),
    h('details', { class: 'advanced', testid: 'commission-advanced' }, h('summary', {}, t('commission.advanced')),
      h('div', { class: 'form-grid' },
        field(t('commission.hold'), hold, t('commission.holdHint')),
        field(t('commission.pipeline'), pipeline),
        field(t('commission.trials'), trials, t('commission.trialsHint')),
        field(t('commission.verify'), verify, t('commission.verifyHint')))),
    h('div', { class: 'actions' }, start));
    return h('section', { class: 'card', testid: 'panel-commission-start' }, h('h2', {}, t('commission.new')), form,
      h('p', { class: 'muted small' }, t('commission.startNote')));
  };

  // ---- job list ----------------------------------------------------------------------------
  const listBody = h('tbody', { testid: 'commission-rows' });
  const refreshList = async () => {
    try {
      const jobs = items(await api('GET', '/commissioning-jobs', { query: { limit: 50 } }));
      openJobs = new Map(jobs.filter((j) => OPEN.has(j.state)).map((j) => [j.dispenser, j.id]));
      drawNeeds();
      const key = JSON.stringify(jobs.map((j) => [j.id, j.state, j.step, String(j.id) === String(selected)]));
      if (keys.list !== key) {
        keys.list = key;
        replace(listBody, jobs.length ? jobs.map((j) => h('tr', { testid: 'commission-row', 'data-job-id': j.id, 'data-state': j.state, class: String(j.id) === String(selected) ? 'selected' : '' },
          h('td', { 'data-label': t('commission.job') }, h('a', { href: `#/commissioning?job=${j.id}` }, `#${j.id}`)),
          h('td', { 'data-label': t('live.unit') }, j.dispenser),
          h('td', { 'data-label': t('alarms.state') }, h('span', { class: ['chip', STATE_CHIP[j.state]] }, tCode('jobState', j.state))),
          h('td', { 'data-label': t('commission.step') }, stepLabel(j.step)),
          h('td', { 'data-label': t('commission.startedCol') }, fmtTime(j.created_at, { date: 'always' }))))
          : h('tr', {}, h('td', { colspan: '5', class: 'muted' }, t('commission.noJobs'))));
      }
      return jobs;
    } catch (e) {
      replace(listBody, h('tr', {}, h('td', { colspan: '5', class: 'form-error' }, e.title || t('common.error'), e.detail ? ` — ${e.detail}` : '')));
      return [];
    }
  };

  // ---- the selected job --------------------------------------------------------------------
  const detail = h('div', { class: 'commission-detail', testid: 'commission-detail' });
  const sec = {
    head: h('div'), stepper: h('div'), progress: h('div'), prompt: h('div'), problem: h('div', { class: 'form' }),
    actions: h('div'), figures: h('div'), verification: h('div'), outcome: h('div'), report: h('div'),
  };
  replace(detail, Object.values(sec));
  // Draws a section again only when what it shows changed: the poll must not swap a button
  // under the operator's finger, nor redraw a plot every second.
  const draw = (name, key, build) => {
    if (keys[name] === key) return;
    keys[name] = key;
    replace(sec[name], build());
  };
  const resetSections = () => {
    for (const k of Object.keys(sec)) delete keys[k];
    for (const p of plots) if (p && p.plot) p.plot.destroy();
    plots = [];
  };

  const act = (job, action, label, cls, confirmText) => {
    // the answers are big (a wet hand on a phone); rolling back a finished job is not an answer
    const b = h('button', { type: 'button', class: ['btn', action === 'rollback' ? '' : 'btn-big', cls], testid: `commission-${action}` }, label);
    b.addEventListener('click', async () => {
      if (confirmText && !(await confirmDialog({ title: label, message: confirmText, confirmLabel: label, danger: true, testid: `commission-confirm-${action}` }))) return;
      refused = null;
      clearProblems(sec.problem);
      await busy(b, async () => {
        try {
          const j = await api('POST', `/commissioning-jobs/${encodeURIComponent(job.id)}/actions`, { body: { action } });
          // the answer comes back before the job has moved on: the same prompt must not be answered twice
          if (action !== 'abort') answered = { id: String(job.id), sig: sigOf(j) };
          showJob(j);
          refreshList();
        } catch (err) {
          refused = { id: String(job.id), sig: sigOf(job), err };
          throw err;
        }
      }, sec.problem);
    });
    return b;
  };
  const sigOf = (j) => JSON.stringify([j.state, j.step, j.prompt && j.prompt.kind, j.prompt && j.prompt.mass_g, j.accepts]);

  const showJob = (job) => {
    clearTimeout(poll);
    if (!job) {
      resetSections();
      replace(detail, h('p', { class: 'muted', testid: 'commission-none' }, t('commission.noneSelected')));
      return;
    }
    if (!shown || String(shown.id) !== String(job.id)) {
      resetSections();
      replace(detail, Object.values(sec));
    }
    shown = job;
    const d = state.dispensers.get(job.dispenser);
    const open = OPEN.has(job.state);
    const p = job.prompt;
    draw('head', JSON.stringify([job.id, job.state, job.by, job.created_at, job.ended_at]), () => [
      h('div', { class: 'card-head' }, h('h2', {}, t('commission.jobTitle', { id: job.id, unit: job.dispenser })),
        h('span', { class: ['chip', STATE_CHIP[job.state]], testid: 'commission-state', 'data-state': job.state }, tCode('jobState', job.state))),
      h('p', { class: 'muted small' }, [
        d ? `${pondName(d.pond)} / ${zoneName(d.zone)}` : null,
        t('commission.busUnit', { bus: job.bus, unit: job.unit_id }),
        t(job.by ? 'commission.startedBy' : 'commission.startedAt', { time: fmtTime(job.created_at, { date: 'always' }), by: job.by }),
        job.ended_at ? t('commission.endedAt', { time: fmtTime(job.ended_at, { date: 'always' }) }) : null,
      ].filter(Boolean).join(' · ')),
    ]);
    draw('stepper', JSON.stringify([job.step, job.state]), () => stepper(job));
    // the bar changes every poll: updated in place
    const frac = Math.max(0, Math.min(1, Number((job.progress || {}).fraction) || 0));
    if (!sec.progress.firstChild) {
      replace(sec.progress, h('div', { class: 'bar big progress-bar', testid: 'commission-progress', role: 'progressbar', 'aria-valuemin': 0, 'aria-valuemax': 100 },
        h('div', { class: 'bar-fill' }), h('span', { class: 'bar-text' })),
      h('p', { class: 'muted small progress-text', testid: 'commission-progress-text' }));
    }
    const bar = sec.progress.firstChild;
    sec.progress.lastChild.textContent = (job.progress || {}).text || '';
    sec.progress.lastChild.lang = 'en'; // the gateway's words
    sec.progress.lastChild.hidden = !open;
    bar.dataset.fraction = String(frac);
    bar.setAttribute('aria-valuenow', String(Math.round(frac * 100)));
    bar.firstChild.style.width = `${(frac * 100).toFixed(1)}%`;
    bar.lastChild.textContent = `${stepLabel(job.step)} · ${pct(frac * 100)}`;
    bar.hidden = !open && job.state !== 'done';

    draw('prompt', JSON.stringify([job.state, p]), () => (p && open
      ? h('div', { class: ['prompt', `prompt-${p.kind}`], testid: 'commission-prompt', 'data-kind': p.kind, 'data-mass-g': p.mass_g ?? '', role: 'status', 'aria-live': 'assertive' },
        h('p', { class: 'prompt-words', testid: 'commission-prompt-text' }, promptWords(p)),
        p.text ? h('p', { class: 'muted small', lang: 'en' }, p.text) : null,
        !operator ? h('p', { class: 'muted small' }, t('commission.operatorAnswers')) : null)
      : open ? h('p', { class: 'muted', testid: 'commission-working' }, t('commission.working')) : null));

    if (answered && (answered.id !== String(job.id) || answered.sig !== sigOf(job))) answered = null;
    draw('actions', JSON.stringify([job.id, job.accepts, operator, Boolean(answered)]), () => {
      if (!operator) return null;
      const acc = new Set(job.accepts || []);
      if (answered) {
        return h('div', { class: 'actions commission-actions' }, h('span', { class: 'muted', testid: 'commission-sent' }, t('commission.sent')),
          acc.has('abort') ? act(job, 'abort', t('commission.abort'), 'btn-danger', t('commission.abortConfirm', { unit: job.dispenser })) : null);
      }
      return h('div', { class: 'actions commission-actions' },
        acc.has('next') ? act(job, 'next', t('commission.next'), 'btn-primary') : null,
        acc.has('accept') ? act(job, 'accept', t('commission.accept'), 'btn-primary') : null,
        acc.has('redo') ? act(job, 'redo', t('commission.redo'), 'btn-warn') : null,
        acc.has('abort') ? act(job, 'abort', t('commission.abort'), 'btn-danger', t('commission.abortConfirm', { unit: job.dispenser })) : null,
        acc.has('rollback') ? act(job, 'rollback', t('commission.rollback'), 'btn-danger', t('commission.rollbackConfirm', { unit: job.dispenser })) : null);
    });
    if (refused && refused.id === String(job.id) && refused.sig === sigOf(job)) {
      if (!sec.problem.querySelector('.form-error')) showProblem(sec.problem, refused.err);
    } else if (refused) {
      refused = null;
      clearProblems(sec.problem);
    }

    // the fit under review: its figures and, when the gateway sends it, fitted against measured
    draw('figures', JSON.stringify([p && p.kind === 'review' ? p.figures : null, p && p.step]), () => {
      if (!p || p.kind !== 'review' || !p.figures) return null;
      const f = p.figures;
      const isCal = p.step === 'calibration';
      const pl = fitPlot(f.plot, isCal ? t('commission.plotReviewCal') : t('commission.plotReviewStep'), 'commission-review-plot');
      plots.push(pl);
      return h('div', { testid: 'commission-review', 'data-step': p.step }, h('h3', {}, isCal ? t('commission.fitCal') : t('commission.fitStep')),
        isCal ? calibrationFigures(f) : identificationFigures(f), pl.el);
    });
    const ver = (job.summary && job.summary.verification) || null;
    draw('verification', JSON.stringify(ver), () => (ver && ver.length
      ? h('div', { testid: 'commission-verification' }, h('h3', {}, t('commission.verifyDoses')), doseTable(ver, 'commission-verification-table', 'commission-verify-row'),
        h('p', { class: 'ok-text', testid: 'commission-verified' }, t('commission.verified', { count: ver.length, n: fmtNumber(ver.length), error: `${fmtNumber(Math.max(...ver.map((v) => Math.abs(Number(v.error_g) || 0))), 2, 2)} g` })))
      : null));
    draw('outcome', JSON.stringify([job.state, job.error, job.cleanup, job.rolled_back_by]), () => {
      if (job.state === 'failed' || job.state === 'aborted') {
        return h('div', { class: 'form-error', role: 'alert', testid: 'commission-error' },
          h('strong', {}, job.state === 'failed' ? t('commission.failed') : t('commission.aborted')), job.error ? [' — ', h('span', { lang: 'en' }, job.error)] : null,
          job.cleanup ? h('p', { class: 'small', testid: 'commission-cleanup', lang: 'en' }, job.cleanup) : null);
      }
      if (job.state === 'rolled_back') return h('p', { class: 'instruction', testid: 'commission-rolled-back' }, t('commission.rolledBack', { by: job.rolled_back_by || '?', generation: job.rolled_back_generation ?? '?' }));
      if (job.state === 'done') return h('p', { class: 'instruction', testid: 'commission-done' }, t('commission.done', { unit: job.dispenser }));
      return null;
    });
    draw('report', JSON.stringify([job.id, job.state === 'done' || job.state === 'rolled_back']), () => {
      if (job.state !== 'done' && job.state !== 'rolled_back') return null;
      const box = h('div', {}, h('p', { class: 'muted small' }, t('commission.loadingReport')));
      api('GET', `/commissioning-jobs/${encodeURIComponent(job.id)}/report`)
        .then((rep) => { if (!gone && shown && String(shown.id) === String(job.id)) replace(box, reportView(rep, plots)); })
        .catch((e) => replace(box, h('p', { class: 'muted small' }, t('commission.noReport', { problem: `${e.title}${e.detail ? ` — ${e.detail}` : ''}` }))));
      return box;
    });

    if (open) {
      poll = setTimeout(async () => {
        try {
          const j = await api('GET', `/commissioning-jobs/${encodeURIComponent(job.id)}`);
          if (gone || String(j.id) !== String(selected)) return;
          const moved = j.state !== job.state || j.step !== job.step;
          showJob(j);
          if (moved) refreshList();
        } catch {
          if (!gone) poll = setTimeout(() => showJob(shown), POLL_MS);
        }
      }, POLL_MS);
    }
  };

  const offDisp = on('dispenser', drawNeeds);
  drawNeeds();
  const el = h('section', { class: 'page page-commissioning', testid: 'page-commissioning' },
    h('div', { class: 'page-head' }, h('h1', {}, t('nav.commissioning')),
      h('span', { class: 'muted small' }, t('commission.subtitle'))),
    h('div', { class: 'grid-2 commission-grid' },
      h('section', { class: 'card' }, detail),
      h('div', {},
        h('section', { class: 'card' }, h('h2', {}, t('commission.needs')), needsBody),
        startPanel(),
        h('section', { class: 'card' }, h('h2', {}, t('commission.jobs')),
          h('div', { class: 'table-wrap' }, h('table', { class: 'table compact stack' },
            h('thead', {}, h('tr', {}, h('th', {}, t('commission.job')), h('th', {}, t('live.unit')), h('th', {}, t('alarms.state')), h('th', {}, t('commission.step')), h('th', {}, t('commission.startedCol')))),
            listBody))))));

  const ro = new ResizeObserver(() => { for (const p of plots) if (p && p.resize) p.resize(); });
  ro.observe(detail);
  refreshList().then((jobs) => {
    if (!selected) {
      const open = jobs.find((j) => OPEN.has(j.state)) || jobs[0];
      selected = open ? String(open.id) : '';
      if (selected) refreshList();
    }
    if (!selected) return showJob(null);
    return api('GET', `/commissioning-jobs/${encodeURIComponent(selected)}`).then(showJob).catch((e) => {
      resetSections();
      replace(detail, h('div', { class: 'form' }));
      showProblem(detail.firstChild, e);
    });
  });
  return {
    el,
    destroy: () => {
      gone = true;
      clearTimeout(poll);
      offDisp();
      ro.disconnect();
      for (const p of plots) if (p && p.plot) p.plot.destroy();
    },
  };
}

function stepLabel(id) {
  return tCode('step', id === 'prepare' ? 'prepare' : id);
}

// The five steps; the job's own is current, those before it done. A failed job marks its step.
function stepper(job) {
  const at = STEPS.findIndex((s) => s.id === job.step);
  const ended = !OPEN.has(job.state);
  return h('ol', { class: 'stepper', testid: 'commission-stepper' }, STEPS.map((s, i) => {
    let status = 'todo';
    if (job.state === 'done' || job.state === 'rolled_back' || i < at) status = 'done';
    else if (i === at) status = ended ? 'stopped' : 'current';
    return h('li', { class: ['stepper-item', `is-${status}`], testid: `commission-step-${s.id}`, 'data-status': status, 'aria-current': status === 'current' ? 'step' : null },
      h('span', { class: 'stepper-dot', 'aria-hidden': 'true' }, status === 'done' ? '✓' : String(i + 1)), h('span', { class: 'stepper-label', title: stepLabel(s.id) }, stepLabel(s.id)));
  }));
}
