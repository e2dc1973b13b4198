// The dashboard: live plots and pose from /ws, the settings form, run history and health trends.

import { api, withToken } from "./api.js";
import { Stream } from "./stream.js";
import { ColumnRing } from "./ring.js";
import { PlotSet, JOINT_COLORS, JOINT_NAMES } from "./plots.js";
import { PoseView } from "./pose.js";
import { SettingsForm } from "./controls.js";
import { RunHistory } from "./history.js";
import { TrendsView } from "./trends.js";

const $ = (s) => document.querySelector(s);
const kHistorySamples = 600000;  // 10 min at the 1 kHz control rate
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

const state = { columns: [], map: null, tCol: 0, runId: null, rig: null, conn: "connecting", frames: 0 };
const ring = new ColumnRing(LIVE.map(([n]) => n), kHistorySamples);
const plots = new PlotSet($("#live-plots"), ring, { syncKey: "live", span: Number($("#win-span").value) });
let present = new Set();  // LIVE columns the current run streams

function buildLivePlots() {
  const js = (f) => J.map((i) => ({ label: f.label(i), col: C[f.col(i)], stroke: JOINT_COLORS[i - 1] }));
  const angle = plots.add({ title: "Joint angle vs reference", unit: "[rad]",
    series: [{ label: "q", col: (j) => C[`q${j + 1}_rad`], stroke: "#1f6feb" },
      { label: "q ref", col: (j) => C[`q${j + 1}_ref_rad`], stroke: "#8b949e", dash: [5, 4] }] });
  plots.add({ title: "Tracking error", unit: "[mm] (paper Fig. 2)", series: js({ label: (i) => `e${i}`, col: (i) => `e${i}_mm` }) });
  plots.add({ title: "Valve commands", unit: "u [-] (Fig. 3)", series: js({ label: (i) => `u${i}`, col: (i) => `u${i}` }) });
  plots.add({ title: "Payload estimate vs truth", unit: "[kg] (Fig. 4)",
    series: [{ label: "estimate", col: C.payload_hat_kg, stroke: "#6e40c9" }, { label: "truth", col: C.payload_true_kg, stroke: "#5f6b7a", dash: [5, 4] }] });
  plots.add({ title: "Desired trajectory", unit: "q ref [rad] (Fig. 5)", series: js({ label: (i) => `q${i} ref`, col: (i) => `q${i}_ref_rad` }) });
  const press = plots.add({ title: "Chamber pressures", unit: "[MPa]",
    series: [{ label: "P1 (cap)", col: (j) => C[`p1_${j + 1}_pa`], stroke: "#c62828" },
      { label: "P2 (rod)", col: (j) => C[`p2_${j + 1}_pa`], stroke: "#1f6feb" }] });
  plots.add({ title: "Disturbance estimates", unit: "T̂n [N·m]", series: js({ label: (i) => `T̂n${i}`, col: (i) => `tn${i}_hat_nm` }) });
  plots.add({ title: "Friction estimates vs the plant's", unit: "b [N·s/m] (cylinder viscous; dashed: truth)",
    series: [...js({ label: (i) => `b̂${i}`, col: (i) => `b${i}_hat_n_s_m` }),
      ...J.map((i) => ({ label: `b${i} true`, col: C[`b${i}_true_n_s_m`], stroke: JOINT_COLORS[i - 1], dash: [5, 4] }))] });
  const retitle = () => {
    const j = plots.joint;
    angle.box.querySelector("h3").innerHTML = `Joint ${j + 1} (${JOINT_NAMES[j]}) angle vs reference <small>[rad]</small>`;
    press.box.querySelector("h3").innerHTML = `Chamber pressures, cylinder ${j + 1} (${JOINT_NAMES[j]}) <small>[MPa]</small>`;
  };
  retitle();
  $("#win-joint").addEventListener("change", (e) => { plots.joint = Number(e.target.value); plots.dirty = true; retitle(); });
}

function setColumns(columns) {
  state.columns = columns || [];
  state.tCol = state.columns.indexOf("t_s");
  state.map = LIVE.map(([n, scale]) => [state.columns.indexOf(n), scale]);
  present = new Set(LIVE.filter((_, k) => state.map[k][0] >= 0).map(([n]) => n));
}

function startRun(runId, columns) {
  if (runId === state.runId) return;
  state.runId = runId;
  if (columns) setColumns(columns);
  ring.clear();
  plots.dirty = true;
}

function onMessage(m) {
  if (m.type === "hello") {
    setColumns(m.columns);
    if (m.run !== null) startRun(m.run, m.columns);
  } else if (m.type === "run_status") {
    if (m.run_id !== null && m.status === "running") startRun(m.run_id, m.columns);
    refreshRig();
    if (m.status !== "running" && m.status !== "idle") runHistory.refresh().catch(() => {});
  } else if (m.type === "telemetry") {
    if (m.run_id !== state.runId) startRun(m.run_id, null);
    if (!state.map) return;
    const row = new Array(LIVE.length);
    for (const s of m.samples) {
      for (let k = 0; k < LIVE.length; k++) {
        const [c, scale] = state.map[k];
        row[k] = c >= 0 && s[c] !== null ? s[c] * scale : NaN;
      }
      ring.push(s[state.tCol], row);
    }
    state.frames++;
    state.lastTelemetry = m;
  } else if (m.type === "event") {
    const d = Object.entries(m.data).map(([k, v]) => `${k} = ${typeof v === "object" ? JSON.stringify(v) : v}`).join(", ");
    const text = `t = ${m.t_s.toFixed(3)} s: ${m.kind} (${d})`;
    showRunMessage(text.length > 200 ? text.slice(0, 199) + "…" : text, m.kind === "rejected" ? "error" : "ok");
  }
}

