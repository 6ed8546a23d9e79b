// Actions, by role (what a role may not do is not shown): manual dose, pause/resume, stop-all,
// meal times, webhooks, the make-up rule and the audit log (admin), zone weight overrides, observations.
import { api, items } from '../api.js';
import { doseButton, openStopAllDialog, pauseButton } from '../dialogs.js';
import { busy, field, h, pct, replace, select, toast } from '../dom.js';
import { fmtNumber, t, tCode } from '../i18n/index.js';
import { farmAdminPanels } from './farmadmin.js';
import { webhooksPanel } from './webhooks.js';
import { can, farmLocalToUtcMs, fmtTime, on, pondChanged, pondName, pondZones, ponds, state, zoneChanged, zoneName } from '../store.js';

// the labels are the catalogue's `obs.<value>`
const OBS_KINDS = [
  { value: 'tray_leftover_pct', min: 0, max: 100, step: 1 },
  { value: 'do_mg_l', min: 0, max: 20, step: 0.1 },
  { value: 'temperature_c', min: 0, max: 45, step: 0.1 },
  { value: 'shrimp_count', min: 0, step: 1 },
  { value: 'activity_index', min: 0, step: 0.1 },
];
const obsLabel = (kind) => tCode('obs', kind);

function dosePanel() {
  if (!can('ingest')) return null;
  return h('section', { class: 'card', testid: 'panel-dose' },
    h('h2', {}, t('dose.title')),
    h('p', { class: 'muted' }, t('actions.doseExplain')),
    h('div', { class: 'actions-inline' }, doseButton(null, { label: t('dose.openManual'), testid: 'dose-open', className: 'btn btn-primary' })));
}

function pondsPanel() {
  if (!can('operate')) return null;
  return h('section', { class: 'card', testid: 'panel-ponds' },
    h('h2', {}, t('actions.ponds')),
    h('ul', { class: 'pond-list' }, ponds().map((p) => h('li', { class: 'pond-line', testid: `pond-line-${p.id}` },
      h('strong', {}, p.name || p.id),
      p.paused ? h('span', { class: 'chip chip-warn', testid: `paused-until-${p.id}` }, p.paused_until ? t('common.pausedUntil', { time: fmtTime(p.paused_until) }) : t('common.paused')) : h('span', { class: 'chip chip-ok' }, t('actions.onPlan')),
      h('span', { class: 'spacer' }), pauseButton(p)))),
    h('div', { class: 'danger-zone' },
      h('div', {}, h('strong', {}, t('stopAll.button')), h('p', { class: 'muted small' }, t('actions.stopAllExplain'))),
      h('button', { type: 'button', class: 'btn btn-danger', testid: 'stop-all-page', 'data-needs-gateway': 'stop-all', onclick: openStopAllDialog }, t('actions.stopAllOpen'))));
}

function mealForm(p) {
  const rows = h('div', { class: 'meal-rows', 'data-pointer': '/meals' });
  const addRow = (m, i) => {
    const row = h('div', { class: 'meal-row', 'data-pointer': `/meals/${i}`, 'data-meal-id': m.id || '' },
      field(t('actions.mealTime'), h('input', { type: 'time', name: 'time', value: m.time || '', required: true, testid: `meal-time-${p.id}-${i}`, 'data-pointer': `/meals/${i}/time` })),
      field(t('actions.mealShare'), h('input', { type: 'number', name: 'share', min: '0', max: '100', step: 'any', inputmode: 'decimal', value: m.share != null ? String(Math.round(m.share * 1000) / 10) : '', testid: `meal-share-${p.id}-${i}`, 'data-pointer': `/meals/${i}/share` })),
      h('button', { type: 'button', class: 'icon-btn', 'aria-label': t('actions.removeMeal'), title: t('actions.removeMeal'), onclick: () => { row.remove(); renumber(); } }, '×'));
    rows.append(row);
  };
  const renumber = () => [...rows.children].forEach((r, i) => {
    r.dataset.pointer = `/meals/${i}`;
    r.querySelector('[name=time]').dataset.pointer = `/meals/${i}/time`;
    r.querySelector('[name=share]').dataset.pointer = `/meals/${i}/share`;
  });
  (p.meals || []).forEach(addRow);
  const save = h('button', { type: 'submit', class: 'btn btn-primary', testid: `meals-save-${p.id}` }, t('actions.saveMeals'));
  const form = h('form', {
    class: 'form meal-form', testid: `meals-form-${p.id}`, novalidate: true,
    onsubmit: (e) => {
      e.preventDefault();
      const meals = [...rows.children].map((r) => {
        const share = r.querySelector('[name=share]').value;
        const m = { time: r.querySelector('[name=time]').value, share: share === '' ? null : Math.round(Number(share) * 10) / 1000 };
        if (r.dataset.mealId) m.id = r.dataset.mealId;
        return m;
      });
      busy(save, async () => {
        const r = await api('PATCH', `/ponds/${encodeURIComponent(p.id)}`, { body: { meals } });
        pondChanged(r);
        toast(t('actions.mealsSaved', { pond: pondName(p.id) }), 'ok');
      }, form);
    },
  },
  h('h3', {}, pondName(p.id)),
  rows,
  h('div', { class: 'actions' },
    h('button', { type: 'button', class: 'btn', onclick: () => { addRow({ time: '', share: null }, rows.children.length); } }, t('actions.addMeal')),
    save));
  return form;
}
function mealsPanel() {
  if (!can('admin')) return null;
  return h('section', { class: 'card', testid: 'panel-meals' },
    h('h2', {}, t('actions.mealTimes')),
    h('p', { class: 'muted small' }, t('actions.mealTimesExplain')),
    h('div', { class: 'grid-2' }, ponds().map(mealForm)));
}

