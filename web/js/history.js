// Run history: the stored runs (filter, sort, pages), CSV download, delete; a run opened is played
// back (playback.js), and up to four ticked runs are compared on one sim-time axis.

import { api, withToken } from "./api.js";
import { PoseView } from "./pose.js";
import { RunPlayback, loadRun, forgetRun, kMaxCompare, RUN_COLORS, kindLabel } from "./playback.js";

const PAGE = 20;
const JOINT_WORDS = ["joint 1 (swing)", "joint 2 (boom)", "joint 3 (stick)"];

export class RunHistory {
  constructor(root) {
    this.root = root;
    this.table = root.querySelector("#runs-table");
    this.tbody = this.table.querySelector("tbody");
    this.filter = root.querySelector("#runs-filter");
    this.offset = 0;
    this.shown = [];  // ids of the runs in the detail: [0] is played back, all are compared
    this.filter.addEventListener("change", () => { this.offset = 0; this.refresh(); });
    root.querySelector("#runs-refresh").addEventListener("click", () => this.refresh());
    root.querySelector("#runs-prev").addEventListener("click", () => { this.offset = Math.max(0, this.offset - PAGE); this.refresh(); });
    root.querySelector("#runs-next").addEventListener("click", () => { this.offset += PAGE; this.refresh(); });
    this.tbody.addEventListener("click", (e) => this.onClick(e));
    this.tbody.addEventListener("change", (e) => this.onClick(e));
    this.table.tHead.innerHTML = `<tr>
      <th title="tick up to ${kMaxCompare} runs to compare them on one time axis">compare</th><th>run</th><th>name</th><th>status</th>
      <th title="controller / estimator (what ran, with live switches)">controller / estimator</th><th title="started (UTC)">started</th>
      <th title="final payload estimate [kg] (error against the truth [%])">payload est. [kg]</th>
      <th title="joint RMS tracking error [mm], joints 1 / 2 / 3 (swing / boom / stick)">RMS error [mm] 1 / 2 / 3</th>
      <th title="joint tracking error at the end points [mm], joints 1 / 2 / 3">end-point error [mm]</th>
      <th title="time after which the payload estimate stays within 2 % of the truth">converged [s]</th><th>actions</th></tr>`;
    this.table.classList.add("runs-compact");
    // The detail: title, the playback and the raw summary.
    const detail = root.querySelector("#run-detail");
    this.detail = detail;
    this.title = detail.querySelector("#run-detail-title");
    this.info = detail.querySelector("#run-detail-info");
    this.json = detail.querySelector("#run-detail-json");
    this.playRoot = document.createElement("div");
    this.playRoot.id = "run-playback";
    const old = detail.querySelector("#run-plots");
    if (old) old.replaceWith(this.playRoot); else detail.append(this.playRoot);
    this.playback = null;
    window.hydroarmRuns = Object.assign(window.hydroarmRuns || {}, { history: this });
  }

  // The filter's kinds from the server's registry (every estimator a run may have used).
  async loadKinds() {
    if (this.kinds) return;
    const kinds = await api("GET", "/api/kinds");
    for (const [name, list] of [["controller", kinds.controllers], ["estimator", kinds.estimators]]) {
      const sel = this.filter.querySelector(`select[name=${name}]`);
      for (const k of list) sel.add(new Option(k.label, k.name));
    }
    this.kinds = kinds;
  }

  async refresh() {
    await this.loadKinds();
    const q = new URLSearchParams({ limit: PAGE, offset: this.offset });
    for (const [k, v] of new FormData(this.filter)) if (v) q.set(k, v);
    const r = await api("GET", `/api/runs?${q}`);
    this.tbody.replaceChildren(...r.runs.map((run) => this.row(run)));
    const last = Math.min(r.total, this.offset + r.runs.length);
    this.message(r.total ? `${this.offset + 1}–${last} of ${r.total}` : "no runs");
    this.root.querySelector("#runs-prev").disabled = this.offset === 0;
    this.root.querySelector("#runs-next").disabled = last >= r.total;
  }

  message(text) { this.root.querySelector("#runs-page").textContent = text; }

