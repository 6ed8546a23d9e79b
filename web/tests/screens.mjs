// Every page of the dashboard in each language at phone and desktop width: a screenshot each, and the
// in-page checks of layout-check.mjs (clipped text, overlap, English left in another language).
// Used by the browser test (e2e.mjs); also runs alone against a running gateway:
//   FEEDER_URL=http://127.0.0.1:8080 FEEDER_SHOTS=/tmp/shots node tests/screens.mjs [en vi es]
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath, pathToFileURL } from 'node:url';
import { englishLeft, layoutProblems } from './layout-check.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const catalogue = (l) => JSON.parse(fs.readFileSync(path.join(here, '..', 'src', 'i18n', `${l}.json`), 'utf8'));
const sameAsEn = JSON.parse(fs.readFileSync(path.join(here, '..', 'src', 'i18n', 'same-as-en.json'), 'utf8'));

// The English messages a language translates: not those it may keep (same-as-en.json), nor one whose
// translation happens to read the same.
export function englishValues(lang) {
  const en = catalogue('en');
  const other = catalogue(lang);
  const out = [];
  for (const [k, v] of Object.entries(en)) {
    if ((sameAsEn[lang] || []).includes(k)) continue;
    const forms = typeof v === 'object' ? Object.values(v) : [v];
    const theirs = new Set(typeof other[k] === 'object' ? Object.values(other[k]) : [other[k]]);
    for (const f of forms) if (!theirs.has(f)) out.push(f);
  }
  return out;
}

// Chooses the language in the header (as a user would) and waits for the page to be drawn in it.
export async function chooseLanguage(page, lang) {
  await page.getByTestId('lang').first().selectOption(lang);
  await page.waitForFunction((l) => document.documentElement.lang === l, lang);
}

// codes reported once (the set in the page keeps growing while the tab lives)
const seenCodes = new Set();

// Every page at every width in `lang`: screenshots <shots>/<prefix>-<lang>-<page>-<width>.png; returns
// {shots, problems: ["vi 390 map: clipped: ..."]}. `screenshot` false only checks.
export async function checkPages(page, { base, shots, prefix, lang, pages, widths, screenshot = true, settleMs = 500 }) {
  const problems = [];
  const values = lang === 'en' ? [] : englishValues(lang);
  let n = 0;
  for (const width of widths) {
    await page.setViewportSize({ width, height: width < 500 ? 844 : 900 });
    for (const p of pages) {
      await page.goto(`${base}/#/${p}`);
      await page.getByTestId(`page-${p}`).waitFor();
      await page.waitForLoadState('networkidle').catch(() => {});
      await page.waitForTimeout(settleMs);
      await page.evaluate(() => window.scrollTo(0, 0));
      if (screenshot) {
        await page.screenshot({ path: path.join(shots, `${prefix}-${lang}-${p}-${width}.png`), fullPage: true });
        n++;
      }
      for (const x of await page.evaluate(layoutProblems)) problems.push(`${lang} ${width} ${p}: ${x}`);
      if (values.length) for (const x of await page.evaluate(englishLeft, values)) problems.push(`${lang} ${width} ${p}: English left: ${x}`);
      // a code the gateway sent that the catalogue has no message for (src/i18n tCode keeps them)
      for (const x of await page.evaluate(() => [...(window.__feederUntranslated || [])])) if (!seenCodes.has(x)) {
        seenCodes.add(x);
        problems.push(`${lang} ${width} ${p}: untranslated code ${x}`);
      }
    }
  }
  return { shots: n, problems };
}

// Alone: sign in as operator, then every page in the languages asked.
if (import.meta.url === pathToFileURL(process.argv[1]).href) {
  const { chromium } = await import('playwright-core');
  const base = (process.env.FEEDER_URL || '').replace(/\/+$/, '');
  const shots = process.env.FEEDER_SHOTS || '/tmp/feeder-screens';
  fs.mkdirSync(shots, { recursive: true });
  const langs = process.argv.slice(2).length ? process.argv.slice(2) : ['en', 'vi', 'es'];
  const pages = (process.env.FEEDER_PAGES || 'map,today,live,history,alarms,actions,commissioning').split(',');
  const browser = await chromium.launch({ executablePath: process.env.FEEDER_CHROMIUM || '/usr/bin/chromium', args: ['--no-sandbox', '--disable-gpu'] });
  const page = await browser.newPage({ viewport: { width: 1280, height: 900 } });
  await page.goto(`${base}/#/signin`);
  await page.getByTestId('signin-token').fill(process.env.FEEDER_OPERATOR_TOKEN || 'demo-operator');
  await page.getByTestId('signin-submit').click();
  await page.getByTestId('page-map').waitFor({ timeout: 20000 });
  let all = [];
  for (const lang of langs) {
    await chooseLanguage(page, lang);
    const r = await checkPages(page, { base, shots, prefix: 'operator', lang, pages, widths: [390, 1280] });
    all = all.concat(r.problems);
  }
  for (const p of all) console.log(p);
  console.log(`screens: ${all.length} problems, shots in ${shots}`);
  await browser.close();
  process.exit(all.length ? 1 : 0);
}
