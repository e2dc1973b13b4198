// The Paper view: the paper's swing experiment beside a stored run of it. The paper's bounds
// (tracking error within ±0.8 mm, about ±0.07 mm at the end points, the 22.5 kg payload) are drawn
// on the run's plots, and its figures are tabled next to the run's summary with a verdict per row.
// Every paper figure comes from data/paper_swing.json (units, figure numbers, criteria).

import { api } from "./api.js";
import { loadRun, buildRing, fullSet, kindLabel, runEvents, fmtNum } from "./playback.js";

export const BAND_COLOR = "#c62828";     // ±0.8 mm over the whole run
export const DWELL_COLOR = "#b26a00";    // ±0.07 mm at the end points
export const PAYLOAD_COLOR = "#2e7d32";  // 22.5 kg
const ERROR_COLOR = "#1f6feb", ESTIMATE_COLOR = "#6e40c9", TRUTH_COLOR = "#5f6b7a";
const kScan = 40;  // newest DIARC runs examined for the swing experiment

const el = (tag, props = {}, ...kids) => {
  const e = Object.assign(document.createElement(tag), props);
  e.append(...kids);
  return e;
};

// Is the run's config the paper's experiment (spec: data file's "experiment")? And did nothing
// switch during the run?
export function isSwingExperiment(run, spec) {
  const c = run.config;
  if (!c || c.controller !== spec.controller || c.estimator !== spec.estimator) return false;
  if (Math.abs(c.payload_kg - spec.payload_kg) > spec.tolerance) return false;
  const tr = c.trajectory;
  if (!tr || tr.shape !== spec.trajectory_shape || !Array.isArray(tr.joints)) return false;
  const moving = tr.joints.map((j, k) => (j.move ? k : -1)).filter((k) => k >= 0);
  if (moving.join() !== spec.moving_joints.join()) return false;
  if (moving.some((k, n) => Math.abs(tr.joints[k].amplitude_rad - spec.amplitude_rad[n]) > spec.tolerance)) return false;
  if ((c.events || []).length) return false;  // scheduled changes: another experiment
  const switched = (s) => typeof s === "string" && s.includes("→");
  return !switched(run.estimators_used) && !switched(run.controllers_used);
}

// The verdict of a row: true (reproduces), false, null (no run figure), or "reference" (the
// paper gives no figure to compare with: shown, not counted).
export function verdict(row, value) {
  if (row.check.op === "reference") return "reference";
  if (row.check.op === "present") return value !== null && value !== undefined && Number.isFinite(value);
  if (value === null || value === undefined || !Number.isFinite(value)) return row.check.op === "present" ? false : null;
  if (row.check.op === "<=") return value <= row.check.value;
  if (row.check.op === "within_pct") return Math.abs(value - row.check.value) <= (row.check.pct / 100) * Math.abs(row.check.value);
  return null;
}

export function rowValue(row, summary) {
  const v = summary?.[row.key];
  return Array.isArray(v) ? v[row.joint ?? 0] : v;
}

export class PaperView {
  constructor(root) {
    this.root = root;
    root.classList.add("paper");
    this.picker = el("select", { id: "paper-run" });
    this.picker.setAttribute("aria-label", "stored run of the swing experiment");
    this.picker.addEventListener("change", () => this.show(Number(this.picker.value)).catch((e) => this.fail(e)));
    this.heading = el("h2", { textContent: "The paper's swing experiment" });
    this.overall = el("span", { className: "pp-overall", id: "paper-overall" });
    this.spec = el("p", { className: "muted pp-spec" });
    this.head = el("div", { className: "pp-head" }, this.heading, el("label", {}, "run ", this.picker), this.overall);
    this.plots = el("div", { className: "plots pp-plots", id: "paper-plots" });
    this.table = el("table", { className: "pp-table", id: "paper-table" });
    this.note = el("p", { className: "muted pp-note" });
    this.grid = el("div", { className: "pp-grid" }, this.plots, el("div", { className: "pp-side" }, this.table, this.note));
    this.empty = el("div", { className: "pp-empty", id: "paper-empty", hidden: true });
    root.replaceChildren(this.head, this.spec, this.grid, this.empty);
    window.hydroarmRuns = Object.assign(window.hydroarmRuns || {}, { paper: this });
  }

