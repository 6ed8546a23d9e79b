// Alarms and events: newest first, severity, acknowledge one or all (POST /events/{id}/ack); live.
// An alarm cleared before anyone acknowledged it stands out: somebody should still look at it.
import { api, items } from '../api.js';
import { busy, confirmDialog, field, h, replace, select, showProblem, toast } from '../dom.js';
import { can, eventChanged, eventSeen, fmtTime, on, pondName } from '../store.js';

const SEVERITIES = [{ value: '', label: 'All' }, { value: 'alarm', label: 'Alarms' }, { value: 'warning', label: 'Warnings' }, { value: 'info', label: 'Info' }];

export function render({ params, navigate }) {
  const active = h('input', { type: 'checkbox', name: 'active', testid: 'alarms-active', checked: params.active === 'true' });
  const sev = select({ name: 'severity', testid: 'alarms-severity' }, SEVERITIES, params.severity || '');
  const change = () => navigate('alarms', { active: active.checked ? 'true' : '', severity: sev.value });
  active.addEventListener('change', change);
  sev.addEventListener('change', change);
  const tbody = h('tbody', { testid: 'alarm-rows' });
  const more = h('button', { type: 'button', class: 'btn', testid: 'alarms-more', hidden: true }, 'Load more');
  const ackAll = can('operate') ? h('button', { type: 'button', class: 'btn', testid: 'ack-all', hidden: true }, 'Acknowledge all') : null;
  const form = h('form', { class: 'filters', onsubmit: (e) => e.preventDefault() },
    field('Severity', sev), h('label', { class: 'check' }, active, ' only open (not cleared or acknowledged)'), ackAll);
  const el = h('section', { class: 'page page-alarms', testid: 'page-alarms' },
    h('div', { class: 'page-head' }, h('h1', {}, 'Alarms and events')),
    h('div', { class: 'card' }, form,
      h('div', { class: 'table-wrap' }, h('table', { class: 'table events-table stack' },
        h('thead', {}, h('tr', {}, h('th', {}, 'Time'), h('th', {}, 'Severity'), h('th', {}, 'What'), h('th', {}, 'Where'), h('th', {}, 'State'), h('th', {}, ''))),
        tbody)),
      h('div', { class: 'actions' }, more)));

  const rows = new Map(); // id -> tr
  const events = new Map(); // id -> Event shown
  const unacked = () => [...events.values()].filter((e) => e.severity !== 'info' && !e.acked_by);
  const countAckable = () => {
    if (!ackAll) return;
    const n = unacked().length;
    ackAll.hidden = n === 0;
    ackAll.textContent = `Acknowledge all (${n})`;
  };
  if (ackAll) {
    ackAll.addEventListener('click', async () => {
      const list = unacked();
      if (!list.length) return;
      const yes = await confirmDialog({ title: `Acknowledge ${list.length} alarm${list.length === 1 ? '' : 's'}?`, message: 'Each open or cleared alarm and warning shown here is marked as seen by you (kept in the audit).', confirmLabel: 'Acknowledge all', testid: 'ack-all-confirm' });
      if (!yes) return;
      await busy(ackAll, async () => {
        let failed = 0;
        for (const e of list) {
          try {
            const r = await api('POST', `/events/${encodeURIComponent(e.id)}/ack`);
            eventChanged(r && r.id !== undefined ? r : { ...e, acked_by: 'you', acked_at: new Date().toISOString() });
          } catch {
            failed += 1;
          }
        }
        toast(failed ? `${list.length - failed} acknowledged, ${failed} refused.` : `${list.length} acknowledged.`, failed ? 'error' : 'ok');
      });
      countAckable();
    });
  }
  const match = (e) => (!sev.value || e.severity === sev.value) && (!active.checked || (e.active && !e.acked_by));

  function row(e) {
    const ackable = can('operate') && !e.acked_by && e.severity !== 'info';
    const ack = ackable ? h('button', { type: 'button', class: 'btn btn-small', testid: `ack-${e.id}`, 'data-ack': e.id }, 'Acknowledge') : null;
    if (ack) {
      ack.addEventListener('click', () => busy(ack, async () => {
        const r = await api('POST', `/events/${encodeURIComponent(e.id)}/ack`);
        eventChanged(r && r.id !== undefined ? r : { ...e, acked_by: 'you', acked_at: new Date().toISOString() });
      }));
    }
    const clearedUnacked = e.severity !== 'info' && !e.active && !e.acked_by;
    return h('tr', {
      testid: e.severity === 'info' ? 'event-row' : 'alarm-row', 'data-event-id': e.id, 'data-severity': e.severity,
      'data-active': e.active ? 'true' : 'false', 'data-acked': e.acked_by ? 'true' : 'false', 'data-cleared-unacked': clearedUnacked ? 'true' : 'false',
      class: [`sev-${e.severity}`, e.active && !e.acked_by ? 'is-open' : '', clearedUnacked ? 'is-cleared-unacked' : ''],
    },
    h('td', { class: 'nowrap', 'data-label': 'Time' }, fmtTime(e.at, { date: 'always' })),
    h('td', { 'data-label': 'Severity' }, h('span', { class: ['chip', `sev-chip-${e.severity}`] }, e.severity)),
    h('td', { class: 'what', 'data-label': 'What' }, h('div', {}, e.text || e.kind), e.kind ? h('div', { class: 'muted small' }, e.kind) : null),
    h('td', { 'data-label': 'Where' }, [e.pond ? pondName(e.pond) : null, e.dispenser, e.dose != null ? `dose #${e.dose}` : null].filter(Boolean).join(' · ') || '—'),
    h('td', { 'data-label': 'State' }, e.acked_by ? h('span', { class: 'muted small' }, `ack ${e.acked_by} ${fmtTime(e.acked_at)}`) : e.active ? h('span', { class: 'chip chip-bad' }, 'open') : e.severity !== 'info' ? h('span', { class: 'chip chip-warn', testid: `cleared-unacked-${e.id}` }, 'cleared · not acknowledged') : h('span', { class: 'muted small' }, 'cleared')),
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
    if (!rows.size) replace(tbody, h('tr', { class: 'none' }, h('td', { colspan: '6', class: 'muted' }, 'Nothing to show.')));
  };
  more.addEventListener('click', () => busy(more, load));
  load().catch((e) => showProblem(form, e));
  const off = on('event', (e) => put(e, true));
  return { el, destroy: off };
}