function zoneForm(z) {
  // a relative weight (the pond's weights are shared out), so the example is one, not a percentage
  const weight = h('input', { type: 'number', name: 'weight', min: '0', step: 'any', inputmode: 'decimal', testid: `zone-weight-${z.id}`, placeholder: t('actions.weightPlaceholder', { value: fmtNumber(z.weight || 0, 2) }), value: z.override ? String(z.override.weight) : '' });
  const until = h('input', { type: 'datetime-local', name: 'until', testid: `zone-until-${z.id}` });
  // the field is read on the farm's clock, not the browser's; its meaning in words beside it
  const untilWords = h('span', { class: 'field-hint', testid: `zone-until-words-${z.id}` }, t('actions.untilNone'));
  until.addEventListener('input', () => {
    const ms = farmLocalToUtcMs(until.value);
    untilWords.textContent = Number.isFinite(ms) ? t('common.farmTimeAt', { time: fmtTime(new Date(ms).toISOString(), { date: 'always' }) }) : t('actions.untilNone');
  });
  const set = h('button', { type: 'submit', class: 'btn btn-primary', testid: `zone-set-${z.id}` }, t('actions.set'));
  const clr = z.weight_source === 'override' ? h('button', { type: 'button', class: 'btn', testid: `zone-clear-${z.id}` }, t('actions.clear')) : null;
  const form = h('form', {
    class: 'zone-form', testid: `zone-form-${z.id}`, novalidate: true,
    onsubmit: (e) => {
      e.preventDefault();
      const body = { weight: weight.value === '' ? null : Number(weight.value) };
      // the farm's wall clock (finding 8: it was read in the browser's zone)
      if (until.value) body.until = new Date(farmLocalToUtcMs(until.value)).toISOString();
      busy(set, async () => {
        zoneChanged(await api('PUT', `/zones/${encodeURIComponent(z.id)}/override`, { body }));
        toast(t('actions.weightSet', { zone: zoneName(z.id) }), 'ok');
      }, form);
    },
  },
  h('div', { class: 'zone-name' }, h('strong', {}, z.name || z.id),
    h('span', { class: 'muted small' }, ` ${pct((z.weight || 0) * 100)} · ${tCode('weightSource', z.weight_source || 'estimate')}${z.override && z.override.until ? ` ${t('actions.until', { time: fmtTime(z.override.until, { date: 'always' }) })}` : ''}`)),
  field(t('actions.weight'), weight), field(t('actions.untilField'), until, untilWords),
  h('div', { class: 'zone-buttons' }, set, clr));
  if (clr) clr.addEventListener('click', () => busy(clr, async () => {
    zoneChanged(await api('DELETE', `/zones/${encodeURIComponent(z.id)}/override`));
    toast(t('actions.weightCleared', { zone: zoneName(z.id) }), 'ok');
  }, form));
  return form;
}
function zonesPanel() {
  if (!can('operate')) return null;
  return h('section', { class: 'card', testid: 'panel-zones' },
    h('h2', {}, t('actions.zoneWeights')),
    h('p', { class: 'muted small' }, t('actions.zoneWeightsExplain')),
    ponds().map((p) => h('div', { class: 'zone-group' }, h('h3', {}, pondName(p.id)), pondZones(p.id).map(zoneForm))));
}

