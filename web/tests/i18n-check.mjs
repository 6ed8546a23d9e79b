#!/usr/bin/env node
// Checks the dashboard's message catalogue (ctest web_i18n_catalogue, label unit):
//   node web/tests/i18n-check.mjs [web dir]
// 1. every language has exactly English's keys, the same plural forms' placeholders, and an "other" form;
// 2. no translation equals the English one unless src/i18n/same-as-en.json allows it (a unit, a name);
// 3. every key the source uses exists (t('a.b'), a literal 'a.b' handed to t, t(`a.${x}`) and
//    tCode('a', x) need at least one key under `a.`), and every English key is used;
// 4. no user-visible literal is left in src: a string with words handed to h() as a child, to toast(),
//    field(), to a title/placeholder/aria-label/label/message/detail/confirmLabel property, or set as
//    textContent/title. A line that carries `i18n-ignore` is skipped (a value for the API, not the screen);
// 5. every code of the gateway's enums the dashboard renders through a family (mealStatus, doseStatus, ...,
//    the event kinds) has an English message (and by 1 a message in every language).
// Prints each problem and "i18n: N keys, N problems"; exits 1 on a problem.
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const web = path.resolve(process.argv[2] || path.join(path.dirname(fileURLToPath(import.meta.url)), '..'));
const dir = path.join(web, 'src', 'i18n');
const LANGS = ['en', 'vi', 'es'];
const cat = Object.fromEntries(LANGS.map((l) => [l, JSON.parse(fs.readFileSync(path.join(dir, `${l}.json`), 'utf8'))]));
const same = JSON.parse(fs.readFileSync(path.join(dir, 'same-as-en.json'), 'utf8'));
const problems = [];
const bad = (msg) => problems.push(msg);

// ---- 1 and 2: the catalogues ------------------------------------------------------------------
const forms = (v) => (typeof v === 'object' && v !== null ? v : { other: v });
const holes = (s) => [...String(s).matchAll(/\{(\w+)\}/g)].map((m) => m[1]).sort().join(',');
const words = (s) => String(s).replace(/\{\w+\}/g, '').match(/\p{L}{2,}/gu) || [];
const en = cat.en;
for (const [k, v] of Object.entries(en)) {
  if (typeof v !== 'string' && (typeof v !== 'object' || !v || typeof v.other !== 'string')) bad(`en: ${k} is neither a string nor plural forms with "other"`);
}
for (const l of LANGS.slice(1)) {
  const c = cat[l];
  for (const k of Object.keys(en)) if (!(k in c)) bad(`${l}: missing key ${k}`);
  for (const k of Object.keys(c)) if (!(k in en)) bad(`${l}: key ${k} is not in en.json`);
  for (const [k, v] of Object.entries(c)) {
    if (!(k in en)) continue;
    const f = forms(v);
    if (typeof f.other !== 'string') bad(`${l}: ${k} has no "other" form`);
    const want = holes(forms(en[k]).other);
    for (const [form, text] of Object.entries(f)) {
      if (holes(text) !== want && !(form === 'one' && holes(text).split(',').every((x) => want.split(',').includes(x)))) {
        bad(`${l}: ${k} (${form}) has placeholders {${holes(text)}}, English has {${want}}`);
      }
    }
    const allowed = (same[l] || []).includes(k);
    if (!allowed && words(JSON.stringify(v)).length && JSON.stringify(v) === JSON.stringify(en[k])) bad(`${l}: ${k} is the English text "${forms(v).other}" (translate it, or list it in same-as-en.json)`);
  }
}

// ---- 3 and 4: the source ------------------------------------------------------------------------
const files = [];
(function walk(d) {
  for (const e of fs.readdirSync(d, { withFileTypes: true })) {
    const p = path.join(d, e.name);
    if (e.isDirectory()) { if (e.name !== 'i18n') walk(p); } else if (e.name.endsWith('.js')) files.push(p);
  }
}(path.join(web, 'src')));

const namespaces = new Set(Object.keys(en).map((k) => k.split('.')[0]));
const used = new Set(); // exact keys
const prefixes = new Set(); // "a." of dynamic keys
const SINK_PROPS = new Set(['title', 'placeholder', 'aria-label', 'label', 'message', 'detail', 'confirmLabel']);
const SINK_CALLS = { h: (i) => i >= 2, toast: (i) => i === 0, field: (i) => i === 0 || i === 2, append: (i) => i >= 1, replace: (i) => i >= 1 };
// Words that are the same in every language: units and symbols.
const UNIT_WORDS = new Set(['kg', 'mg', 'FCR', 'RMS', 'CSV', 'duty']);

