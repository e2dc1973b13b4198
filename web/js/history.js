// Run history: the stored runs (filter, sort, pages), a run's figures from its stored samples,
// a second run overlaid on the first, CSV download, delete.

import { api, withToken } from "./api.js";
import { ColumnRing } from "./ring.js";
import { PlotSet } from "./plots.js";

const PAGE = 20;
const kMaxRows = 12000;  // samples fetched per run (decimated server-side by every=N)

export class RunHistory {
  constructor(root) {
    this.root = root;
    this.tbody = root.querySelector("#runs-table tbody");
    this.filter = root.querySelector("#runs-filter");
    this.offset = 0;
    this.filter.addEventListener("change", () => { this.offset = 0; this.refresh(); });
    root.querySelector("#runs-refresh").addEventListener("click", () => this.refresh());
    root.querySelector("#runs-prev").addEventListener("click", () => { this.offset = Math.max(0, this.offset - PAGE); this.refresh(); });
    root.querySelector("#runs-next").addEventListener("click", () => { this.offset += PAGE; this.refresh(); });
    this.tbody.addEventListener("click", (e) => this.onClick(e));
    this.selected = null;
    this.overlay = null;
  }

  // The filter's kinds from the server's registry (every estimator a run may have used).
  async loadKinds() {
    if (this.kindsLoaded) return;
    const kinds = await api("GET", "/api/kinds");
    for (const [name, list] of [["controller", kinds.controllers], ["estimator", kinds.estimators]]) {
      const sel = this.filter.querySelector(`select[name=${name}]`);
      for (const k of list) sel.add(new Option(k.label, k.name));
    }
    this.kindsLoaded = true;
  }

  async refresh() {
    await this.loadKinds();
    const q = new URLSearchParams({ limit: PAGE, offset: this.offset });
    for (const [k, v] of new FormData(this.filter)) if (v) q.set(k, v);
    const r = await api("GET", `/api/runs?${q}`);
    this.tbody.replaceChildren(...r.runs.map((run) => this.row(run)));
    const last = Math.min(r.total, this.offset + r.runs.length);
    this.root.querySelector("#runs-page").textContent = r.total ? `${this.offset + 1}–${last} of ${r.total}` : "no runs";
    this.root.querySelector("#runs-prev").disabled = this.offset === 0;
    this.root.querySelector("#runs-next").disabled = last >= r.total;
  }

  row(run) {
    const s = run.summary || {};
    const f = (v, d = 3) => (typeof v === "number" && Number.isFinite(v) ? v.toFixed(d) : "—");
    const j = (a, d) => (Array.isArray(a) ? a.map((v) => f(v, d)).join(" / ") : "—");
    const tr = document.createElement("tr");
    tr.dataset.id = run.id;
    if (run.id === this.selected) tr.className = "selected";
    if (run.id === this.overlay) tr.className = "overlay";
    tr.innerHTML = `<td>${run.id}</td><td>${esc(run.name)}</td><td>${run.kind}</td>
      <td><span class="status-${run.status}" title="${esc(run.error || "")}">${run.status}</span></td>
      <td>${esc(run.controllers_used || run.controller)}</td><td>${esc(run.estimators_used || run.estimator)}</td><td>${esc((run.started_at || "").replace("T", " ").replace("Z", ""))}</td>
      <td>${f(s.payload_estimate_kg, 2)}</td><td>${f(s.payload_error_pct, 2)}</td>
      <td>${j(s.rms_error_mm, 3)}</td><td>${j(s.endpoint_abs_error_mm, 3)}</td><td>${f(s.payload_convergence_s, 1)}</td>
      <td><button data-act="open">open</button> <button data-act="overlay" title="overlay on the open run">overlay</button>
      <a href="/api/runs/${run.id}/samples?format=csv" download="run_${run.id}_samples.csv" data-act="csv">CSV</a>
      <button data-act="delete" ${run.status === "running" ? "disabled" : ""}>delete</button></td>`;
    return tr;
  }

  async onClick(e) {
    const act = e.target.dataset.act, tr = e.target.closest("tr");
    if (!act || !tr || act === "csv") return;
    try {
      await this.act(act, Number(tr.dataset.id));
    } catch (err) {
      this.root.querySelector("#runs-page").textContent = `run ${tr.dataset.id}: ${err.message}`;
    }
  }

  async act(act, id) {
    if (act === "open") {
      this.selected = id;
      this.overlay = null;
      await this.show();
    } else if (act === "overlay") {
      if (this.selected === null || this.selected === id) { this.selected = id; this.overlay = null; } else this.overlay = id;
      await this.show();
    } else if (act === "delete") {
      if (!confirm(`Delete run ${id} and its samples?`)) return;
      await withToken(() => api("DELETE", `/api/runs/${id}`));
      if (this.selected === id) { this.selected = null; this.root.querySelector("#run-detail").hidden = true; }
      if (this.overlay === id) this.overlay = null;
    }
    await this.refresh();
  }

