// Dialogs of the operational writes shared by several pages: manual dose, stop-all, refill, pause.
import { api } from './api.js';
import { busy, clearProblems, field, grams, h, modal, replace, select, showProblem, toast, uuid } from './dom.js';
import { can, dispenserChanged, dispensers, fmtTime, KIND_LABEL, pondChanged, pondName, state, unitKind, zoneName } from './store.js';

export const CONTROLLERS = [
  { value: '', label: 'Unit default' },
  { value: 'p', label: 'P (fixed gain)' },
  { value: 'fuzzy', label: 'Fuzzy-P' },
  { value: 'str', label: 'Self-tuning (STR)' },
];

// A "Dose…" button for a dispenser (or a chooser when none), only for roles that may dose.
export function doseButton(dispenserId, { label = 'Dose…', testid, onDone, className = 'btn' } = {}) {
  if (!can('ingest')) return null;
  return h('button', {
    type: 'button', class: className, testid: testid || (dispenserId ? `dose-open-${dispenserId}` : 'dose-open'),
    onclick: () => openDoseDialog(dispenserId, onDone),
  }, label);
}

// The manual-dose dialog: POST /doses {dispenser, target_g, controller?, request_id}. The
// request_id is made once per dialog, so a double click or a retry after a lost answer doses once.
export function openDoseDialog(dispenserId, onDone) {
  const requestId = uuid();
  const list = dispensers();
  const first = dispenserId || (list.find((d) => unitKind(d) === 'idle') || list[0] || {}).id;
  const dispSel = select({ name: 'dispenser', testid: 'dose-dispenser', required: true },
    list.map((d) => ({ value: d.id, label: `${d.id} · ${pondName(d.pond)} / ${zoneName(d.zone)}` })), first);
  const target = h('input', {
    name: 'target_g', type: 'number', inputmode: 'decimal', min: '0.1', step: 'any', required: true,
    testid: 'dose-target', placeholder: 'grams', autocomplete: 'off',
  });
  const ctrl = select({ name: 'controller', testid: 'dose-controller' }, CONTROLLERS, '');
  const summary = h('p', { class: 'dose-summary', testid: 'dose-summary' });
  const submit = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'dose-submit' }, 'Dose');
  // Only current, true warnings: the unit's state as the gateway knows it, the hopper only when its
  // content is known (null = no refill recorded), and nothing for a unit stopped by a stop-all (it is
  // ready: this dose clears the stop).
  const update = () => {
    const d = state.dispensers.get(dispSel.value);
    const g = Number(target.value);
    const kind = d ? unitKind(d) : 'offline';
    const raw = d && d.state ? d.state.hopper_g : null;
    const hopper = raw === null || raw === undefined || raw === '' ? NaN : Number(raw);
    const note = {
      stopped: h('span', { class: 'muted', testid: 'dose-note' }, ' It was stopped by an operator\'s stop-all; this dose clears the stop.'),
      feeding: h('span', { class: 'warn kind-feeding', testid: 'dose-warning' }, ' The unit is feeding a dose now.'),
      faulted: h('span', { class: 'warn kind-faulted', testid: 'dose-warning' }, ' The unit is faulted.'),
      offline: h('span', { class: 'warn kind-offline', testid: 'dose-warning' }, ' The unit is offline.'),
      empty: h('span', { class: 'warn kind-empty', testid: 'dose-warning' }, ` The unit is ${KIND_LABEL.empty.toLowerCase()}.`),
    }[kind];
    replace(summary,
      g > 0 ? `Dose ${grams(g)} from ${dispSel.value} into ${d ? zoneName(d.zone) : '?'} (${d ? pondName(d.pond) : '?'}).` : 'Enter the mass to dose.',
      note || null,
      Number.isFinite(hopper) && g > hopper ? h('span', { class: 'warn', testid: 'dose-hopper-warning' }, ` Its hopper holds only ${grams(hopper)}.`) : null,
    );
    submit.textContent = g > 0 ? `Dose ${grams(g)}` : 'Dose';
  };
  // a problem the gateway found with the values before is not about the values now
  const edited = () => {
    if (form) clearProblems(form);
    update();
  };
  dispSel.addEventListener('change', edited);
  target.addEventListener('input', edited);
  ctrl.addEventListener('change', edited);
  update();
  let form;
  const { close } = modal({
    title: 'Manual dose',
    testid: 'dose-dialog',
    content: (close) => {
      form = h('form', {
        class: 'modal-body form', novalidate: true,
        onsubmit: (e) => {
          e.preventDefault();
          const body = { dispenser: dispSel.value, target_g: target.value === '' ? null : Number(target.value), request_id: requestId };
          if (ctrl.value) body.controller = ctrl.value;
          busy(submit, async () => {
            const r = await api('POST', '/doses', { body });
            const dose = r.dose || r;
            toast(h('span', {}, `Dose #${dose.id} ${r.created === false ? 'already requested' : 'started'} on ${dose.dispenser}. `,
              h('a', { href: `#/live?d=${encodeURIComponent(dose.dispenser)}` }, 'Watch it')), 'ok');
            close();
            if (onDone) onDone(dose);
          }, form);
        },
      },
      field('Dispenser', dispSel),
      field('Target mass (g)', target),
      field('Controller', ctrl),
      summary,
      h('div', { class: 'actions' },
        h('button', { type: 'button', class: 'btn', testid: 'dose-cancel', onclick: close }, 'Cancel'),
        submit));
      return form;
    },
  });
  setTimeout(() => target.focus(), 0);
  return { close, form };
}

