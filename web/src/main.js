// The dashboard's shell: header, navigation, hash routing, sign-in and sign-out.
import 'uplot/dist/uPlot.min.css';
import './style.css';
import { setUnauthorizedHandler } from './api.js';
import { openStopAllDialog } from './dialogs.js';
import { clearToasts, h, replace, toast, toastArea } from './dom.js';
import { currentLang, LANGUAGES, rememberLang, setLang, storedLang, t } from './i18n/index.js';
import { can, fmtTime, on, signIn, signOut, state, storedToken } from './store.js';
import * as signinPage from './pages/signin.js';
import * as mapPage from './pages/map.js';
import * as todayPage from './pages/today.js';
import * as livePage from './pages/live.js';
import * as historyPage from './pages/history.js';
import * as alarmsPage from './pages/alarms.js';
import * as actionsPage from './pages/actions.js';
import * as commissioningPage from './pages/commissioning.js';

// name -> {module, visible()}; the order is the nav's, the label the catalogue's `nav.<name>`.
const PAGES = {
  map: { module: mapPage },
  today: { module: todayPage },
  live: { module: livePage },
  history: { module: historyPage },
  alarms: { module: alarmsPage },
  actions: { module: actionsPage, visible: () => can('ingest') },
  commissioning: { module: commissioningPage },
};
const pageLabel = (name) => t(`nav.${name}`);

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
const badge = h('span', { class: 'live-badge', testid: 'live-badge', 'data-status': 'offline' });
const alarmCount = h('span', { class: 'count', testid: 'alarm-count', hidden: true }, '0');
const nav = h('nav', { class: 'nav' });
const who = h('span', { class: 'who', testid: 'whoami' });
const headerActions = h('div', { class: 'header-actions' });
// the language, kept per user on this browser (i18n/index.js); the same chooser is on the sign-in page
export function languageSelect(onChange) {
  const sel = h('select', { class: 'lang-select', testid: 'lang', name: 'lang', 'aria-label': t('common.language') },
    Object.entries(LANGUAGES).map(([code, l]) => h('option', { value: code, selected: code === currentLang() }, l.name)));
  sel.addEventListener('change', () => {
    setLang(sel.value);
    rememberLang(sel.value, state.me && state.me.user);
    if (onChange) onChange();
    renderShell();
    route();
  });
  return sel;
}
const langBox = h('span', { class: 'lang-box' });
const signOutBox = h('span', { class: 'signout-box' });
const brandName = h('span', { class: 'brand-name', testid: 'farm-name' });
// language, role and sign out: in the header row from 760 px; on a phone in a strip under the header
// (not sticky), so the header keeps one line with the farm's name, the badge and Stop all
const userBox = h('div', { class: 'user-box', testid: 'user-box' }, langBox, who, signOutBox);
const headerRow = h('div', { class: 'header-row' },
  h('a', { class: 'brand', href: '#/map', testid: 'brand' }, h('span', { class: 'brand-mark', 'aria-hidden': 'true' }), brandName),
  badge, h('span', { class: 'spacer' }), userBox, headerActions);
const header = h('header', { class: 'header' }, headerRow, nav);
const userStrip = h('div', { class: 'user-strip', testid: 'user-strip' });
const wide = window.matchMedia('(min-width: 760px)');
function placeUserBox() {
  if (wide.matches) headerRow.insertBefore(userBox, headerActions);
  else userStrip.append(userBox);
  userStrip.hidden = wide.matches || header.hidden;
}
wide.addEventListener('change', placeUserBox);
// the sticky toasts sit right under the sticky header, whatever its height
new ResizeObserver(() => document.documentElement.style.setProperty('--header-h', `${header.offsetHeight}px`)).observe(header);
const main = h('main', { class: 'main', id: 'main', tabindex: '-1' });
const banner = h('div', { class: 'banner', testid: 'banner', hidden: true });
const staleBanner = h('div', { class: 'stale-banner', testid: 'stale-banner', role: 'alert', hidden: true });

