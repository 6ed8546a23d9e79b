// Pond map: each pond's zones to scale (rect_m), coloured by the estimated shrimp density (zone
// weight), and its dispensers at position_m coloured by state, with hopper level and dose
// progress; kept current by the live stream.
import { api } from '../api.js';
import { doseButton, pauseButton, refillButton } from '../dialogs.js';
import { fmtNumber, t, tCode } from '../i18n/index.js';
import { grams, h, pct, replace } from '../dom.js';
import { blockingFaults, can, doseTarget, fmtTime, KIND_LABEL, NOTICE_FAULTS, on, pondDispensers, pondZones, ponds, state, stoppedNote, unitKind, zoneName } from '../store.js';

// Light-to-dark blue: low to high density. t in 0..1.
export function heat(level) {
  const x = Math.max(0, Math.min(1, level));
  const l = 95 - x * 55; // lightness 95 % .. 40 %
  const s = 55 + x * 25;
  return `hsl(203 ${s}% ${l}%)`;
}

function bounds(zs, ds) {
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  for (const z of zs) {
    const r = z.rect_m || {};
    if (![r.x, r.y, r.w, r.h].every(Number.isFinite)) continue;
    x0 = Math.min(x0, r.x); y0 = Math.min(y0, r.y); x1 = Math.max(x1, r.x + r.w); y1 = Math.max(y1, r.y + r.h);
  }
  for (const d of ds) {
    const p = d.position_m;
    if (!p || !Number.isFinite(p.x) || !Number.isFinite(p.y)) continue;
    x0 = Math.min(x0, p.x); y0 = Math.min(y0, p.y); x1 = Math.max(x1, p.x); y1 = Math.max(y1, p.y);
  }
  if (!Number.isFinite(x0)) return { x0: 0, y0: 0, x1: 10, y1: 10 };
  return { x0, y0, x1, y1 };
}

const hopperFraction = (d) => {
  const cap = Number(d.hopper_capacity_g);
  const raw = d.state ? d.state.hopper_g : null;
  const g = raw === null || raw === undefined || raw === '' ? NaN : Number(raw); // null: not known yet (no refill recorded)
  if (!(cap > 0) || !Number.isFinite(g)) return null;
  return Math.max(0, Math.min(1, g / cap));
};

function marker(d, r, fs) {
  const kind = unitKind(d);
  const p = d.position_m || { x: 0, y: 0 };
  const s = d.state || {};
  const frac = hopperFraction(d);
  const prog = Math.max(0, Math.min(100, Number(s.progress_pct) || 0));
  const circ = 2 * Math.PI * (r * 1.35);
  const g = h('svg:g', {
    class: ['unit', `kind-${kind}`], testid: `dispenser-${d.id}`, 'data-state': kind, 'data-id': d.id,
    transform: `translate(${p.x} ${p.y})`, tabindex: '0', role: 'button',
    'aria-label': `${d.id}: ${KIND_LABEL[kind]}`,
  },
  h('svg:title', {}, [`${d.id} — ${KIND_LABEL[kind]}`, frac !== null ? t('map.markerHopper', { pct: pct(frac * 100) }) : null, kind === 'feeding' ? t('map.markerDose', { pct: pct(prog) }) : null].filter(Boolean).join(', ')),
  kind === 'feeding' ? h('svg:circle', { class: 'ring-bg', r: r * 1.35, 'stroke-width': r * 0.35 }) : null,
  kind === 'feeding' ? h('svg:circle', {
    class: 'ring', r: r * 1.35, 'stroke-width': r * 0.35, 'stroke-dasharray': `${(circ * prog) / 100} ${circ}`,
    transform: 'rotate(-90)', testid: `map-progress-${d.id}`, 'data-pct': Math.round(prog),
  }) : null,
  h('svg:circle', { class: 'dot', r, 'stroke-width': r * 0.22 }),
  kind === 'faulted' ? h('svg:text', { class: 'glyph', y: r * 0.36, 'font-size': r * 1.1 }, '!') : null,
  kind === 'offline' ? h('svg:text', { class: 'glyph', y: r * 0.36, 'font-size': r * 1.0 }, '×') : null,
  // hopper level bar, right of the marker
  frac !== null ? h('svg:g', { class: 'hopper', transform: `translate(${r * 1.9} ${-r})` },
    h('svg:rect', { class: 'hopper-frame', width: r * 0.6, height: r * 2, 'stroke-width': r * 0.1 }),
    h('svg:rect', { class: ['hopper-fill', frac < 0.15 ? 'low' : ''], y: r * 2 * (1 - frac), width: r * 0.6, height: r * 2 * frac })) : null,
  h('svg:text', { class: 'unit-label', y: r + fs * 1.05, 'font-size': fs * 0.9, 'stroke-width': fs * 0.12 }, d.id));
  return g;
}

