// The dashboard: live plots and pose from /ws (back-filled from the store when the page opens
// during or after a run), the settings form, run history, the paper view, health trends and the
// health report (per component), parameter sweeps;
// the server's reachability and the rig's status in the top bar.

import { api, ApiError, withToken } from "./api.js";
import { Stream } from "./stream.js";
import { ColumnRing } from "./ring.js";
import { PlotSet, JOINT_COLORS } from "./plots.js";
import { PoseView } from "./pose.js";
import { SettingsForm, JOINT_LABELS } from "./controls.js";
import { RunHistory } from "./history.js";
import { TrendsView } from "./trends.js";
import { PaperView } from "./paper.js";
import { HealthView } from "./health.js";
import { SweepsView } from "./sweeps.js";
import { showMessage } from "./message.js";

const $ = (s) => document.querySelector(s);
const kHistorySamples = 600000;  // 10 min at the 1 kHz control rate
const kBackfillRows = 20000;     // stored samples fetched when the page opens mid-run (decimated)
const kDrawHz = 15;
const J = [1, 2, 3];

// Live columns kept in the ring: [stream column, scale to the plotted unit].
const LIVE = [
  ...J.map((i) => [`q${i}_rad`, 1]), ...J.map((i) => [`q${i}_ref_rad`, 1]), ...J.map((i) => [`e${i}_mm`, 1]),
  ...J.map((i) => [`u${i}`, 1]), ...J.map((i) => [`p1_${i}_pa`, 1e-6]), ...J.map((i) => [`p2_${i}_pa`, 1e-6]),
  ["payload_hat_kg", 1], ["payload_true_kg", 1], ...J.map((i) => [`tn${i}_hat_nm`, 1]), ...J.map((i) => [`b${i}_hat_n_s_m`, 1]),
  ...J.map((i) => [`b${i}_true_n_s_m`, 1]),
];
const C = Object.fromEntries(LIVE.map(([n], k) => [n, k]));

const state = {
  columns: [], map: null, tCol: 0, runId: null, rig: null, conn: "connecting", frames: 0,
  down: null,        // Date the server was first found unreachable, null while it answers
  events: [],        // the run's events as time-axis markers
  backfilling: null, // live telemetry held while the run's stored history loads: [messages]
  controlPeriod: 1e-3,
};
const ring = new ColumnRing(LIVE.map(([n]) => n), kHistorySamples);
const plots = new PlotSet($("#live-plots"), ring, { syncKey: "live", span: Number($("#win-span").value) });
let present = new Set();  // LIVE columns the current run streams
let errorChart = null;

function buildLivePlots() {
  const js = (f) => J.map((i) => ({ label: f.label(i), col: C[f.col(i)], stroke: JOINT_COLORS[i - 1] }));
  // The paper's figures first: at 1280 x 720 tracking error (Fig. 2) and payload (Fig. 4) are
  // the first row, on screen without scrolling.
  errorChart = plots.add({ title: "Tracking error", unit: "e [mm] (paper Fig. 2)",
    series: js({ label: (i) => `e${i} ${JOINT_LABELS[i - 1]}`, col: (i) => `e${i}_mm` }) });
  plots.add({ title: "Payload estimate vs truth", unit: "[kg] (Fig. 4)",
    series: [{ label: "estimate", col: C.payload_hat_kg, stroke: "#6e40c9" }, { label: "truth", col: C.payload_true_kg, stroke: "#5f6b7a", dash: [5, 4] }] });
  plots.add({ title: "Valve commands", unit: "u [-] (Fig. 3)", series: js({ label: (i) => `u${i} ${JOINT_LABELS[i - 1]}`, col: (i) => `u${i}` }) });
  const angle = plots.add({ title: "Joint angle vs reference", unit: "[rad]",
    series: [{ label: "q", col: (j) => C[`q${j + 1}_rad`], stroke: "#1f6feb" },
      { label: "q ref", col: (j) => C[`q${j + 1}_ref_rad`], stroke: "#8b949e", dash: [5, 4] }] });
  plots.add({ title: "Desired trajectory", unit: "q ref [rad] (Fig. 5)", series: js({ label: (i) => `q${i} ref`, col: (i) => `q${i}_ref_rad` }) });
  const press = plots.add({ title: "Chamber pressures", unit: "[MPa]",
    series: [{ label: "P1 (cap side)", col: (j) => C[`p1_${j + 1}_pa`], stroke: "#c62828" },
      { label: "P2 (rod side)", col: (j) => C[`p2_${j + 1}_pa`], stroke: "#1f6feb" }] });
  plots.add({ title: "Disturbance estimates", unit: "T̂n [N·m]", series: js({ label: (i) => `T̂n${i}`, col: (i) => `tn${i}_hat_nm` }) });
  plots.add({ title: "Friction estimates vs the plant's", unit: "b [N·s/m] (cylinder viscous; dashed: truth)",
    series: [...js({ label: (i) => `b̂${i}`, col: (i) => `b${i}_hat_n_s_m` }),
      ...J.map((i) => ({ label: `b${i} true`, col: C[`b${i}_true_n_s_m`], stroke: JOINT_COLORS[i - 1], dash: [5, 4] }))] });
  const retitle = () => {
    const j = plots.joint;
    angle.box.querySelector("h3").innerHTML = `Angle of ${JOINT_LABELS[j]} vs reference <small>[rad]</small>`;
    press.box.querySelector("h3").innerHTML = `Chamber pressures, cylinder ${j + 1} (${JOINT_LABELS[j].split(" ")[2].slice(1, -1)}) <small>[MPa]</small>`;
  };
  retitle();
  $("#win-joint").addEventListener("change", (e) => { plots.joint = Number(e.target.value); plots.dirty = true; retitle(); });
  $("#live-plots").append($(".pose-figure"));  // the pose is the grid's last cell
}