function observationPanel() {
  if (!can('ingest')) return null;
  const pondSel = select({ name: 'pond', testid: 'obs-pond' }, ponds().map((p) => ({ value: p.id, label: p.name || p.id })));
  const zoneSel = select({ name: 'zone', testid: 'obs-zone' }, []);
  const fillZones = () => replace(zoneSel, h('option', { value: '' }, t('actions.wholePond')), pondZones(pondSel.value).map((z) => h('option', { value: z.id }, z.name || z.id)));
  fillZones();
  pondSel.addEventListener('change', fillZones);
  const kind = select({ name: 'kind', testid: 'obs-kind' }, OBS_KINDS.map((k) => ({ value: k.value, label: obsLabel(k.value) })));
  const value = h('input', { type: 'number', name: 'value', step: 'any', inputmode: 'decimal', required: true, testid: 'obs-value' });
  const setRange = () => {
    const k = OBS_KINDS.find((x) => x.value === kind.value);
    value.min = k.min ?? '';
    value.max = k.max ?? '';
  };
  kind.addEventListener('change', setRange);
  setRange();
  const submit = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'obs-submit' }, t('actions.postObservation'));
  const recent = h('ul', { class: 'recent', testid: 'obs-recent' });
  const loadRecent = () => api('GET', '/observations', { query: { limit: 8 } }).then((r) => replace(recent, items(r).map((o) =>
    h('li', {}, h('strong', {}, `${obsLabel(o.kind)}: ${fmtNumber(o.value, 2)}`),
      h('span', { class: 'muted small' }, ` · ${pondName(o.pond)}${o.zone ? ` / ${zoneName(o.zone)}` : ''} · ${fmtTime(o.at)} · ${o.by || o.source || ''}`))))).catch(() => {});
  loadRecent();
  const form = h('form', {
    class: 'form obs-form', testid: 'obs-form', novalidate: true,
    onsubmit: (e) => {
      e.preventDefault();
      const body = { pond: pondSel.value, kind: kind.value, value: value.value === '' ? null : Number(value.value) };
      if (zoneSel.value) body.zone = zoneSel.value;
      busy(submit, async () => {
        await api('POST', '/observations', { body });
        toast(t('actions.observationDone'), 'ok');
        value.value = '';
        loadRecent();
      }, form);
    },
  }, h('div', { class: 'form-grid' }, field(t('common.pond'), pondSel), field(t('common.zone'), zoneSel), field(t('actions.obsWhat'), kind), field(t('actions.obsValue'), value)),
  h('div', { class: 'actions' }, submit));
  return h('section', { class: 'card', testid: 'panel-observation' }, h('h2', {}, t('actions.observation')), form, h('h3', {}, t('actions.recent')), recent);
}

export function render() {
  const el = h('section', { class: 'page page-actions', testid: 'page-actions' });
  const draw = () => replace(el,
    h('div', { class: 'page-head' }, h('h1', {}, t('nav.actions')), h('span', { class: 'muted small' }, t('actions.as', { role: t(`role.${state.me.role}`) }))),
    h('div', { class: 'grid-2' }, dosePanel(), pondsPanel()),
    observationPanel(),
    zonesPanel(),
    mealsPanel(),
    webhooksPanel(),
    ...farmAdminPanels());
  draw();
  // Pond and zone changes redraw the panels, unless a field has focus (someone is typing).
  // The timer is cleared when the page goes (a redraw after signing out has no role to show).
  let pending = null;
  const soon = () => {
    if (pending) return;
    pending = setTimeout(() => {
      pending = null;
      if (!state.me) return;
      if (el.contains(document.activeElement) && document.activeElement.matches('input,select,textarea')) soon();
      else if (!document.querySelector('dialog[open]')) draw();
      else soon();
    }, 300);
  };
  const offs = [on('pond', soon), on('zone', soon)];
  return { el, destroy: () => { offs.forEach((f) => f()); clearTimeout(pending); pending = null; } };
}
