// Admin: the farm's make-up rule (PATCH /farm {policies}) and the audit log (GET /audit), issue 14 finding 10.
import { api, items } from '../api.js';
import { t, tCode } from '../i18n/index.js';
import { busy, field, h, replace, select, toast } from '../dom.js';
import { can, fmtTime, loadFarm, state } from '../store.js';

// the policy's values, sent as they are; the labels are the catalogue's makeUp.<value>
const MAKE_UP = ['none', 'next_meal', 'window']; // i18n-ignore: values sent to the API

// The make-up rule: what a short, stopped or missed meal did not deliver goes to the pond's next meal
// (next_meal), only when that meal comes within the window (window), or nowhere (none); capped at a
// share of the meal's own plan. A merge patch of policies: the other policies stay as they are.
function makeUpPanel() {
  const pol = (state.farm && state.farm.policies) || {};
  const rule = select({ name: 'make_up', testid: 'policy-make-up', 'data-pointer': '/policies/make_up' },
    MAKE_UP.map((v) => ({ value: v, label: tCode('makeUp', v) })), pol.make_up || 'none');
  const windowMin = h('input', { name: 'make_up_window_min', type: 'number', min: '1', max: '1440', step: '1', inputmode: 'numeric', testid: 'policy-make-up-window', value: pol.make_up_window_min != null ? String(pol.make_up_window_min) : '', 'data-pointer': '/policies/make_up_window_min' });
  const maxPct = h('input', { name: 'make_up_max_pct', type: 'number', min: '0', max: '100', step: 'any', inputmode: 'decimal', testid: 'policy-make-up-max', value: pol.make_up_max_pct != null ? String(pol.make_up_max_pct) : '', 'data-pointer': '/policies/make_up_max_pct' });
  const save = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'policy-save' }, t('policies.save'));
  const form = h('form', {
    class: 'form', testid: 'policy-form', novalidate: true,
    onsubmit: (e) => {
      e.preventDefault();
      const policies = { make_up: rule.value };
      if (windowMin.value !== '') policies.make_up_window_min = Number(windowMin.value);
      if (maxPct.value !== '') policies.make_up_max_pct = Number(maxPct.value);
      busy(save, async () => {
        await api('PATCH', '/farm', { body: { policies } });
        await loadFarm();
        toast(t('policies.saved', { rule: tCode('makeUp', policies.make_up) }), 'ok');
      }, form);
    },
  }, h('div', { class: 'form-grid' },
    field(t('policies.makeUp'), rule, t('policies.makeUpHint')),
    field(t('policies.window'), windowMin, t('policies.windowHint')),
    field(t('policies.maxPct'), maxPct, t('policies.maxPctHint'))),
  h('div', { class: 'actions' }, save));
  return h('section', { class: 'card', testid: 'panel-policies' }, h('h2', {}, t('policies.title')), h('p', { class: 'muted small' }, t('policies.explain')), form);
}

// The last writes, newest first: who, what, the answer. The summary is the gateway's English.
function auditPanel() {
  const list = h('ul', { class: 'recent', testid: 'audit-list' });
  const more = h('button', { type: 'button', class: 'btn', testid: 'audit-refresh' }, t('audit.refresh'));
  const load = () => api('GET', '/audit', { query: { limit: 15 } }).then((r) => {
    const rows = items(r);
    replace(list, rows.length === 0 ? h('li', { class: 'muted small' }, t('audit.none')) : rows.map((a) => h('li', { testid: 'audit-row', 'data-path': a.path, 'data-status': a.status },
      h('strong', {}, `${a.method} ${a.path}`),
      h('span', { class: 'muted small' }, ' · ', t('audit.line', { user: a.user || '—', status: a.status, time: fmtTime(a.at, { seconds: true }) })),
      a.summary ? h('div', { class: 'muted small', lang: 'en' }, a.summary) : null)));
  }).catch(() => {});
  more.addEventListener('click', () => busy(more, load));
  load();
  return h('section', { class: 'card', testid: 'panel-audit' }, h('h2', {}, t('audit.title')), h('p', { class: 'muted small' }, t('audit.explain')), list, h('div', { class: 'actions' }, more));
}

export function farmAdminPanels() {
  if (!can('admin')) return [];
  return [makeUpPanel(), auditPanel()];
}