// The tracking-error plot shows the joints the trajectory moves (the paper's Fig. 2 is the
// swing's error; a held joint's start transient would set the scale); the legend brings the
// others back.
function showMovingJoints(settings) {
  const joints = settings?.trajectory?.joints;
  if (!joints || !plots.setSeriesShown) return;
  const idx = plots.charts.indexOf(errorChart);
  const moving = joints.map((j) => !!j.move);
  if (!moving.some(Boolean)) return;
  moving.forEach((m, k) => plots.setSeriesShown(idx, k, m));
}

function setColumns(columns) {
  state.columns = columns || [];
  state.tCol = state.columns.indexOf("t_s");
  state.map = LIVE.map(([n, scale]) => [state.columns.indexOf(n), scale]);
  present = new Set(LIVE.filter((_, k) => state.map[k][0] >= 0).map(([n]) => n));
}

function pushRows(rows, tCol, map) {
  const row = new Array(LIVE.length);
  for (const s of rows) {
    for (let k = 0; k < LIVE.length; k++) {
      const [c, scale] = map[k];
      row[k] = c >= 0 && s[c] !== null ? s[c] * scale : NaN;
    }
    ring.push(s[tCol], row);
  }
}

function setEvents(list) {
  state.events = list;
  plots.setEvents?.(list);
}

function eventText(ev) {
  const d = Object.entries(ev.data || {}).map(([k, v]) => `${k} = ${typeof v === "object" ? JSON.stringify(v) : v}`).join(", ");
  const text = `${ev.kind}${d ? ` (${d})` : ""}`;
  return text.length > 160 ? text.slice(0, 159) + "…" : text;
}

// A new run on the rig (or the page opened during or after one): the ring starts over with the
// run's stored history, decimated, then continues live. Live frames that arrive meanwhile are
// held and appended after the history (bounded: at most the few seconds the fetch takes).
async function startRun(runId, columns, { backfill = false } = {}) {
  if (runId === state.runId) return;
  state.runId = runId;
  if (columns) setColumns(columns);
  ring.clear();
  setEvents([]);
  plots.follow?.();
  plots.dirty = true;
  if (!backfill || runId === null) return;
  state.backfilling = [];
  try {
    const run = await api("GET", `/api/runs/${runId}`);
    setEvents((run.events || []).map((e) => ({ t_s: e.t_s, kind: e.kind, text: eventText(e) })));
    if (run.sample_count > 0) {
      const cols = ["t_s", ...LIVE.map(([n]) => n).filter((n) => present.has(n))];
      const every = Math.max(1, Math.ceil(run.sample_count / kBackfillRows));
      const url = `/api/runs/${runId}/samples?format=json&every=${every}`;
      // The rig's columns may not all be in an older run's samples: then all of its columns.
      const s = await api("GET", `${url}&columns=${cols.join(",")}`).catch((e) => {
        if (e instanceof ApiError && e.status === 422) return api("GET", url);
        throw e;
      });
      if (state.runId !== runId) return;
      const map = LIVE.map(([n, scale]) => [s.columns.indexOf(n), scale]);
      const tLive = state.backfilling.length ? state.backfilling[0].samples[0]?.[state.tCol] : Infinity;
      ring.clear();
      pushRows(s.rows.filter((r) => r[0] < tLive), s.columns.indexOf("t_s"), map);
      state.backfilled = { run: runId, rows: s.rows.length, every };
    }
  } catch (e) {
    showRunMessage(`history of run #${runId} not loaded: ${e.message}`, "error");
  } finally {
    const held = state.backfilling || [];
    state.backfilling = null;
    for (const m of held) onTelemetry(m);
    plots.dirty = true;
  }
}

