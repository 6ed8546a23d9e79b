// The dashboard's shell: header, navigation, hash routing, sign-in and sign-out.
import 'uplot/dist/uPlot.min.css';
import './style.css';
import { setUnauthorizedHandler } from './api.js';
import { openStopAllDialog } from './dialogs.js';
import { h, replace, toast } from './dom.js';
import { can, fmtTime, on, signIn, signOut, state, storedToken } from './store.js';
import * as signinPage from './pages/signin.js';
import * as mapPage from './pages/map.js';
import * as todayPage from './pages/today.js';
import * as livePage from './pages/live.js';
import * as historyPage from './pages/history.js';
import * as alarmsPage from './pages/alarms.js';
import * as actionsPage from './pages/actions.js';
import * as commissioningPage from './pages/commissioning.js';

// name -> {label, module, visible()}; the order is the nav's.
const PAGES = {
  map: { label: 'Pond map', module: mapPage },
  today: { label: 'Today', module: todayPage },
  live: { label: 'Live dose', module: livePage },
  history: { label: 'History', module: historyPage },
  alarms: { label: 'Alarms', module: alarmsPage },
  actions: { label: 'Actions', module: actionsPage, visible: () => can('ingest') },
  commissioning: { label: 'Commissioning', module: commissioningPage },
};

const app = document.getElementById('app');
let current = null; // {name, view}

