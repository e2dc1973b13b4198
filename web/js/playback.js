// Stored runs played back: a run's (or up to four runs') figures on one sim-time axis, the arm's
// pose at a scrub slider's time, Play at 1x and 10x, the run's events as markers, and the
// difference of one signal between two runs.
//
// Samples are fetched decimated (every=N, at most kMaxRows rows per run); the slider and the pose
// show the nearest stored sample (no interpolation). The difference A - B puts B onto A's sample
// times by linear interpolation (NaN outside B's time range).

import { api } from "./api.js";
import { ColumnRing } from "./ring.js";
import { PlotSet, JOINT_COLORS, JOINT_NAMES } from "./plots.js";

export const kMaxRows = 12000;
export const kMaxCompare = 4;
export const RUN_COLORS = ["#1f6feb", "#e8710a", "#2e9d4f", "#c2185b"];
export const RUN_DASH = [undefined, [8, 4], [2, 3], [10, 3, 2, 3]];
const REF_COLOR = "#8b949e";
const kCursorHz = 30;

// Columns kept from the stored samples: [name, scale to the plotted unit].
const KEEP = [1, 2, 3].flatMap((j) => [[`q${j}_rad`, 1], [`q${j}_ref_rad`, 1], [`e${j}_mm`, 1], [`u${j}`, 1],
  [`p1_${j}_pa`, 1e-6], [`p2_${j}_pa`, 1e-6]]).concat([["payload_hat_kg", 1], ["payload_true_kg", 1]]);

export const jointLabel = (j) => `joint ${j + 1} (${JOINT_NAMES[j]})`;

// The signals of the difference plot.
export const DIFF_SIGNALS = [
  ...[0, 1, 2].map((j) => ({ name: `e${j + 1}_mm`, label: `tracking error, ${jointLabel(j)}`, unit: "mm" })),
  ...[0, 1, 2].map((j) => ({ name: `q${j + 1}_rad`, label: `angle, ${jointLabel(j)}`, unit: "rad" })),
  ...[0, 1, 2].map((j) => ({ name: `u${j + 1}`, label: `valve command, ${jointLabel(j)}`, unit: "−1…1" })),
  { name: "payload_hat_kg", label: "payload estimate", unit: "kg" },
  ...[0, 1, 2].flatMap((j) => [
    { name: `p1_${j + 1}_pa`, label: `cap-side pressure, cylinder ${j + 1} (${JOINT_NAMES[j]})`, unit: "MPa" },
    { name: `p2_${j + 1}_pa`, label: `rod-side pressure, cylinder ${j + 1} (${JOINT_NAMES[j]})`, unit: "MPa" }]),
];

const cache = new Map();  // id -> loaded run (finished runs only; a few)

// A stored run with its samples as columns: {run, every, t: Float64Array, v: {name: Float64Array}}.
export async function loadRun(id, { fresh = false } = {}) {
  if (!fresh && cache.has(id)) return cache.get(id);
  const run = await api("GET", `/api/runs/${id}`);
  const every = Math.max(1, Math.ceil(run.sample_count / kMaxRows));
  const s = await api("GET", `/api/runs/${id}/samples?format=json&every=${every}`);
  const n = s.rows.length, ti = s.columns.indexOf("t_s");
  const t = new Float64Array(n), v = {};
  for (const [name, scale] of KEEP) {
    const k = s.columns.indexOf(name);
    if (k < 0) continue;
    const a = new Float64Array(n);
    for (let i = 0; i < n; i++) { const x = s.rows[i][k]; a[i] = x === null ? NaN : x * scale; }
    v[name] = a;
  }
  for (let i = 0; i < n; i++) t[i] = s.rows[i][ti];
  const loaded = { run, every, t, v };
  if (run.status !== "running") {
    cache.set(id, loaded);
    while (cache.size > 8) cache.delete(cache.keys().next().value);
  }
  return loaded;
}
export function forgetRun(id) { cache.delete(id); }

// Index of the sample of sorted times `t` nearest to `x`.
export function nearestIndex(t, x) {
  let lo = 0, hi = t.length - 1;
  if (hi < 0) return -1;
  while (lo < hi) {
    const mid = (lo + hi) >>> 1;
    if (t[mid] < x) lo = mid + 1; else hi = mid;
  }
  return lo > 0 && Math.abs(t[lo - 1] - x) <= Math.abs(t[lo] - x) ? lo - 1 : lo;
}