function onTelemetry(m) {
  if (state.backfilling) { state.backfilling.push(m); return; }
  if (!state.map) return;
  pushRows(m.samples, state.tCol, state.map);
  state.frames++;
  state.lastTelemetry = m;
}

function onMessage(m) {
  if (m.type === "hello") {
    setColumns(m.columns);
    if (m.run !== null) startRun(m.run, m.columns, { backfill: true });
  } else if (m.type === "run_status") {
    if (m.run_id !== null && m.status === "running") {
      startRun(m.run_id, m.columns);
      showRunMessage(`run #${m.run_id} running`, "ok");
    } else if (m.run_id !== null && m.status !== "idle") {
      showRunMessage(`run #${m.run_id} ${m.status}`, m.status === "completed" || m.status === "stopped" ? "ok" : "error");
    }
    refreshRig();
    if (m.status !== "running" && m.status !== "idle") runHistory.refresh().catch(() => {});
  } else if (m.type === "telemetry") {
    if (m.run_id !== state.runId) startRun(m.run_id, null);
    onTelemetry(m);
  } else if (m.type === "sweep_progress") {
    sweeps.onProgress(m);
  } else if (m.type === "event") {
    const text = eventText(m);
    setEvents([...state.events, { t_s: m.t_s, kind: m.kind, text }]);
    showRunMessage(`t = ${m.t_s.toFixed(3)} s: ${text}`, m.kind === "rejected" ? "error" : "ok");
  }
}

// Reachability: the stream's state and the REST calls together. Down: a banner with the time it
// was first noticed, every action disabled, the run's state unknown (not the last one seen).
function setReachable(up) {
  if (up === !state.down) return;
  if (!up) {
    state.down = new Date();
    const t = state.down.toLocaleTimeString([], { hour12: false });
    $("#banner").textContent = `Server unreachable since ${t}: reconnecting by itself; actions are disabled until it answers.`;
    $("#banner").hidden = false;
    document.body.classList.add("offline");
    for (const b of document.querySelectorAll("#btn-start, #btn-stop")) b.disabled = true;
    form.setEnabled(false);
    setServerActions(false);
    $("#st-run").textContent = "unknown (server unreachable)";
    $("#st-rtf").textContent = $("#st-jitter").textContent = $("#st-overruns").textContent = "—";
    showRunMessage("", "");
  } else {
    state.down = null;
    $("#banner").hidden = true;
    document.body.classList.remove("offline");
    form.setEnabled(true);
    setServerActions(true);
  }
}

// The controls of the other views that ask the server (a stored run's playback works on
// what it has loaded and stays usable). Rows drawn while down carry the body's offline class.
const kServerActions = "#runs-filter select, #runs-refresh, #runs-prev, #runs-next, #view-runs [data-act], #paper-root select, #view-trends button, #view-health button, #view-health select, #view-health input, #view-sweeps button, #sweep-pick";
function setServerActions(on) {
  for (const el of document.querySelectorAll(kServerActions)) {
    if (el.tagName === "A") { el.toggleAttribute("inert", !on); continue; }
    if (!on) { el.dataset.wasDisabled = String(el.disabled); el.disabled = true; }
    else if (el.dataset.wasDisabled !== undefined) { el.disabled = el.dataset.wasDisabled === "true"; delete el.dataset.wasDisabled; }
  }
}

function onState(s) {
  const was = state.conn;
  state.conn = s;
  const el = $("#st-conn");
  el.dataset.state = s === "open" ? "open" : state.everOpen ? "down" : s;
  el.textContent = s === "open" ? "connected" : s;
  if (s === "open") {
    if (state.everOpen && was !== "open") {
      // Back after an outage: the server may have restarted with other settings and another run.
      state.runId = undefined;
      form.load().then(() => form.message("Reconnected: settings reloaded from the server.", "ok")).catch(() => {});
    }
    state.everOpen = true;
    refreshRig();
  } else if (state.everOpen) {
    setReachable(false);
  }
}

const health = (ok) => (ok ? "healthy" : "degraded");