  row(run) {
    const s = run.summary || {};
    const f = (v, d = 3) => (typeof v === "number" && Number.isFinite(v) ? v.toFixed(d) : "—");
    const sig = (v) => (typeof v === "number" && Number.isFinite(v) ? (Math.abs(v) >= 10 ? v.toFixed(1) : v.toPrecision(2)) : "—");
    const per = (a, what) => (Array.isArray(a)
      ? `<span title="${a.map((v, k) => `${what}, ${JOINT_WORDS[k]}: ${f(v, 4)} mm`).join("\n")}">${a.map(sig).join(" / ")}</span>` : "—");
    const tr = document.createElement("tr");
    tr.dataset.id = run.id;
    const k = this.shown.indexOf(run.id);
    if (k === 0) tr.className = "selected";
    else if (k > 0) tr.className = "compared";
    const started = (run.started_at || "").replace("T", " ").replace("Z", "");
    const what = kindLabel(this.kinds, run);
    // A sweep member: its index in the name cell, its sweep and axis values in the tooltip.
    const sweepText = run.sweep ? `sweep ${run.sweep.id}, member ${run.sweep.index}: ` +
      Object.entries(run.sweep.axes || {}).map(([k, v]) => `${k} = ${typeof v === "number" ? f(v, 4) : JSON.stringify(v)}`).join(", ") : "";
    const tick = `<input type="checkbox" data-act="compare" aria-label="compare run ${run.id}" ${k >= 0 ? "checked" : ""}>` +
      (k >= 0 ? `<span class="rp-dot" style="background:${RUN_COLORS[k]}" title="colour of run ${run.id} in the plots"></span>` : "");
    tr.innerHTML = `<td class="c-tick">${tick}</td><td>${run.id}</td>
      <td class="c-name" title="${esc(run.name)} (${run.kind})${sweepText ? `\n${esc(sweepText)}` : ""}">${esc(run.name)}${sweepText ? ` <small class="muted">#${run.sweep.index}</small>` : ""}</td>
      <td><span class="status-${run.status}" title="${esc(run.error || run.kind)}">${run.status}</span></td>
      <td class="c-kind" title="${esc(what)}">${esc(what)}</td>
      <td title="${esc(started)} UTC">${esc(started.slice(5, 16))}</td>
      <td title="${esc(`estimate ${f(s.payload_estimate_kg, 3)} kg, truth ${f(s.payload_true_kg, 2)} kg, error ${f(s.payload_error_pct, 2)} %`)}">${f(s.payload_estimate_kg, 2)} <small>(${f(s.payload_error_pct, 1)} %)</small></td>
      <td>${per(s.rms_error_mm, "RMS tracking error")}</td><td>${per(s.endpoint_abs_error_mm, "end-point error")}</td>
      <td>${f(s.payload_convergence_s, 1)}</td>
      <td class="c-act"><button type="button" data-act="open" title="play back this run alone">open</button>
      <a href="/api/runs/${run.id}/samples?format=csv" download="run_${run.id}_samples.csv" data-act="csv" title="every stored sample as CSV">CSV</a>
      <button type="button" data-act="delete" title="delete the run and its samples" ${run.status === "running" ? "disabled" : ""}>delete</button></td>`;
    return tr;
  }

  async onClick(e) {
    const act = e.target.dataset.act, tr = e.target.closest("tr");
    if (!act || !tr || act === "csv") return;
    if (act === "compare" && e.type === "click") return;  // handled on change
    try {
      await this.act(act, Number(tr.dataset.id), e.target);
    } catch (err) {
      this.message(`run ${tr.dataset.id}: ${err.message}`);
    }
  }

  async act(act, id, target) {
    if (act === "open") {
      this.shown = [id];
      await this.show();
    } else if (act === "compare") {
      if (target.checked && !this.shown.includes(id)) {
        if (this.shown.length >= kMaxCompare) {
          target.checked = false;
          this.message(`at most ${kMaxCompare} runs compared: untick one first`);
          return;
        }
        this.shown.push(id);
      } else if (!target.checked) {
        this.shown = this.shown.filter((x) => x !== id);
      }
      if (this.shown.length) await this.show(); else this.detail.hidden = true;
    } else if (act === "delete") {
      if (!confirm(`Delete run ${id} and its samples?`)) return;
      await withToken(() => api("DELETE", `/api/runs/${id}`));
      forgetRun(id);
      this.shown = this.shown.filter((x) => x !== id);
      if (this.shown.length) await this.show(); else this.detail.hidden = true;
    }
    await this.refresh();
  }

  // Plays back shown[0]; compares all shown runs.
  async show() {
    this.detail.hidden = false;
    const ids = [...this.shown];
    this.title.textContent = `loading run${ids.length > 1 ? "s" : ""} ${ids.join(", ")}…`;
    const [runs, plant] = await Promise.all([Promise.all(ids.map((id) => loadRun(id))), this.plant || api("GET", "/api/plant")]);
    this.plant = plant;
    if (ids.join() !== this.shown.join()) return;  // a newer click won
    if (!this.playback) this.playback = new RunPlayback(this.playRoot, { plant, kinds: this.kinds, PoseView });
    const a = runs[0];
    this.title.textContent = runs.length > 1
      ? `Runs ${ids.join(", ")} compared on sim time (pose and slider: run ${a.run.id})`
      : `Run ${a.run.id}: ${a.run.name} — ${kindLabel(this.kinds, a.run)}`;
    this.info.textContent = runs.map((x) => `${runs.length > 1 ? `#${x.run.id}: ` : ""}${x.run.sample_count.toLocaleString()} samples` +
      (x.every > 1 ? ` (every ${x.every}th shown)` : "")).join(" · ");
    this.playback.show(runs);
    this.json.textContent = JSON.stringify(runs.map((x) =>
      ({ id: x.run.id, summary: x.run.summary, events: x.run.events, error: x.run.error, config: x.run.config })), null, 1);
    this.detail.scrollIntoView({ block: "start" });
  }
}

export function esc(s) {
  return String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}
