// Admin: the webhook endpoints alarms reach a person through (GET/POST/PATCH/DELETE /webhooks, test-send, deliveries).
import { api, items } from '../api.js';
import { t, tCode } from '../i18n/index.js';
import { busy, field, h, replace, toast } from '../dom.js';
import { can, fmtTime } from '../store.js';

const DEFAULT_EVENTS = 'alarm.raised, alarm.cleared, alarm.acknowledged'; // i18n-ignore: event types sent to the API

function deliveriesList(id, box) {
  return api('GET', `/webhooks/${encodeURIComponent(id)}/deliveries`, { query: { limit: 20 } }).then((r) => {
    const list = items(r);
    replace(box, list.length === 0 ? h('p', { class: 'muted small' }, t('webhooks.noDeliveries'))
      : h('ul', { class: 'recent', testid: `webhook-deliveries-${id}` }, list.map((d) => h('li', { 'data-outcome': d.outcome },
        h('strong', {}, d.type, ' · ', tCode('webhookOutcome', d.outcome)),
        h('span', { class: 'muted small' }, ' · ', t('webhooks.deliveryDetail', { attempt: d.attempt, result: d.status_code != null ? t('webhooks.httpStatus', { code: d.status_code }) : d.error, time: fmtTime(d.at, { seconds: true }) }))))));
  });
}

function endpointRow(w, redraw) {
  const box = h('div', { class: 'webhook-deliveries' });
  const test = h('button', { type: 'button', class: 'btn', testid: `webhook-test-${w.id}` }, t('webhooks.test'));
  const show = h('button', { type: 'button', class: 'btn', testid: `webhook-show-${w.id}` }, t('webhooks.deliveries'));
  const toggle = h('button', { type: 'button', class: 'btn', testid: `webhook-toggle-${w.id}` }, w.enabled ? t('webhooks.disable') : t('webhooks.enable'));
  const remove = h('button', { type: 'button', class: 'btn btn-danger', testid: `webhook-remove-${w.id}` }, t('webhooks.remove'));
  test.addEventListener('click', () => busy(test, async () => {
    await api('POST', `/webhooks/${encodeURIComponent(w.id)}/test`);
    toast(t('webhooks.testSent', { id: w.id }), 'ok');
    setTimeout(() => deliveriesList(w.id, box).catch(() => {}), 1500);
  }));
  show.addEventListener('click', () => busy(show, () => deliveriesList(w.id, box)));
  toggle.addEventListener('click', () => busy(toggle, async () => {
    await api('PATCH', `/webhooks/${encodeURIComponent(w.id)}`, { body: { enabled: !w.enabled } });
    redraw();
  }));
  remove.addEventListener('click', () => busy(remove, async () => {
    await api('DELETE', `/webhooks/${encodeURIComponent(w.id)}`);
    toast(t('webhooks.removed', { id: w.id }), 'ok');
    redraw();
  }));
  return h('li', { class: 'webhook-line', testid: `webhook-${w.id}` },
    h('div', {}, h('strong', {}, w.id), ' ',
      h('span', { class: ['chip', w.enabled ? 'chip-ok' : 'chip-warn'] }, w.enabled ? t('webhooks.on') : t('webhooks.off')),
      h('div', { class: 'muted small' }, `${w.url} · ${w.events.join(', ')}${w.queued ? ` · ${t('webhooks.waiting', { count: w.queued })}` : ''}`)),
    h('div', { class: 'actions-inline' }, test, show, toggle, remove),
    box);
}

function addForm(redraw) {
  const id = h('input', { name: 'id', type: 'text', testid: 'webhook-id', required: true, maxlength: '64', autocomplete: 'off', 'data-pointer': '/id' });
  const url = h('input', { name: 'url', type: 'url', testid: 'webhook-url', required: true, placeholder: t('webhooks.urlPlaceholder'), 'data-pointer': '/url' });
  const secret = h('input', { name: 'secret', type: 'password', testid: 'webhook-secret', required: true, minlength: '16', autocomplete: 'new-password', 'data-pointer': '/secret' });
  const events = h('input', { name: 'events', type: 'text', testid: 'webhook-events', value: DEFAULT_EVENTS, 'data-pointer': '/events' });
  const save = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'webhook-add' }, t('webhooks.add'));
  const form = h('form', {
    class: 'form', testid: 'webhook-form', novalidate: true,
    onsubmit: (e) => {
      e.preventDefault();
      const body = { id: id.value.trim(), url: url.value.trim(), secret: secret.value, events: events.value.split(',').map((s) => s.trim()).filter(Boolean) };
      busy(save, async () => {
        await api('POST', '/webhooks', { body });
        toast(t('webhooks.added', { id: body.id }), 'ok');
        redraw();
      }, form);
    },
  }, h('div', { class: 'form-grid' }, field(t('webhooks.id'), id), field(t('webhooks.url'), url), field(t('webhooks.secret'), secret, t('webhooks.secretHint')), field(t('webhooks.events'), events)),
  h('div', { class: 'actions' }, save));
  return form;
}

export function webhooksPanel() {
  if (!can('admin')) return null;
  const list = h('ul', { class: 'pond-list', testid: 'webhook-list' });
  const el = h('section', { class: 'card', testid: 'panel-webhooks' },
    h('h2', {}, t('webhooks.title')),
    h('p', { class: 'muted small' }, t('webhooks.explain')),
    list);
  const redraw = () => api('GET', '/webhooks').then((r) => replace(list, items(r).map((w) => endpointRow(w, redraw)))).catch(() => {});
  el.append(addForm(redraw));
  redraw();
  return el;
}
