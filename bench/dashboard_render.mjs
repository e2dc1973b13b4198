// Render benchmark of the dashboard (run on purpose, not a test):
//
//   node bench/dashboard_render.mjs BUILD_DIR
//
// Starts hydroarm-server (idle), opens the dashboard in Debian's Chromium, fills the live ring
// with 10 minutes of synthetic 1 kHz samples (600 000) and reports: push throughput, the time of
// one redraw of all live plots (decimation + uPlot's paint) for 10 s, 1 min and 10 min windows
// (median and max over 30), of the charts on screen only (10 min window, 1440 x 900), the points
// each plot draws, a playback cursor move (setCursor) and the page's JS heap.
//
//   node bench/dashboard_render.mjs BUILD_DIR --live [SECONDS] [SPAN_S]
//
// CPU of the page during a live run: starts a real run on the bench's own server (POST
// /api/runs, real-time factor 1), waits 5 s, then over SECONDS (30) reads the renderer
// process's CPU time (/proc/<pid>/stat utime+stime, all its threads), the GPU/viz process's
// (Chromium composites in software there with --disable-gpu) and the main thread's task time
// (CDP Performance.getMetrics TaskDuration); reports each as % of one core, with the window
// SPAN_S (30 s, the page's default) and the draws per second.
import { spawn } from "node:child_process";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import { createRequire } from "node:module";

const require = createRequire(new URL("../tests/browser/package.json", import.meta.url));
const { chromium } = require("playwright-core");
const BUILD = process.argv[2] || "build";
const SOURCE = path.dirname(path.dirname(new URL(import.meta.url).pathname));
const tmp = fs.mkdtempSync(path.join(os.tmpdir(), "hydroarm-render-"));
const LIVE = process.argv.includes("--live");
const liveArgs = process.argv.slice(process.argv.indexOf("--live") + 1).map(Number);
const LIVE_S = LIVE && liveArgs[0] > 0 ? liveArgs[0] : 30, LIVE_SPAN = LIVE && liveArgs[1] > 0 ? liveArgs[1] : 30;
const expPath = path.join(tmp, "exp.json");
const exp = JSON.parse(fs.readFileSync(path.join(SOURCE, "experiments", "swing_diarc_ls.json"), "utf8"));
exp.duration_s = Math.max(exp.duration_s, LIVE_S + 30);
fs.writeFileSync(expPath, JSON.stringify(exp));
const server = spawn(path.join(BUILD, "server", "hydroarm-server"), ["--port", "0", "--db", path.join(tmp, "b.db"),
  "--web-root", path.join(SOURCE, "web"), "--experiment", expPath, "--realtime-factor", "1"],
{ stdio: ["ignore", "pipe", "ignore"], cwd: SOURCE });
const base = await new Promise((resolve) => {
  let seen = "";
  server.stdout.on("data", (d) => { seen += d; const m = seen.match(/http:\/\/127\.0\.0\.1:(\d+)/); if (m) resolve(`http://127.0.0.1:${m[1]}`); });
});
const ctx = await chromium.launchPersistentContext(path.join(tmp, "profile"), {
  executablePath: "/usr/bin/chromium", headless: true, viewport: { width: 1440, height: 900 },
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--no-first-run", "--enable-precise-memory-info"],
});
const page = ctx.pages()[0] || (await ctx.newPage());
await page.goto(base + "/");
await page.waitForFunction(() => window.hydroarm);
if (LIVE) {
  console.log(JSON.stringify(await liveCpu(), null, 1));
  await ctx.close();
  server.kill("SIGTERM");
  fs.rmSync(tmp, { recursive: true, force: true });
  process.exit(0);
}
const r = await page.evaluate(async () => {
  const { ring, plots } = window.hydroarm;
  // A task boundary without setTimeout's clamping (>= 4 ms when nested).
  const yieldTask = () => new Promise((done) => { const ch = new MessageChannel(); ch.port1.onmessage = () => done(); ch.port2.postMessage(0); });
  ring.clear();
  const row = new Array(ring.columns.length);
  const t0 = performance.now();
  for (let k = 0; k < 600000; k++) {
    const t = k * 1e-3;
    for (let c = 0; c < row.length; c++) row[c] = Math.sin(0.5 * t + c) + (k % 9973 === 0 ? 5 : 0);  // spikes to keep
    ring.push(t, row);
  }
  const pushMs = performance.now() - t0;
  const out = { samples: ring.size, push_samples_per_s: Math.round(600000 / (pushMs / 1000)) };
  plots.drawHidden = true;  // the worst case: every plot redrawn, on screen or not
  for (const span of [10, 60, 600]) {
    plots.view = { follow: true, span };
    const times = [];
    for (let i = 0; i < 30; i++) {
      plots.dirty = true;
      const a = performance.now();
      plots.draw();
      await yieldTask();  // uPlot paints in a microtask: include it
      times.push(performance.now() - a);
    }
    times.sort((x, y) => x - y);
    out[`draw_${span}s_ms`] = { median: +times[15].toFixed(2), max: +times[29].toFixed(2),
      points_per_plot: plots.charts.map((c) => c.u.data[0].length) };
  }
  // As on screen (1440 x 900, top of the page): off-screen charts are skipped.
  plots.drawHidden = false;
  plots.view = { follow: true, span: 600 };
  const seen = [];
  for (let i = 0; i < 30; i++) {
    plots.dirty = true;
    const a = performance.now();
    plots.draw();
    await yieldTask();
    seen.push(performance.now() - a);
  }
  seen.sort((x, y) => x - y);
  out.draw_600s_on_screen_ms = { median: +seen[15].toFixed(2), max: +seen[29].toFixed(2),
    charts_on_screen: plots.charts.filter((c) => c.visible).length };
  // The stored-run player's cursor (setCursor at up to 30 Hz): moves a line and the legend on
  // every plot, no re-decimation.
  const cur = [];
  for (let i = 0; i < 30; i++) {
    const a = performance.now();
    plots.setCursor(ring.tLast - 300 + i);
    await yieldTask();
    cur.push(performance.now() - a);
  }
  cur.sort((x, y) => x - y);
  out.set_cursor_ms = { median: +cur[15].toFixed(2), max: +cur[29].toFixed(2) };
  out.js_heap_mb = performance.memory ? +(performance.memory.usedJSHeapSize / 2 ** 20).toFixed(0) : null;
  return out;
});
console.log(JSON.stringify(r, null, 1));
await ctx.close();
server.kill("SIGTERM");
fs.rmSync(tmp, { recursive: true, force: true });