async function refreshRig() {
  let r;
  try {
    r = await api("GET", "/api/rig");
  } catch (e) {
    if (!(e instanceof Error && "status" in e)) setReachable(false);  // no answer at all (not an HTTP error)
    return;
  }
  if (state.conn === "open") setReachable(true);
  state.rig = r.status;
  const s = r.status;
  if (form.sync(r)) showMovingJoints(r.settings);
  setText($("#st-run"), s.run_id ? `#${s.run_id} ${s.status} · ${s.controller}/${s.estimator}` : s.status);
  setText($("#st-time"), s.running || s.run_id ? `${s.sim_time_s.toFixed(1)} s` : "—");
  const target = s.target_realtime_factor === 0 ? "as fast as possible" : `target ${s.target_realtime_factor}`;
  setText($("#st-rtf"), s.running || s.run_id ? `${s.realtime_factor.toFixed(3)} (${target})` : `— (${target})`);
  const periodUs = state.controlPeriod * 1e6;
  const jit = $("#st-jitter");
  setText(jit, `${s.jitter_p50_us.toFixed(0)} / ${s.jitter_p99_us.toFixed(0)} / ${s.jitter_max_us.toFixed(0)} µs`);
  jit.dataset.health = s.running ? health(s.jitter_p99_us < periodUs) : "";
  jit.title = s.running ? `${health(s.jitter_p99_us < periodUs)}: p99 ${s.jitter_p99_us < periodUs ? "under" : "over"} one control period (${periodUs.toFixed(0)} µs)` : "";
  const ticks = s.sim_time_s / state.controlPeriod;
  const share = ticks > 0 ? s.overruns / ticks : 0;
  const ov = $("#st-overruns");
  setText(ov, `${s.overruns} (${(100 * share).toFixed(2)} %)` + (s.realtime_priority ? "" : " · no RT priority"));
  ov.dataset.health = s.running ? health(share < 0.01) : "";
  ov.title = `${s.overruns} of ${Math.round(ticks)} ticks late by more than one period` + (s.realtime_priority ? "" : "; the rig thread has no real-time priority here");
  $("#btn-start").disabled = s.running || !!state.down;
  $("#btn-stop").disabled = !s.running || !!state.down;
  const err = s.error ? `run #${s.run_id}: ${s.error}` : null;
  if (err && err !== state.lastError) showRunMessage(err, "error");  // once, not at every poll
  state.lastError = err;
  // Opened after a run: show that run's history (the stream only carries the running one).
  if (state.runId === undefined && state.columns.length) startRun(s.run_id ?? null, null, { backfill: !!s.run_id });
}

// Writes only a change: assigning textContent, even the same text, relayouts and repaints.
function setText(el, text) {
  if (el.textContent !== text) el.textContent = text;
}

function showRunMessage(text, kind) { showMessage($("#run-message"), text, kind); }

const runHistory = new RunHistory($("#view-runs"));
const trends = new TrendsView($("#view-trends"));
const paper = new PaperView($("#paper-root"));
const healthView = new HealthView($("#health-root"));  // refreshed on entering its view, never polled
const form = new SettingsForm($("#settings-form"), { onApplied: () => refreshRig() });
const sweeps = new SweepsView($("#sweeps-root"));  // refreshed on entering its view; live from sweep_progress
const views = { runs: runHistory, trends, paper, health: healthView, sweeps };

function showView(name) {
  for (const o of document.querySelectorAll("nav [data-view]")) o.setAttribute("aria-selected", String(o.dataset.view === name));
  for (const v of document.querySelectorAll(".view")) v.hidden = v.id !== `view-${name}`;
  views[name]?.refresh().catch((e) => console.warn(e));
  if (name === "live") plots.dirty = true;
  if (location.hash.slice(1).split("/")[0] !== name) history.replaceState(null, "", `#${name}`);
}

