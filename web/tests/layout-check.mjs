// In-page checks of the browser test (web/tests/e2e.mjs): text that is clipped or overlaps, and English
// catalogue text left on a page in another language. Each function is handed to page.evaluate().

// Problems of the page as it is drawn now, each a line of words:
// - clipped: a visible element with text whose content is wider than its box (scrollWidth > clientWidth + 1),
//   unless it scrolls by design (overflow-x auto/scroll: the nav, wide tables) or it ends in an ellipsis
//   by design and carries its whole text in a title; a date or time field narrower than its value; a
//   placeholder wider than its field; an SVG label wider than its zone; the page wider than the window;
// - overlap: two visible siblings in the page's flow (not absolutely placed, not inline runs of text)
//   whose boxes intersect by more than 1 px each way: cards, chips, buttons, fields, labels, toasts.
export function layoutProblems() {
  const out = [];
  const skip = (e) => e.closest('svg, .uplot, script, style, noscript, dialog:not([open])');
  const visible = (e) => {
    const r = e.getBoundingClientRect();
    if (r.width <= 0 || r.height <= 0) return false;
    const cs = getComputedStyle(e);
    return cs.visibility !== 'hidden' && cs.display !== 'none' && Number(cs.opacity) > 0;
  };
  const name = (e) => {
    const id = e.getAttribute('data-testid');
    const cls = typeof e.className === 'string' && e.className.trim() ? `.${e.className.trim().split(/\s+/).slice(0, 2).join('.')}` : '';
    return `${e.tagName.toLowerCase()}${id ? `[${id}]` : ''}${cls}`;
  };
  const text = (e) => (e.innerText || e.textContent || '').trim().replace(/\s+/g, ' ').slice(0, 60);
  if (document.documentElement.scrollWidth > window.innerWidth + 1) {
    out.push(`clipped: the page is ${document.documentElement.scrollWidth} px wide in a ${window.innerWidth} px window`);
  }
  for (const e of document.body.querySelectorAll('*')) {
    if (skip(e) || !visible(e)) continue;
    if (['INPUT', 'SELECT', 'TEXTAREA', 'OPTION', 'BR', 'IMG', 'CANVAS'].includes(e.tagName)) continue;
    const cs = getComputedStyle(e);
    if (cs.display === 'inline' || cs.display === 'contents') continue;
    if (!text(e)) continue;
    if (['auto', 'scroll'].includes(cs.overflowX)) continue;
    if (e.scrollWidth > e.clientWidth + 1) {
      if (cs.textOverflow === 'ellipsis' && e.getAttribute('title')) continue;
      out.push(`clipped: ${name(e)} "${text(e)}" (${e.scrollWidth} px of text in ${e.clientWidth} px)`);
    }
  }
  // fields: a date or time field narrower than what it shows (its own width, measured on a copy of it
  // with width:auto, which the browser sizes to its content), and a placeholder wider than its field
  const ctx = document.createElement('canvas').getContext('2d');
  for (const f of document.querySelectorAll('input, select')) {
    if (skip(f) || !visible(f) || f.type === 'checkbox' || f.type === 'hidden') continue;
    const cs = getComputedStyle(f);
    const inner = f.clientWidth - parseFloat(cs.paddingLeft) - parseFloat(cs.paddingRight);
    if (['date', 'datetime-local', 'time', 'month', 'week'].includes(f.type)) {
      const copy = f.cloneNode();
      Object.assign(copy.style, { width: 'auto', minWidth: '0', maxWidth: 'none', position: 'absolute', visibility: 'hidden' });
      document.body.append(copy);
      const need = copy.getBoundingClientRect().width;
      copy.remove();
      if (f.getBoundingClientRect().width + 1 < need) out.push(`clipped: the ${f.type} field ${name(f)} is ${Math.round(f.getBoundingClientRect().width)} px wide, its value needs ${Math.round(need)} px`);
    } else if (f.placeholder && !f.value) {
      ctx.font = `${cs.fontStyle} ${cs.fontWeight} ${cs.fontSize} ${cs.fontFamily}`;
      const w = ctx.measureText(f.placeholder).width;
      if (w > inner + 1) out.push(`clipped: the placeholder "${f.placeholder}" of ${name(f)} (${Math.round(w)} px in ${Math.round(inner)} px)`);
    }
  }
  // SVG labels inside their zone (the label of "Centre third" ran into the next zone)
  for (const z of document.querySelectorAll('svg g.zone')) {
    const rect = z.querySelector('rect.zone-rect');
    if (!rect || !visible(rect)) continue;
    const zr = { x: Number(rect.getAttribute('x')), w: Number(rect.getAttribute('width')) };
    for (const tx of z.querySelectorAll('text')) {
      const b = tx.getBBox();
      if (b.x < zr.x - 0.01 || b.x + b.width > zr.x + zr.w + 0.01) out.push(`clipped: the zone label "${tx.textContent}" is wider than its zone`);
    }
  }
  // overlap of siblings in the flow
  const inFlow = (e) => {
    const cs = getComputedStyle(e);
    return !['absolute', 'fixed'].includes(cs.position) && cs.display !== 'inline' && cs.display !== 'contents' && cs.float === 'none';
  };
  for (const parent of document.body.querySelectorAll('*')) {
    if (skip(parent) || parent.children.length < 2 || !visible(parent)) continue;
    const kids = [...parent.children].filter((k) => !skip(k) && visible(k) && inFlow(k));
    const rects = kids.map((k) => k.getBoundingClientRect());
    for (let i = 0; i < kids.length; i++) {
      for (let j = i + 1; j < kids.length; j++) {
        const a = rects[i];
        const b = rects[j];
        const w = Math.min(a.right, b.right) - Math.max(a.left, b.left);
        const hgt = Math.min(a.bottom, b.bottom) - Math.max(a.top, b.top);
        if (w > 1 && hgt > 1) out.push(`overlap: ${name(kids[i])} "${text(kids[i]).slice(0, 30)}" and ${name(kids[j])} "${text(kids[j]).slice(0, 30)}" (${Math.round(w)}×${Math.round(hgt)} px)`);
      }
    }
  }
  // toasts never cover a card
  for (const t of document.querySelectorAll('.toast')) {
    if (!visible(t)) continue;
    const a = t.getBoundingClientRect();
    for (const c of document.querySelectorAll('.card')) {
      if (!visible(c)) continue;
      const b = c.getBoundingClientRect();
      if (Math.min(a.right, b.right) - Math.max(a.left, b.left) > 1 && Math.min(a.bottom, b.bottom) - Math.max(a.top, b.top) > 1) out.push(`overlap: a toast "${text(t)}" covers ${name(c)}`);
    }
  }
  return [...new Set(out)];
}

