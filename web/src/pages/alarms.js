// Alarms and events: newest first, severity, acknowledge one or all (POST /events/{id}/ack); live.
// An alarm cleared before anyone acknowledged it stands out: somebody should still look at it.
import { api, items } from '../api.js';
import { busy, confirmDialog, field, h, replace, select, showProblem, toast } from '../dom.js';
import { t, tCode } from '../i18n/index.js';
import { can, eventChanged, eventSeen, fmtTime, on, pondName } from '../store.js';

const severities = () => [{ value: '', label: t('common.all') }, { value: 'alarm', label: t('alarms.alarms') }, { value: 'warning', label: t('alarms.warnings') }, { value: 'info', label: t('alarms.infos') }];

export function render({ params, navigate }) {
  const active = h('input', { type: 'checkbox', name: 'active', testid: 'alarms-active', checked: params.active === 'true' });
  const sev = select({ name: 'severity', testid: 'alarms-severity' }, severities(), params.severity || '');
  const change = () => navigate('alarms', { active: active.checked ? 'true' : '', severity: sev.value });
  active.addEventListener('change', change);
  sev.addEventListener('change', change);
  const tbody = h('tbody', { testid: 'alarm-rows' });
  const more = h('button', { type: 'button', class: 'btn', testid: 'alarms-more', hidden: true }, t('common.loadMore'));
  const ackAll = can('operate') ? h('button', { type: 'button', class: 'btn', testid: 'ack-all', hidden: true }, t('alarms.ackAll')) : null;
  const form = h('form', { class: 'filters alarm-filters', onsubmit: (e) => e.preventDefault() },
    field(t('alarms.severity'), sev), h('label', { class: 'check' }, active, ' ', t('alarms.onlyOpen')), ackAll);
  const el = h('section', { class: 'page page-alarms', testid: 'page-alarms' },
    h('div', { class: 'page-head' }, h('h1', {}, t('alarms.title'))),
    h('div', { class: 'card' }, form,
      h('div', { class: 'table-wrap' }, h('table', { class: 'table events-table stack' },
        h('thead', {}, h('tr', {}, h('th', {}, t('alarms.time')), h('th', {}, t('alarms.severity')), h('th', {}, t('alarms.what')), h('th', {}, t('alarms.where')), h('th', {}, t('alarms.state')), h('th', {}, ''))),
        tbody)),
      h('div', { class: 'actions' }, more)));

  const rows = new Map(); // id -> tr
  const events = new Map(); // id -> Event shown
  const unacked = () => [...events.values()].filter((e) => e.severity !== 'info' && !e.acked_by);
  const countAckable = () => {
    if (!ackAll) return;
    const n = unacked().length;
    ackAll.hidden = n === 0;
    ackAll.textContent = t('alarms.ackAllN', { count: n });
  };
  if (ackAll) {
    ackAll.addEventListener('click', async () => {
      const list = unacked();
      if (!list.length) return;
      const yes = await confirmDialog({ title: t('alarms.ackAllTitle', { count: list.length }), message: t('alarms.ackAllExplain'), confirmLabel: t('alarms.ackAll'), testid: 'ack-all-confirm' });
      if (!yes) return;
      await busy(ackAll, async () => {
        let failed = 0;
        for (const e of list) {
          try {
            const r = await api('POST', `/events/${encodeURIComponent(e.id)}/ack`);
            eventChanged(r && r.id !== undefined ? r : { ...e, acked_by: t('alarms.you'), acked_at: new Date().toISOString() });
          } catch {
            failed += 1;
          }
        }
        toast(failed ? t('alarms.ackSome', { count: list.length - failed, refused: failed }) : t('alarms.ackDone', { count: list.length }), failed ? 'error' : 'ok');
      });
      countAckable();
    });
  }
  const match = (e) => (!sev.value || e.severity === sev.value) && (!active.checked || (e.active && !e.acked_by));

  function row(e) {
    const ackable = can('operate') && !e.acked_by && e.severity !== 'info';
    const ack = ackable ? h('button', { type: 'button', class: 'btn btn-small', testid: `ack-${e.id}`, 'data-ack': e.id }, t('alarms.ack')) : null;
    if (ack) {
      ack.addEventListener('click', () => busy(ack, async () => {
        const r = await api('POST', `/events/${encodeURIComponent(e.id)}/ack`);
        eventChanged(r && r.id !== undefined ? r : { ...e, acked_by: t('alarms.you'), acked_at: new Date().toISOString() });
      }));
    }
    const clearedUnacked = e.severity !== 'info' && !e.active && !e.acked_by;
    return h('tr', {
      testid: e.severity === 'info' ? 'event-row' : 'alarm-row', 'data-event-id': e.id, 'data-severity': e.severity,
      'data-active': e.active ? 'true' : 'false', 'data-acked': e.acked_by ? 'true' : 'false', 'data-cleared-unacked': clearedUnacked ? 'true' : 'false',
      class: [`sev-${e.severity}`, e.active && !e.acked_by ? 'is-open' : '', clearedUnacked ? 'is-cleared-unacked' : ''],
    },
    h('td', { class: 'nowrap', 'data-label': t('alarms.time') }, fmtTime(e.at, { date: 'always' })),
    h('td', { 'data-label': t('alarms.severity') }, h('span', { class: ['chip', `sev-chip-${e.severity}`] }, tCode('severity', e.severity))),
    // the gateway's own words (its language), and the kind in the dashboard's
    h('td', { class: 'what', 'data-label': t('alarms.what') }, e.text ? h('div', { lang: 'en' }, e.text) : h('div', {}, tCode('eventKind', e.kind)), e.kind ? h('div', { class: 'muted small' }, tCode('eventKind', e.kind)) : null),
    h('td', { 'data-label': t('alarms.where') }, [e.pond ? pondName(e.pond) : null, e.dispenser, e.dose != null ? t('alarms.dose', { id: e.dose }) : null].filter(Boolean).join(' · ') || '—'),
    h('td', { 'data-label': t('alarms.state') }, e.acked_by ? h('span', { class: 'muted small' }, t('alarms.acked', { by: e.acked_by, time: fmtTime(e.acked_at) })) : e.active ? h('span', { class: 'chip chip-bad' }, t('alarms.open')) : e.severity !== 'info' ? h('span', { class: 'chip chip-warn', testid: `cleared-unacked-${e.id}` }, t('alarms.clearedUnacked')) : h('span', { class: 'muted small' }, t('alarms.cleared'))),
    h('td', { class: 'ack-cell' }, ack));
  }
  const put = (e, top) => {
    const old = rows.get(e.id);
    if (!match(e)) {
      if (old) { old.remove(); rows.delete(e.id); }
      events.delete(e.id);
      countAckable();
      return;
    }
    events.set(e.id, e);
    const r = row(e);
    if (old) old.replaceWith(r);
    else if (top) tbody.prepend(r);
    else tbody.append(r);
    rows.set(e.id, r);
    const none = tbody.querySelector('.none');
    if (none) none.remove();
    countAckable();
  };

  let cursor = null;
  const load = async () => {
    const r = await api('GET', '/events', { query: { active: active.checked ? 'true' : undefined, limit: 100, cursor: cursor || undefined } });
    for (const e of items(r)) {
      eventSeen(e);
      put(e, false);
    }
    cursor = r.next_cursor || null;
    more.hidden = !cursor;
    if (!rows.size) replace(tbody, h('tr', { class: 'none' }, h('td', { colspan: '6', class: 'muted' }, t('alarms.none'))));
  };
  more.addEventListener('click', () => busy(more, load));
  load().catch((e) => showProblem(form, e));
  const off = on('event', (e) => put(e, true));
  return { el, destroy: off };
}