  fail(e) {
    this.overall.textContent = `failed: ${e.message}`;
    this.overall.className = "pp-overall bad";
  }

  async refresh() {
    try {
      await this.refreshInner();
    } catch (e) {
      this.fail(e);
    }
  }

  async refreshInner() {
    if (!this.paper) {
      const [paper, kinds] = await Promise.all([fetch("data/paper_swing.json").then((r) => {
        if (!r.ok) throw new Error(`data/paper_swing.json: HTTP ${r.status}`);
        return r.json();
      }), api("GET", "/api/kinds")]);
      this.paper = paper;
      this.kinds = kinds;
      this.heading.textContent = paper.title;
      this.spec.textContent = `${paper.experiment.description}. ${paper.figure_note}`;
      this.spec.title = paper.source;
    }
    const spec = this.paper.experiment;
    const q = new URLSearchParams({ controller: spec.controller, order: "id", dir: "desc", limit: kScan });
    const list = (await api("GET", `/api/runs?${q}`)).runs.filter((r) => r.status !== "running");
    this.details ??= new Map();
    const runs = await Promise.all(list.map(async (r) => {
      if (!this.details.has(r.id)) this.details.set(r.id, await api("GET", `/api/runs/${r.id}`));
      return this.details.get(r.id);
    }));
    const swing = runs.filter((r) => isSwingExperiment(r, spec));
    this.candidates = swing;
    const prev = Number(this.picker.value);
    this.picker.replaceChildren(...swing.map((r) => new Option(
      `run ${r.id} · ${r.status} · ${(r.started_at || "").slice(0, 16).replace("T", " ")} · ${r.sample_count.toLocaleString()} samples` +
      ((r.events || []).length ? ` · ${r.events.length} live changes` : ""), String(r.id))));
    if (!swing.length) {
      this.grid.hidden = true;
      this.picker.disabled = true;
      this.overall.textContent = "";
      this.showEmpty();
      return;
    }
    this.picker.disabled = false;
    this.empty.hidden = true;
    this.grid.hidden = false;
    const def = swing.find((r) => r.status === "completed" && !(r.events || []).length) || swing.find((r) => r.status === "completed") || swing[0];
    const id = swing.some((r) => r.id === prev) ? prev : def.id;
    this.picker.value = String(id);
    if (id !== this.shownId) await this.show(id);
  }

  showEmpty() {
    const origin = location.origin;
    this.empty.hidden = false;
    this.empty.innerHTML = `<h3>No stored run of the swing experiment yet</h3>
      <p>The rig's default settings are this experiment (${esc(this.paper.experiment.description)}). Make one:</p>
      <ul><li>in the <b>Live</b> view press <b>Start run</b> with the default settings and let it complete (61 s of sim time in real time), or</li>
      <li>queue it faster than real time as a batch run:<br>
      <code>curl -X POST -H 'Content-Type: application/json' -d "{\\"experiment\\": $(cat experiments/swing_diarc_ls.json)}" ${esc(origin)}/api/experiments</code></li></ul>
      <p class="muted">Then open this view again. Runs listed here: ${esc(this.paper.experiment.controller)} with ${esc(this.paper.experiment.estimator)},
      ${this.paper.experiment.payload_kg} kg, joint 1 swinging ±${this.paper.experiment.amplitude_rad[0]} rad, joints 2 and 3 held, no scheduled or live switch.</p>`;
  }