function parseHash() {
  const raw = location.hash.replace(/^#\/?/, '');
  const [name, qs] = raw.split('?');
  return { name: name || '', params: Object.fromEntries(new URLSearchParams(qs || '')) };
}
export function navigate(name, params) {
  const qs = params ? new URLSearchParams(Object.entries(params).filter(([, v]) => v !== undefined && v !== '')).toString() : '';
  location.hash = `#/${name}${qs ? `?${qs}` : ''}`;
}

// ---- shell ----------------------------------------------------------------------------------
const badge = h('span', { class: 'live-badge', testid: 'live-badge', 'data-status': 'offline', title: 'live updates from the gateway' }, 'offline');
const alarmCount = h('span', { class: 'count', testid: 'alarm-count', hidden: true }, '0');
const nav = h('nav', { class: 'nav', 'aria-label': 'Pages' });
const who = h('span', { class: 'who', testid: 'whoami' });
const headerActions = h('div', { class: 'header-actions' });
const header = h('header', { class: 'header' },
  h('div', { class: 'header-row' },
    h('a', { class: 'brand', href: '#/map', testid: 'brand' }, h('span', { class: 'brand-mark', 'aria-hidden': 'true' }), h('span', { class: 'brand-name' }, 'Feeder')),
    badge, h('span', { class: 'spacer' }), who, headerActions),
  nav);
const main = h('main', { class: 'main', id: 'main', tabindex: '-1' });
const banner = h('div', { class: 'banner', testid: 'banner', hidden: true });
const staleBanner = h('div', { class: 'stale-banner', testid: 'stale-banner', role: 'alert', hidden: true });
const STOP_ALL_GONE = 'Stop all is unavailable: it reaches the units through the gateway, which does not answer.';

// What the lines do without the gateway, as docs/when-something-is-gone.md says, with the settings of
// this gateway as its last GET /farm gave them (line_handover).
function withoutGateway() {
  const lh = state.farm && state.farm.line_handover;
  let meals;
  if (!lh) meals = 'This gateway did not say whether it hands the meals to the lines ahead: a meal may not be fed until it is back.';
  else if (!(Number(lh.ahead_min) > 0)) meals = 'Meals are not handed to the lines ahead on this gateway: no meal is fed until it is back.';
  else meals = `Meals already handed to the lines (those due within ${lh.ahead_min} min of the loss) are fed by the bridges once ${lh.grace_min} min past their time, each dose once, within the caps, never more than ${lh.window_min} min late.`;
  return [
    meals,
    'Held meals stay held (a pause, a stop-all, an oxygen or tray hold).',
    'A dose in progress finishes or aborts at the unit by its own rules.',
    STOP_ALL_GONE,
  ];
}
function renderStale() {
  const lost = state.gatewayLost;
  document.body.dataset.stale = lost ? 'true' : 'false';
  staleBanner.hidden = !lost;
  if (lost) {
    const since = fmtTime(new Date(lost.sinceMs).toISOString());
    staleBanner.dataset.since = new Date(lost.sinceMs).toISOString();
    replace(staleBanner,
      h('div', {}, h('strong', { testid: 'stale-since' }, `Data stale: gateway lost since ${since}`),
        ` (farm time). What you see is the last the gateway sent; it is greyed and does not change until the gateway answers again.`),
      h('ul', { testid: 'stale-what' }, withoutGateway().map((t) => h('li', {}, t))));
    badge.textContent = 'gateway lost';
    badge.dataset.status = 'lost';
  } else {
    setBadge(state.streamStatus);
  }
  // every Stop all button: unavailable with its reason while the gateway is gone
  for (const b of document.querySelectorAll('[data-needs-gateway]')) markUnavailable(b, lost);
}
function markUnavailable(b, lost) {
  b.disabled = Boolean(lost);
  b.dataset.unavailable = lost ? 'true' : 'false';
  if (lost) b.title = STOP_ALL_GONE;
  else b.removeAttribute('title');
  if (b.dataset.label === undefined) b.dataset.label = b.textContent;
  b.textContent = lost ? 'Stop all unavailable' : b.dataset.label;
}

function setBadge(status) {
  if (state.gatewayLost) return; // the stale banner's word stands until the gateway is back
  const text = { live: 'live', reconnecting: 'reconnecting', connecting: 'connecting', offline: 'offline' }[status] || status;
  badge.textContent = text;
  badge.dataset.status = status;
}
function setAlarmCount() {
  const n = state.alarms.size;
  alarmCount.textContent = String(n);
  alarmCount.hidden = n === 0;
}

function renderShell() {
  const signedIn = Boolean(state.me);
  header.hidden = !signedIn;
  replace(nav, signedIn ? Object.entries(PAGES).filter(([, p]) => !p.visible || p.visible()).map(([name, p]) =>
    h('a', { href: `#/${name}`, class: 'nav-link', testid: `nav-${name}`, 'data-page': name },
      p.label, name === 'alarms' ? alarmCount : null)) : []);
  if (signedIn) {
    const farmName = (state.farm && state.farm.name) || '';
    header.querySelector('.brand-name').textContent = farmName || 'Feeder';
    replace(who, h('span', { class: 'who-user' }, state.me.user || 'signed in'), ' ',
      h('span', { class: ['role', `role-${state.me.role}`], testid: 'role' }, state.me.role));
    replace(headerActions,
      can('operate') ? h('button', { type: 'button', class: 'btn btn-danger btn-small', testid: 'stop-all', 'data-needs-gateway': 'stop-all', onclick: openStopAllDialog }, 'Stop all') : null,
      h('button', { type: 'button', class: 'btn btn-small', testid: 'signout', onclick: () => { signOut(); navigate('signin'); } }, 'Sign out'));
    banner.hidden = state.roleKnown;
    banner.textContent = state.roleKnown ? '' : 'This gateway does not say which role the token has (no /api/v1/whoami): only read-only pages are shown.';
  } else {
    banner.hidden = true;
  }
  setAlarmCount();
  markNav();
  renderStale();
}
function markNav() {
  const { name } = parseHash();
  for (const a of nav.querySelectorAll('a')) {
    if (a.dataset.page === name) a.setAttribute('aria-current', 'page');
    else a.removeAttribute('aria-current');
  }
}

async function route() {
  const { name, params } = parseHash();
  if (!state.me) {
    if (name !== 'signin') return navigate('signin', name && name !== 'signin' ? { next: location.hash.slice(2) } : undefined);
  } else if (name === 'signin' || !PAGES[name] || (PAGES[name].visible && !PAGES[name].visible())) {
    return navigate('map');
  }
  if (current && current.view && current.view.destroy) current.view.destroy();
  current = null;
  markNav();
  const mod = name === 'signin' ? signinPage : PAGES[name].module;
  const view = mod.render({ params, navigate, onSignedIn });
  current = { name, view };
  replace(main, view.el || view);
  renderStale(); // the new page's Stop all
  document.title = `${name === 'signin' ? 'Sign in' : PAGES[name].label} · Feeder`;
  main.dataset.page = name;
  window.scrollTo(0, 0);
  return undefined;
}

function onSignedIn(next) {
  renderShell();
  const target = next && !next.startsWith('signin') ? next : 'map';
  location.hash = `#/${target}`;
}

setUnauthorizedHandler(() => {
  if (!state.me) return;
  signOut();
  toast('The gateway refused the token (expired or revoked): sign in again.', 'error', 10000);
  navigate('signin');
});
on('stream', setBadge);
on('gateway', renderStale);
on('alarms', setAlarmCount);
on('session', renderShell);
on('farm', renderShell);
window.addEventListener('hashchange', route);

async function boot() {
  app.replaceChildren(header, staleBanner, banner, main);
  renderShell();
  const token = storedToken();
  if (token) {
    main.replaceChildren(h('p', { class: 'muted pad' }, 'Connecting to the gateway…'));
    try {
      await signIn(token);
    } catch (e) {
      // A refused token is forgotten; an unreachable gateway keeps it in the sign-in field.
      if (e.status === 401) signOut();
      else toast(`Could not reach the gateway: ${e.title}${e.detail ? ` — ${e.detail}` : ''}`, 'error', 10000);
    }
    renderShell();
  }
  route();
}
boot();
