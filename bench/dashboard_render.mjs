// Render benchmark of the dashboard (run on purpose, not a test):
//
//   node bench/dashboard_render.mjs BUILD_DIR
//
// Starts hydroarm-server (idle), opens the dashboard in Debian's Chromium, fills the live ring
// with 10 minutes of synthetic 1 kHz samples (600 000) and reports: push throughput, the time of
// one redraw of all live plots (decimation + uPlot's paint) for 10 s, 1 min and 10 min windows
// (median and max over 30), of the charts on screen only (10 min window, 1440 x 900), the points
// each plot draws, and the page's JS heap.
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
const server = spawn(path.join(BUILD, "server", "hydroarm-server"), ["--port", "0", "--db", path.join(tmp, "b.db"),
  "--web-root", path.join(SOURCE, "web"), "--experiment", path.join(SOURCE, "experiments", "swing_diarc_ls.json")],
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
  out.js_heap_mb = performance.memory ? +(performance.memory.usedJSHeapSize / 2 ** 20).toFixed(0) : null;
  return out;
});
console.log(JSON.stringify(r, null, 1));
await ctx.close();
server.kill("SIGTERM");
fs.rmSync(tmp, { recursive: true, force: true });