// Stop-all: stops every dispenser now and pauses every pond (POST /stop-all {reason}).
export function openStopAllDialog() {
  if (state.gatewayLost) {
    toast('Stop all is unavailable: it reaches the units through the gateway, which does not answer.', 'error', 8000);
    return;
  }
  const reason = h('input', { name: 'reason', type: 'text', testid: 'stop-all-reason', placeholder: 'why (kept in the audit)', autocomplete: 'off', maxlength: '500', required: true });
  const ok = h('button', { type: 'submit', class: 'btn btn-danger', testid: 'stop-all-confirm' }, 'Stop every dispenser');
  modal({
    title: 'Stop all dispensers?',
    testid: 'stop-all-dialog',
    content: (close) => {
      const form = h('form', {
        class: 'modal-body form', novalidate: true,
        onsubmit: (e) => {
          e.preventDefault();
          if (!reason.value.trim()) {
            showProblem(form, { title: 'Reason required', detail: 'say why everything is stopped (it goes into the audit)', errors: [{ pointer: '/reason', detail: 'required' }] });
            return;
          }
          busy(ok, async () => {
            await api('POST', '/stop-all', { body: { reason: reason.value.trim() } });
            toast('Every dispenser stopped and every pond paused.', 'warn', 8000);
            close();
          }, form);
        },
      },
      h('p', {}, 'Every running dose is stopped now and every pond is paused: no meal starts until a pond is resumed.'),
      field('Reason', reason),
      h('div', { class: 'actions' },
        h('button', { type: 'button', class: 'btn', testid: 'stop-all-cancel', onclick: close }, 'Cancel'), ok));
      return form;
    },
  });
  setTimeout(() => reason.focus(), 0);
}

