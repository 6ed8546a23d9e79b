// Calibration: start a job for a unit with known masses, step through it (next / fit / apply /
// cancel), and show the fit's quality (rms_g, p95_g).
import { api, items } from '../api.js';
import { busy, confirmDialog, field, grams, h, replace, select, showProblem } from '../dom.js';
import { can, dispensers, fmtTime, pondName, state, zoneName } from '../store.js';

const OPEN = new Set(['created', 'recording', 'fitted']);

function parseMasses(text) {
  return text.split(/[\s,;]+/).filter(Boolean).map((x) => Number(x));
}

export function render({ params, navigate }) {
  const listBody = h('tbody', { testid: 'calib-rows' });
  const detail = h('div', { class: 'calib-detail', testid: 'calib-detail' });
  let selected = params.job || '';
  let poll = null;
  // The last refused action of the shown job: the poll below redraws the job, and an answer such
  // as 501 (the unit cannot record) must stay on screen until the job changes or another action.
  let refused = null; // {id, state, err}

  const startPanel = () => {
    if (!can('operate')) return null;
    const disp = select({ name: 'dispenser', testid: 'calib-dispenser' }, dispensers().map((d) => ({ value: d.id, label: `${d.id} · ${pondName(d.pond)} / ${zoneName(d.zone)}` })), params.d);
    const masses = h('input', { name: 'masses_g', type: 'text', testid: 'calib-masses', value: '50, 100, 200, 500', inputmode: 'decimal', autocomplete: 'off' });
    const start = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'calib-start' }, 'Start calibration');
    const form = h('form', {
      class: 'form', testid: 'calib-form', novalidate: true,
      onsubmit: (e) => {
        e.preventDefault();
        busy(start, async () => {
          const job = await api('POST', '/calibration-jobs', { body: { dispenser: disp.value, masses_g: parseMasses(masses.value) } });
          selected = String(job.id);
          navigate('calibration', { job: selected });
        }, form);
      },
    }, h('div', { class: 'form-grid' },
      field('Dispenser', disp),
      field('Known masses (g)', masses, 'The reference weights you will put on the tray, in order, separated by commas.')),
    h('div', { class: 'actions' }, start));
    // Errors on /masses_g/2 go next to the masses field.
    masses.dataset.pointer = '/masses_g';
    return h('section', { class: 'card', testid: 'panel-calib-start' }, h('h2', {}, 'New calibration'), form);
  };

  const showJob = (job) => {
    clearTimeout(poll);
    if (!job) {
      replace(detail, h('p', { class: 'muted' }, 'Choose a job from the list.'));
      return;
    }
    const steps = job.steps || [];
    const current = steps.findIndex((s) => s.state !== 'done');
    const allDone = steps.length > 0 && current === -1;
    const d = state.dispensers.get(job.dispenser);
    const actions = h('div', { class: 'actions' });
    const form = h('div', { class: 'form' });
    const act = (action, label, cls = 'btn', confirmText) => {
      const b = h('button', { type: 'button', class: cls, testid: `calib-${action}` }, label);
      b.addEventListener('click', async () => {
        if (confirmText && !(await confirmDialog({ title: label, message: confirmText, confirmLabel: label, danger: action === 'cancel', testid: `calib-confirm-${action}` }))) return;
        refused = null;
        busy(b, async () => {
          try {
            const r = await api('POST', `/calibration-jobs/${encodeURIComponent(job.id)}/actions`, { body: { action } });
            showJob(r);
            refreshList();
          } catch (err) {
            refused = { id: String(job.id), state: job.state, err };
            throw err;
          }
        }, form);
      });
      return b;
    };
    // A step the unit is recording now has to finish before the next one.
    const inProgress = current >= 0 && ['recording', 'running', 'active'].includes(steps[current].state);
    if (can('operate') && OPEN.has(job.state)) {
      if (inProgress) actions.append(h('span', { class: 'muted', testid: 'calib-recording' }, `Recording ${grams(steps[current].mass_g)}…`));
      else if (!allDone && (job.state === 'created' || job.state === 'recording')) actions.append(act('next', current >= 0 ? `Record ${grams(steps[current].mass_g)}` : 'Next', 'btn btn-primary'));
      if (allDone && job.state === 'recording') actions.append(act('fit', 'Fit', 'btn btn-primary'));
      if (job.state === 'fitted') actions.append(act('apply', 'Apply to the unit', 'btn btn-primary', `Write the new calibration to ${job.dispenser}? Its mass readings change from the next dose.`));
      actions.append(act('cancel', 'Cancel job', 'btn', 'Cancel this calibration? The unit keeps its current calibration.'));
    }
    const fit = job.fit;
    replace(detail,
      h('div', { class: 'card-head' }, h('h2', {}, `Job #${job.id} · ${job.dispenser}`),
        h('span', { class: ['chip', `calib-${job.state}`], testid: 'calib-state', 'data-state': job.state }, job.state)),
      h('p', { class: 'muted small' }, `${d ? `${pondName(d.pond)} / ${zoneName(d.zone)} · ` : ''}started ${fmtTime(job.created_at, { date: 'always' })}${job.by ? ` by ${job.by}` : ''}`),
      OPEN.has(job.state) && current >= 0 && can('operate')
        ? h('p', { class: 'instruction', testid: 'calib-instruction' }, `Step ${current + 1} of ${steps.length}: put ${grams(steps[current].mass_g)} on the empty tray, wait until the platform is steady, then press Record.`)
        : null,
      OPEN.has(job.state) && allDone && job.state === 'recording' ? h('p', { class: 'instruction' }, 'Every mass is recorded: fit the model.') : null,
      h('ol', { class: 'steps', testid: 'calib-steps' }, steps.map((s, i) => h('li', { class: ['step', `step-${s.state}`, i === current && OPEN.has(job.state) ? 'current' : ''], 'data-state': s.state },
        h('span', {}, grams(s.mass_g)), h('span', { class: 'muted small' }, ` ${s.state}`)))),
      fit ? h('div', { class: 'fit', testid: 'calib-fit' },
        h('div', { class: 'stat' }, h('span', { class: 'stat-label' }, 'RMS error'), h('span', { class: 'stat-big', testid: 'calib-rms' }, grams(fit.rms_g))),
        h('div', { class: 'stat' }, h('span', { class: 'stat-label' }, '95th percentile'), h('span', { class: 'stat-big', testid: 'calib-p95' }, grams(fit.p95_g))),
        h('p', { class: 'muted small' }, fitVerdict(fit))) : null,
      job.note ? h('p', { class: 'muted small', testid: 'calib-note' }, job.note) : null,
      form, actions);
    if (refused && refused.id === String(job.id) && refused.state === job.state) showProblem(form, refused.err);
    else refused = null;
    // A recording step may finish on the unit's time: look again while the job is open.
    if (OPEN.has(job.state) && job.state !== 'fitted') {
      poll = setTimeout(() => api('GET', `/calibration-jobs/${encodeURIComponent(job.id)}`).then((j) => {
        if (String(j.id) === String(selected) && detail.isConnected && !detail.contains(document.activeElement)) showJob(j);
      }).catch(() => {}), inProgress ? 1000 : 3000);
    }
  };

  const refreshList = async () => {
    try {
      const r = await api('GET', '/calibration-jobs', { query: { limit: 50 } });
      const jobs = items(r);
      replace(listBody, jobs.length ? jobs.map((j) => h('tr', { testid: 'calib-row', 'data-job-id': j.id, class: String(j.id) === String(selected) ? 'selected' : '' },
        h('td', {}, h('a', { href: `#/calibration?job=${j.id}` }, `#${j.id}`)),
        h('td', {}, j.dispenser),
        h('td', {}, h('span', { class: ['chip', `calib-${j.state}`] }, j.state)),
        h('td', { class: 'num' }, j.fit ? grams(j.fit.rms_g) : '—'),
        h('td', { class: 'num' }, j.fit ? grams(j.fit.p95_g) : '—'),
        h('td', {}, fmtTime(j.created_at, { date: 'always' })))) : h('tr', {}, h('td', { colspan: '6', class: 'muted' }, 'No calibration jobs yet.')));
      return jobs;
    } catch (e) {
      showProblem(detail, e);
      return [];
    }
  };

  const el = h('section', { class: 'page page-calibration', testid: 'page-calibration' },
    h('div', { class: 'page-head' }, h('h1', {}, 'Calibration')),
    h('div', { class: 'grid-2' },
      h('div', {}, startPanel(),
        h('section', { class: 'card' }, h('h2', {}, 'Jobs'),
          h('div', { class: 'table-wrap' }, h('table', { class: 'table compact' },
            h('thead', {}, h('tr', {}, h('th', {}, 'Job'), h('th', {}, 'Unit'), h('th', {}, 'State'), h('th', { class: 'num' }, 'RMS'), h('th', { class: 'num' }, 'P95'), h('th', {}, 'Started'))),
            listBody)))),
      h('section', { class: 'card' }, detail)));

  refreshList().then((jobs) => {
    if (!selected) {
      const open = jobs.find((j) => OPEN.has(j.state)) || jobs[0];
      selected = open ? String(open.id) : '';
    }
    if (!selected) return showJob(null);
    return api('GET', `/calibration-jobs/${encodeURIComponent(selected)}`).then(showJob).catch((e) => showProblem(detail, e));
  });
  return { el, destroy: () => clearTimeout(poll) };
}

function fitVerdict(fit) {
  if (fit.p95_g == null) return '';
  if (fit.p95_g <= 2) return 'Good: 95 % of the readings are within this error.';
  if (fit.p95_g <= 5) return 'Usable, but check the platform and masses before applying.';
  return 'Poor fit: cancel and record again in calmer water.';
}