function bar(fraction, { testid, cls, label, pctValue }) {
  const f = fraction === null || fraction === undefined ? 0 : Math.max(0, Math.min(1, fraction));
  return h('div', { class: ['bar', cls], testid, 'data-pct': pctValue ?? Math.round(f * 100), role: 'meter', 'aria-valuemin': '0', 'aria-valuemax': '100', 'aria-valuenow': String(Math.round(f * 100)), 'aria-label': label },
    h('div', { class: 'bar-fill', style: { width: `${f * 100}%` } }),
    h('span', { class: 'bar-text' }, label));
}

// The unit's last dose as the gateway recorded it (GET /doses/{id}, or its `dose` message): its grams
// and its time, not only a status. Asked once per dose; the card is drawn again when it comes.
const lastDoses = new Map(); // dose id -> Dose, or null while asked
let onLastDose = () => {};
function lastDose(id) {
  if (id === undefined || id === null) return undefined;
  if (!lastDoses.has(id)) {
    lastDoses.set(id, null);
    api('GET', `/doses/${encodeURIComponent(id)}`).then((r) => { lastDoses.set(id, r); onLastDose(r); }).catch(() => lastDoses.delete(id));
  }
  return lastDoses.get(id) || undefined;
}
function lastDoseText(s, prog) {
  const dose = lastDose(s.dose_id);
  if (dose) {
    const at = fmtTime(dose.finished_at || dose.updated_at || dose.created_at);
    return t('map.lastDose', { id: dose.id, status: tCode('doseStatus', dose.status), delivered: grams(dose.delivered_g), target: grams(dose.target_g), time: at });
  }
  // not known yet: the unit's own word, else its progress (0 % would read as "nothing delivered")
  const st = s.dose_status && s.dose_status !== 'none' && s.dose_status !== '?' ? tCode('doseStatus', s.dose_status) : prog > 0 ? pct(prog) : '';
  return st ? t('map.lastDoseShort', { id: s.dose_id, status: st }) : t('map.lastDoseId', { id: s.dose_id });
}

