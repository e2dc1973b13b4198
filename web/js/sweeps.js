// Sweeps (issue 14): the sweeps the server ran or holds (GET /api/sweeps), one picked with its
// state and progress (live from the stream's sweep_progress messages, and a poll while it runs),
// its members' table (GET /api/sweeps/{id}) and a scatter plot of a summary figure against an
// axis (numeric axes as numbers; other axes as categories, one x position each).

import { api, withToken } from "./api.js";
import { esc } from "./history.js";
import { fmt } from "./plots.js";
import { showMessage } from "./message.js";

const kPollMs = 2000;                // while the picked sweep runs (the stream pushes too)
const kTableFigures = 3;             // figures shown as table columns (all are in the plot's select)
// The boom's tracking error first: the shipped experiments move it most (the paper's Fig. 2 joint).
const kPreferredFigures = ["rms_error_mm[1]", "payload_error_pct", "rms_error_mm[0]", "rms_error_mm[2]"];
const kPointColor = "#1f6feb";       // the plot's points (the browser test reads this colour)
// One colour per group when the points are coloured by a second axis (kPointColor first).
const kGroupColors = [kPointColor, "#d1242f", "#1a7f37", "#bf8700", "#8250df", "#1b7c83", "#0a3069", "#6e7781"];
const kPlotHeight = 300;

const isNumber = (v) => typeof v === "number" && Number.isFinite(v);
const axisText = (v) => (typeof v === "string" ? v : JSON.stringify(v));

export class SweepsView {
  constructor(root) {
    this.root = root;
    root.innerHTML = `
      <div class="toolbar sweep-toolbar">
        <label>sweep <select id="sweep-pick" name="sweep"></select></label>
        <button type="button" id="sweep-refresh">Refresh</button>
        <button type="button" id="sweep-cancel" hidden>Cancel sweep</button>
        <span class="muted" id="sweep-info"></span>
      </div>
      <p class="message" id="sweep-message" role="status"></p>
      <div class="sweep-progress" id="sweep-status">
        <span class="sweep-state" id="sweep-state">—</span>
        <progress id="sweep-progress" max="1" value="0"></progress>
        <span id="sweep-progress-text">no sweep</span>
      </div>
      <div class="sweep-grid">
        <div class="plot sweep-plot">
          <h3>Summary figure against an axis</h3>
          <div class="toolbar">
            <label>figure <select id="sweep-figure" name="figure"></select></label>
            <label>against <select id="sweep-axis" name="axis"></select></label>
            <label>colour by <select id="sweep-group" name="group"></select></label>
          </div>
          <div id="sweep-plot"></div>
          <p class="muted" id="sweep-plot-note"></p>
        </div>
        <div class="table-wrap sweep-table">
          <table id="sweep-members"><thead></thead><tbody></tbody></table>
        </div>
      </div>`;
    this.$ = (s) => root.querySelector(s);
    this.sweeps = [];
    this.detail = null;
    this.chart = null;
    this.$("#sweep-pick").addEventListener("change", () => this.load(this.$("#sweep-pick").value));
    this.$("#sweep-refresh").addEventListener("click", () => this.refresh());
    this.$("#sweep-cancel").addEventListener("click", () => this.cancel());
    this.$("#sweep-figure").addEventListener("change", () => this.plot());
    this.$("#sweep-axis").addEventListener("change", () => { this.fillGroups(); this.plot(); });
    this.$("#sweep-group").addEventListener("change", () => { this.userGroup = this.$("#sweep-group").value; this.plot(); });
    new ResizeObserver(() => this.resize()).observe(this.$("#sweep-plot"));
  }

  // Entering the view: the list, then the picked (or newest) sweep.
  // `prefer`: a sweep to pick (one the stream just announced).
  async refresh(prefer = "") {
    const list = await api("GET", "/api/sweeps");
    this.sweeps = list.sweeps;
    const pick = this.$("#sweep-pick");
    const keep = prefer || pick.value || list.active || this.sweeps[this.sweeps.length - 1]?.id || "";
    pick.replaceChildren(...this.sweeps.map((s) => new Option(`${s.name || s.id} · ${s.id.slice(0, 8)} · ${s.state}`, s.id)));
    if (!this.sweeps.length) {
      this.$("#sweep-info").textContent = "No sweeps yet: POST /api/sweeps (server/README.md, \"Sweeps\") or hydroarm-sim sweep, then import.";
      this.showProgress(null);
      return;
    }
    pick.value = this.sweeps.some((s) => s.id === keep) ? keep : this.sweeps[this.sweeps.length - 1].id;
    await this.load(pick.value);
  }

  async load(id) {
    clearTimeout(this.timer);
    if (!id) return;
    const d = await api("GET", `/api/sweeps/${id}`);
    if (this.$("#sweep-pick").value !== id) return;  // another pick meanwhile
    this.detail = d;
    const axes = d.axes.length ? d.axes.join(", ") : "no axes";
    this.$("#sweep-info").textContent = `${d.members} member${d.members === 1 ? "" : "s"} · axes: ${axes} · created ${d.created_at}` +
      (d.executor ? ` · ${d.executor}` : "");
    this.showProgress(d);
    this.fillSelects(d);
    this.table(d);
    this.plot();
    if (d.state === "running") this.timer = setTimeout(() => this.load(id).catch(() => {}), kPollMs);
  }