// A - B on A's times, B linearly interpolated (NaN outside B's time range or where either is NaN).
export function difference(a, b, name) {
  const ya = a.v[name], yb = b.v[name], ta = a.t, tb = b.t;
  const out = new Float64Array(ta.length).fill(NaN);
  if (!ya || !yb || !tb.length) return out;
  let k = 0;
  for (let i = 0; i < ta.length; i++) {
    const x = ta[i];
    if (x < tb[0] || x > tb[tb.length - 1]) continue;
    while (k < tb.length - 2 && tb[k + 1] < x) k++;
    const k1 = Math.min(k + 1, tb.length - 1), t0 = tb[k], t1 = tb[k1];
    // At a common sample time B's own sample (so a run minus itself is exactly zero).
    const y = x === t0 ? yb[k] : x === t1 ? yb[k1] : yb[k] + ((x - t0) / (t1 - t0)) * (yb[k1] - yb[k]);
    out[i] = ya[i] - y;
  }
  return out;
}

// One ring over the runs' union of sample times; column `${r}:${name}` (NaN where run r has no
// sample at that time; the plots span the gaps). `extra` adds columns {name: (t, row0) => value}
// computed per sample of run 0 (bounds drawn as series).
export function buildRing(runs, names, extra = {}) {
  const cols = runs.flatMap((_, r) => names.map((n) => `${r}:${n}`)).concat(Object.keys(extra));
  const byTime = new Map();
  runs.forEach((x, r) => {
    for (let i = 0; i < x.t.length; i++) {
      const key = Math.round(x.t[i] * 1e6);
      let row = byTime.get(key);
      if (!row) { row = [x.t[i], new Array(cols.length).fill(NaN)]; byTime.set(key, row); }
      names.forEach((n, c) => { row[1][r * names.length + c] = x.v[n] ? x.v[n][i] : NaN; });
      if (r === 0) Object.values(extra).forEach((f, e) => { row[1][runs.length * names.length + e] = f(x, i); });
    }
  });
  const sorted = [...byTime.values()].sort((p, q) => p[0] - q[0]);
  const ring = new ColumnRing(cols, Math.max(1, sorted.length));
  for (const [t, v] of sorted) ring.push(t, v);
  return { ring, col: (r, n) => cols.indexOf(r === null ? n : `${r}:${n}`) };
}

// A plot set showing all of the ring, whatever the zoom's double-click asks.
export function fullSet(container, ring, syncKey) {
  const set = new PlotSet(container, ring, { syncKey, span: Infinity, stored: true });
  const all = () => ({ follow: false, span: Infinity, t0: ring.tFirst, t1: ring.tLast });
  set.view = all();
  set.onViewChange = (v) => { if (v.follow) { set.view = all(); set.dirty = true; } };
  return set;
}

// "DIARC / least squares" from the registry's labels (GET /api/kinds), the names otherwise.
export function kindLabel(kinds, run) {
  const c = kinds?.controllers?.find((k) => k.name === run.controller)?.label || run.controller;
  const label = (n) => kinds?.estimators?.find((k) => k.name === n)?.label || n;
  // "ls → gradient at 4 s": each estimator named by its label, as the other rows are.
  const used = run.estimators_used && run.estimators_used !== run.estimator
    ? run.estimators_used.replace(/[a-z_]+/g, (w) => (kinds?.estimators?.some((k) => k.name === w) ? label(w) : w)) : null;
  const e = used || label(run.estimator);
  return `${c} / ${e}`;
}

// The run's events as plot markers: the stored events, then the experiment's scheduled changes.
export function runEvents(run, prefix = "") {
  const fmt = (d) => Object.entries(d || {}).filter(([k]) => k !== "t_s")
    .map(([k, v]) => `${k} = ${typeof v === "object" ? JSON.stringify(v) : v}`).join(", ");
  const stored = (run.events || []).map((e) => ({ t_s: e.t_s, kind: e.kind, text: `${prefix}${e.kind}: ${fmt(e.data)}` }));
  const planned = (run.config?.events || []).map((e) => ({ t_s: e.t_s, kind: "scheduled", text: `${prefix}scheduled: ${fmt(e)}` }));
  return [...stored, ...planned].filter((e) => Number.isFinite(e.t_s));
}

// The joints the run's trajectory moves (0-based); all three when the config does not say.
export function movingJoints(run) {
  const js = run.config?.trajectory?.joints;
  if (!Array.isArray(js)) return [0, 1, 2];
  const m = js.map((j, k) => (j.move ? k : -1)).filter((k) => k >= 0);
  return m.length ? m : [0, 1, 2];
}

const el = (tag, props = {}, ...kids) => {
  const e = Object.assign(document.createElement(tag), props);
  e.append(...kids);
  return e;
};

