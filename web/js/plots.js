// Scope-grade uPlot charts over a ColumnRing: one shared time view for a set of plots (follow the
// live edge, pause, zoom, pan, fit), redrawn from min/max-decimated windows at the plot's pixel
// width; per plot: y lock / typed y range, two cursors with Δt and Δy, statistics of the raw
// samples in the window, legend toggles, CSV and PNG export, event markers.
//
// API (PlotSet; the live view and the stored runs use it alike):
//   new PlotSet(container, ring, {syncKey, span, stored})  ring: a ColumnRing; span: the follow
//                                 window [s] (Infinity: the whole run); stored: a stored run
//   add({title, unit, series:[{label, col, stroke, dash, spanGaps}]}) -> {u, box, series}
//                                 col: ring column index, or (joint) => index
//   view {follow, span, t0, t1}   the time view; follow: [tLast - span, tLast]
//   zoom(t0, t1)                  a fixed window; zoom(null, null): follow the live edge
//   fit()                         the whole buffered run (the coarse ring reaches back ~2 h)
//   follow()                      = zoom(null, null)
//   pause(bool)                   freeze the current follow window / follow again
//   draw()                        redraw what changed (call at display rate; cheap when idle)
//   dirty, drawHidden             force a redraw; redraw off-screen charts too (benchmarks, tests)
//   onViewChange(view)            called when the view changes (zoom, pan, fit, follow)
//   joint, charts                 the selected joint (for col functions); the charts added
//   setEvents([{t_s, kind, text}]) vertical markers with a short label on every plot; kinds:
//                                 payload, estimator, controller, faults, trajectory, gains, rejected
//   setCursor(t | null)           a playback cursor at sim time t on every plot, the legend showing
//                                 the raw values at t (moves a line, no re-decimation: 30 Hz is fine)
//   setSeriesShown(ci, si, bool)  show/hide series si of chart ci (as its legend entry does)
//   setYRange(ci, [lo, hi] | null) fix chart ci's y range; null: autoscale over the shown series
//   stats(ci) -> [{label, min, max, mean, rms, n}]  raw samples of the shown series in the window
//   cursors(ci) -> {a, b, dt, values:[{label, a, b, dy}]}  the pinned cursors (t [s] or null)
//   setCursors(a, b)              pin cursor A / B at times (null clears)
//   exportCsv(ci) -> string       raw samples of the shown series in the window, header with units
//   exportPng(ci) -> Promise<Blob> the chart's canvas with its title and legend
//   range() -> [t0, t1]           the visible window
//
// Gestures (on a plot): drag = zoom; wheel = zoom about the pointer; shift+drag or drag on the
// time axis = pan; click = cursor A; shift+click (or the "B" toggle + click) = cursor B; double-click
// = follow; keyboard with the plot focused: ← → pan, ↑ / + zoom in, ↓ / - zoom out, f fit,
// l or End follow, Esc clears the cursors.

import { parseNumber } from "./number.js";

export const JOINT_COLORS = ["#1f6feb", "#e8710a", "#2e9d4f"];
export const JOINT_NAMES = ["swing", "boom", "stick"];
export const EVENT_COLORS = {
  payload: "#b58900", estimator: "#d33682", controller: "#00a3a3", faults: "#8b0000",
  trajectory: "#6c8e00", gains: "#7a5230", rejected: "#ff1744",
};
const kClickMs = 230;  // a click waits this long for a double-click

