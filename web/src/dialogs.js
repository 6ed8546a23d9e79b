// Dialogs of the operational writes shared by several pages: manual dose, stop-all, refill, pause.
import { api } from './api.js';
import { t } from './i18n/index.js';
import { busy, clearProblems, field, grams, h, modal, replace, select, showProblem, toast, uuid } from './dom.js';
import { can, dispenserChanged, dispensers, fmtTime, pondChanged, pondName, state, unitKind, zoneName } from './store.js';

export const controllers = () => [
  { value: '', label: t('dose.ctrl.default') },
  { value: 'p', label: t('dose.ctrl.p') },
  { value: 'fuzzy', label: t('dose.ctrl.fuzzy') },
  { value: 'str', label: t('dose.ctrl.str') },
];

// A "Dose…" button for a dispenser (or a chooser when none), only for roles that may dose.
export function doseButton(dispenserId, { label = t('dose.open'), testid, onDone, className = 'btn' } = {}) {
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
    testid: 'dose-target', placeholder: t('dose.placeholder'), autocomplete: 'off',
  });
  const ctrl = select({ name: 'controller', testid: 'dose-controller' }, controllers(), '');
  const summary = h('p', { class: 'dose-summary', testid: 'dose-summary' });
  const submit = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'dose-submit' }, t('dose.submit'));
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
      stopped: h('span', { class: 'muted', testid: 'dose-note' }, ` ${t('dose.noteStopped')}`),
      feeding: h('span', { class: 'warn kind-feeding', testid: 'dose-warning' }, ` ${t('dose.warnFeeding')}`),
      faulted: h('span', { class: 'warn kind-faulted', testid: 'dose-warning' }, ` ${t('dose.warnFaulted')}`),
      offline: h('span', { class: 'warn kind-offline', testid: 'dose-warning' }, ` ${t('dose.warnOffline')}`),
      empty: h('span', { class: 'warn kind-empty', testid: 'dose-warning' }, ` ${t('dose.warnEmpty')}`),
    }[kind];
    replace(summary,
      g > 0 ? t('dose.summary', { mass: grams(g), unit: dispSel.value, zone: d ? zoneName(d.zone) : '?', pond: d ? pondName(d.pond) : '?' }) : t('dose.enterMass'),
      note || null,
      Number.isFinite(hopper) && g > hopper ? h('span', { class: 'warn', testid: 'dose-hopper-warning' }, ` ${t('dose.hopperOnly', { mass: grams(hopper) })}`) : null,
    );
    submit.textContent = g > 0 ? t('dose.submitMass', { mass: grams(g) }) : t('dose.submit');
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
    title: t('dose.title'),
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
            toast(h('span', {}, `${t(r.created === false ? 'dose.toastAgain' : 'dose.toastStarted', { id: dose.id, unit: dose.dispenser })} `,
              h('a', { href: `#/live?d=${encodeURIComponent(dose.dispenser)}` }, t('dose.watch'))), 'ok');
            close();
            if (onDone) onDone(dose);
          }, form);
        },
      },
      field(t('common.dispenser'), dispSel),
      field(t('dose.target'), target),
      field(t('dose.controller'), ctrl),
      summary,
      h('div', { class: 'actions' },
        h('button', { type: 'button', class: 'btn', testid: 'dose-cancel', onclick: close }, t('common.cancel')),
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
    toast(t('stale.stopAllGone'), 'error', 8000);
    return;
  }
  const reason = h('input', { name: 'reason', type: 'text', testid: 'stop-all-reason', placeholder: t('common.reasonPlaceholder'), autocomplete: 'off', maxlength: '500', required: true });
  const ok = h('button', { type: 'submit', class: 'btn btn-danger', testid: 'stop-all-confirm' }, t('stopAll.confirm'));
  modal({
    title: t('stopAll.title'),
    testid: 'stop-all-dialog',
    content: (close) => {
      const form = h('form', {
        class: 'modal-body form', novalidate: true,
        onsubmit: (e) => {
          e.preventDefault();
          if (!reason.value.trim()) {
            showProblem(form, { title: t('common.reasonRequired'), detail: t('stopAll.reasonDetail'), errors: [{ pointer: '/reason', detail: t('common.required') }] });
            return;
          }
          busy(ok, async () => {
            await api('POST', '/stop-all', { body: { reason: reason.value.trim() } });
            toast(t('stopAll.done'), 'warn', 8000);
            close();
          }, form);
        },
      },
      h('p', {}, t('stopAll.explain')),
      field(t('common.reason'), reason),
      h('div', { class: 'actions' },
        h('button', { type: 'button', class: 'btn', testid: 'stop-all-cancel', onclick: close }, t('common.cancel')), ok));
      return form;
    },
  });
  setTimeout(() => reason.focus(), 0);
}