function onState(s) {
  state.conn = s;
  const el = $("#st-conn");
  el.dataset.state = s;
  el.textContent = s === "open" ? "connected" : s;
}

async function refreshRig() {
  try {
    const r = await api("GET", "/api/rig");
    state.rig = r.status;
    const s = r.status;
    $("#st-run").textContent = s.run_id ? `#${s.run_id} ${s.status} · ${s.controller}/${s.estimator}` : s.status;
    $("#st-time").textContent = s.running || s.run_id ? `${s.sim_time_s.toFixed(1)} s` : "—";
    $("#st-rtf").textContent = `${s.realtime_factor.toFixed(3)} (target ${s.target_realtime_factor})`;
    $("#st-jitter").textContent = `${s.jitter_p50_us.toFixed(0)} / ${s.jitter_p99_us.toFixed(0)} / ${s.jitter_max_us.toFixed(0)} µs`;
    $("#st-overruns").textContent = String(s.overruns) + (s.realtime_priority ? "" : " (no RT priority)");
    $("#btn-start").disabled = s.running;
    $("#btn-stop").disabled = !s.running;
    if (s.error) showRunMessage(`run #${s.run_id}: ${s.error}`, "error");
  } catch (e) {
    // The stream's state shows a lost server; keep polling.
  }
}

function showRunMessage(text, kind) {
  $("#run-message").textContent = text;
  $("#run-message").className = `message ${kind}`;
}

const runHistory = new RunHistory($("#view-runs"));
const trends = new TrendsView($("#view-trends"));
const form = new SettingsForm($("#settings-form"), { onApplied: () => refreshRig() });

function wire() {
  for (const b of document.querySelectorAll("nav [data-view]")) {
    b.addEventListener("click", () => {
      for (const o of document.querySelectorAll("nav [data-view]")) o.setAttribute("aria-selected", String(o === b));
      for (const v of document.querySelectorAll(".view")) v.hidden = v.id !== `view-${b.dataset.view}`;
      if (b.dataset.view === "runs") runHistory.refresh().catch((e) => console.warn(e));
      if (b.dataset.view === "trends") trends.refresh().catch((e) => console.warn(e));
      if (b.dataset.view === "live") plots.dirty = true;
    });
  }
  $("#btn-start").addEventListener("click", async () => {
    try {
      const r = await withToken(() => api("POST", "/api/runs"));
      showRunMessage(`run #${r.run_id} started`, "ok");
      refreshRig();
    } catch (e) { showRunMessage(e.message, "error"); }
  });
  $("#btn-stop").addEventListener("click", async () => {
    try {
      if (state.rig?.run_id) await withToken(() => api("POST", `/api/runs/${state.rig.run_id}/stop`));
      showRunMessage("stopping…", "ok");
    } catch (e) { showRunMessage(e.message, "error"); }
  });
  $("#win-span").addEventListener("change", (e) => { plots.view.span = Number(e.target.value); plots.dirty = true; });
  const pauseBtn = $("#btn-pause");
  const syncPause = () => {
    const paused = !plots.view.follow;
    pauseBtn.setAttribute("aria-pressed", String(paused));
    pauseBtn.textContent = paused ? "Live ▶" : "Pause";
  };
  pauseBtn.addEventListener("click", () => { plots.pause(plots.view.follow); syncPause(); });
  plots.onViewChange = syncPause;  // a zoom pauses, a double-click follows again
  // The form's apply goes through the token prompt too.
  const apply = form.apply.bind(form);
  form.apply = () => withToken(apply).catch((e) => form.message(e.message, "error"));

  // Redraw at kDrawHz, or slower when a redraw (with its paint, measured to the next frame) is
  // expensive: drawing takes at most a third of the main thread, so the page stays responsive
  // with a 10 min window even under software rendering (bench/dashboard_render.mjs).
  let last = 0, drawStart = 0, drawCost = 0;
  const frame = (now) => {
    requestAnimationFrame(frame);
    if (drawStart) {
      drawCost = 0.7 * drawCost + 0.3 * (now - drawStart);
      drawStart = 0;
    }
    if (now - last < Math.max(1000 / kDrawHz, 3 * drawCost) || $("#view-live").hidden) return;
    last = now;
    syncPause();
    drawStart = performance.now();
    plots.draw();
    $("#buffer-info").textContent = `${ring.size.toLocaleString()} samples buffered` +
      (ring.size ? ` (${(ring.tLast - ring.tFirst).toFixed(1)} s)` : "");
    if (ring.size && pose) {
      const q = [0, 1, 2].map((k) => ring.latest(C[`q${k + 1}_rad`]));
      const qr = [0, 1, 2].map((k) => ring.latest(C[`q${k + 1}_ref_rad`]));
      pose.draw(q, qr, ring.latest(C.payload_true_kg), ring.latest(C.payload_hat_kg));
    }
  };
  requestAnimationFrame(frame);
}

let pose = null;
async function main() {
  buildLivePlots();
  wire();
  const [plant] = await Promise.all([api("GET", "/api/plant"), form.load()]);
  pose = new PoseView($("#pose"), plant);
  await refreshRig();
  setInterval(refreshRig, 1000);
  new Stream({ onMessage, onState, subscribe: { rate_hz: 20, every: 1 } });
  // For tests and the console: the live buffer and counters.
  window.hydroarm = { ring, plots, state, present: () => [...present], columns: () => state.columns };
}

main().catch((e) => showRunMessage(`dashboard failed to start: ${e.message}`, "error"));