// A small tokenizer: string and template literals with where they are (the innermost call or object
// key), identifiers, punctuation; comments and regular expressions skipped well enough for this code.
function scan(file) {
  const src = fs.readFileSync(file, 'utf8');
  const lines = src.split('\n');
  const rel = path.relative(web, file);
  const stack = []; // {kind: 'call'|'obj'|'paren'|'arr', name, arg, key}
  let i = 0;
  let lastTok = '';
  let lastIdent = '';
  let pendingKey = '';
  const lineOf = (pos) => src.slice(0, pos).split('\n').length;
  const literal = (text, pos, isTemplate, dynamicKey) => {
    const line = lineOf(pos);
    if (/i18n-ignore/.test(lines[line - 1])) return;
    const top = stack[stack.length - 1];
    // catalogue keys
    const inT = top && top.kind === 'call' && top.name === 't' && top.arg === 0;
    if (/^[a-z][A-Za-z]*(\.[A-Za-z0-9_]+)+$/.test(text) && (inT || namespaces.has(text.split('.')[0]))) {
      used.add(text);
      if (!(text in en)) bad(`${rel}:${line}: key ${text} is not in en.json`);
      return;
    }
    if (dynamicKey) {
      prefixes.add(dynamicKey);
      if (!Object.keys(en).some((k) => k.startsWith(dynamicKey))) bad(`${rel}:${line}: no key starts with ${dynamicKey}`);
      return;
    }
    if (top && top.kind === 'call' && top.name === 'tCode' && top.arg === 0) {
      prefixes.add(`${text}.`);
      if (!Object.keys(en).some((k) => k.startsWith(`${text}.`))) bad(`${rel}:${line}: tCode prefix ${text} has no key`);
      return;
    }
    const ws = words(text).filter((w) => !UNIT_WORDS.has(w));
    if (!ws.length) return;
    // a code compared (kind === 'feeding'), not text shown
    if (/[=!]==?\s*$/.test(src.slice(Math.max(0, pos - 6), pos)) || /^\s*[=!]==?/.test(src.slice(pos + text.length + 2, pos + text.length + 8))) return;
    let sink = false;
    if (top && top.kind === 'obj' && SINK_PROPS.has(top.key)) sink = true;
    if (top && top.kind === 'call' && SINK_CALLS[top.name] && SINK_CALLS[top.name](top.arg)) sink = true;
    if (/(textContent|\.title|innerText)\s*=\s*$/.test(src.slice(Math.max(0, pos - 40), pos))) sink = true;
    if (sink) bad(`${rel}:${line}: literal text ${JSON.stringify(text)} on the screen (put it in the catalogue)`);
  };
  while (i < src.length) {
    const c = src[i];
    if (c === '/' && src[i + 1] === '/') { i = src.indexOf('\n', i); if (i < 0) break; continue; }
    if (c === '/' && src[i + 1] === '*') { i = src.indexOf('*/', i) + 2; continue; }
    if (c === '/' && /[=(,:[!&|?{};]|^$|return/.test(lastTok)) { // a regular expression
      let j = i + 1;
      let cls = false;
      while (j < src.length && (src[j] !== '/' || cls)) { if (src[j] === '\\') j++; else if (src[j] === '[') cls = true; else if (src[j] === ']') cls = false; j++; }
      i = j + 1;
      while (/[a-z]/.test(src[i])) i++;
      lastTok = 'regex';
      continue;
    }
    if (c === "'" || c === '"') {
      let j = i + 1;
      let s = '';
      while (j < src.length && src[j] !== c) { if (src[j] === '\\') { s += src[j + 1]; j += 2; } else s += src[j++]; }
      literal(s, i, false, '');
      pendingKey = s; // a quoted property key ('aria-label': ...), for the ':' after it
      i = j + 1;
      lastTok = 'str';
      continue;
    }
    if (c === '`') {
      // the static parts; ${...} is scanned as code afterwards by recursion on its text
      let j = i + 1;
      let s = '';
      const inner = [];
      while (j < src.length && src[j] !== '`') {
        if (src[j] === '\\') { s += src[j + 1]; j += 2; continue; }
        if (src[j] === '$' && src[j + 1] === '{') {
          let depth = 1;
          let k = j + 2;
          while (k < src.length && depth) { if (src[k] === '{') depth++; else if (src[k] === '}') depth--; k++; }
          inner.push(src.slice(j + 2, k - 1));
          s += '${}';
          j = k;
          continue;
        }
        s += src[j++];
      }
      const m = /^([a-z][A-Za-z]*(?:\.[A-Za-z_]+)*\.)\$\{\}$/.exec(s);
      if (m && namespaces.has(m[1].split('.')[0])) literal(s, i, true, m[1]);
      else literal(s.replace(/\$\{\}/g, ' '), i, true, '');
      for (const code of inner) for (const k of code.matchAll(/(['"])([a-z][A-Za-z]*(?:\.[A-Za-z_]+)+)\1/g)) if (namespaces.has(k[2].split('.')[0])) { used.add(k[2]); if (!(k[2] in en)) bad(`${rel}:${lineOf(i)}: key ${k[2]} is not in en.json`); }
      for (const k of code2(inner)) prefixes.add(k);
      i = j + 1;
      lastTok = 'str';
      continue;
    }
    if (/[A-Za-z_$]/.test(c)) {
      let j = i;
      while (/[\w$]/.test(src[j])) j++;
      lastIdent = src.slice(i, j);
      lastTok = lastIdent;
      i = j;
      continue;
    }
    if (c === '(') {
      stack.push({ kind: /^[A-Za-z_$]/.test(lastTok) && !['if', 'for', 'while', 'switch', 'catch', 'return'].includes(lastTok) ? 'call' : 'paren', name: lastIdent, arg: 0 });
    } else if (c === '{') {
      stack.push({ kind: 'obj', key: '' });
    } else if (c === '[') {
      stack.push({ kind: 'arr' });
    } else if (c === ')' || c === '}' || c === ']') {
      stack.pop();
    } else if (c === ',') {
      const top = stack[stack.length - 1];
      if (top && top.kind === 'call') top.arg++;
      if (top && top.kind === 'obj') top.key = '';
    } else if (c === ':') {
      const top = stack[stack.length - 1];
      if (top && top.kind === 'obj' && !top.key) top.key = lastTok === 'str' ? pendingKey : lastIdent;
    }
    if (!/\s/.test(c)) lastTok = c;
    i++;
  }
}
// dynamic keys of a template inside a template (`${t(`today.lead.${status}`)}`)
function code2(inner) {
  const out = [];
  for (const code of inner) for (const k of code.matchAll(/`([a-z][A-Za-z]*(?:\.[A-Za-z_]+)*\.)\$\{/g)) if (namespaces.has(k[1].split('.')[0])) out.push(k[1]);
  return out;
}
for (const f of files) scan(f);

for (const k of Object.keys(en)) {
  if (!used.has(k) && ![...prefixes].some((p) => k.startsWith(p))) bad(`en: ${k} is used nowhere in src (remove it)`);
}

// ---- 5: the codes the gateway sends ----------------------------------------------------------------
// Every value of the gateway's code enums (gateway/api/openapi.json, the one statement of the shapes) that the
// dashboard renders through a catalogue family has a message there, so a code added at the gateway and
// not to the catalogue fails here (the rendered pages are checked too: tests/screens.mjs reads the codes
// tCode found no message for). The event kinds are the ones WebhookCreate.events lists.
const openapiPath = path.resolve(web, '..', 'gateway', 'api', 'openapi.json');
if (fs.existsSync(openapiPath)) {
  const schemas = JSON.parse(fs.readFileSync(openapiPath, 'utf8')).components.schemas;
  const at = (ref) => ref.split('/').reduce((o, k) => (o == null ? undefined : o[k]), schemas);
  const CODES = {
    mealStatus: ['MealRun/properties/status', 'PlanMeal/properties/status'],
    doseStatus: ['Dose/properties/status'],
    severity: ['Event/properties/severity'],
    jobState: ['CommissioningJob/properties/state'],
    step: ['CommissioningJob/properties/step'],
    obs: ['ObservationKind'],
    weightSource: ['Zone/properties/weight_source'],
    webhookOutcome: ['WebhookDelivery/properties/outcome'],
  };
  for (const [family, refs] of Object.entries(CODES)) {
    for (const ref of refs) {
      const values = (at(ref) || {}).enum;
      if (!values) { bad(`openapi.json: ${ref} has no enum (the codes of ${family}.*)`); continue; }
      for (const v of values) if (!(`${family}.${v}` in en)) bad(`en: no ${family}.${v} for the code ${JSON.stringify(v)} of openapi.json ${ref}`);
    }
  }
  const listed = /an event kind sent when it is raised: ([a-z_, ]+)\./.exec(((at('WebhookCreate/properties/events') || {}).description) || '');
  if (!listed) bad('openapi.json: WebhookCreate.events no longer lists the event kinds ("an event kind sent when it is raised: ...")');
  else for (const k of listed[1].split(',').map((x) => x.trim()).filter(Boolean)) if (!(`eventKind.${k}` in en)) bad(`en: no eventKind.${k} for the event kind ${k} (openapi.json WebhookCreate.events)`);
}

for (const p of problems) console.log(`FAIL  ${p}`);
console.log(`i18n: ${Object.keys(en).length} keys in ${LANGS.join(', ')}, ${files.length} source files, ${problems.length} problems`);
process.exit(problems.length ? 1 : 0);