// /proc: the processes under our Chromium (by its profile dir) and their CPU ticks.
function procs() {
  const out = [];
  for (const d of fs.readdirSync("/proc")) {
    if (!/^\d+$/.test(d)) continue;
    try {
      const cmd = fs.readFileSync(`/proc/${d}/cmdline`, "utf8").split("\0");
      const st = fs.readFileSync(`/proc/${d}/stat`, "utf8");
      const f = st.slice(st.lastIndexOf(")") + 2).split(" ");
      out.push({ pid: +d, ppid: +f[1], ticks: +f[11] + +f[12], cmd });
    } catch { /* gone */ }
  }
  return out;
}
function chromiumTree() {
  // Chromium rewrites its argv: one string, arguments separated by spaces.
  const all = procs().map((p) => ({ ...p, args: p.cmd.join(" ") }));
  const root = all.find((p) => p.args.includes(path.join(tmp, "profile")) && !/--type=/.test(p.args) && /chrom/.test(p.args.split(" ")[0]));
  const mine = new Set(root ? [root.pid] : []);
  for (let grew = true; grew;) {
    grew = false;
    for (const p of all) if (!mine.has(p.pid) && mine.has(p.ppid)) { mine.add(p.pid); grew = true; }
  }
  const kids = all.filter((p) => mine.has(p.pid));
  const type = (p) => p.args.match(/--type=(\S+)/)?.[1] || "browser";
  return { renderer: kids.filter((p) => type(p) === "renderer" && !/--top-chrome-webui|--extension-process/.test(p.args)),
    gpu: kids.filter((p) => type(p) === "gpu-process"), all: kids };
}
async function liveCpu() {
  const hz = 100;  // USER_HZ
  const cdp = await page.context().newCDPSession(page);
  await cdp.send("Performance.enable");
  await page.evaluate((span) => { const s = document.querySelector("#win-span"); s.value = String(span);
    s.dispatchEvent(new Event("change")); }, LIVE_SPAN);
  if (process.env.BENCH_NO_DRAW) await page.evaluate(() => { window.hydroarm.plots.draw = () => {}; });
  const res = await fetch(base + "/api/runs", { method: "POST" });
  if (!res.ok) throw new Error(`POST /api/runs: ${res.status}`);
  await page.waitForFunction(() => window.hydroarm.ring.size > 2000, null, { timeout: 20000 });
  await new Promise((r) => setTimeout(r, 5000));
  // Count the plot redraws (uPlot draw hooks) in the window.
  await page.evaluate(() => { window.__draws = 0; for (const c of window.hydroarm.plots.charts) (c.u.hooks.draw ??= []).push(() => window.__draws++); });
  const ticks = (ps) => ps.reduce((a, p) => a + (procs().find((q) => q.pid === p.pid)?.ticks || 0), 0);
  const tree = chromiumTree();
  if (process.env.DEBUG_TREE) console.error(tree.all.map((p) => [p.pid, p.ppid, p.args.slice(0, 60)]));
  const m0 = Object.fromEntries((await cdp.send("Performance.getMetrics")).metrics.map((m) => [m.name, m.value]));
  const r0 = ticks(tree.renderer), g0 = ticks(tree.gpu), a0 = ticks(tree.all), w0 = Date.now();
  const samples0 = await page.evaluate(() => window.hydroarm.ring.total);
  if (process.env.BENCH_PROFILE) { await cdp.send("Profiler.enable"); await cdp.send("Profiler.start"); }
  await new Promise((r) => setTimeout(r, LIVE_S * 1000));
  if (process.env.BENCH_PROFILE) {  // self time per function, top 25
    const { profile } = await cdp.send("Profiler.stop");
    const self = new Map(), dt = profile.timeDeltas, byId = new Map(profile.nodes.map((n) => [n.id, n]));
    profile.samples.forEach((id, k) => { const f = byId.get(id).callFrame; const key = `${f.functionName || "(anon)"} ${f.url.split("/").pop()}:${f.lineNumber}`;
      self.set(key, (self.get(key) || 0) + (dt[k] || 0) / 1000); });
    console.error([...self].sort((a, b) => b[1] - a[1]).slice(0, 25).map(([k, v]) => `${v.toFixed(0).padStart(7)} ms ${k}`).join("\n"));
  }
  const wall = (Date.now() - w0) / 1000;
  const m1 = Object.fromEntries((await cdp.send("Performance.getMetrics")).metrics.map((m) => [m.name, m.value]));
  const r1 = ticks(tree.renderer), g1 = ticks(tree.gpu), a1 = ticks(tree.all);
  const st = await page.evaluate(() => ({ total: window.hydroarm.ring.total, draws: window.__draws,
    charts: window.hydroarm.plots.charts.length, onScreen: window.hydroarm.plots.charts.filter((c) => c.visible).length }));
  const pct = (x) => +(100 * x / wall).toFixed(1);
  return { seconds: +wall.toFixed(1), span_s: LIVE_SPAN, samples_per_s: Math.round((st.total - samples0) / wall),
    renderer_cpu_pct: pct((r1 - r0) / hz), main_thread_task_pct: pct(m1.TaskDuration - m0.TaskDuration),
    script_pct: pct(m1.ScriptDuration - m0.ScriptDuration), layout_pct: pct(m1.LayoutDuration - m0.LayoutDuration),
    gpu_process_cpu_pct: pct((g1 - g0) / hz), all_chromium_cpu_pct: pct((a1 - a0) / hz),
    chart_draws_per_s: +(st.draws / wall).toFixed(1), renderers: tree.renderer.length, charts_on_screen: st.onScreen, charts: st.charts };
}