// The playback of one to four loaded runs in `root`: transport bar, legend, pose and plots, and
// the difference plot. Run 0 drives the slider and the pose.
export class RunPlayback {
  constructor(root, { plant, kinds, PoseView }) {
    this.root = root;
    this.plant = plant;
    this.kinds = kinds;
    this.speed = 0;
    this.t = 0;
    root.classList.add("rp");
    const btn = (text, title, speed) => {
      const b = el("button", { type: "button", textContent: text, title });
      b.dataset.speed = speed;
      b.addEventListener("click", () => (speed ? this.play(speed) : this.pause()));
      return b;
    };
    this.btnPlay1 = btn("▶ 1×", "play at sim speed (space: play / pause)", 1);
    this.btnPlay10 = btn("▶ 10×", "play at ten times sim speed", 10);
    this.btnPause = btn("❚❚ pause", "pause", 0);
    this.slider = el("input", { type: "range", min: 0, max: 1, step: "any", value: 0, className: "rp-slider" });
    this.slider.setAttribute("aria-label", "sim time of the shown sample");
    this.slider.addEventListener("input", () => { this.pause(); this.seek(Number(this.slider.value)); });
    this.timeOut = el("output", { className: "rp-time" });
    this.jointSel = el("select", { className: "rp-joint" });
    this.jointSel.setAttribute("aria-label", "joints shown");
    this.jointSel.add(new Option("all joints", "all"));
    for (const j of [0, 1, 2]) this.jointSel.add(new Option(jointLabel(j), String(j)));
    this.jointSel.addEventListener("change", () => this.render());
    this.bar = el("div", { className: "rp-bar" }, this.btnPlay1, this.btnPlay10, this.btnPause, this.slider, this.timeOut,
      el("label", {}, "show ", this.jointSel));
    this.bar.addEventListener("keydown", (e) => {
      if (e.key === " " && e.target.tagName !== "BUTTON") { e.preventDefault(); this.speed ? this.pause() : this.play(1); }
    });
    this.legend = el("div", { className: "rp-legend" });
    this.canvas = el("canvas", { width: 340, height: 156 });
    this.canvas.setAttribute("aria-label", "arm pose at the slider's time");
    this.poseCaption = el("figcaption");
    this.pose = new PoseView(this.canvas, plant);
    // A resize clears the canvas (PoseView sizes its backing store): draw the shown sample again.
    new ResizeObserver(() => requestAnimationFrame(() => { if (this.index !== undefined) this.drawAt(this.index); })).observe(this.canvas);
    this.plotsBox = el("div", { className: "plots rp-plots" });
    this.grid = el("div", { className: "rp-grid" }, el("figure", { className: "pose-figure rp-pose" }, this.canvas, this.poseCaption), this.plotsBox);
    // Difference of one signal between two runs.
    this.diffSignal = el("select", { name: "diff-signal" });
    for (const s of DIFF_SIGNALS) this.diffSignal.add(new Option(`${s.label} [${s.unit}]`, s.name));
    this.diffA = el("select", { name: "diff-a" });
    this.diffB = el("select", { name: "diff-b" });
    for (const s of [this.diffSignal, this.diffA, this.diffB]) s.addEventListener("change", () => { s.dataset.user = s.value; this.renderDiff(); });
    this.diffInfo = el("span", { className: "muted rp-diff-info" });
    this.diffPlots = el("div", { className: "plots rp-diff-plots" });
    this.diff = el("section", { className: "rp-diff" },
      el("div", { className: "rp-diff-bar" }, el("strong", { textContent: "Difference A − B" }),
        el("label", {}, "signal ", this.diffSignal), el("label", {}, "A ", this.diffA), el("label", {}, "B ", this.diffB), this.diffInfo),
      this.diffPlots);
    root.replaceChildren(this.bar, this.legend, this.grid, this.diff);
    this.tick = this.tick.bind(this);
    document.addEventListener("visibilitychange", () => { if (document.hidden) this.pause(); });
  }

