// Pond map: each pond's zones to scale (rect_m), coloured by the estimated shrimp density (zone
// weight), and its dispensers at position_m coloured by state, with hopper level and dose
// progress; kept current by the live stream.
import { doseButton, pauseButton, refillButton } from '../dialogs.js';
import { grams, h, pct, replace } from '../dom.js';
import { blockingFaults, can, doseTarget, fmtTime, KIND_LABEL, NOTICE_FAULTS, on, pondDispensers, pondZones, ponds, state, STOPPED_NOTE, unitKind, zoneName } from '../store.js';

// Light-to-dark blue: low to high density. t in 0..1.
export function heat(t) {
  const x = Math.max(0, Math.min(1, t));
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
  h('svg:title', {}, `${d.id} — ${KIND_LABEL[kind]}${frac !== null ? `, hopper ${Math.round(frac * 100)} %` : ''}${kind === 'feeding' ? `, dose ${Math.round(prog)} %` : ''}`),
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

// After a dose: its status when the unit reports one, else its progress if any (the gateway's
// unit state may carry neither: 0 % would read as "nothing delivered").
function lastDoseNote(s, prog) {
  const st = s.dose_status;
  if (st && st !== 'none' && st !== '?') return `: ${String(st).replace(/_/g, ' ')}`;
  return prog > 0 ? `: ${pct(prog)}` : '';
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
      h('span', { class: 'muted' }, zoneName(d.zone)),
      h('span', { class: 'spacer' }),
      h('span', { class: ['chip', `kind-${kind}`], testid: `unit-state-${d.id}` }, KIND_LABEL[kind])),
    bar(frac, { testid: `hopper-${d.id}`, cls: ['hopper-bar', frac !== null && frac < 0.15 ? 'low' : ''], label: `Hopper ${frac === null ? '—' : `${grams(s.hopper_g)} (${Math.round(frac * 100)} %)`}` }),
    kind === 'feeding' || s.dose_id
      ? bar(prog / 100, { testid: `progress-${d.id}`, cls: 'progress-bar', pctValue: Math.round(prog), label: kind === 'feeding' ? `Dose #${s.dose_id ?? '?'}: ${grams(s.mass_g)}${target ? ` of ${grams(target)}` : ''} · ${pct(prog)}${s.dose_state ? ` · ${s.dose_state}` : ''}` : `Last dose #${s.dose_id}${lastDoseNote(s, prog)}` })
      : null,
    blockingFaults(s).length ? h('p', { class: 'faults', testid: `faults-${d.id}` }, 'Fault: ', blockingFaults(s).map((f) => String(f).replace(/_/g, ' ')).join(', ')) : null,
    (s.faults || []).some((f) => NOTICE_FAULTS.has(f)) ? h('p', { class: 'muted small' }, 'Clock not set by the line yet (time unsynced): it doses.') : null,
    kind === 'stopped' ? h('p', { class: 'stopped-note', testid: `unit-stopped-${d.id}` }, STOPPED_NOTE) : null,
    h('p', { class: 'unit-meta muted' }, `mode ${s.mode ?? '—'} · ${s.online === false ? 'no answer since' : 'updated'} ${fmtTime(s.updated_at, { seconds: true })}`),
    h('div', { class: 'unit-actions' },
      h('a', { class: 'btn btn-small', href: `#/live?d=${encodeURIComponent(d.id)}`, testid: `live-open-${d.id}` }, 'Live'),
      // a blank unit is taken to a configured one on the commissioning page
      s.mode === 'not_configured'
        ? can('operate') && h('a', { class: 'btn btn-small btn-primary', href: `#/commissioning?d=${encodeURIComponent(d.id)}`, testid: `commission-open-${d.id}` }, 'Commission…')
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
    'aria-label': `${p.name || p.id}: ${zs.length} zones, ${ds.length} dispensers`, preserveAspectRatio: 'xMidYMid meet',
  },
  h('svg:rect', { class: 'pond-water', x: b.x0, y: b.y0, width: b.x1 - b.x0, height: b.y1 - b.y0 }),
  zs.map((z) => {
    const rc = z.rect_m || {};
    const w = Number(z.weight) || 0;
    const t = w / maxW;
    return h('svg:g', { class: 'zone', testid: `zone-${z.id}`, 'data-weight': w },
      h('svg:rect', { x: rc.x, y: rc.y, width: rc.w, height: rc.h, fill: heat(t), class: 'zone-rect', 'stroke-width': Math.max(0.05, r * 0.12) },
        h('svg:title', {}, `${z.name || z.id}: ${Math.round(w * 100)} % of the shrimp (${z.weight_source || 'estimate'})`)),
      h('svg:text', { class: ['zone-label', t > 0.6 ? 'on-dark' : ''], x: rc.x + fs * 0.6, y: rc.y + fs * 1.3, 'font-size': fs }, z.name || z.id),
      h('svg:text', { class: ['zone-weight', t > 0.6 ? 'on-dark' : ''], x: rc.x + fs * 0.6, y: rc.y + fs * 2.5, 'font-size': fs * 0.9 },
        `${Math.round(w * 100)} %${z.weight_source === 'override' ? ' (set)' : ''}`));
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
      p.paused ? h('span', { class: 'chip chip-warn', testid: `paused-${p.id}` }, p.paused_until ? `Paused until ${fmtTime(p.paused_until)}` : 'Paused') : null,
      h('span', { class: 'muted small' }, [
        c.do_mg_l != null ? `DO ${c.do_mg_l} mg/l` : null,
        c.temperature_c != null ? `${c.temperature_c} °C` : null,
        p.area_m2 ? `${p.area_m2} m²` : null,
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
    h('span', { class: 'legend-heat' }, 'Shrimp density',
      h('span', { class: 'heat-scale' }, [0, 0.25, 0.5, 0.75, 1].map((t) => h('span', { style: { background: heat(t) } }))),
      h('span', { class: 'muted small' }, 'low → high')),
    kinds.map((k) => h('span', { class: 'legend-item' }, h('span', { class: ['dot-chip', `kind-${k}`] }), KIND_LABEL[k])));
}

export function render() {
  const el = h('section', { class: 'page page-map', testid: 'page-map' });
  let views = [];
  const draw = () => {
    const ps = ponds();
    views = ps.map(pondCard);
    replace(el,
      h('div', { class: 'page-head' }, h('h1', {}, 'Pond map'), h('span', { class: 'muted small' }, `${state.dispensers.size} dispensers`)),
      legend(),
      ps.length ? h('div', { class: 'ponds' }, views.map((v) => v.el)) : h('p', { class: 'muted' }, 'No ponds configured.'));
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
  const offs = [
    on('dispenser', (d) => {
      if (!views.some((v) => v.update(d))) redraw();
    }),
    on('pond', redraw),
    on('zone', redraw),
    on('farm', redraw),
  ];
  return { el, destroy: () => { offs.forEach((f) => f()); if (pending) cancelAnimationFrame(pending); } };
}