function unitCard(d) {
  const kind = unitKind(d);
  const s = d.state || {};
  const frac = hopperFraction(d);
  const target = doseTarget(s.dose_id);
  const prog = Number(s.progress_pct) || 0;
  return h('article', { class: ['unit-card', `kind-${kind}`], testid: `unit-card-${d.id}`, 'data-id': d.id, 'data-state': kind },
    h('div', { class: 'unit-card-head' },
      h('span', { class: ['dot-chip', `kind-${kind}`], 'aria-hidden': 'true' }),
      h('strong', { class: 'unit-name' }, d.id),
      h('span', { class: 'muted unit-zone', title: zoneName(d.zone) }, zoneName(d.zone)),
      h('span', { class: 'spacer' }),
      h('span', { class: ['chip', `kind-${kind}`], testid: `unit-state-${d.id}` }, KIND_LABEL[kind])),
    bar(frac, { testid: `hopper-${d.id}`, cls: ['hopper-bar', frac !== null && frac < 0.15 ? 'low' : ''], label: frac === null ? t('map.hopperUnknown') : t('map.hopper', { mass: grams(s.hopper_g), pct: pct(frac * 100) }) }),
    kind === 'feeding' || s.dose_id
      ? bar(prog / 100, {
        testid: `progress-${d.id}`, cls: 'progress-bar', pctValue: Math.round(prog),
        label: kind === 'feeding'
          ? [target ? t('map.doseOf', { id: s.dose_id ?? '?', mass: grams(s.mass_g), target: grams(target) }) : t('map.dose', { id: s.dose_id ?? '?', mass: grams(s.mass_g) }), pct(prog), s.dose_state ? tCode('doseState', s.dose_state) : null].filter(Boolean).join(' · ')
          : lastDoseText(s, prog),
      })
      : null,
    blockingFaults(s).length ? h('p', { class: 'faults', testid: `faults-${d.id}` }, t('map.fault', { faults: blockingFaults(s).map((f) => tCode('fault', f)).join(', ') })) : null,
    (s.faults || []).some((f) => NOTICE_FAULTS.has(f)) ? h('p', { class: 'muted small' }, t('map.unsynced')) : null,
    kind === 'stopped' ? h('p', { class: 'stopped-note', testid: `unit-stopped-${d.id}` }, stoppedNote()) : null,
    h('p', { class: 'unit-meta muted' }, t(s.online === false ? 'map.metaNoAnswer' : 'map.metaUpdated', { mode: tCode('mode', s.mode), time: fmtTime(s.updated_at, { seconds: true }) })),
    h('div', { class: 'unit-actions' },
      h('a', { class: 'btn btn-small', href: `#/live?d=${encodeURIComponent(d.id)}`, testid: `live-open-${d.id}` }, t('map.live')),
      // a blank unit is taken to a configured one on the commissioning page
      s.mode === 'not_configured'
        ? can('operate') && h('a', { class: 'btn btn-small btn-primary', href: `#/commissioning?d=${encodeURIComponent(d.id)}`, testid: `commission-open-${d.id}` }, t('map.commission'))
        : doseButton(d.id, { className: 'btn btn-small' }),
      refillButton(d)));
}