  // Shows `runs` (loaded, 1..4); keeps the slider's time when the first run stays the same.
  show(runs) {
    const keepT = this.runs?.[0]?.run.id === runs[0].run.id;
    this.runs = runs;
    const a = runs[0];
    this.tFirst = a.t.length ? a.t[0] : 0;
    this.tLast = a.t.length ? a.t[a.t.length - 1] : 0;
    this.slider.min = String(this.tFirst);
    this.slider.max = String(this.tLast);
    if (runs.length > 1 && this.jointSel.value === "all") this.jointSel.value = String(movingJoints(a.run)[0]);
    this.legend.replaceChildren(...runs.map((x, r) => {
      const sw = el("span", { className: "rp-swatch" });
      sw.style.borderTopColor = RUN_COLORS[r];
      sw.style.borderTopStyle = r === 0 ? "solid" : r === 2 ? "dotted" : "dashed";
      const item = el("span", { className: "rp-legend-item", title: `${x.run.name}: ${x.run.status}, ${x.run.sample_count} samples` +
        (x.every > 1 ? ` (every ${x.every}th shown)` : "") }, sw,
        el("b", { textContent: `run ${x.run.id}` }), ` ${kindLabel(this.kinds, x.run)} · ${x.run.name} · ${x.run.status}`);
      item.dataset.run = x.run.id;
      return item;
    }));
    // A and B: the user's choice while that run is shown, else the first and the second run.
    [this.diffA, this.diffB].forEach((s, k) => {
      s.replaceChildren(...runs.map((x) => new Option(`run ${x.run.id} (${kindLabel(this.kinds, x.run)})`, String(x.run.id))));
      const user = runs.some((x) => String(x.run.id) === s.dataset.user);
      s.value = user ? s.dataset.user : String(runs[Math.min(k, runs.length - 1)].run.id);
    });
    this.render();
    this.renderDiff();
    this.seek(keepT ? this.t : this.tFirst);
  }

  // The figures: tracking error, valve commands, payload estimate vs truth, joint angles vs reference.
  render() {
    const runs = this.runs;
    const js = this.jointSel.value === "all" ? [0, 1, 2] : [Number(this.jointSel.value)];
    const byJoint = js.length > 1;  // colour by joint (dash by run), else colour by run
    const names = KEEP.map(([n]) => n);
    const { ring, col } = buildRing(runs, names);
    this.ring = ring;
    this.plotsBox.replaceChildren();
    const set = fullSet(this.plotsBox, ring, "playback");
    const h = chartHeight(2, 250);
    // Short legend labels (the legend above names the runs): "joint 1", "j1 #12", "run 12".
    const tag = (r) => (runs.length > 1 ? ` #${runs[r].run.id}` : "");
    const per = (name) => runs.flatMap((x, r) => js.map((j) => ({
      label: runs.length === 1 ? `joint ${j + 1}` : byJoint ? `j${j + 1} #${x.run.id}` : `run ${x.run.id}`, col: col(r, name(j)), stroke: byJoint ? JOINT_COLORS[j] : RUN_COLORS[r], dash: RUN_DASH[r], spanGaps: true })));
    const jt = js.length > 1 ? "" : `, ${jointLabel(js[0])}`;
    set.add({ title: `Tracking error${jt}`, unit: "[mm] (paper Fig. 2)", height: h, series: per((j) => `e${j + 1}_mm`) });
    set.add({ title: `Valve commands${jt}`, unit: "[−1…1] (Fig. 3)", height: h, series: per((j) => `u${j + 1}`) });
    set.add({ title: "Payload estimate vs truth", unit: "[kg] (Fig. 4)", height: h, series: runs.flatMap((x, r) => [
      { label: runs.length > 1 ? `truth${tag(r)}` : "truth", col: col(r, "payload_true_kg"), stroke: "#5f6b7a", dash: [3, 3], spanGaps: true },
      { label: runs.length > 1 ? `est.${tag(r)}` : "estimate", col: col(r, "payload_hat_kg"), stroke: runs.length > 1 ? RUN_COLORS[r] : "#6e40c9", dash: RUN_DASH[r], spanGaps: true }]) });
    set.add({ title: `Joint angles vs reference${jt}`, unit: "[rad] (Fig. 5; grey: reference)", height: h, series: [
      ...js.map((j) => ({ label: `ref ${j + 1}`, col: col(0, `q${j + 1}_ref_rad`), stroke: REF_COLOR, dash: [5, 4], spanGaps: true })),
      ...per((j) => `q${j + 1}_rad`)] });
    set.drawHidden = true;
    set.draw();
    set.setEvents?.(runs.flatMap((x) => runEvents(x.run, runs.length > 1 ? `#${x.run.id} ` : "")));
    this.set = set;
    if (this.t) set.setCursor?.(this.t);
  }

