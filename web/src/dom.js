// Tiny DOM helpers: element creation, dialogs, toasts and showing API problems next to fields.
import { fmtNumber, t } from './i18n/index.js';

// h('div', {class: 'x', testid: 'y', onclick: fn, 'data-id': 1}, child, [children], 'text')
export function h(tag, props, ...children) {
  const svg = tag.startsWith('svg:');
  const el = svg ? document.createElementNS('http://www.w3.org/2000/svg', tag.slice(4)) : document.createElement(tag);
  for (const [k, v] of Object.entries(props || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k === 'testid') el.setAttribute('data-testid', v);
    else if (k === 'class') el.setAttribute('class', Array.isArray(v) ? v.filter(Boolean).join(' ') : v);
    else if (k.startsWith('on') && typeof v === 'function') el.addEventListener(k.slice(2), v);
    else if (k === 'style' && typeof v === 'object') Object.assign(el.style, v);
    else if (k === 'value' && !svg) el.value = v;
    else if (k === 'checked' || k === 'disabled' || k === 'selected' || k === 'required') el[k] = Boolean(v);
    else el.setAttribute(k, v === true ? '' : String(v));
  }
  append(el, children);
  return el;
}

export function append(el, children) {
  for (const c of children.flat(Infinity)) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

export function clear(el) {
  while (el.firstChild) el.firstChild.remove();
  return el;
}

export function replace(el, ...children) {
  clear(el);
  return append(el, children);
}

// <select> with [{value, label}] or [value]
export function select(props, options, selected) {
  return h('select', props, options.map((o) => {
    const value = typeof o === 'object' ? o.value : o;
    const label = typeof o === 'object' ? o.label : o;
    return h('option', { value, selected: String(value) === String(selected ?? '') }, label);
  }));
}

// A labelled field. `name` doubles as the JSON pointer's last segment for problem display.
export function field(label, input, hint) {
  const name = input.getAttribute('name');
  return h('label', { class: 'field', 'data-field': name }, h('span', { class: 'field-label' }, label), input,
    hint ? h('span', { class: 'field-hint' }, hint) : null);
}

// ---- toasts ---------------------------------------------------------------------------------
// The toasts sit in the page's flow under the header (main.js places the box), so they push the cards
// down instead of covering them, and a page change clears them (a toast is about the page it came from).
let toastBox;
export function toastArea() {
  if (!toastBox) toastBox = h('div', { class: 'toasts', role: 'status', 'aria-live': 'polite', testid: 'toasts' });
  return toastBox;
}
export function clearToasts() {
  if (toastBox) clear(toastBox);
}
export function toast(message, kind = 'info', timeoutMs = 5000) {
  const box = toastArea();
  if (!box.isConnected) document.body.prepend(box);
  const el = h('div', { class: ['toast', `toast-${kind}`], testid: `toast-${kind}` }, h('span', { class: 'toast-text' }, message),
    h('button', { type: 'button', class: 'toast-close', 'aria-label': t('common.dismiss'), onclick: () => el.remove() }, '×'));
  box.append(el);
  if (timeoutMs) setTimeout(() => el.remove(), timeoutMs);
  return el;
}

// ---- dialogs --------------------------------------------------------------------------------
// A modal <dialog>; returns {dialog, close}. content(close) builds the body.
export function modal({ title, testid, content, onclose }) {
  const dialog = h('dialog', { class: 'modal', testid, 'aria-label': title });
  const close = () => {
    if (dialog.open) dialog.close();
  };
  dialog.addEventListener('close', () => {
    dialog.remove();
    if (onclose) onclose();
  });
  dialog.addEventListener('click', (e) => {
    if (e.target === dialog) close(); // a click on the backdrop
  });
  append(dialog, [
    h('div', { class: 'modal-head' }, h('h2', {}, title),
      h('button', { type: 'button', class: 'icon-btn', 'aria-label': t('common.close'), testid: `${testid}-close`, onclick: close }, '×')),
    content(close),
  ]);
  document.body.append(dialog);
  dialog.showModal();
  return { dialog, close };
}

// A yes/no dialog; resolves true when confirmed.
export function confirmDialog({ title, message, confirmLabel = t('common.confirm'), danger = false, testid = 'confirm-dialog' }) {
  return new Promise((resolve) => {
    let answer = false;
    modal({
      title,
      testid,
      onclose: () => resolve(answer),
      content: (close) => h('div', { class: 'modal-body' },
        h('p', {}, message),
        h('div', { class: 'actions' },
          h('button', { type: 'button', class: 'btn', testid: `${testid}-cancel`, onclick: close }, t('common.cancel')),
          h('button', {
            type: 'button', class: ['btn', danger ? 'btn-danger' : 'btn-primary'], testid: `${testid}-ok`,
            onclick: () => { answer = true; close(); },
          }, confirmLabel))),
    });
  });
}

// ---- API problems ---------------------------------------------------------------------------
// Clears earlier messages of a form.
export function clearProblems(form) {
  form.querySelectorAll('.field-error').forEach((e) => e.remove());
  form.querySelectorAll('.has-error').forEach((e) => e.classList.remove('has-error'));
  form.querySelectorAll('[aria-invalid]').forEach((e) => e.removeAttribute('aria-invalid'));
  form.querySelectorAll('.form-error').forEach((e) => e.remove());
}

// Shows an ApiError inside a form: the title and detail on top, each {pointer, detail} next to
// its field (matched by name against the pointer: "/target_g" -> name="target_g", "/meals/1/time"
// -> data-pointer="/meals/1/time" first, then name="time" inside data-pointer="/meals/1").
export function showProblem(form, err) {
  clearProblems(form);
  // a problem the gateway sent is in its words (English); one of the dashboard's own is in the catalogue's
  const box = h('div', { class: 'form-error', role: 'alert', testid: 'form-error', lang: err.status > 0 ? 'en' : null },
    h('strong', {}, err.title || t('common.error')), err.detail ? h('span', {}, ` — ${err.detail}`) : null);
  const unplaced = [];
  for (const e of err.errors || []) {
    const pointer = e.pointer || '';
    const target = pointer && findField(form, pointer);
    if (target) {
      const isInput = target.matches('input,select,textarea');
      const wrap = isInput ? target.closest('.field') || target.parentElement : target;
      wrap.classList.add('has-error');
      if (isInput) target.setAttribute('aria-invalid', 'true');
      const key = pointer.replace(/^\//, '').replace(/\//g, '.');
      wrap.append(h('span', { class: 'field-error', testid: `field-error-${key}` }, e.detail));
    } else {
      unplaced.push(e);
    }
  }
  if (unplaced.length) {
    box.append(h('ul', {}, unplaced.map((e) => h('li', {}, e.pointer || e.parameter ? h('code', {}, e.pointer || e.parameter) : null, ' ', e.detail))));
  }
  form.prepend(box);
  const first = form.querySelector('[aria-invalid="true"]');
  if (first) first.focus();
}

function findField(form, pointer) {
  const esc = (s) => s.replace(/["\\]/g, '\\$&');
  const exact = form.querySelector(`[data-pointer="${esc(pointer)}"]`);
  if (exact) return exact; // a field, or a container (a list's error goes below the list)
  const parts = pointer.split('/').filter(Boolean);
  const last = parts[parts.length - 1];
  const parent = '/' + parts.slice(0, -1).join('/');
  const scope = parts.length > 1 ? form.querySelector(`[data-pointer="${esc(parent)}"]`) : null;
  if (scope) {
    const f = scope.querySelector(`[name="${esc(last)}"]`);
    if (f) return f;
    // "/masses_g/2": an item of a list typed into one field.
    return scope.matches('input,select,textarea') ? scope : scope.querySelector('input,select,textarea');
  }
  if (parts.length === 1) return form.querySelector(`[name="${esc(last)}"]`);
  return null;
}

// Runs an async action from a button: disables it meanwhile, shows a problem in `form` or a toast.
export async function busy(button, fn, form) {
  if (button.disabled) return undefined;
  button.disabled = true;
  button.classList.add('is-busy');
  try {
    if (form) clearProblems(form);
    return await fn();
  } catch (err) {
    if (form) showProblem(form, err);
    else toast(problemText(err), 'error', 8000);
    return undefined;
  } finally {
    button.disabled = false;
    button.classList.remove('is-busy');
  }
}

export function problemText(err) {
  const parts = [err.title || t('common.error')];
  if (err.detail) parts.push(err.detail);
  for (const e of err.errors || []) parts.push(`${e.pointer || e.parameter || ''} ${e.detail}`.trim());
  return parts.join(' — ');
}

// ---- formatting -----------------------------------------------------------------------------
// Grams in the language's digits: 1 decimal under 100 g, whole grams to 10 kg, then kg.
export function grams(g, { unit = true } = {}) {
  if (g === null || g === undefined || g === '' || Number.isNaN(Number(g))) return '—';
  const v = Number(g);
  const abs = Math.abs(v);
  if (abs >= 10000) return `${fmtNumber(v / 1000, 1)}${unit ? ' kg' : ''}`;
  return `${fmtNumber(v, abs < 100 ? 1 : 0)}${unit ? ' g' : ''}`;
}

// A percentage, rounded once here for every page (the map and Today read the same figure).
export function pct(x, digits = 0) {
  if (x === null || x === undefined || !Number.isFinite(Number(x))) return '—';
  return `${fmtNumber(x, digits, digits)} %`;
}

// A random UUID v4. crypto.randomUUID needs a secure context (https or localhost), which a
// gateway on the farm's LAN over http is not; getRandomValues works everywhere.
export function uuid() {
  const b = crypto.getRandomValues(new Uint8Array(16));
  b[6] = (b[6] & 0x0f) | 0x40;
  b[8] = (b[8] & 0x3f) | 0x80;
  const x = [...b].map((v) => v.toString(16).padStart(2, '0')).join('');
  return `${x.slice(0, 8)}-${x.slice(8, 12)}-${x.slice(12, 16)}-${x.slice(16, 20)}-${x.slice(20)}`;
}
