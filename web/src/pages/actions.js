// Actions, by role (what a role may not do is not shown): manual dose, pause/resume, stop-all,
// meal times (admin), zone weight overrides, observations.
import { api, items } from '../api.js';
import { doseButton, openStopAllDialog, pauseButton } from '../dialogs.js';
import { busy, field, h, pct, replace, select, toast } from '../dom.js';
import { webhooksPanel } from './webhooks.js';
import { can, fmtTime, on, pondChanged, pondName, pondZones, ponds, state, zoneChanged, zoneName } from '../store.js';

const OBS_KINDS = [
  { value: 'tray_leftover_pct', label: 'Tray leftovers (%)', min: 0, max: 100, step: 1 },
  { value: 'do_mg_l', label: 'Dissolved oxygen (mg/l)', min: 0, max: 20, step: 0.1 },
  { value: 'temperature_c', label: 'Water temperature (°C)', min: 0, max: 45, step: 0.1 },
  { value: 'shrimp_count', label: 'Shrimp count (cast net)', min: 0, step: 1 },
  { value: 'activity_index', label: 'Activity index', min: 0, step: 0.1 },
];

function dosePanel() {
  if (!can('ingest')) return null;
  return h('section', { class: 'card', testid: 'panel-dose' },
    h('h2', {}, 'Manual dose'),
    h('p', { class: 'muted' }, 'Doses one dispenser now, outside the meal plan. Each confirmed dialog doses once, even if its button is pressed twice.'),
    h('div', { class: 'actions-inline' }, doseButton(null, { label: 'Manual dose…', testid: 'dose-open', className: 'btn btn-primary' })));
}

function pondsPanel() {
  if (!can('operate')) return null;
  return h('section', { class: 'card', testid: 'panel-ponds' },
    h('h2', {}, 'Ponds'),
    h('ul', { class: 'pond-list' }, ponds().map((p) => h('li', { class: 'pond-line', testid: `pond-line-${p.id}` },
      h('strong', {}, p.name || p.id),
      p.paused ? h('span', { class: 'chip chip-warn', testid: `paused-until-${p.id}` }, p.paused_until ? `Paused until ${fmtTime(p.paused_until)}` : 'Paused') : h('span', { class: 'chip chip-ok' }, 'On plan'),
      h('span', { class: 'spacer' }), pauseButton(p)))),
    h('div', { class: 'danger-zone' },
      h('div', {}, h('strong', {}, 'Stop all'), h('p', { class: 'muted small' }, 'Stops every running dose now and pauses every pond.')),
      h('button', { type: 'button', class: 'btn btn-danger', testid: 'stop-all-page', 'data-needs-gateway': 'stop-all', onclick: openStopAllDialog }, 'Stop all…')));
}

function mealForm(p) {
  const rows = h('div', { class: 'meal-rows', 'data-pointer': '/meals' });
  const addRow = (m, i) => {
    const row = h('div', { class: 'meal-row', 'data-pointer': `/meals/${i}`, 'data-meal-id': m.id || '' },
      field('Time', h('input', { type: 'time', name: 'time', value: m.time || '', required: true, testid: `meal-time-${p.id}-${i}`, 'data-pointer': `/meals/${i}/time` })),
      field('Share (%)', h('input', { type: 'number', name: 'share', min: '0', max: '100', step: 'any', inputmode: 'decimal', value: m.share != null ? String(Math.round(m.share * 1000) / 10) : '', testid: `meal-share-${p.id}-${i}`, 'data-pointer': `/meals/${i}/share` })),
      h('button', { type: 'button', class: 'icon-btn', 'aria-label': 'Remove meal', title: 'Remove meal', onclick: () => { row.remove(); renumber(); } }, '×'));
    rows.append(row);
  };
  const renumber = () => [...rows.children].forEach((r, i) => {
    r.dataset.pointer = `/meals/${i}`;
    r.querySelector('[name=time]').dataset.pointer = `/meals/${i}/time`;
    r.querySelector('[name=share]').dataset.pointer = `/meals/${i}/share`;
  });
  (p.meals || []).forEach(addRow);
  const save = h('button', { type: 'submit', class: 'btn btn-primary', testid: `meals-save-${p.id}` }, 'Save meals');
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
        toast(`Meal times of ${pondName(p.id)} saved.`, 'ok');
      }, form);
    },
  },
  h('h3', {}, pondName(p.id)),
  rows,
  h('div', { class: 'actions' },
    h('button', { type: 'button', class: 'btn', onclick: () => { addRow({ time: '', share: null }, rows.children.length); } }, 'Add meal'),
    save));
  return form;
}
function mealsPanel() {
  if (!can('admin')) return null;
  return h('section', { class: 'card', testid: 'panel-meals' },
    h('h2', {}, 'Meal times'),
    h('p', { class: 'muted small' }, 'Local farm time; the shares of a pond add up to 100 %. Changes apply from the next meal.'),
    h('div', { class: 'grid-2' }, ponds().map(mealForm)));
}

