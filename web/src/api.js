// REST client of the gateway's /api/v1: bearer token, JSON in and out, problem+json errors.
import { t } from './i18n/index.js';

export const API_BASE = '/api/v1';
const TOKEN_KEY = 'feeder.token';

export function getToken() {
  return sessionStorage.getItem(TOKEN_KEY) || '';
}
export function setToken(token) {
  if (token) sessionStorage.setItem(TOKEN_KEY, token);
  else sessionStorage.removeItem(TOKEN_KEY);
}

// An API answer that is not 2xx, as RFC 9457 describes it.
export class ApiError extends Error {
  constructor(status, problem = {}) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.title = problem.title || (status ? `HTTP ${status}` : t('api.networkError'));
    this.detail = problem.detail || '';
    this.errors = Array.isArray(problem.errors) ? problem.errors : [];
    // A single-field problem some servers send as {field}: treat it as one pointer.
    if (!this.errors.length && typeof problem.field === 'string' && problem.field) {
      this.errors = [{ pointer: problem.field, detail: problem.detail || '' }];
    }
  }
}

let onUnauthorized = () => {};
export function setUnauthorizedHandler(fn) {
  onUnauthorized = fn;
}
// Told of every HTTP answer (true) and every request that reached nothing (false): the gateway's
// presence as the stale-data banner needs it (store.js).
let onReach = () => {};
export function setReachHandler(fn) {
  onReach = fn;
}

export function query(params = {}) {
  const q = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) {
    if (v === undefined || v === null || v === '') continue;
    q.set(k, String(v));
  }
  const s = q.toString();
  return s ? `?${s}` : '';
}

// api('GET', '/farm'), api('POST', '/doses', {body}), api('GET', '/doses', {query: {pond}})
// Options: body (JSON), query, token (overrides the stored one), raw (return the Response),
// signal, quiet401 (do not sign out on 401).
export async function api(method, path, opts = {}) {
  const token = opts.token ?? getToken();
  const headers = { Accept: opts.accept || 'application/json, application/problem+json' };
  if (token) headers.Authorization = `Bearer ${token}`;
  let body;
  if (opts.body !== undefined) {
    headers['Content-Type'] = 'application/json';
    body = JSON.stringify(opts.body);
  }
  let res;
  try {
    res = await fetch(`${API_BASE}${path}${query(opts.query)}`, { method, headers, body, signal: opts.signal, cache: 'no-store' });
  } catch (e) {
    if (e.name === 'AbortError') throw e;
    onReach(false);
    throw new ApiError(0, { title: t('api.unreachable'), detail: t('api.unreachableDetail') });
  }
  // 502 and 504 come from a proxy in front (vite dev) when the gateway is gone; the gateway never sends them
  onReach(res.status !== 502 && res.status !== 504);
  if (!res.ok) {
    let problem = {};
    const type = res.headers.get('content-type') || '';
    try {
      if (type.includes('json')) problem = await res.json();
      else {
        const text = (await res.text()).trim();
        problem = { title: `${res.status} ${res.statusText}`.trim(), detail: text.slice(0, 300) };
      }
    } catch {
      problem = { title: `${res.status} ${res.statusText}`.trim() };
    }
    if (!problem.title) problem.title = `${res.status} ${res.statusText}`.trim();
    const err = new ApiError(res.status, problem);
    if (res.status === 401 && !opts.quiet401) onUnauthorized(err);
    throw err;
  }
  if (opts.raw) return res;
  if (res.status === 204) return null;
  const type = res.headers.get('content-type') || '';
  return type.includes('json') ? res.json() : res.text();
}

// A list call's items, whether the answer is {items, next_cursor} or a bare array.
export const items = (r) => (Array.isArray(r) ? r : (r && r.items) || []);

// Downloads a file the API serves behind the token: fetched as a blob, saved through an <a download>.
export async function download(path, params, filename) {
  const res = await api('GET', path, { query: params, raw: true, accept: 'text/csv, */*' });
  const blob = await res.blob();
  const url = URL.createObjectURL(blob);
  const a = document.createElement('a');
  a.href = url;
  a.download = filename;
  a.style.display = 'none';
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
  return blob;
}