  renderDiff() {
    const runs = this.runs;
    if (!runs) return;
    const a = runs.find((x) => String(x.run.id) === this.diffA.value) || runs[0];
    const b = runs.find((x) => String(x.run.id) === this.diffB.value) || runs[0];
    const sig = DIFF_SIGNALS.find((s) => s.name === this.diffSignal.value);
    const d = difference(a, b, sig.name);
    const ring = new ColumnRing(["diff"], Math.max(1, a.t.length));
    let max = 0;
    for (let i = 0; i < a.t.length; i++) { ring.push(a.t[i], [d[i]]); if (Math.abs(d[i]) > max) max = Math.abs(d[i]); }
    this.diffRing = ring;
    this.diffMax = max;
    this.diffPlots.replaceChildren();
    const set = fullSet(this.diffPlots, ring, "playback");
    set.add({ title: `${sig.label}: run ${a.run.id} − run ${b.run.id}`, unit: `[${sig.unit}]`, height: chartHeight(3, 180),
      series: [{ label: `A − B`, col: 0, stroke: "#c2185b", spanGaps: true }] });
    set.drawHidden = true;
    set.draw();
    this.diffSet = set;
    this.diffInfo.textContent = `largest |A − B| = ${fmtNum(max)} ${sig.unit} · B linearly interpolated onto A's sample times` +
      (a === b ? " (a run with itself: zero)" : "");
    if (this.t) set.setCursor?.(this.t);
  }

  // The nearest stored sample of run 0 to `t`: slider, time, cursors, pose.
  seek(t) {
    const a = this.runs?.[0];
    if (!a || !a.t.length) return;
    const i = nearestIndex(a.t, t);
    this.t = Math.min(this.tLast, Math.max(this.tFirst, t));
    this.index = i;
    this.slider.value = String(this.t);
    this.drawAt(i);
  }

  drawAt(i) {
    const a = this.runs[0], ts = a.t[i], v = a.v;
    this.shownT = ts;
    this.timeOut.textContent = `t = ${ts.toFixed(3)} s of ${this.tLast.toFixed(1)} s`;
    this.set?.setCursor?.(ts);
    this.diffSet?.setCursor?.(ts);
    const q = [0, 1, 2].map((k) => v[`q${k + 1}_rad`]?.[i] ?? 0);
    const qr = [0, 1, 2].map((k) => v[`q${k + 1}_ref_rad`]?.[i] ?? NaN);
    this.pose.draw(q, qr.every(Number.isFinite) ? qr : null, v.payload_true_kg?.[i] ?? 0, v.payload_hat_kg?.[i]);
    const kg = (x) => (Number.isFinite(x) ? `${x.toFixed(2)} kg` : "—");
    this.poseCaption.textContent = `run ${a.run.id} at t = ${ts.toFixed(3)} s: payload ${kg(v.payload_true_kg?.[i])}, ` +
      `estimate ${kg(v.payload_hat_kg?.[i])}; top view (swing) and side view (boom, stick), dashed: reference`;
  }

  play(speed) {
    if (!this.runs) return;
    if (this.t >= this.tLast) this.seek(this.tFirst);
    this.speed = speed;
    this.syncButtons();
    this.lastFrame = performance.now();
    this.lastDraw = 0;
    if (!this.raf) this.raf = requestAnimationFrame(this.tick);
  }

  pause() {
    this.speed = 0;
    this.syncButtons();
    if (this.raf) cancelAnimationFrame(this.raf);
    this.raf = 0;
    if (this.runs && this.index !== undefined && this.shownT !== this.runs[0].t[this.index]) this.drawAt(this.index);
  }

  syncButtons() {
    this.btnPlay1.setAttribute("aria-pressed", String(this.speed === 1));
    this.btnPlay10.setAttribute("aria-pressed", String(this.speed === 10));
    this.btnPause.disabled = !this.speed;
  }

  tick(now) {
    this.raf = 0;
    if (!this.speed) return;
    if (!this.root.isConnected || this.root.offsetParent === null) { this.pause(); return; }
    const dt = Math.min(0.25, (now - this.lastFrame) / 1000);  // a stalled tab does not jump
    this.lastFrame = now;
    this.t = Math.min(this.tLast, this.t + dt * this.speed);
    this.slider.value = String(this.t);
    if (now - this.lastDraw >= 1000 / kCursorHz || this.t >= this.tLast) {
      this.lastDraw = now;
      this.index = nearestIndex(this.runs[0].t, this.t);
      this.drawAt(this.index);
    }
    if (this.t >= this.tLast) { this.pause(); return; }
    this.raf = requestAnimationFrame(this.tick);
  }
}

// A chart's canvas height so that `rows` of charts (title, axis, legend) fit under the page's
// bars, within [150, max] px.
export function chartHeight(rows, max) {
  return Math.round(Math.max(140, Math.min(max, (window.innerHeight - 300) / rows - 95)));
}

export function fmtNum(v, d = 3) {
  if (v === null || v === undefined || !Number.isFinite(v)) return "—";
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(2);
  return v.toFixed(d);
}