  // A sweep_progress message of the stream: the picked sweep's progress at once; its table and
  // plot again when members were added (or at its end).
  onProgress(m) {
    const d = this.detail;
    if (!d || d.id !== m.id) {
      if (!this.sweeps.some((s) => s.id === m.id) && !this.root.closest(".view")?.hidden) this.refresh(m.id).catch(() => {});
      return;
    }
    const grew = m.done !== d.done || m.state !== d.state;
    Object.assign(d, { state: m.state, done: m.done, failed: m.failed, total: m.total, eta_s: m.eta_s });
    this.showProgress(d);
    if (grew && !this.root.closest(".view")?.hidden) this.load(d.id).catch(() => {});
  }

  showProgress(d) {
    const bar = this.$("#sweep-progress"), text = this.$("#sweep-progress-text"), st = this.$("#sweep-state");
    if (!d) {
      bar.max = 1; bar.value = 0; text.textContent = "no sweep"; st.textContent = "—"; st.dataset.state = "";
      return;
    }
    bar.max = Math.max(1, d.total);
    bar.value = d.done;
    st.textContent = d.state;
    st.dataset.state = d.state;
    const failed = d.failed === null || d.failed === undefined ? "" : ` · ${d.failed} failed`;
    const eta = d.state === "running" && isNumber(d.eta_s) ? ` · ETA ${formatDuration(d.eta_s)}` : "";
    text.textContent = `${d.done} / ${d.total} done${failed}${eta}`;
    this.$("#sweep-cancel").hidden = d.state !== "running";
  }

  fillSelects(d) {
    const fig = this.$("#sweep-figure"), axis = this.$("#sweep-axis");
    const oldFig = fig.value, oldAxis = axis.value;
    fig.replaceChildren(...d.figures.map((f) => new Option(f, f)));
    const preferred = kPreferredFigures.find((f) => d.figures.includes(f));
    fig.value = d.figures.includes(oldFig) ? oldFig : preferred || d.figures[0] || "";
    const opts = [...d.axes.map((a) => new Option(`${a}${this.numeric(a) ? "" : " (categories)"}`, a)), new Option("member index", "#index")];
    axis.replaceChildren(...opts);
    // By default the first numeric axis that varies (a one-value axis, e.g. a shortened
    // duration_s, would stack every point on one x).
    const varies = (a) => new Set(d.rows.map((r) => axisText(r.axes?.[a]))).size > 1;
    axis.value = [...d.axes, "#index"].includes(oldAxis) ? oldAxis
      : d.axes.find((a) => this.numeric(a) && varies(a)) || d.axes.find(varies) || d.axes[0] || "#index";
    this.fillGroups();
  }

  // Colour by: the axes other than the x axis with 2 to kGroupColors.length values (a grid axis,
  // usually); the first such unless the user picked (nothing included), so e.g. ls and gradient are
  // told apart at once.
  fillGroups() {
    const d = this.detail, sel = this.$("#sweep-group"), x = this.$("#sweep-axis").value, want = this.userGroup;
    const values = (a) => new Set(d.rows.map((r) => axisText(r.axes?.[a]))).size;
    const fit = d.axes.filter((a) => a !== x && values(a) >= 2 && values(a) <= kGroupColors.length);
    sel.replaceChildren(new Option("nothing", ""), ...fit.map((a) => new Option(a, a)));
    sel.value = want === "" || fit.includes(want) ? want : fit[0] || "";  // the user's pick while it fits
  }

  numeric(field) { return this.detail.rows.every((r) => isNumber(r.axes?.[field])); }

  tableFigures(d) {
    const pick = kPreferredFigures.filter((f) => d.figures.includes(f));
    for (const f of d.figures) if (pick.length < kTableFigures && !pick.includes(f)) pick.push(f);
    return pick.slice(0, kTableFigures);
  }

  table(d) {
    const figs = this.tableFigures(d);
    const t = this.$("#sweep-members");
    t.tHead.innerHTML = `<tr><th>#</th>${d.axes.map((a) => `<th>${esc(a)}</th>`).join("")}<th>status</th><th>run</th>` +
      `${figs.map((f) => `<th>${esc(f)}</th>`).join("")}</tr>`;
    t.tBodies[0].innerHTML = d.rows.map((r) => `<tr data-index="${r.index}"><td>${r.index}</td>` +
      d.axes.map((a) => `<td>${esc(isNumber(r.axes?.[a]) && !Number.isInteger(r.axes[a]) ? fmt(r.axes[a]) : axisText(r.axes?.[a]))}</td>`).join("") +
      `<td><span class="status-${esc(r.status)}">${esc(r.status)}</span></td>` +
      `<td><a href="#runs/${r.run_id}" data-run="${r.run_id}" title="open run ${r.run_id} in Runs">#${r.run_id}</a></td>` +
      figs.map((f) => `<td>${isNumber(r.figures[f]) ? fmt(r.figures[f]) : "—"}</td>`).join("") + "</tr>").join("");
    if (d.members_in_store > d.rows.length)
      t.tBodies[0].insertAdjacentHTML("beforeend", `<tr><td colspan="${d.axes.length + 3 + figs.length}" class="muted">` +
        `${d.rows.length} of ${d.members_in_store} members shown (GET /api/sweeps/${esc(d.id)}?offset=&limit=)</td></tr>`);
  }