export function fmt(v) {
  if (v == null || Number.isNaN(v)) return "—";
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(3);
  return v.toPrecision(5);
}
const fmtT = (t) => (t == null ? "—" : t.toFixed(3));
const unitOf = (unit) => (unit || "").match(/\[[^\]]*\]/)?.[0] || unit || "";
// Float32 values round-trip with 9 significant digits.
const num = (v) => (Number.isFinite(v) ? String(Number(v.toPrecision(9))) : "");
const csvCell = (s) => (/[",\n]/.test(s) ? `"${s.replace(/"/g, '""')}"` : s);

function el(tag, cls, text) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text != null) e.textContent = text;
  return e;
}

// One chart: `series` is [{label, col, stroke, dash}], `col` a ring column index (or a function
// of the selected joint returning one). `set` is the PlotSet (gestures, values); without it the
// chart only draws.
export function makeChart(container, { title, unit, series, syncKey, onZoom, height = 190, set = null }) {
  const box = el("div", "plot scope");
  box.tabIndex = 0;
  const h = document.createElement("h3");
  h.innerHTML = `${title} <small>${unit}</small>`;
  box.append(h);
  const tools = el("div", "scope-tools");
  const btn = (act, text, tip) => {
    const b = el("button", "", text);
    b.type = "button";
    b.dataset.act = act;
    b.title = tip;
    tools.append(b);
    return b;
  };
  btn("fit", "fit", "whole buffered run (f)");
  if (set?.stored) btn("follow", "all", "the whole run (double-click, l)");
  else btn("follow", "live", "follow the live edge (double-click, l)");
  const lock = btn("ylock", "y lock", "hold the current y range");
  lock.setAttribute("aria-pressed", "false");
  const ymin = el("input");
  const ymax = el("input");
  for (const [i, name] of [[ymin, "y min"], [ymax, "y max"]]) {
    i.type = "text";
    i.inputMode = "decimal";
    i.placeholder = name;
    i.title = i.dataset.tip = `${name} (Enter; empty both: autoscale)`;
    i.dataset.act = name.replace(" ", "");
    i.size = 6;
    tools.append(i);
  }
  const curB = btn("cursorB", "B", "next click sets cursor B (or shift+click)");
  curB.setAttribute("aria-pressed", "false");
  btn("clear", "✕", "clear the cursors (Esc)");
  const statsBtn = btn("stats", "Σ", "statistics of the window (min/max/mean/RMS of the raw samples)");
  statsBtn.setAttribute("aria-pressed", "false");
  btn("csv", "CSV", "the visible window's raw samples of the shown series");
  btn("png", "PNG", "the figure as PNG");
  box.append(tools);
  const holder = el("div", "scope-holder");
  box.append(holder);
  const readout = el("div", "scope-readout", " ");
  box.append(readout);
  const statsTable = el("table", "scope-stats");
  statsTable.hidden = true;
  box.append(statsTable);
  container.append(box);

  const c = { box, series, title, unit, yRange: null, readout, statsTable, tools, cols: [] };
  const width = Math.max(300, holder.clientWidth || 460);
  const opts = {
    width, height,
    scales: {
      x: { time: false },
      y: { range: (u, mn, mx) => c.yRange ? [c.yRange[0], c.yRange[1]]
        : (mn == null ? [0, 1] : uPlot.rangeNum(mn, mx, 0.1, true)) },
    },
    legend: { live: true },
    cursor: {
      sync: syncKey ? { key: syncKey, setSeries: false } : undefined,
      drag: { x: true, y: false, setScale: false },
      // Double-click is ours (follow), not uPlot's x autoscale.
      bind: { dblclick: () => null },
      points: { show: false },
    },
    series: [{ label: "t [s]", value: (u, v) => fmtT(set?.legendTime(c, v) ?? v) },
      ...series.map((s, k) => ({ label: s.label, stroke: s.stroke, width: 1, dash: s.dash, points: { show: false }, spanGaps: !!s.spanGaps,
        value: (u, v, sidx, idx) => fmt(set ? set.legendValue(c, k, v, idx) : v) }))],
    axes: [{ label: "t [s]", labelSize: 18, size: 34 }, { size: 58 }],
    hooks: {
      setSelect: [(u) => {
        // Only the plot the drag started on zooms: the synced plots get the selection too, and
        // an off-screen plot never drawn has no x scale (posToVal: NaN) — that blanked every plot.
        const own = set ? set._dragChart === c : true;
        const w = u.select.width, left = u.select.left;
        u.setSelect({ left: 0, width: 0, top: 0, height: 0 }, false);
        if (!own || w < 4) return;
        const t0 = u.posToVal(left, "x"), t1 = u.posToVal(left + w, "x");
        if (Number.isFinite(t0) && Number.isFinite(t1)) onZoom?.(t0, t1);
      }],
      draw: [(u) => set?.decorate(c)],
      setSeries: [() => set?.seriesChanged(c)],
    },
  };
  const empty = [[], ...series.map(() => [])];
  const u = new uPlot(opts, empty, holder);
  c.u = u;
  u.root.querySelectorAll(".u-legend .u-series").forEach((tr, i) => { if (i) tr.title = "click: hide / show this series"; });
  // Cursor lines (DOM, so moving them redraws nothing): A, B, and the playback cursor.
  c.lines = {};
  for (const k of ["a", "b", "play"]) {
    const line = el("div", `scope-line scope-line-${k}`);
    line.hidden = true;
    u.over.append(line);
    c.lines[k] = line;
  }
  new ResizeObserver(() => {
    const w = Math.floor(holder.clientWidth);
    if (w > 0 && Math.abs(w - u.width) > 2) {
      u.setSize({ width: w, height });
      if (set) { set.dirty = true; set.requestDraw(); }
    }
  }).observe(holder);
  return c;
}

// A set of charts over one ring with one time view.
export class PlotSet {
  constructor(container, ring, { syncKey, span = 30, stored = false }) {
    this.container = container;
    this.stored = stored;  // a stored run: "follow" is the whole run
    this.ring = ring;
    this.syncKey = syncKey;
    this.charts = [];
    this.view = { follow: true, span, t0: 0, t1: 0 };
    this.joint = 0;
    this.dirty = true;
    this.drawHidden = false;  // true: redraw off-screen charts too (benchmarks, tests)
    this.events = [];
    this.playT = null;
    this.cur = { a: null, b: null };
    this.hovering = false;
    this._raf = 0;
    this._last = null;  // what the last draw showed
    // Following the live edge, a redraw waits until the edge moved a pixel and at most
    // maxFollowHz a second (6: every 3rd frame of the page's 15 Hz loop; the sub-pixel motion is
    // invisible; a full 10 min window redraws ~1 Hz).
    this.maxFollowHz = 6;
    this._lastFollow = { wall: -Infinity, t: -Infinity };
  }

  add(spec) {
    const c = makeChart(this.container, { ...spec, syncKey: this.syncKey, set: this, onZoom: (t0, t1) => this.zoom(t0, t1) });
    // Off-screen charts are not redrawn (a laptop shows about half of them): they catch up when
    // scrolled into view.
    c.visible = true;
    c.box.dataset.chart = String(this.charts.length);
    c.box.scope = { chart: c, set: this };  // for tests and the console: the chart and its set
    new IntersectionObserver(([entry]) => {
      c.visible = entry.isIntersecting;
      if (c.visible) { this.dirty = true; this.requestDraw(); }
    }).observe(c.box);
    this.charts.push(c);
    this.wire(c);
    return c;
  }

  // --- the time view ---

  zoom(t0, t1) {
    if (t0 === null || t0 === undefined) this.view = { ...this.view, follow: true };
    else {
      if (!Number.isFinite(t0) || !Number.isFinite(t1)) return;
      let a = Math.min(t0, t1), b = Math.max(t0, t1);
      if (b - a < 1e-3) { const m = (a + b) / 2; a = m - 5e-4; b = m + 5e-4; }
      this.view = { ...this.view, follow: false, t0: a, t1: b };
    }
    this.onViewChange?.(this.view);
    this.dirty = true;
    this.requestDraw();
  }

  fit() {
    if (!this.ring.size) return;
    this.zoom(this.ring.tStart, this.ring.tLast);
  }

  follow() { this.zoom(null, null); }

  pause(paused) {
    if (paused) {
      const [t0, t1] = this.range();  // the window on screen (never before the run's start)
      this.view = { ...this.view, follow: false, t0, t1 };
    }
    else this.view = { ...this.view, follow: true };
    this.dirty = true;
    this.requestDraw();
  }

  range() {
    if (this.view.follow) {
      const t1 = this.ring.tLast;
      return [Math.max(this.ring.tStart, t1 - this.view.span), t1];
    }
    return [this.view.t0, this.view.t1];
  }

  // Pans the window by `frac` of its span (negative: back in time).
  pan(frac) {
    const [t0, t1] = this.range();
    const d = (t1 - t0) * frac;
    this.zoom(t0 + d, t1 + d);
  }

  // Zooms by `factor` (< 1: in) about time tp (default the centre).
  zoomBy(factor, tp) {
    const [t0, t1] = this.range();
    if (tp == null || !Number.isFinite(tp)) tp = (t0 + t1) / 2;
    this.zoom(tp - (tp - t0) * factor, tp + (t1 - tp) * factor);
  }

  requestDraw() {
    if (this._raf) return;
    this._raf = requestAnimationFrame(() => { this._raf = 0; this.draw(); });
  }

  // Redraws the charts whose window, data or size changed (cheap when nothing changed: call at
  // display rate).
  draw() {
    // The ring was cleared (a new run): follow it, drop the cursors.
    if (this.ring.total < (this._total ?? 0)) {
      this.view = { ...this.view, follow: true };
      this.cur = { a: null, b: null };
      this.dirty = true;
      this.onViewChange?.(this.view);
    }
    this._total = this.ring.total;
    if (!this.ring.size) return;
    const [t0, t1] = this.range();
    // A fixed window redraws only when its samples changed (new ones inside it, old ones evicted),
    // not for every sample arriving after it (a paused or zoomed view is idle).
    let key;
    if (this.view.follow) key = `${t0}|${t1}|${this.ring.total}|${this.joint}`;
    else {
      const r = this.ring.source(t0);
      key = `${t0}|${t1}|${r === this.ring ? "f" : "c"}|${r.lowerBound(t0)}|${r.lowerBound(t1 + 1e-12)}|${this.joint}`;
    }
    if (!this.dirty && key === this._last) return;
    const now = performance.now();
    if (!this.dirty && this.view.follow) {
      const w = this.charts[0]?.u.bbox.width / devicePixelRatio || 400;
      if (now - this._lastFollow.wall < 1000 / this.maxFollowHz - 4 || t1 - this._lastFollow.t < (t1 - t0) / w) return;
    }
    if (this.view.follow) this._lastFollow = { wall: now, t: t1 };
    for (const c of this.charts) {
      if (!c.visible && !this.drawHidden) { c.stale = true; continue; }
      if (!this.dirty && !c.stale && c.key === key) continue;
      this.drawChart(c, t0, t1);
      c.key = key;
      c.stale = false;
    }
    this._last = key;
    this.dirty = false;
  }

  colsOf(c) {
    return c.series.map((s) => (typeof s.col === "function" ? s.col(this.joint) : s.col));
  }

  drawChart(c, t0, t1) {
    const cols = this.colsOf(c);
    c.cols = cols;
    if (!cols.every((k) => k >= 0)) return;
    const data = this.ring.window(cols, t0, t1, c.u.bbox.width / devicePixelRatio);
    // Not setData(data): its full scale reset costs ~8 ms per plot on a 10 min window; setting
    // x re-ranges the y scales over the new data all the same.
    const n = data[0].length;
    c.u.batch(() => {
      c.u.setData(data, false);
      c.u.setScale("x", n ? { min: Math.min(t0, data[0][0]), max: Math.max(t1, data[0][n - 1]) } : { min: t0, max: t1 });
    });
    if (!c.statsTable.hidden) this.renderStats(c);
    this.renderReadout(c);
  }

  // --- per chart state ---

  setSeriesShown(ci, si, shown) {
    const c = this.charts[ci];
    if (c.u.series[si + 1].show !== shown) c.u.setSeries(si + 1, { show: shown });
  }

  seriesChanged(c) {
    c.key = null;
    this.dirty = true;
    this.requestDraw();
  }

  setYRange(ci, range, { keepInputs = false } = {}) {
    const c = this.charts[ci];
    c.yRange = range && Number.isFinite(range[0]) && Number.isFinite(range[1]) && range[1] > range[0] ? [range[0], range[1]] : null;
    const lock = c.tools.querySelector("[data-act=ylock]");
    lock.setAttribute("aria-pressed", String(!!c.yRange));
    if (!keepInputs) {
      const [i0, i1] = c.tools.querySelectorAll("input");
      i0.value = c.yRange ? fmt(c.yRange[0]) : "";
      i1.value = c.yRange ? fmt(c.yRange[1]) : "";
    }
    c.u.setScale("y", { min: c.yRange ? c.yRange[0] : null, max: c.yRange ? c.yRange[1] : null });
    c.key = null;
    this.dirty = true;
    this.requestDraw();
  }

  shownSeries(c) {
    const cols = this.colsOf(c);
    return c.series.map((s, k) => ({ s, k, col: cols[k] })).filter(({ k, col }) => c.u.series[k + 1].show && col >= 0);
  }

  stats(ci) {
    const c = this.charts[ci];
    const [t0, t1] = this.range();
    return this.shownSeries(c).map(({ s, col }) => ({ label: s.label, ...this.ring.stats(col, t0, t1) }));
  }

  exportCsv(ci) {
    const c = this.charts[ci];
    const [t0, t1] = this.range();
    const shown = this.shownSeries(c);
    const unit = unitOf(c.unit);
    const { t, ys } = this.ring.slice(shown.map((x) => x.col), t0, t1);
    const lines = [["t [s]", ...shown.map(({ s }) => `${s.label} ${unit}`.trim())].map(csvCell).join(",")];
    for (let k = 0; k < t.length; k++) {
      let line = String(t[k]);
      for (const y of ys) line += "," + num(y[k]);
      lines.push(line);
    }
    return lines.join("\n") + "\n";
  }

  exportPng(ci) {
    const c = this.charts[ci], u = c.u, src = u.ctx.canvas, dpr = devicePixelRatio || 1;
    const title = c.box.querySelector("h3").textContent.trim();
    const font = (px, w = 400) => `${w} ${Math.round(px * dpr)}px system-ui, sans-serif`;
    const out = document.createElement("canvas");
    const m = out.getContext("2d");
    // Legend entries (shown series only), wrapped to the canvas width.
    m.font = font(11);
    const pad = 8 * dpr, sw = 16 * dpr, rowH = 16 * dpr;
    const items = this.shownSeries(c).map(({ s }) => ({ s, w: sw + 4 * dpr + m.measureText(s.label).width + 12 * dpr }));
    let x = pad, rows = 1;
    for (const it of items) {
      if (x + it.w > src.width - pad && x > pad) { rows++; x = pad; }
      it.x = x; it.row = rows - 1; x += it.w;
    }
    const headH = 22 * dpr, legH = rows * rowH + 6 * dpr;
    out.width = src.width;
    out.height = headH + src.height + legH;
    m.fillStyle = "#fff";
    m.fillRect(0, 0, out.width, out.height);
    m.fillStyle = "#111";
    m.font = font(13, 600);
    m.textBaseline = "middle";
    m.fillText(title, pad, headH / 2);
    m.drawImage(src, 0, headH);
    m.font = font(11);
    for (const it of items) {
      const y = headH + src.height + 3 * dpr + it.row * rowH + rowH / 2;
      m.strokeStyle = it.s.stroke;
      m.lineWidth = 2 * dpr;
      m.setLineDash((it.s.dash || []).map((d) => d * dpr));
      m.beginPath(); m.moveTo(it.x, y); m.lineTo(it.x + sw, y); m.stroke();
      m.fillStyle = "#111";
      m.fillText(it.s.label, it.x + sw + 4 * dpr, y);
    }
    return new Promise((resolve, reject) => out.toBlob((b) => (b ? resolve(b) : reject(new Error("toBlob failed"))), "image/png"));
  }

  // --- events and cursors ---

  setEvents(list) {
    this.events = (list || []).filter((e) => e && Number.isFinite(e.t_s)).sort((a, b) => a.t_s - b.t_s);
    for (const c of this.charts) c.u.redraw(false, false);
  }

  setCursor(t) {
    this.playT = t == null || !Number.isFinite(t) ? null : t;
    for (const c of this.charts) {
      this.placeLine(c, "play", this.playT);
      if (!this.hovering && (c.visible || this.drawHidden)) {
        c.u.setLegend({ idx: this.playT == null || !c.u.data[0].length ? null : c.u.valToIdx(this.playT) }, false);
      }
    }
  }

  setCursors(a, b) {
    this.cur = { a: a ?? null, b: b ?? null };
    for (const c of this.charts) { this.placeLines(c); this.renderReadout(c); }
  }

  cursors(ci) {
    const c = this.charts[ci], { a, b } = this.cur;
    const values = this.shownSeries(c).map(({ s, col }) => {
      const va = a == null ? null : this.ring.valueAt(col, a), vb = b == null ? null : this.ring.valueAt(col, b);
      return { label: s.label, a: va, b: vb, dy: va == null || vb == null ? null : vb - va };
    });
    return { a, b, dt: a == null || b == null ? null : b - a, values };
  }

  // The legend shows raw ring values: at the playback cursor, or at the hovered point's time.
  legendTime(c, tHover) {
    return !this.hovering && this.playT != null ? this.playT : tHover;
  }

  legendValue(c, k, v, idx) {
    const u = c.u;
    const t = !this.hovering && this.playT != null ? this.playT : (idx == null ? null : u.data[0][idx]);
    const col = c.cols[k];
    if (t == null || col == null || col < 0) return v;
    return this.ring.valueAt(col, t);
  }

  placeLine(c, k, t) {
    const line = c.lines[k], u = c.u;
    const x = t == null || u.scales.x.min == null ? NaN : u.valToPos(t, "x");
    if (!Number.isFinite(x) || x < 0 || x > u.bbox.width / devicePixelRatio) { if (!line.hidden) line.hidden = true; return; }
    if (line.hidden) line.hidden = false;
    const tr = `translateX(${Math.round(x)}px)`;
    if (line.style.transform !== tr) line.style.transform = tr;
  }

  placeLines(c) {
    this.placeLine(c, "a", this.cur.a);
    this.placeLine(c, "b", this.cur.b);
    this.placeLine(c, "play", this.playT);
  }

  // After every paint of a chart: the event markers (on the canvas) and the cursor lines.
  decorate(c) {
    const u = c.u, ctx = u.ctx, { left, top, width, height } = u.bbox;
    const x0 = u.scales.x.min, x1 = u.scales.x.max;
    if (this.events.length && x0 != null) {
      const dpr = devicePixelRatio || 1;
      ctx.save();
      ctx.font = `${Math.round(10 * dpr)}px system-ui, sans-serif`;
      ctx.textBaseline = "top";
      let lastRight = -Infinity;  // labels that would overlap the previous one are left out
      for (const e of this.events) {
        if (e.t_s < x0 || e.t_s > x1) continue;
        const x = Math.round(u.valToPos(e.t_s, "x", true)) + 0.5;
        const color = EVENT_COLORS[e.kind] || "#444";
        ctx.strokeStyle = color;
        ctx.lineWidth = 2 * dpr;
        ctx.setLineDash([4 * dpr, 3 * dpr]);
        ctx.beginPath(); ctx.moveTo(x, top); ctx.lineTo(x, top + height); ctx.stroke();
        const label = String(e.text || e.kind).slice(0, 16), w = ctx.measureText(label).width;
        let lx = x + 3 * dpr;
        if (lx + w > left + width) lx = x - 3 * dpr - w;
        if (lx > lastRight + 4 * dpr && lx >= left) {
          ctx.fillStyle = color;
          ctx.fillText(label, lx, top + 2 * dpr);
          lastRight = lx + w;
        }
      }
      ctx.restore();
    }
    this.placeLines(c);
  }

  renderReadout(c) {
    const { a, b, dt, values } = this.cursors(this.charts.indexOf(c));
    if (a == null && b == null) { if (c.readout.textContent !== " ") { c.readout.textContent = " "; c.readout.title = ""; } return; }
    let text = `A ${fmtT(a)} s`;
    if (b != null) text += ` · B ${fmtT(b)} s`;
    if (dt != null) text += ` · Δt ${fmt(dt)} s · Δy ` + values.map((v) => `${v.label} ${fmt(v.dy)}`).join(", ");
    else text += " · " + values.map((v) => `${v.label} ${fmt(v.a ?? v.b)}`).join(", ");
    if (c.readout.textContent !== text) { c.readout.textContent = text; c.readout.title = text; }
  }

  renderStats(c) {
    const rows = this.stats(this.charts.indexOf(c));
    const unit = unitOf(c.unit);
    c.statsTable.innerHTML = `<tr><th>${unit}</th><th>min</th><th>max</th><th>mean</th><th>RMS</th><th>n</th></tr>` +
      rows.map((r) => `<tr><td>${r.label.replace(/</g, "&lt;")}</td><td>${fmt(r.min)}</td><td>${fmt(r.max)}</td><td>${fmt(r.mean)}</td>` +
        `<td>${fmt(r.rms)}</td><td>${r.n}${r.coarse ? "*" : ""}</td></tr>`).join("");
  }

  // --- gestures ---

  wire(c) {
    const u = c.u, over = u.over, ci = () => this.charts.indexOf(c);
    const tAt = (clientX) => u.posToVal(clientX - over.getBoundingClientRect().left, "x");
    let down = null;
    const pending = new Set();  // clicks waiting to see if they become a double-click
    const startPan = (e) => {
      e.preventDefault();
      e.stopPropagation();
      const [t0, t1] = this.range(), x0 = e.clientX, w = over.clientWidth || 1;
      const move = (m) => { const d = ((m.clientX - x0) / w) * (t1 - t0); this.zoom(t0 - d, t1 - d); };
      const up = () => { window.removeEventListener("mousemove", move); window.removeEventListener("mouseup", up); };
      window.addEventListener("mousemove", move);
      window.addEventListener("mouseup", up);
    };
    // Capture on the root: runs before uPlot's own mousedown on .u-over.
    u.root.addEventListener("mousedown", (e) => {
      if (e.button !== 0) return;
      c.box.focus({ preventScroll: true });
      if (!over.contains(e.target)) return;
      down = { x: e.clientX, y: e.clientY, shift: e.shiftKey };
      if (e.shiftKey) { startPan(e); return; }
      this._dragChart = c;
    }, true);
    const xAxis = u.root.querySelector(".u-axis");
    if (xAxis) {
      xAxis.classList.add("scope-xaxis");
      xAxis.title = "drag to pan";
      xAxis.addEventListener("mousedown", (e) => { if (e.button === 0) startPan(e); });
    }
    window.addEventListener("mouseup", (e) => {
      if (!down) return;
      const d = down;
      down = null;
      if (Math.abs(e.clientX - d.x) > 3 || Math.abs(e.clientY - d.y) > 3) return;  // a drag
      if (!over.contains(e.target)) return;
      const t = tAt(e.clientX), toB = d.shift || c.tools.querySelector("[data-act=cursorB]").getAttribute("aria-pressed") === "true";
      const timer = setTimeout(() => {
        pending.delete(timer);
        if (toB) this.setCursors(this.cur.a, t); else this.setCursors(t, this.cur.b);
      }, kClickMs);
      pending.add(timer);
    });
    over.addEventListener("dblclick", (e) => { for (const p of pending) clearTimeout(p); pending.clear(); e.preventDefault(); this.follow(); });
    over.addEventListener("wheel", (e) => {
      e.preventDefault();
      const f = Math.pow(1.2, Math.max(-5, Math.min(5, e.deltaY / 100)));
      this.zoomBy(f, tAt(e.clientX));
    }, { passive: false });
    over.addEventListener("mouseenter", () => { this.hovering = true; });
    over.addEventListener("mouseleave", () => { this.hovering = false; if (this.playT != null) this.setCursor(this.playT); });
    c.box.addEventListener("keydown", (e) => {
      if (e.target.tagName === "INPUT") return;
      const k = e.key;
      if (k === "ArrowLeft" || k === "ArrowRight") this.pan((k === "ArrowLeft" ? -1 : 1) * (e.shiftKey ? 0.5 : 0.1));
      else if (k === "ArrowUp" || k === "+" || k === "=") this.zoomBy(1 / 1.5);
      else if (k === "ArrowDown" || k === "-") this.zoomBy(1.5);
      else if (k === "f") this.fit();
      else if (k === "l" || k === "End") this.follow();
      else if (k === "Escape") this.setCursors(null, null);
      else return;
      e.preventDefault();
    });
    c.tools.addEventListener("click", async (e) => {
      const act = e.target.closest("button")?.dataset.act;
      if (!act) return;
      const b = e.target.closest("button");
      if (act === "fit") this.fit();
      else if (act === "follow") this.follow();
      else if (act === "ylock") this.setYRange(ci(), c.yRange ? null : [u.scales.y.min, u.scales.y.max]);
      else if (act === "cursorB") b.setAttribute("aria-pressed", String(b.getAttribute("aria-pressed") !== "true"));
      else if (act === "clear") this.setCursors(null, null);
      else if (act === "stats") {
        c.statsTable.hidden = !c.statsTable.hidden;
        b.setAttribute("aria-pressed", String(!c.statsTable.hidden));
        if (!c.statsTable.hidden) this.renderStats(c);
      } else if (act === "csv") download(new Blob([this.exportCsv(ci())], { type: "text/csv" }), `${slug(c.title)}.csv`);
      else if (act === "png") download(await this.exportPng(ci()), `${slug(c.title)}.png`);
    });
    c.tools.addEventListener("change", (e) => {
      if (e.target.tagName !== "INPUT") return;
      const [i0, i1] = c.tools.querySelectorAll("input");
      // An empty bound keeps the current one; both empty: autoscale. A bound that is not a
      // number, or a min not below the max, is refused at its box and changes nothing.
      if (i0.value.trim() === "" && i1.value.trim() === "") {
        for (const i of [i0, i1]) refuse(i, null);
        this.setYRange(ci(), null, { keepInputs: true });
        return;
      }
      const cur = [u.scales.y.min, u.scales.y.max];
      const [lo, hi] = [i0, i1].map((i, k) => {
        if (i.value.trim() === "") return { value: cur[k] };
        return parseNumber(i.value);
      });
      refuse(i0, lo.error ?? null);
      refuse(i1, hi.error ?? null);
      if (lo.error || hi.error) return;
      if (!(lo.value < hi.value)) {
        for (const i of [i0, i1]) refuse(i, `y min (${lo.value}) must be below y max (${hi.value})`);
        return;
      }
      this.setYRange(ci(), [lo.value, hi.value], { keepInputs: true });
    });
  }
}

// Marks a y-range box refused (its reason in the tooltip and for screen readers) or clears it.
function refuse(input, why) {
  input.setAttribute("aria-invalid", String(!!why));
  input.title = why || input.dataset.tip || "";
}

function slug(s) { return String(s).toLowerCase().replace(/[^a-z0-9]+/g, "_").replace(/^_|_$/g, "") || "plot"; }

function download(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}