// Refill: POST /dispensers/{id}/refill {mass_g?} (empty = filled up).
export function refillButton(d, { testid, label } = {}) {
  if (!can('operate')) return null;
  return h('button', { type: 'button', class: 'btn', testid: testid || `refill-open-${d.id}`, onclick: () => openRefillDialog(d.id) }, label || t('refill.open'));
}
export function openRefillDialog(id) {
  const d = state.dispensers.get(id) || { id };
  const mass = h('input', { name: 'mass_g', type: 'number', min: '1', step: 'any', inputmode: 'decimal', testid: 'refill-mass', placeholder: t('refill.placeholder') });
  const ok = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'refill-submit' }, t('refill.submit'));
  modal({
    title: t('refill.title', { unit: id }),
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
            toast(t('refill.done', { unit: id }), 'ok');
            close();
          }, form);
        },
      },
      h('p', {}, d.state && d.state.hopper_g != null ? t('refill.now', { mass: grams(d.state.hopper_g), capacity: grams(d.hopper_capacity_g) }) : t('refill.unknown', { capacity: grams(d.hopper_capacity_g) })),
      field(t('refill.added'), mass),
      h('div', { class: 'actions' }, h('button', { type: 'button', class: 'btn', onclick: close }, t('common.cancel')), ok));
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
      const r = await api('POST', `/ponds/${encodeURIComponent(pond.id)}/resume`, { body: { reason: 'resumed from the dashboard' } }); // i18n-ignore: the audit's words, not the screen's
      pondChanged(r);
      toast(t('pause.resumed', { pond: (r && r.name) || pond.id }), 'ok');
    })),
  }, pausing ? t('pause.open') : t('pause.resume'));
  return b;
}

export function openPauseDialog(pond) {
  const reason = h('input', { name: 'reason', type: 'text', testid: 'pause-reason', placeholder: t('common.reasonPlaceholder'), autocomplete: 'off', maxlength: '500', required: true });
  // Finding 9: a pause may end by itself. The field's wall-clock value is sent as it is: the gateway
  // reads it in the farm's time zone, not the browser's.
  const until = h('input', { name: 'until', type: 'datetime-local', testid: 'pause-until', 'data-pointer': '/until' });
  const ok = h('button', { type: 'submit', class: 'btn btn-warn', testid: 'pause-confirm' }, t('pause.confirm'));
  const name = pond.name || pond.id;
  modal({
    title: t('pause.title', { pond: name }),
    testid: 'pause-dialog',
    content: (close) => {
      const form = h('form', {
        class: 'modal-body form', novalidate: true,
        onsubmit: (e) => {
          e.preventDefault();
          if (!reason.value.trim()) {
            showProblem(form, { title: t('common.reasonRequired'), detail: t('pause.reasonDetail'), errors: [{ pointer: '/reason', detail: t('common.required') }] });
            return;
          }
          const body = { reason: reason.value.trim() };
          if (until.value) body.until = until.value;
          busy(ok, async () => {
            const r = await api('POST', `/ponds/${encodeURIComponent(pond.id)}/pause`, { body });
            pondChanged(r);
            toast(r && r.paused_until ? t('pause.doneUntil', { pond: name, time: fmtTime(r.paused_until) }) : t('pause.done', { pond: name }), 'warn', 8000);
            close();
          }, form);
        },
      },
      h('p', {}, t('pause.explain', { pond: name })),
      field(t('common.reason'), reason),
      field(t('pause.untilField'), until),
      h('div', { class: 'actions' },
        h('button', { type: 'button', class: 'btn', testid: 'pause-cancel', onclick: close }, t('common.cancel')), ok));
      return form;
    },
  });
  setTimeout(() => reason.focus(), 0);
}