// English catalogue text on a page in another language (names and ids are marked translate="no"): `values` are the English messages that language
// translates (its same-as-en ones left out), placeholders cut out. A text node, an option, or a title,
// placeholder or aria-label that equals a message, or contains a fragment of several words of one, is
// English left. Text the gateway wrote (its reasons, event texts, prompts) is marked lang="en" by the
// dashboard and is not counted: the gateway speaks English.
export function englishLeft(values) {
  const frags = new Set();
  const whole = new Set();
  for (const v of values) {
    for (const part of String(v).split(/\{\w+\}/)) {
      const p = part.trim().replace(/^[\s·,:;()–—-]+|[\s·,:;()–—-]+$/g, '').trim();
      if (!/\p{L}{2,}/u.test(p)) continue;
      if (p.split(/\s+/).length >= 3) frags.add(p);
      else whole.add(p.toLowerCase());
    }
  }
  const found = new Set();
  const test = (s, where) => {
    const x = String(s || '').trim().replace(/\s+/g, ' ');
    if (!x) return;
    if (whole.has(x.toLowerCase()) || whole.has(x.toLowerCase().replace(/[.…:]+$/, ''))) found.add(`${where}: "${x}"`);
    for (const f of frags) if (x.includes(f)) found.add(`${where}: "${f}" in "${x.slice(0, 80)}"`);
  };
  const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  for (let n = walker.nextNode(); n; n = walker.nextNode()) {
    const el = n.parentElement;
    if (!el || el.closest('[lang="en"], [translate="no"], script, style') || (el.closest('[hidden]') && !el.closest('option'))) continue;
    test(n.textContent, el.tagName.toLowerCase());
  }
  for (const el of document.body.querySelectorAll('[title], [placeholder], [aria-label]')) {
    if (el.closest('[lang="en"], [translate="no"]')) continue;
    for (const a of ['title', 'placeholder', 'aria-label']) if (el.hasAttribute(a)) test(el.getAttribute(a), `${el.tagName.toLowerCase()}@${a}`);
  }
  return [...found];
}