  // The points (x, y) of the picked figure against the picked axis, sorted by x (uPlot's order).
  points() {
    const d = this.detail, fig = this.$("#sweep-figure").value, axis = this.$("#sweep-axis").value;
    let categories = null;
    const xOf = (r) => {
      if (axis === "#index") return r.index;
      const v = r.axes?.[axis];
      if (categories) return categories.indexOf(axisText(v));
      return v;
    };
    if (axis !== "#index" && !this.numeric(axis)) categories = [...new Set(d.rows.map((r) => axisText(r.axes?.[axis])))];
    const group = this.$("#sweep-group").value;
    const pts = d.rows.filter((r) => isNumber(r.figures[fig]))
      .map((r) => [xOf(r), r.figures[fig], group ? axisText(r.axes?.[group]) : ""]).sort((a, b) => a[0] - b[0]);
    const groups = group ? [...new Set(d.rows.map((r) => axisText(r.axes?.[group])))] : [""];
    return { pts, categories, fig, axis, group, groups };
  }

  plot() {
    const holder = this.$("#sweep-plot");
    this.chart?.destroy();
    this.chart = null;
    holder.replaceChildren();
    const d = this.detail;
    if (!d || !d.rows.length) {
      this.$("#sweep-plot-note").textContent = d ? "No member is in the store yet." : "";
      return;
    }
    const { pts, categories, fig, axis, group, groups } = this.points();
    const page = d.members_in_store > d.rows.length ? ` (this page: members ${d.rows[0].index}–${d.rows[d.rows.length - 1].index} of the ${d.members_in_store} in the store)` : "";
    this.$("#sweep-plot-note").textContent = `${pts.length} of ${d.rows.length} members have ${fig}${page}` +
      (categories ? `; ${axis} as categories: ${categories.map((c, k) => `${k} = ${c}`).join(", ")}` : "");
    const xLabel = axis === "#index" ? "member index" : axis;
    const xAxis = { label: xLabel, labelSize: 18, size: 40 };
    if (categories) Object.assign(xAxis, { incrs: [1], values: (u, ticks) => ticks.map((t) => (Number.isInteger(t) && categories[t] ? categories[t].slice(0, 14) : "")) });
    const opts = {
      width: this.plotWidth(), height: kPlotHeight,
      scales: { x: { time: false, range: (u, lo, hi) => pad(lo, hi) }, y: { range: (u, lo, hi) => pad(lo, hi) } },
      axes: [xAxis, { label: fig, labelSize: 16, size: 70, values: (u, ticks) => ticks.map(tick) }],
      legend: { show: !!group, live: false },
      // One series per group over the same x values (null where a point is another group's).
      series: [{ label: xLabel }, ...groups.map((g, k) => {
        const c = kGroupColors[k % kGroupColors.length];
        return { label: group ? `${group} = ${g}` : fig, stroke: c, paths: () => null, points: { show: true, size: 8, stroke: c, fill: c } };
      })],
    };
    this.chart = new uPlot(opts, [pts.map((p) => p[0]), ...groups.map((g) => pts.map((p) => (p[2] === g ? p[1] : null)))], holder);
  }

  plotWidth() { return Math.max(260, this.$("#sweep-plot").clientWidth || 480); }

  resize() {
    if (this.chart && Math.abs(this.chart.width - this.plotWidth()) > 2) this.chart.setSize({ width: this.plotWidth(), height: kPlotHeight });
  }

  async cancel() {
    const d = this.detail;
    if (!d) return;
    try {
      await withToken(() => api("DELETE", `/api/sweeps/${d.id}`));
      showMessage(this.$("#sweep-message"), `cancelling sweep ${d.id}…`, "ok");
    } catch (e) {
      showMessage(this.$("#sweep-message"), e.message, "error");
    }
  }
}

// An axis tick with the digits its neighbours need (uPlot's default rounds 0.00108 to 0.001).
const tick = (t) => (t === 0 ? "0" : Math.abs(t) < 1e-3 || Math.abs(t) >= 1e5 ? t.toExponential(2) : String(Number(t.toPrecision(4))));

// A range with a margin (a single point or equal values still get an extent).
function pad(lo, hi) {
  if (!Number.isFinite(lo) || !Number.isFinite(hi)) return [0, 1];
  const span = hi - lo || Math.abs(hi) || 1;
  return [lo - 0.08 * span, hi + 0.08 * span];
}

function formatDuration(s) {
  if (s < 90) return `${Math.round(s)} s`;
  if (s < 5400) return `${Math.round(s / 60)} min`;
  return `${(s / 3600).toFixed(1)} h`;
}