function pondCard(p) {
  const zs = pondZones(p.id);
  const ds = pondDispensers(p.id);
  const b = bounds(zs, ds);
  const pad = Math.max(b.x1 - b.x0, b.y1 - b.y0) * 0.04 + 0.5;
  const vb = [b.x0 - pad, b.y0 - pad, b.x1 - b.x0 + 2 * pad, b.y1 - b.y0 + 2 * pad];
  // Sizes follow the drawing's width, which is what the screen scales: the same on every pond.
  const r = Math.max(0.2, vb[2] * 0.028);
  const fs = vb[2] * 0.04;
  const maxW = Math.max(1e-9, ...zs.map((z) => Number(z.weight) || 0));
  const markers = new Map();
  const svg = h('svg:svg', {
    class: 'pond-svg', viewBox: vb.join(' '), role: 'img', testid: `pond-svg-${p.id}`,
    'aria-label': `${p.name || p.id}: ${t('map.zones', { count: zs.length })}, ${t('map.dispensers', { count: ds.length })}`, preserveAspectRatio: 'xMidYMid meet',
  },
  h('svg:rect', { class: 'pond-water', x: b.x0, y: b.y0, width: b.x1 - b.x0, height: b.y1 - b.y0 }),
  zs.map((z) => {
    const rc = z.rect_m || {};
    const w = Number(z.weight) || 0;
    const dark = w / maxW > 0.6;
    const name = z.name || z.id;
    const weightText = `${pct(w * 100)}${z.weight_source === 'override' ? ` ${t('map.zoneSet')}` : ''}`;
    // the label fits its zone ("Centre third" ran into the next one): smaller type for a long name in
    // a narrow zone, estimated at 0.62 em a character, and clipped to the zone whatever the font
    const room = Math.max(0, (Number(rc.w) || 0) - fs * 1.0);
    const fsName = Math.min(fs, room / Math.max(1, name.length * 0.62));
    const fsWeight = Math.min(fs * 0.9, room / Math.max(1, weightText.length * 0.6));
    const clip = `zone-clip-${String(z.id).replace(/[^A-Za-z0-9_-]/g, '_')}`;
    return h('svg:g', { class: 'zone', testid: `zone-${z.id}`, 'data-weight': w },
      h('svg:clipPath', { id: clip }, h('svg:rect', { x: rc.x, y: rc.y, width: rc.w, height: rc.h })),
      h('svg:rect', { x: rc.x, y: rc.y, width: rc.w, height: rc.h, fill: heat(w / maxW), class: 'zone-rect', 'stroke-width': Math.max(0.05, r * 0.12) },
        h('svg:title', {}, t('map.zoneTitle', { zone: name, pct: pct(w * 100), source: tCode('weightSource', z.weight_source || 'estimate') }))),
      h('svg:g', { 'clip-path': `url(#${clip})` },
        h('svg:text', { class: ['zone-label', dark ? 'on-dark' : ''], x: rc.x + fs * 0.5, y: rc.y + fs * 1.3, 'font-size': fsName, testid: `zone-label-${z.id}` }, name),
        h('svg:text', { class: ['zone-weight', dark ? 'on-dark' : ''], x: rc.x + fs * 0.5, y: rc.y + fs * 1.3 + fsName * 0.3 + fsWeight * 1.1, 'font-size': fsWeight, testid: `zone-pct-${z.id}`, 'data-pct': pct(w * 100) }, weightText)));
  }),
  ds.map((d) => {
    const m = marker(d, r, fs);
    markers.set(d.id, m);
    return m;
  }));
  const cards = new Map(ds.map((d) => [d.id, unitCard(d)]));
  const c = p.conditions || {};
  const el = h('section', { class: 'card pond-card', testid: `pond-${p.id}`, 'data-paused': p.paused ? 'true' : 'false' },
    h('div', { class: 'card-head' },
      h('h2', {}, p.name || p.id),
      p.paused ? h('span', { class: 'chip chip-warn', testid: `paused-${p.id}` }, p.paused_until ? t('common.pausedUntil', { time: fmtTime(p.paused_until) }) : t('common.paused')) : null,
      h('span', { class: 'muted small' }, [
        c.do_mg_l != null ? t('map.do', { value: fmtNumber(c.do_mg_l, 1) }) : null,
        c.temperature_c != null ? `${fmtNumber(c.temperature_c, 1)} °C` : null,
        p.area_m2 ? `${fmtNumber(p.area_m2)} m²` : null,
      ].filter(Boolean).join(' · ')),
      h('span', { class: 'spacer' }),
      pauseButton(p)),
    h('div', { class: 'pond-map' }, svg),
    h('div', { class: 'units' }, [...cards.values()]));
  // Clicking a marker brings its card into view.
  svg.addEventListener('click', (e) => {
    const g = e.target.closest('.unit');
    if (!g) return;
    const card = cards.get(g.dataset.id);
    if (card) {
      card.scrollIntoView({ block: 'nearest', behavior: 'smooth' });
      card.classList.remove('flash');
      void card.offsetWidth;
      card.classList.add('flash');
    }
  });
  svg.addEventListener('keydown', (e) => {
    if ((e.key === 'Enter' || e.key === ' ') && e.target.closest('.unit')) {
      e.preventDefault();
      e.target.dispatchEvent(new MouseEvent('click', { bubbles: true }));
    }
  });
  return {
    el,
    update(d) {
      const old = markers.get(d.id);
      if (old) {
        const m = marker(d, r, fs);
        old.replaceWith(m);
        markers.set(d.id, m);
      }
      const oc = cards.get(d.id);
      if (oc) {
        const nc = unitCard(d);
        oc.replaceWith(nc);
        cards.set(d.id, nc);
      }
      return Boolean(old);
    },
  };
}

