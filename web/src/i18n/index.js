// The dashboard's languages: one message catalogue per language (en.json, vi.json, es.json), t(key,
// params) with plural forms, and the Intl locale every number, date and unit is formatted with.
import en from './en.json';
import vi from './vi.json';
import es from './es.json';

// code -> {tag: the Intl locale, name: the language in itself, messages}. es-EC: the farms of Ecuador.
export const LANGUAGES = {
  en: { tag: 'en-GB', name: 'English', messages: en },
  vi: { tag: 'vi-VN', name: 'Tiếng Việt', messages: vi },
  es: { tag: 'es-EC', name: 'Español', messages: es },
};
export const DEFAULT_LANG = 'en';

let lang = DEFAULT_LANG;
const plurals = new Map(); // tag -> Intl.PluralRules

export const currentLang = () => lang;
export const localeTag = () => LANGUAGES[lang].tag;

// The language in use; unknown codes fall back to English. Sets <html lang> (fonts, hyphenation,
// screen readers).
export function setLang(code) {
  lang = LANGUAGES[code] ? code : DEFAULT_LANG;
  if (typeof document !== 'undefined') document.documentElement.lang = lang;
  return lang;
}

// The language kept for a user on this browser (localStorage `feeder.lang.<user>`), else the one last
// chosen here (`feeder.lang`, also before signing in), else the browser's when the dashboard has it.
const KEY = 'feeder.lang';
export function storedLang(user) {
  try {
    const own = user ? localStorage.getItem(`${KEY}.${user}`) : null;
    const last = localStorage.getItem(KEY);
    const browser = ((typeof navigator !== 'undefined' && navigator.language) || '').slice(0, 2).toLowerCase();
    return [own, last, browser].find((c) => c && LANGUAGES[c]) || DEFAULT_LANG;
  } catch {
    return DEFAULT_LANG;
  }
}
export function rememberLang(code, user) {
  try {
    localStorage.setItem(KEY, code);
    if (user) localStorage.setItem(`${KEY}.${user}`, code);
  } catch {
    // private mode: the choice lasts this page only
  }
}

// t('map.units', {count: 3}): the message of the language in use, else English's (a key missing in a
// translation shows in English, never as the key), else the key itself. A message is a string with
// {name} placeholders, or plural forms {one, other, ...} chosen by params.count (Intl.PluralRules).
export function t(key, params) {
  const msg = LANGUAGES[lang].messages[key] ?? en[key];
  if (msg === undefined) return key;
  let text = msg;
  if (typeof msg === 'object') {
    const tag = localeTag();
    if (!plurals.has(tag)) plurals.set(tag, new Intl.PluralRules(tag));
    const n = Number(params && params.count);
    text = msg[plurals.get(tag).select(Number.isFinite(n) ? n : 0)] ?? msg.other;
  }
  if (!params) return text;
  return text.replace(/\{(\w+)\}/g, (m, name) => (params[name] === undefined || params[name] === null ? m : String(params[name])));
}

// ---- numbers --------------------------------------------------------------------------------
const numberFormats = new Map();
// A number in the language's digits and separators: fmtNumber(1234.5, 1) -> "1.234,5" (es), "1,234.5" (en).
export function fmtNumber(v, maxDigits = 0, minDigits = 0) {
  if (v === null || v === undefined || v === '' || !Number.isFinite(Number(v))) return '—';
  const k = `${localeTag()}|${maxDigits}|${minDigits}`;
  if (!numberFormats.has(k)) {
    numberFormats.set(k, new Intl.NumberFormat(localeTag(), { maximumFractionDigits: maxDigits, minimumFractionDigits: Math.min(minDigits, maxDigits) }));
  }
  // float noise off first (0.37499999999999994 is 0.375: 38 %, as the plan's 0.375 reads), and -0
  // after rounding reads as "−0": shown as 0
  const n = Number(Number(v).toPrecision(12));
  const f = 10 ** maxDigits;
  return numberFormats.get(k).format(Math.round(n * f) / f === 0 ? 0 : n);
}

// A word the gateway sends as a code (a fault, a mode, a dose state) in the language's words when the
// catalogue has it, else the code made readable ("hopper_jam" -> "hopper jam"). A code the catalogue lacks
// is also kept in window.__feederUntranslated ("fault.hopper_jam"), which the browser test reads on every
// page (tests/screens.mjs): a code the gateway sends that no language has fails it. Meal names are the
// farm config's own ids (a farm may name a meal anything): they are not codes.
const NAMES_NOT_CODES = new Set(['mealName']);
const untranslated = new Set();
if (typeof window !== 'undefined') window.__feederUntranslated = untranslated;
export function tCode(prefix, code) {
  if (code === null || code === undefined || code === '') return '—';
  const key = `${prefix}.${code}`;
  const msg = LANGUAGES[lang].messages[key] ?? en[key];
  if (msg === undefined && !NAMES_NOT_CODES.has(prefix)) untranslated.add(key);
  return msg === undefined ? String(code).replace(/_/g, ' ') : t(key);
}
