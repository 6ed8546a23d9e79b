// Dialogs of the operational writes shared by several pages: manual dose, stop-all, refill, pause.
import { api } from './api.js';
import { busy, field, grams, h, modal, replace, select, showProblem, toast, uuid } from './dom.js';
import { can, dispenserChanged, dispensers, pondChanged, pondName, state, unitKind, zoneName } from './store.js';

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
  const update = () => {
    const d = state.dispensers.get(dispSel.value);
    const g = Number(target.value);
    const kind = d ? unitKind(d) : 'offline';
    const hopper = d && d.state ? d.state.hopper_g : undefined;
    replace(summary,
      g > 0 ? `Dose ${grams(g)} from ${dispSel.value} into ${d ? zoneName(d.zone) : '?'} (${d ? pondName(d.pond) : '?'}).` : 'Enter the mass to dose.',
      kind !== 'idle' ? h('span', { class: `warn kind-${kind}` }, ` The unit is ${kind}.`) : null,
      hopper !== undefined && g > hopper ? h('span', { class: 'warn' }, ` Its hopper holds only ${grams(hopper)}.`) : null,
    );
    submit.textContent = g > 0 ? `Dose ${grams(g)}` : 'Dose';
  };
  dispSel.addEventListener('change', update);
  target.addEventListener('input', update);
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

// Pause / resume one pond (POST /ponds/{id}/pause|resume {reason}).
export function pauseButton(pond) {
  if (!can('operate')) return null;
  const pausing = !pond.paused;
  const b = h('button', {
    type: 'button', class: ['btn', pausing ? 'btn-warn' : 'btn-primary'], testid: `${pausing ? 'pause' : 'resume'}-${pond.id}`,
    onclick: () => busy(b, async () => {
      const r = await api('POST', `/ponds/${encodeURIComponent(pond.id)}/${pausing ? 'pause' : 'resume'}`, { body: { reason: pausing ? 'paused from the dashboard' : '' } });
      pondChanged(r);
      toast(`${(r && r.name) || pond.id} ${pausing ? 'paused' : 'resumed'}.`, 'ok');
    }),
  }, pausing ? 'Pause pond' : 'Resume pond');
  return b;
}