function legend() {
  const kinds = ['feeding', 'idle', 'stopped', 'empty', 'faulted', 'offline'];
  return h('div', { class: 'legend', testid: 'map-legend' },
    h('span', { class: 'legend-heat' }, t('map.density'),
      h('span', { class: 'heat-scale' }, [0, 0.25, 0.5, 0.75, 1].map((x) => h('span', { style: { background: heat(x) } }))),
      h('span', { class: 'muted small' }, t('map.lowHigh'))),
    kinds.map((k) => h('span', { class: 'legend-item' }, h('span', { class: ['dot-chip', `kind-${k}`] }), KIND_LABEL[k])));
}

// Finding 5 (issue 14): the first run asks for the hopper levels. The configured units whose content is not
// known yet (no refill recorded, no level from the unit) are listed, each a Refill button, until each is
// recorded. Drawn again only when that list changes (a unit's messages come many times a second, and the
// cards under the prompt must not move for nothing); a unit that does not answer is left out meanwhile.
function hopperPrompt(box) {
  const unknown = can('operate') ? [...state.dispensers.values()].filter((d) => hopperFraction(d) === null && d.state && d.state.mode && d.state.mode !== 'not_configured' && d.state.online !== false) : [];
  const key = unknown.map((d) => d.id).join(' ');
  if (box.dataset.units === key && box.childElementCount) return;
  box.dataset.units = key;
  box.hidden = !unknown.length;
  if (!unknown.length) {
    replace(box);
    return;
  }
  replace(box,
    h('strong', {}, t('map.hopperPromptTitle', { count: unknown.length })),
    h('p', { class: 'muted small' }, t('map.hopperPromptExplain')),
    h('div', { class: 'actions-inline' }, unknown.map((d) => h('span', { testid: `hopper-unknown-${d.id}` },
      refillButton(d, { testid: `hopper-prompt-refill-${d.id}`, label: t('map.hopperPromptRefill', { unit: d.id }) })))));
}

export function render() {
  const el = h('section', { class: 'page page-map', testid: 'page-map' });
  let views = [];
  const prompt = h('section', { class: 'card hopper-prompt', testid: 'hopper-prompt', hidden: true });
  const draw = () => {
    const ps = ponds();
    views = ps.map(pondCard);
    prompt.dataset.units = '-';
    hopperPrompt(prompt);
    replace(el,
      h('div', { class: 'page-head' }, h('h1', {}, t('nav.map')), h('span', { class: 'muted small' }, t('map.dispensers', { count: state.dispensers.size }))),
      prompt,
      legend(),
      ps.length ? h('div', { class: 'ponds' }, views.map((v) => v.el)) : h('p', { class: 'muted' }, t('map.noPonds')));
  };
  draw();
  let pending = null;
  const redraw = () => {
    if (pending) return;
    pending = requestAnimationFrame(() => {
      pending = null;
      draw();
    });
  };
  const cardOf = (d) => {
    if (!views.some((v) => v.update(d))) redraw();
    hopperPrompt(prompt);
  };
  // a last dose's figures came: the card of its unit again
  onLastDose = (dose) => { const d = state.dispensers.get(dose.dispenser); if (d) cardOf(d); };
  const offs = [
    on('dispenser', cardOf),
    on('dose', (dose) => {
      if (dose && dose.id !== undefined && ['delivered', 'aborted', 'failed', 'lost'].includes(dose.status)) {
        lastDoses.set(dose.id, dose);
        onLastDose(dose);
      }
    }),
    on('pond', redraw),
    on('zone', redraw),
    on('farm', redraw),
  ];
  return { el, destroy: () => { offs.forEach((f) => f()); onLastDose = () => {}; if (pending) cancelAnimationFrame(pending); } };
}