function zoneForm(z) {
  const weight = h('input', { type: 'number', name: 'weight', min: '0', step: 'any', inputmode: 'decimal', testid: `zone-weight-${z.id}`, placeholder: `e.g. ${Math.round((z.weight || 0) * 100)}`, value: z.override ? String(z.override.weight) : '' });
  const until = h('input', { type: 'datetime-local', name: 'until', testid: `zone-until-${z.id}` });
  const set = h('button', { type: 'submit', class: 'btn btn-primary', testid: `zone-set-${z.id}` }, 'Set');
  const clr = z.weight_source === 'override' ? h('button', { type: 'button', class: 'btn', testid: `zone-clear-${z.id}` }, 'Clear') : null;
  const form = h('form', {
    class: 'zone-form', testid: `zone-form-${z.id}`, novalidate: true,
    onsubmit: (e) => {
      e.preventDefault();
      const body = { weight: weight.value === '' ? null : Number(weight.value) };
      if (until.value) body.until = new Date(until.value).toISOString();
      busy(set, async () => {
        zoneChanged(await api('PUT', `/zones/${encodeURIComponent(z.id)}/override`, { body }));
        toast(`Weight of ${zoneName(z.id)} set.`, 'ok');
      }, form);
    },
  },
  h('div', { class: 'zone-name' }, h('strong', {}, z.name || z.id),
    h('span', { class: 'muted small' }, ` ${pct((z.weight || 0) * 100)} · ${z.weight_source || 'estimate'}${z.override && z.override.until ? ` until ${fmtTime(z.override.until)}` : ''}`)),
  field('Weight', weight), field('Until (optional)', until),
  h('div', { class: 'zone-buttons' }, set, clr));
  if (clr) clr.addEventListener('click', () => busy(clr, async () => {
    zoneChanged(await api('DELETE', `/zones/${encodeURIComponent(z.id)}/override`));
    toast(`${zoneName(z.id)} back on the estimate.`, 'ok');
  }, form));
  return form;
}
function zonesPanel() {
  if (!can('operate')) return null;
  return h('section', { class: 'card', testid: 'panel-zones' },
    h('h2', {}, 'Zone weights'),
    h('p', { class: 'muted small' }, 'Where the shrimp are, as relative weights within a pond: a set weight replaces the estimate (until a time, if given). The meal is split by these weights.'),
    ponds().map((p) => h('div', { class: 'zone-group' }, h('h3', {}, pondName(p.id)), pondZones(p.id).map(zoneForm))));
}

function observationPanel() {
  if (!can('ingest')) return null;
  const pondSel = select({ name: 'pond', testid: 'obs-pond' }, ponds().map((p) => ({ value: p.id, label: p.name || p.id })));
  const zoneSel = select({ name: 'zone', testid: 'obs-zone' }, []);
  const fillZones = () => replace(zoneSel, h('option', { value: '' }, 'Whole pond'), pondZones(pondSel.value).map((z) => h('option', { value: z.id }, z.name || z.id)));
  fillZones();
  pondSel.addEventListener('change', fillZones);
  const kind = select({ name: 'kind', testid: 'obs-kind' }, OBS_KINDS);
  const value = h('input', { type: 'number', name: 'value', step: 'any', inputmode: 'decimal', required: true, testid: 'obs-value' });
  const setRange = () => {
    const k = OBS_KINDS.find((x) => x.value === kind.value);
    value.min = k.min ?? '';
    value.max = k.max ?? '';
  };
  kind.addEventListener('change', setRange);
  setRange();
  const submit = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'obs-submit' }, 'Post observation');
  const recent = h('ul', { class: 'recent', testid: 'obs-recent' });
  const loadRecent = () => api('GET', '/observations', { query: { limit: 8 } }).then((r) => replace(recent, items(r).map((o) =>
    h('li', {}, h('strong', {}, `${(OBS_KINDS.find((k) => k.value === o.kind) || { label: o.kind }).label}: ${o.value}`),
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
        toast('Observation recorded.', 'ok');
        value.value = '';
        loadRecent();
      }, form);
    },
  }, h('div', { class: 'form-grid' }, field('Pond', pondSel), field('Zone', zoneSel), field('What', kind), field('Value', value)),
  h('div', { class: 'actions' }, submit));
  return h('section', { class: 'card', testid: 'panel-observation' }, h('h2', {}, 'Observation'), form, h('h3', {}, 'Recent'), recent);
}

export function render() {
  const el = h('section', { class: 'page page-actions', testid: 'page-actions' });
  const draw = () => replace(el,
    h('div', { class: 'page-head' }, h('h1', {}, 'Actions'), h('span', { class: 'muted small' }, `as ${state.me.role}`)),
    h('div', { class: 'grid-2' }, dosePanel(), pondsPanel()),
    observationPanel(),
    zonesPanel(),
    mealsPanel(),
    webhooksPanel());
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
