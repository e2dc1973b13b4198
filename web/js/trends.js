// Health trends (GET /api/trends): per indicator (human name and unit) the values over runs,
// the plant's truth where the store knows it, the EWMA with its control limits, the CUSUM with
// its decision interval, the flagged (out-of-control) runs, and the runs whose experiment
// settings changed (a step there is a change of experiment, not of health). Readable from the
// first run: until the baseline exists the chart says how many of its runs there are.

import { api } from "./api.js";
import { esc } from "./history.js";

export class TrendsView {
  constructor(root) {
    this.root = root;
    this.summary = root.querySelector("#trends-summary");
    this.plots = root.querySelector("#trend-plots");
    this.shown = null;  // indicator names the user picked; null: the flagged ones
    this.summary.addEventListener("click", (e) => {
      const name = e.target.dataset?.indicator;
      if (!name) return;
      this.shown = this.shown ? (this.shown.includes(name) ? this.shown.filter((n) => n !== name) : [...this.shown, name]) : [name];
      this.render();
    });
  }

  async refresh() {
    this.data = await api("GET", "/api/trends");
    this.render();
  }

  render() {
    const d = this.data;
    // Out-of-control indicators first, the earliest flagged first: where a fault shows first.
    const first = (i) => (i.flagged_runs?.length ? i.flagged_runs[0] : Infinity);
    const ind = d.indicators.filter((i) => i.values.length)
      .map((i, k) => [i, k]).sort((a, b) => first(a[0]) - first(b[0]) || a[1] - b[1]).map(([i]) => i);
    const o = d.options;
    this.root.querySelector("#trends-info").textContent = d.run_count === 0
      ? "No completed runs yet: each completed run adds a point to every indicator (start one in the Live view, or queue a batch with POST /api/experiments)."
      : `${d.run_count} completed run${d.run_count > 1 ? "s" : ""}. Baseline: the first ${o.baseline} runs` +
        (d.run_count <= o.baseline ? ` (${d.run_count} of ${o.baseline} so far: the control limits appear with the ${o.baseline + 1}th run)` : "") +
        `; EWMA λ = ${o.lambda} with ±${o.L}σ limits; CUSUM k = ${o.k}σ, h = ${o.h}σ. ` +
        "Dotted vertical lines: runs whose experiment settings changed. Click an indicator to show or hide it.";
    this.summary.replaceChildren(...ind.map((i) => {
      const b = document.createElement("button");
      b.className = `trend-chip ${i.status}`;
      b.dataset.indicator = i.indicator;
      b.textContent = label(i) + (i.flagged_runs?.length ? ` (${i.flagged_runs.length} flagged)` : "");
      b.title = `${i.indicator}: ${statusText(i, o)}`;
      return b;
    }));
    const flagged = ind.filter((i) => i.status === "out_of_control").map((i) => i.indicator);
    const names = this.shown ?? (flagged.length ? flagged : ind.slice(0, 2).map((i) => i.indicator));
    this.plots.replaceChildren();
    for (const i of ind.filter((x) => names.includes(x.indicator))) this.chart(i);
  }