  async load(id) {
    const run = await api("GET", `/api/runs/${id}`);
    const every = Math.max(1, Math.ceil(run.sample_count / kMaxRows));
    const s = await api("GET", `/api/runs/${id}/samples?format=json&every=${every}`);
    return { run, every, columns: s.columns, rows: s.rows };
  }

  // Figures of the open run (solid) and the overlaid run (dashed) on a shared time axis.
  async show() {
    const detail = this.root.querySelector("#run-detail");
    detail.hidden = false;
    const a = await this.load(this.selected);
    const b = this.overlay !== null ? await this.load(this.overlay) : null;
    const runs = b ? [a, b] : [a];
    const names = ["e1_mm", "e2_mm", "e3_mm", "u1", "u2", "u3", "payload_hat_kg", "payload_true_kg", "q1_rad", "q1_ref_rad",
      "q2_rad", "q2_ref_rad", "q3_rad", "q3_ref_rad"];
    const cols = runs.flatMap((_, r) => names.map((n) => `${r}:${n}`));
    const rows = new Map();  // time -> row over both runs (the runs share their control period)
    runs.forEach((x, r) => {
      const idx = names.map((n) => x.columns.indexOf(n));
      for (const row of x.rows) {
        const t = row[0];
        const key = t.toFixed(6);
        if (!rows.has(key)) rows.set(key, [t, new Array(cols.length).fill(NaN)]);
        idx.forEach((k, c) => { rows.get(key)[1][r * names.length + c] = k >= 0 && row[k] !== null ? row[k] : NaN; });
      }
    });
    const sorted = [...rows.values()].sort((p, q) => p[0] - q[0]);
    const ring = new ColumnRing(cols, Math.max(1, sorted.length));
    for (const [t, v] of sorted) ring.push(t, v);
    const plots = this.root.querySelector("#run-plots");
    plots.replaceChildren();
    const set = new PlotSet(plots, ring, { syncKey: "history", span: Infinity });
    set.view = { follow: false, span: Infinity, t0: ring.tFirst, t1: ring.tLast };
    set.onViewChange = (v) => { if (v.follow) set.view = { follow: false, span: Infinity, t0: ring.tFirst, t1: ring.tLast }; };
    const col = (r, n) => cols.indexOf(`${r}:${n}`);
    const style = (r) => (r ? [6, 4] : undefined);
    const lab = (r, l) => `${l} #${runs[r].run.id}`;
    const colors = ["#1f6feb", "#e8710a", "#2e9d4f"];
    const series = (ns, labels) => runs.flatMap((_, r) => ns.map((n, k) => ({ label: lab(r, labels[k]), col: col(r, n), stroke: colors[k % 3], dash: style(r), spanGaps: true })));
    set.add({ title: "Tracking error", unit: "[mm] (Fig. 2)", series: series(["e1_mm", "e2_mm", "e3_mm"], ["e1", "e2", "e3"]) });
    set.add({ title: "Valve commands", unit: "u [-] (Fig. 3)", series: series(["u1", "u2", "u3"], ["u1", "u2", "u3"]) });
    set.add({ title: "Payload estimate vs truth", unit: "[kg] (Fig. 4)", series: runs.flatMap((_, r) => [
      { label: lab(r, "estimate"), col: col(r, "payload_hat_kg"), stroke: "#6e40c9", dash: style(r), spanGaps: true },
      { label: lab(r, "truth"), col: col(r, "payload_true_kg"), stroke: "#5f6b7a", dash: style(r), spanGaps: true }]) });
    set.add({ title: "Joint angles vs reference", unit: "[rad] (Fig. 5)", series: runs.flatMap((_, r) => [1, 2, 3].flatMap((j) => [
      { label: lab(r, `q${j}`), col: col(r, `q${j}_rad`), stroke: colors[j - 1], dash: style(r), spanGaps: true },
      { label: lab(r, `q${j} ref`), col: col(r, `q${j}_ref_rad`), stroke: "#8b949e", dash: [2, 3], spanGaps: true }])) });
    set.draw();
    this.set = set;
    this.root.querySelector("#run-detail-title").textContent = b ? `Run ${a.run.id} (solid) and run ${b.run.id} (dashed)` : `Run ${a.run.id}: ${a.run.name}`;
    this.root.querySelector("#run-detail-info").textContent = runs.map((x) =>
      `#${x.run.id} ${x.run.controller}/${x.run.estimator}, ${x.run.status}, ${x.run.sample_count} samples` +
      (x.every > 1 ? ` (every ${x.every}th shown)` : "")).join(" · ");
    this.root.querySelector("#run-detail-json").textContent = JSON.stringify(runs.map((x) =>
      ({ id: x.run.id, summary: x.run.summary, events: x.run.events, error: x.run.error, config: x.run.config })), null, 1);
  }
}

export function esc(s) {
  return String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}