// Refill: POST /dispensers/{id}/refill {mass_g?} (empty = filled up).
export function refillButton(d, { testid } = {}) {
  if (!can('operate')) return null;
  return h('button', { type: 'button', class: 'btn', testid: testid || `refill-open-${d.id}`, onclick: () => openRefillDialog(d.id) }, 'Refill…');
}
export function openRefillDialog(id) {
  const d = state.dispensers.get(id) || { id };
  const mass = h('input', { name: 'mass_g', type: 'number', min: '1', step: 'any', inputmode: 'decimal', testid: 'refill-mass', placeholder: 'blank = filled to the top' });
  const ok = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'refill-submit' }, 'Record refill');
  modal({
    title: `Refill ${id}`,
    testid: 'refill-dialog',
    content: (close) => {
      const form = h('form', {
        class: 'modal-body form', novalidate: true,
        onsubmit: (e) => {
          e.preventDefault();
          busy(ok, async () => {
            const body = mass.value === '' ? {} : { mass_g: Number(mass.value) };
            const r = await api('POST', `/dispensers/${encodeURIComponent(id)}/refill`, { body });
            dispenserChanged(r);
            toast(`Refill of ${id} recorded.`, 'ok');
            close();
          }, form);
        },
      },
      h('p', {}, `Hopper now ${grams(d.state && d.state.hopper_g)} of ${grams(d.hopper_capacity_g)}.`),
      field('Feed added (g)', mass),
      h('div', { class: 'actions' }, h('button', { type: 'button', class: 'btn', onclick: close }, 'Cancel'), ok));
      return form;
    },
  });
}

// Pause / resume one pond (POST /ponds/{id}/pause|resume {reason, until?}). A pause is confirmed in a dialog
// with its reason (it goes into the audit and onto the pond); a resume is one click.
export function pauseButton(pond) {
  if (!can('operate')) return null;
  const pausing = !pond.paused;
  const b = h('button', {
    type: 'button', class: ['btn', pausing ? 'btn-warn' : 'btn-primary'], testid: `${pausing ? 'pause' : 'resume'}-${pond.id}`,
    onclick: () => (pausing ? openPauseDialog(pond) : busy(b, async () => {
      const r = await api('POST', `/ponds/${encodeURIComponent(pond.id)}/resume`, { body: { reason: 'resumed from the dashboard' } });
      pondChanged(r);
      toast(`${(r && r.name) || pond.id} resumed.`, 'ok');
    })),
  }, pausing ? 'Pause pond…' : 'Resume pond');
  return b;
}

export function openPauseDialog(pond) {
  const reason = h('input', { name: 'reason', type: 'text', testid: 'pause-reason', placeholder: 'why (kept in the audit)', autocomplete: 'off', maxlength: '500', required: true });
  // Finding 9: a pause may end by itself. The field's wall-clock value is sent as it is: the gateway
  // reads it in the farm's time zone, not the browser's.
  const until = h('input', { name: 'until', type: 'datetime-local', testid: 'pause-until', 'data-pointer': '/until' });
  const ok = h('button', { type: 'submit', class: 'btn btn-warn', testid: 'pause-confirm' }, 'Pause pond');
  const name = pond.name || pond.id;
  modal({
    title: `Pause ${name}?`,
    testid: 'pause-dialog',
    content: (close) => {
      const form = h('form', {
        class: 'modal-body form', novalidate: true,
        onsubmit: (e) => {
          e.preventDefault();
          if (!reason.value.trim()) {
            showProblem(form, { title: 'Reason required', detail: 'say why the pond is paused (it goes into the audit)', errors: [{ pointer: '/reason', detail: 'required' }] });
            return;
          }
          const body = { reason: reason.value.trim() };
          if (until.value) body.until = until.value;
          busy(ok, async () => {
            const r = await api('POST', `/ponds/${encodeURIComponent(pond.id)}/pause`, { body });
            pondChanged(r);
            toast(r && r.paused_until ? `${name} paused until ${fmtTime(r.paused_until)}.` : `${name} paused: no meal starts until it is resumed.`, 'warn', 8000);
            close();
          }, form);
        },
      },
      h('p', {}, `No meal of ${name} starts while it is paused (a running dose finishes); the meals due meanwhile are skipped. It stays paused until resumed, or until the time given below (farm time), also across a gateway restart.`),
      field('Reason', reason),
      field('Until (optional, farm time)', until),
      h('div', { class: 'actions' },
        h('button', { type: 'button', class: 'btn', testid: 'pause-cancel', onclick: close }, 'Cancel'), ok));
      return form;
    },
  });
  setTimeout(() => reason.focus(), 0);
}
