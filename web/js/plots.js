// uPlot charts over a ColumnRing: one shared time view for a set of plots (follow the live edge,
// pause, or a zoomed range), redrawn from min/max-decimated windows at the plot's pixel width.

export const JOINT_COLORS = ["#1f6feb", "#e8710a", "#2e9d4f"];
export const JOINT_NAMES = ["swing", "boom", "stick"];

// One chart: `series` is [{label, col, stroke, dash}], `col` a ring column index (or a function
// of the selected joint returning one).
export function makeChart(container, { title, unit, series, syncKey, onZoom, height = 190 }) {
  const box = document.createElement("div");
  box.className = "plot";
  const h = document.createElement("h3");
  h.innerHTML = `${title} <small>${unit}</small>`;
  box.append(h);
  const holder = document.createElement("div");
  box.append(holder);
  container.append(box);
  const width = Math.max(300, holder.clientWidth || 460);
  const opts = {
    width, height,
    scales: { x: { time: false } },
    legend: { live: true },
    cursor: { sync: syncKey ? { key: syncKey } : undefined, drag: { x: true, y: false, setScale: false } },
    series: [{ label: "t [s]", value: (u, v) => (v == null ? "—" : v.toFixed(3)) },
      ...series.map((s) => ({ label: s.label, stroke: s.stroke, width: 1.25, dash: s.dash, points: { show: false }, spanGaps: !!s.spanGaps,
        value: (u, v) => (v == null || Number.isNaN(v) ? "—" : fmt(v)) }))],
    axes: [{ label: "t [s]", labelSize: 18, size: 34 }, { size: 58 }],
    hooks: {
      setSelect: [(u) => {
        if (u.select.width < 4) return;
        const t0 = u.posToVal(u.select.left, "x"), t1 = u.posToVal(u.select.left + u.select.width, "x");
        u.setSelect({ left: 0, width: 0, top: 0, height: 0 }, false);
        onZoom?.(t0, t1);
      }],
    },
  };
  const empty = [[], ...series.map(() => [])];
  const u = new uPlot(opts, empty, holder);
  u.over.addEventListener("dblclick", () => onZoom?.(null, null));
  new ResizeObserver(() => {
    const w = Math.floor(holder.clientWidth);
    if (w > 0 && Math.abs(w - u.width) > 2) u.setSize({ width: w, height });
  }).observe(holder);
  return { u, box, series };
}

function fmt(v) {
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(3);
  return v.toPrecision(5);
}

// A set of charts over one ring with one time view.
export class PlotSet {
  constructor(container, ring, { syncKey, span = 30 }) {
    this.container = container;
    this.ring = ring;
    this.syncKey = syncKey;
    this.charts = [];
    this.view = { follow: true, span, t0: 0, t1: 0 };
    this.joint = 0;
    this.dirty = true;
    this.drawHidden = false;  // true: redraw off-screen charts too (benchmarks, tests)
  }

  add(spec) {
    const c = makeChart(this.container, { ...spec, syncKey: this.syncKey, onZoom: (t0, t1) => this.zoom(t0, t1) });
    // Off-screen charts are not redrawn (a laptop shows about half of them): they catch up when
    // scrolled into view.
    c.visible = true;
    new IntersectionObserver(([entry]) => {
      c.visible = entry.isIntersecting;
      if (c.visible) this.dirty = true;
    }).observe(c.box);
    this.charts.push(c);
    return c;
  }

  zoom(t0, t1) {
    if (t0 === null) this.view = { ...this.view, follow: true };
    else this.view = { ...this.view, follow: false, t0: Math.min(t0, t1), t1: Math.max(t0, t1) };
    this.onViewChange?.(this.view);
    this.dirty = true;
  }

  pause(paused) {
    if (paused) this.view = { ...this.view, follow: false, t0: this.ring.tLast - this.view.span, t1: this.ring.tLast };
    else this.view = { ...this.view, follow: true };
    this.dirty = true;
  }

  range() {
    if (this.view.follow) {
      const t1 = this.ring.tLast;
      return [Math.max(this.ring.tFirst, t1 - this.view.span), t1];
    }
    return [this.view.t0, this.view.t1];
  }

  // Redraws every chart (cheap when nothing changed: call at display rate).
  draw() {
    if (!this.ring.size) return;
    if (!this.dirty && !this.view.follow) return;
    const [t0, t1] = this.range();
    for (const c of this.charts) {
      if (!c.visible && !this.drawHidden) continue;
      const cols = c.series.map((s) => (typeof s.col === "function" ? s.col(this.joint) : s.col));
      const ok = cols.every((k) => k >= 0);
      if (!ok) continue;
      const data = this.ring.window(cols, t0, t1, c.u.bbox.width / devicePixelRatio);
      // Not setData(data): its full scale reset costs ~8 ms per plot on a 10 min window; setting
      // x re-ranges the y scales over the new data all the same.
      c.u.batch(() => {
        c.u.setData(data, false);
        c.u.setScale("x", { min: data[0][0], max: data[0][data[0].length - 1] });
      });
    }
    this.dirty = false;
  }
}