  chart(i) {
    const d = this.data, o = d.options;
    const box = document.createElement("div");
    box.className = "plot trend";
    box.dataset.indicator = i.indicator;
    const flagged = new Set(i.flagged_runs || []);
    box.innerHTML = `<h3>${esc(label(i))} <small>${esc(statusText(i, o))}</small></h3>` +
      (flagged.size ? `<p class="flagged-list">flagged runs: ${[...flagged].map((r) => `<span class="flagged-run">${r}</span>`).join(", ")}</p>` : "");
    this.plots.append(box);
    const order = i.runs.map((r, k) => [r, k]).sort((a, b) => a[0] - b[0]);
    const x = order.map(([r]) => r);
    const pick = (arr) => order.map(([, k]) => (arr ? arr[k] : null));
    const has = !!i.ewma;
    const changes = x.filter((r) => d.runs?.[r]?.config_changes?.length);
    const width = Math.max(300, box.clientWidth - 12 || 460);
    const runAxis = { label: "run id", labelSize: 18, size: 34, incrs: [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000],
      values: (u, ticks) => ticks.map((t) => (Number.isInteger(t) ? String(t) : "")) };
    const base = { width, height: 180, scales: { x: { time: false, range: (u, lo, hi) => [lo - 0.5, hi + 0.5] } },
      axes: [runAxis, { size: 58, label: i.unit, labelSize: 16 }],
      plugins: [configMarks(changes, d.runs)] };
    const value = pick(i.values);
    const series = [{ label: "run", value: (u, v) => (v == null ? "—" : String(v)) },
      { label: `value [${i.unit}]`, stroke: "#1f6feb", width: 1, points: { show: true, size: 5 } }];
    const data = [x, value];
    if (i.truth) {
      series.push({ label: "plant's truth", stroke: "#5f6b7a", dash: [5, 4], width: 1, points: { show: false } });
      data.push(pick(i.truth));
    }
    if (has) {
      series.push({ label: "EWMA", stroke: "#e8710a", width: 1.5, points: { show: false } },
        { label: "lower limit", stroke: "#c62828", dash: [5, 4], width: 1, points: { show: false } },
        { label: "upper limit", stroke: "#c62828", dash: [5, 4], width: 1, points: { show: false } },
        { label: "flagged", stroke: "transparent", points: { show: true, size: 9, stroke: "#c62828", fill: "#c62828" } });
      data.push(pick(i.ewma.values), x.map(() => i.ewma.lower), x.map(() => i.ewma.upper),
        x.map((r, k) => (flagged.has(r) ? value[k] : null)));
    }
    const holder = document.createElement("div");
    box.append(holder);
    new uPlot({ ...base, series }, data, holder);
    if (has && i.cusum) {
      const h = i.cusum.h;  // C+, C- and h are in baseline sigmas
      const c = document.createElement("div");
      box.append(c);
      new uPlot({ ...base, height: 120, axes: [runAxis, { size: 58, label: "σ", labelSize: 16 }], series: [{ label: "run" },
        { label: "CUSUM C+ [σ]", stroke: "#6e40c9", points: { show: false } },
        { label: "CUSUM C− [σ]", stroke: "#2e9d4f", points: { show: false } },
        { label: "decision interval h", stroke: "#c62828", dash: [5, 4], points: { show: false } }] },
      [x, pick(i.cusum.upper), pick(i.cusum.lower), x.map(() => h)], c);
    }
  }
}

const label = (i) => `${i.label || i.indicator.replace(/_/g, " ")}${i.unit ? ` [${i.unit}]` : ""}`;

function statusText(i, o) {
  if (i.status === "insufficient_baseline") return `${i.baseline?.have ?? i.values.length} of ${o.baseline} baseline runs`;
  return i.status.replace(/_/g, " ");
}

// Dotted vertical lines at runs whose experiment settings changed, labelled with what changed.
function configMarks(runs, info) {
  return {
    hooks: {
      draw: [(u) => {
        const c = u.ctx;
        c.save();
        c.strokeStyle = "#8b949e";
        c.fillStyle = "#5f6b7a";
        c.setLineDash([2, 3]);
        c.font = `${10 * devicePixelRatio}px system-ui, sans-serif`;
        let free = -Infinity;  // labels that would overlap the previous one are left out (the line stays)
        for (const r of runs) {
          const x = u.valToPos(r - 0.5, "x", true);
          c.beginPath(); c.moveTo(x, u.bbox.top); c.lineTo(x, u.bbox.top + u.bbox.height); c.stroke();
          const text = info[r].config_changes.join(", ").slice(0, 40);
          if (x + 3 < free) continue;
          c.fillText(text, x + 3, u.bbox.top + 10 * devicePixelRatio);
          free = x + 3 + c.measureText(text).width + 6 * devicePixelRatio;
        }
        c.restore();
      }],
    },
  };
}