  async show(id) {
    const x = await loadRun(id);
    this.shownId = id;
    this.run = x;
    const b = this.paper.bounds;
    // End points: where the joint-1 reference stands still away from the centre (the dwells).
    const ref = x.v.q1_ref_rad, amp = this.paper.experiment.amplitude_rad[0];
    const center = x.run.config?.trajectory?.joints?.[0]?.center_rad ?? 0;
    const still = (i) => ref && i > 0 && i < ref.length - 1 && Math.abs(ref[i] - ref[i - 1]) < 1e-7 &&
      Math.abs(ref[i + 1] - ref[i]) < 1e-7 && Math.abs(ref[i] - center) > 0.9 * amp;
    const e = b.endpoint_error_mm.value, m = b.tracking_error_mm.value, p = b.payload_kg.value;
    const { ring, col } = buildRing([x], ["e1_mm", "payload_hat_kg", "payload_true_kg"], {
      band_hi: () => m, band_lo: () => -m,
      dwell_hi: (_, i) => (still(i) ? e : NaN), dwell_lo: (_, i) => (still(i) ? -e : NaN),
      paper_payload: () => p,
    });
    this.ring = ring;
    this.plots.replaceChildren();
    const set = fullSet(this.plots, ring, "paper");
    const h = Math.round(Math.max(140, Math.min(300, (window.innerHeight - 300) / 2 - 40)));
    this.fig2 = set.add({ title: "Tracking error, joint 1 (swing)", unit: `[mm] (paper ${b.tracking_error_mm.figure})`, height: h, series: [
      { label: `+${m}`, col: col(null, "band_hi"), stroke: BAND_COLOR, dash: [6, 3] },
      { label: `−${m}`, col: col(null, "band_lo"), stroke: BAND_COLOR, dash: [6, 3] },
      { label: `+${e}`, col: col(null, "dwell_hi"), stroke: DWELL_COLOR },
      { label: `−${e}`, col: col(null, "dwell_lo"), stroke: DWELL_COLOR },
      { label: `e run ${id}`, col: col(0, "e1_mm"), stroke: ERROR_COLOR, spanGaps: true }] });
    this.fig4 = set.add({ title: "Payload estimate vs truth", unit: `[kg] (paper ${b.payload_kg.figure})`, height: h, series: [
      { label: "truth", col: col(0, "payload_true_kg"), stroke: TRUTH_COLOR, dash: [2, 3], spanGaps: true },
      { label: "estimate", col: col(0, "payload_hat_kg"), stroke: ESTIMATE_COLOR, spanGaps: true },
      { label: `${p} kg`, col: col(null, "paper_payload"), stroke: PAYLOAD_COLOR, dash: [8, 4] }] });
    this.fig2.box.dataset.fig = "2";
    this.fig2.box.title = `${b.tracking_error_mm.label} (red, dashed); ${b.endpoint_error_mm.label} (orange)`;
    this.fig4.box.dataset.fig = "4";
    this.fig4.box.title = b.payload_kg.label;
    set.drawHidden = true;
    set.draw();
    set.setEvents?.(runEvents(x.run));
    this.set = set;
    this.renderTable(x.run);
  }

  renderTable(run) {
    const s = run.summary || {};
    let ok = 0, n = 0;
    const body = this.paper.rows.map((row) => {
      const v = rowValue(row, s);
      const r = verdict(row, v);
      if (r === true || r === false) { n++; if (r) ok++; }
      const word = r === "reference" ? "for reference (no figure in the paper)" : r === null ? "no run figure" : r ? "reproduces" : "does not reproduce";
      const cls = r === null || r === "reference" ? "na" : r ? "ok" : "bad";
      return `<tr data-key="${row.key}" title="${esc(row.criterion)}">
        <th scope="row">${esc(row.label)} <small>[${esc(row.unit)}]</small></th>
        <td class="num" data-value="${v ?? ""}">${fmtNum(v, row.digits)}</td>
        <td class="num">${esc(row.paper_text)} <small>${esc(row.figure)}</small></td>
        <td class="verdict ${cls}">${r === true ? "✓ " : r === false ? "✗ " : ""}${word}</td></tr>`;
    });
    this.table.innerHTML = `<caption>Run ${run.id} (${esc(kindLabel(this.kinds, run))}, ${esc(run.status)}, ${fmtNum(s.sim_time_s, 1)} s) against the paper</caption>
      <thead><tr><th>figure</th><th>this run</th><th>paper</th><th>verdict</th></tr></thead><tbody>${body.join("")}</tbody>`;
    this.overall.textContent = n ? `${ok} of ${n} figures reproduce` : "";
    this.overall.className = `pp-overall ${ok === n ? "ok" : "bad"}`;
    this.note.textContent = "Hover a row for its criterion. The run's figures are its stored summary (every 1 ms sample); " +
      "the plots show the stored samples decimated.";
  }
}

function esc(s) {
  return String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}