// What the lines do without the gateway, as docs/when-something-is-gone.md says, with the settings of
// this gateway as its last GET /farm gave them (line_handover).
function withoutGateway() {
  const lh = state.farm && state.farm.line_handover;
  let meals;
  if (!lh) meals = t('stale.handoverUnknown');
  else if (!(Number(lh.ahead_min) > 0)) meals = t('stale.noHandover');
  else meals = t('stale.handover', { ahead: lh.ahead_min, grace: lh.grace_min, window: lh.window_min });
  return [meals, t('stale.heldStay'), t('stale.doseFinishes'), t('stale.stopAllGone')];
}
function renderStale() {
  const lost = state.gatewayLost;
  document.body.dataset.stale = lost ? 'true' : 'false';
  staleBanner.hidden = !lost;
  if (lost) {
    const since = fmtTime(new Date(lost.sinceMs).toISOString());
    staleBanner.dataset.since = new Date(lost.sinceMs).toISOString();
    replace(staleBanner,
      h('div', {}, h('strong', { testid: 'stale-since' }, t('stale.since', { time: since })), ' ', t('stale.explain')),
      h('ul', { testid: 'stale-what' }, withoutGateway().map((t) => h('li', {}, t))));
    badge.textContent = t('badge.lost');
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
  if (lost) b.title = t('stale.stopAllGone');
  else b.removeAttribute('title');
  if (b.dataset.label === undefined) b.dataset.label = b.textContent;
  b.textContent = lost ? t('stale.stopAllUnavailable') : b.dataset.label;
}

function setBadge(status) {
  if (state.gatewayLost) return; // the stale banner's word stands until the gateway is back
  badge.textContent = ['live', 'reconnecting', 'connecting', 'offline'].includes(status) ? t(`badge.${status}`) : status;
  badge.title = t('badge.title');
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
  nav.setAttribute('aria-label', t('nav.label'));
  replace(nav, signedIn ? Object.keys(PAGES).filter((name) => !PAGES[name].visible || PAGES[name].visible()).map((name) =>
    h('a', { href: `#/${name}`, class: 'nav-link', testid: `nav-${name}`, 'data-page': name },
      pageLabel(name), name === 'alarms' ? alarmCount : null)) : []);
  if (signedIn) {
    // the farm's name stays on a phone too: it shrinks with an ellipsis, the whole name in its title
    const farmName = (state.farm && state.farm.name) || t('app.name');
    brandName.textContent = farmName;
    brandName.title = farmName;
    replace(langBox, languageSelect());
    replace(who, h('span', { class: 'who-user', translate: state.me.user ? 'no' : null }, state.me.user || t('app.signedIn')), ' ',
      h('span', { class: ['role', `role-${state.me.role}`], testid: 'role', 'data-role': state.me.role }, t(`role.${state.me.role}`)));
    replace(headerActions,
      can('operate') ? h('button', { type: 'button', class: 'btn btn-danger btn-small', testid: 'stop-all', 'data-needs-gateway': 'stop-all', onclick: openStopAllDialog }, t('stopAll.button')) : null);
    replace(signOutBox, h('button', { type: 'button', class: 'btn btn-small', testid: 'signout', onclick: () => { signOut(); navigate('signin'); } }, t('app.signOut')));
    banner.hidden = state.roleKnown;
    banner.textContent = state.roleKnown ? '' : t('app.noWhoami');
  } else {
    banner.hidden = true;
  }
  placeUserBox();
  setAlarmCount();
  markNav();
  renderStale();
}
function markNav() {
  const { name } = parseHash();
  for (const a of nav.querySelectorAll('a')) {
    if (a.dataset.page === name) {
      a.setAttribute('aria-current', 'page');
      // the phone's nav is one scrolling row: the page's own link in view
      if (nav.scrollWidth > nav.clientWidth) nav.scrollLeft = Math.max(0, a.offsetLeft - (nav.clientWidth - a.offsetWidth) / 2);
    } else {
      a.removeAttribute('aria-current');
    }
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
  if (!current || current.name !== name) clearToasts(); // a toast belongs to the page it came from
  current = null;
  markNav();
  const mod = name === 'signin' ? signinPage : PAGES[name].module;
  const view = mod.render({ params, navigate, onSignedIn, languageSelect });
  current = { name, view };
  replace(main, view.el || view);
  renderStale(); // the new page's Stop all
  document.title = `${name === 'signin' ? t('signin.title') : pageLabel(name)} · ${(state.farm && state.farm.name) || t('app.name')}`;
  main.dataset.page = name;
  window.scrollTo(0, 0);
  return undefined;
}

function onSignedIn(next) {
  // the language this user chose before on this browser, else the one in use stays and becomes theirs
  const own = storedLang(state.me && state.me.user);
  if (own !== currentLang()) setLang(own);
  rememberLang(currentLang(), state.me && state.me.user);
  renderShell();
  const target = next && !next.startsWith('signin') ? next : 'map';
  location.hash = `#/${target}`;
}

setUnauthorizedHandler(() => {
  if (!state.me) return;
  signOut();
  toast(t('app.tokenRefused'), 'error', 10000);
  navigate('signin');
});
on('stream', setBadge);
on('gateway', renderStale);
on('alarms', setAlarmCount);
on('session', renderShell);
on('farm', renderShell);
window.addEventListener('hashchange', route);

async function boot() {
  setLang(storedLang(''));
  app.replaceChildren(header, userStrip, staleBanner, banner, toastArea(), main);
  renderShell();
  const token = storedToken();
  if (token) {
    main.replaceChildren(h('p', { class: 'muted pad' }, t('app.connecting')));
    try {
      await signIn(token);
    } catch (e) {
      // A refused token is forgotten; an unreachable gateway keeps it in the sign-in field.
      if (e.status === 401) signOut();
      else toast(t('app.unreachable', { problem: `${e.title}${e.detail ? ` — ${e.detail}` : ''}` }), 'error', 10000);
    }
    if (state.me) setLang(storedLang(state.me.user));
    renderShell();
  }
  route();
}
boot();