function wire() {
  for (const b of document.querySelectorAll("nav [data-view]")) b.addEventListener("click", () => showView(b.dataset.view));
  $("#btn-start").addEventListener("click", async () => {
    try {
      const r = await withToken(() => api("POST", "/api/runs"));
      showRunMessage(`run #${r.run_id} started`, "ok");
      refreshRig();
    } catch (e) { showRunMessage(e.message, "error"); }
  });
  $("#btn-stop").addEventListener("click", async () => {
    const id = state.rig?.run_id;
    if (!id) return;
    // Before the request: the stream's "stopped" may arrive before the POST's answer.
    showRunMessage(`stopping run #${id}…`, "ok");
    try {
      await withToken(() => api("POST", `/api/runs/${id}/stop`));
    } catch (e) { showRunMessage(e.message, "error"); }
  });
  $("#win-span").addEventListener("change", (e) => {
    // "whole run" (Infinity) follows too: the window grows with the run.
    plots.view = { ...plots.view, follow: true, span: Number(e.target.value) };
    plots.onViewChange?.(plots.view);
    plots.dirty = true;
    plots.requestDraw?.();
  });
  const pauseBtn = $("#btn-pause");
  const syncPause = () => {
    const paused = !plots.view.follow;
    if (pauseBtn.getAttribute("aria-pressed") !== String(paused)) pauseBtn.setAttribute("aria-pressed", String(paused));
    setText(pauseBtn, paused ? "Live ▶" : "Pause");
  };
  pauseBtn.addEventListener("click", () => { plots.pause(plots.view.follow); syncPause(); });
  const onView = plots.onViewChange;
  plots.onViewChange = (v) => { onView?.(v); syncPause(); };  // a zoom pauses, a double-click follows again
  // The form's apply goes through the token prompt too.
  const apply = form.apply.bind(form);
  form.apply = () => withToken(apply).catch((e) => form.message(e.message, "error"));
  // A phone shows the plots first and folds the settings away.
  if (matchMedia("(max-width: 700px)").matches) $("#settings-fold").open = false;

  // Redraw at kDrawHz, or slower when a redraw (with its paint, measured to the next frame) is
  // expensive: drawing takes at most a third of the main thread, so the page stays responsive
  // with a 10 min window even under software rendering (bench/dashboard_render.mjs). A timer
  // asks for each frame: a standing requestAnimationFrame loop would make the compositor produce
  // 60 frames a second for nothing.
  let drawCost = 0;
  const next = () => setTimeout(() => requestAnimationFrame(frame), Math.max(1000 / kDrawHz, 3 * drawCost));
  const frame = () => {
    if ($("#view-live").hidden) { next(); return; }
    syncPause();
    const drawStart = performance.now();
    plots.draw();
    const now = drawStart;
    if (now - lastText > kTextMs) {  // a text change relayouts and repaints: 2 Hz is enough to read
      lastText = now;
      setText($("#buffer-info"), ring.size ? `${ring.size.toLocaleString()} samples (${(ring.tLast - ring.tFirst).toFixed(1)} s)` +
        (state.backfilled && state.backfilled.run === state.runId ? `; history from the store${state.backfilled.every > 1 ? `, every ${state.backfilled.every}th stored sample` : ""}` : "") : "no samples yet");
    }
    if (ring.size && pose && poseOnScreen) {
      const q = [0, 1, 2].map((k) => ring.latest(C[`q${k + 1}_rad`]));
      const qr = [0, 1, 2].map((k) => ring.latest(C[`q${k + 1}_ref_rad`]));
      const args = [q, qr, ring.latest(C.payload_true_kg), ring.latest(C.payload_hat_kg)];
      const key = JSON.stringify(args, (k, v) => (typeof v === "number" ? Math.round(v * 1e3) : v));  // mrad, g
      if (key !== lastPose) { lastPose = key; pose.draw(...args); }
    }
    requestAnimationFrame((t) => {  // the paint of this frame is done by the next one
      drawCost = 0.7 * drawCost + 0.3 * (t - drawStart);
      next();
    });
  };
  // The pose is drawn only while on screen (the grid's last cell, below the fold on a laptop).
  let poseOnScreen = true, lastPose = "", lastText = 0;
  const kTextMs = 500;
  new IntersectionObserver(([e]) => { poseOnScreen = e.isIntersecting; lastPose = ""; }).observe($("#pose"));
  next();
}

let pose = null;
async function main() {
  buildLivePlots();
  wire();
  const [plant, rig] = await Promise.all([api("GET", "/api/plant"), form.load()]);
  state.controlPeriod = plant.integration?.control_period_s ?? state.controlPeriod;
  pose = new PoseView($("#pose"), plant);
  showMovingJoints(rig.settings);
  state.runId = undefined;  // the first status decides what the plots show
  await refreshRig();
  setInterval(refreshRig, 1000);
  new Stream({ onMessage, onState, subscribe: { rate_hz: 20, every: 1 } });
  // The view named by the hash, at load and when the hash changes (a pasted link, Back).
  // #runs/ID opens that run (the Sweeps view's member links).
  const fromHash = () => {
    const [name = "live", arg] = location.hash.slice(1).split("/");
    if (!document.querySelector(`#view-${name || "live"}`)) return;
    showView(name || "live");
    if (name === "runs" && /^[1-9][0-9]{0,15}$/.test(arg || "")) runHistory.act("open", Number(arg)).catch((e) => console.warn(e));
  };
  window.addEventListener("hashchange", fromHash);
  fromHash();
  // For tests and the console: the live buffer and counters.
  window.hydroarm = { ring, plots, state, form, sweeps, present: () => [...present], columns: () => state.columns };
}

main().catch((e) => showRunMessage(`dashboard failed to start: ${e.message}`, "error"));
