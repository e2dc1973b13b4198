// Browser tests of the dashboard: playwright-core drives Debian's Chromium (headless) against a
// hydroarm-server this test starts on a loopback port with a fresh store.
//
//   node --test tests/browser/dashboard.test.mjs   (env: HYDROARM_BUILD, HYDROARM_SOURCE, HYDROARM_TEST_OUTPUT)
//
// Every wait is bounded; the page must log no console error and throw no exception.

import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { spawn } from "node:child_process";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import { chromium } from "playwright-core";

const BUILD = process.env.HYDROARM_BUILD || "build";
const SOURCE = process.env.HYDROARM_SOURCE || ".";
const OUT = process.env.HYDROARM_TEST_OUTPUT || path.join(BUILD, "test-output");
const CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
  "--disable-component-update", "--disable-sync", "--no-first-run",
  // e.g. --disable-dev-shm-usage in a container whose /dev/shm is 64 MB (docker/Dockerfile sets it)
  ...(process.env.HYDROARM_CHROMIUM_EXTRA_ARGS || "").split(" ").filter(Boolean)];

let server, base, ctx, page, tmp;
const consoleErrors = [];
// Chromium logs every non-2xx response as a console error; the validation test provokes exactly
// one 422 on purpose, and only that one is allowed.
let expected422 = 0, expected401 = 0;

async function call(method, p, body) {
  const res = await fetch(base + p, { method, headers: body ? { "Content-Type": "application/json" } : {},
    body: body ? JSON.stringify(body) : undefined });
  const type = res.headers.get("Content-Type") || "";
  return { status: res.status, body: type.includes("json") ? await res.json() : await res.text() };
}

async function until(what, pred, timeoutMs = 20000, everyMs = 100) {
  const t0 = Date.now();
  for (;;) {
    const v = await pred();
    if (v) return v;
    if (Date.now() - t0 > timeoutMs) throw new Error(`timed out after ${timeoutMs} ms waiting for ${what}`);
    await new Promise((r) => setTimeout(r, everyMs));
  }
}

// Starts hydroarm-server on `port` ("0": any free one) with the test's store; resolves its base URL.
function startServer(port, ...extra) {
  server = spawn(path.join(BUILD, "server", "hydroarm-server"), ["--port", port, "--db", path.join(tmp, "hydroarm.db"),
    "--web-root", path.join(SOURCE, "web"), "--experiment", path.join(tmp, "exp.json"), "--realtime-factor", "2", ...extra],
  { stdio: ["ignore", "pipe", "pipe"] });
  const log = fs.createWriteStream(path.join(tmp, "server.log"), { flags: "a" });
  server.stderr.pipe(log);
  return new Promise((resolve, reject) => {
    let seen = "";
    const timer = setTimeout(() => reject(new Error(`server did not start: ${seen}`)), 20000);
    server.stdout.on("data", (d) => {
      seen += d;
      log.write(d);
      const m = seen.match(/http:\/\/127\.0\.0\.1:(\d+)/);
      if (m) { clearTimeout(timer); resolve(`http://127.0.0.1:${m[1]}`); }
    });
  });
}

before(async () => {
  tmp = fs.mkdtempSync(path.join(os.tmpdir(), "hydroarm-browser-"));
  const exp = JSON.parse(fs.readFileSync(path.join(SOURCE, "experiments", "swing_diarc_ls.json"), "utf8"));
  exp.duration_s = 120;
  fs.writeFileSync(path.join(tmp, "exp.json"), JSON.stringify(exp));
  base = await startServer("0");
  ctx = await chromium.launchPersistentContext(path.join(tmp, "chromium-profile"), {
    executablePath: "/usr/bin/chromium", headless: true, args: CHROMIUM_ARGS,
    viewport: { width: 1440, height: 900 }, acceptDownloads: true,
  });
  page = ctx.pages()[0] || (await ctx.newPage());
  page.on("console", (m) => {
    if (m.type() !== "error") return;
    if (expected422 > 0 && /status of 422/.test(m.text())) expected422--;
    else if (expected401 > 0 && /status of 401/.test(m.text())) expected401--;
    else consoleErrors.push(m.text());
  });
  page.on("pageerror", (e) => consoleErrors.push(`uncaught: ${e.message}`));
});

after(async () => {
  await ctx?.close();
  server?.kill("SIGTERM");
  await new Promise((r) => (server ? server.once("exit", r) : r()));
  fs.rmSync(tmp, { recursive: true, force: true });
});

test("the page loads and connects", async () => {
  await page.goto(base + "/");
  await until("the stream to connect", () => page.evaluate(() => document.querySelector("#st-conn").textContent === "connected"));
  await until("the settings form", () => page.locator('[data-field="payload_kg"] input').count());
  assert.equal(await page.locator('[data-field="payload_kg"] input').inputValue(), "22.5");
});

test("a run started in the page streams into the live plots", async () => {
  await page.click("#btn-start");
  await until("samples in the live buffer", () => page.evaluate(() => window.hydroarm.ring.size > 2000));
  const lastT = () => page.evaluate(() => { const d = window.hydroarm.plots.charts[1].u.data[0]; return d.length ? d[d.length - 1] : 0; });
  const t1 = await until("the tracking-error plot to have data", lastT);
  await until("the plot to advance", async () => (await lastT()) > t1 + 0.5);
  // Charts below the fold are drawn once scrolled into view.
  await page.evaluate(() => window.scrollTo(0, document.body.scrollHeight));
  await until("every live plot to have points", () => page.evaluate(() => window.hydroarm.plots.charts.every((c) => c.u.data[0].length > 0)), 5000);
  await page.evaluate(() => window.scrollTo(0, 0));
  assert.match(await page.textContent("#st-rtf"), /^\d\.\d{3} \(target 2\)$/);
});

test("a field error from the API is shown at the field", async () => {
  await page.click("details.group >> text=Trajectory");
  await page.fill('[data-field="trajectory.move_time_s"] input', "-1");
  expected422 = 1;
  await page.click("#btn-apply");
  const err = page.locator('[data-field="trajectory.move_time_s"] .field-error');
  await err.waitFor({ timeout: 5000 });
  assert.match(await err.textContent(), /move_time_s.*out of range; allowed \[0\.1, 100\] s/);
  const rig = (await call("GET", "/api/rig")).body;
  assert.equal(rig.settings.trajectory.move_time_s, 2, "a refused change changes nothing");
  await page.click("#btn-revert");
});

test("payload and estimator changed in the page reach the rig and the stream", async () => {
  await page.fill('[data-field="payload_kg"] input', "11");
  await page.selectOption('[data-field="estimator"] select', "gradient");
  await page.click("#btn-apply");
  await until("the apply message", async () => /applied live: .*payload_kg/.test(await page.textContent("#apply-message")));
  const rig = (await call("GET", "/api/rig")).body;
  assert.equal(rig.settings.payload_kg, 11);
  assert.equal(rig.settings.estimator, "gradient");
  await until("the new payload in the stream", () => page.evaluate(() => {
    const h = window.hydroarm;
    return h.ring.latest(h.ring.columns.indexOf("payload_true_kg")) === 11;
  }));
  await until("the estimator event in the page", async () => /estimator/.test(await page.textContent("#run-message")));
});

test("the finished run appears in the history and its CSV downloads", async () => {
  const runId = (await call("GET", "/api/rig")).body.status.run_id;
  await page.click("#btn-stop");
  await until("the run to stop", async () => (await call("GET", `/api/runs/${runId}`)).body.status === "stopped");
  await page.click('nav [data-view="runs"]');
  const row = page.locator(`#runs-table tr[data-id="${runId}"]`);
  await row.waitFor({ timeout: 10000 });
  assert.match(await row.textContent(), /stopped/);
  const [download] = await Promise.all([page.waitForEvent("download", { timeout: 10000 }), row.locator('[data-act="csv"]').click()]);
  const file = path.join(tmp, "run.csv");
  await download.saveAs(file);
  const lines = fs.readFileSync(file, "utf8").trim().split("\n");
  assert.match(lines[0], /^t_s,q1_rad,/);
  const run = (await call("GET", `/api/runs/${runId}`)).body;
  assert.equal(lines.length - 1, run.sample_count, "every stored sample is in the CSV");
  await row.locator('[data-act="open"]').click();
  await until("the run's figures", async () => (await page.locator("#run-plots .plot").count()) === 4);
});

test("the trend view shows the runs flagged in a seeded friction-growth sweep", async () => {
  const exp = JSON.parse(fs.readFileSync(path.join(SOURCE, "experiments", "swing_diarc_ls.json"), "utf8"));
  exp.duration_s = 16;
  exp.trajectory.cycles = 3;
  const k = 7;  // friction grows +15 % per run from the 7th run (as in test_service)
  const experiments = Array.from({ length: 12 }, (_, n) => ({ ...exp, seed: n + 1,
    faults: { friction_factor: n + 1 < k ? 1 : 1 + 0.15 * (n + 2 - k) } }));
  const queued = await call("POST", "/api/experiments", { experiments });
  assert.equal(queued.status, 202);
  await until("the sweep to complete", async () => (await call("GET", "/api/runs?status=completed&limit=100")).body.total >= 12, 120000, 500);
  const ids = (await call("GET", "/api/runs?status=completed&order=id&dir=asc&limit=100")).body.runs.map((r) => r.id);
  await page.click('nav [data-view="trends"]');
  const chip = page.locator(".trend-chip.out_of_control", { hasText: "friction_estimate_n_s_m_1" });
  await chip.waitFor({ timeout: 10000 });
  const plot = page.locator('.plot.trend[data-indicator="friction_estimate_n_s_m_1"]');
  await plot.waitFor({ timeout: 5000 });
  const flagged = (await plot.locator(".flagged-run").allTextContents()).map(Number);
  assert.ok(flagged.length > 0, "flagged runs listed");
  assert.ok(flagged[0] >= ids[k - 1] && flagged[0] <= ids[k - 1] + 2, `first flagged ${flagged[0]} soon after run ${ids[k - 1]}`);
  fs.mkdirSync(OUT, { recursive: true });
  await page.screenshot({ path: path.join(OUT, "dashboard-trends.png"), fullPage: true });
});

test("two runs overlaid in the history (least squares against gradient)", async () => {
  const exp = JSON.parse(fs.readFileSync(path.join(SOURCE, "experiments", "swing_diarc_ls.json"), "utf8"));
  exp.duration_s = 8;
  exp.trajectory.cycles = 1;
  const queued = await call("POST", "/api/experiments", { experiments: [exp, { ...exp, estimator: "gradient" }] });
  assert.equal(queued.status, 202);
  const ids = queued.body.run_ids;
  await until("both runs to complete", async () => {
    const runs = await Promise.all(ids.map((id) => call("GET", `/api/runs/${id}`)));
    return runs.every((r) => r.body.status === "completed");
  }, 60000, 250);
  await page.click('nav [data-view="runs"]');
  await page.click("#runs-refresh");
  await page.locator(`#runs-table tr[data-id="${ids[0]}"] [data-act="open"]`).click();
  await page.locator(`#runs-table tr[data-id="${ids[1]}"] [data-act="overlay"]`).click();
  await until("the overlay title", async () => /\(solid\) and run .*\(dashed\)/.test(await page.textContent("#run-detail-title")));
  const labels = await page.evaluate(() => [...document.querySelectorAll("#run-plots .plot")][0].textContent);
  assert.match(labels, new RegExp(`e1 #${ids[0]}.*e1 #${ids[1]}`), "both runs in the tracking-error figure");
  assert.match(await page.textContent(`#runs-table tr[data-id="${ids[1]}"]`), /gradient/);
});

test("10 minutes of 1 kHz data are held and drawn decimated to the pixel width, peaks kept", async () => {
  await page.click('nav [data-view="live"]');
  const r = await page.evaluate(async () => {
    const { ring, plots } = window.hydroarm;
    ring.clear();
    const e1 = ring.columns.indexOf("e1_mm"), row = new Array(ring.columns.length).fill(0);
    for (let k = 0; k < 600000; k++) {
      row[e1] = Math.sin(k * 1e-3) + (k === 123457 ? 9.5 : 0);  // one 1-sample peak in 10 minutes
      ring.push(k * 1e-3, row);
    }
    plots.view = { follow: true, span: 600 };
    plots.drawHidden = true;  // the tracking-error chart may be scrolled out of view
    plots.dirty = true;
    await new Promise((done) => setTimeout(done, 500));  // the page's own redraw loop
    const c = plots.charts[1].u;  // tracking error
    return { size: ring.size, span: ring.tLast - ring.tFirst, points: c.data[0].length, width: c.bbox.width / devicePixelRatio,
      max: Math.max(...c.data[1].filter((v) => v !== null)) };
  });
  assert.equal(r.size, 600000);
  assert.ok(Math.abs(r.span - 599.999) < 1e-6, `the ring spans 10 min (${r.span} s)`);
  assert.ok(r.points <= 2 * Math.ceil(r.width) + 2, `at most 2 points per pixel (${r.points} for ${r.width} px)`);
  assert.ok(Math.abs(r.max - (Math.sin(123.457) + 9.5)) < 1e-5, `the single-sample peak survives decimation (${r.max})`);
  await page.click("#btn-pause");
  assert.equal(await page.getAttribute("#btn-pause", "aria-pressed"), "true", "the page still answers a click");
  await page.click("#btn-pause");
  await page.evaluate(() => { window.hydroarm.plots.drawHidden = false; });
});

test("the live view after all of it, and no console errors", async () => {
  await page.click('nav [data-view="live"]');
  await page.click("#btn-start");
  await until("live samples again", () => page.evaluate(() => window.hydroarm.ring.size > 3000));
  await page.waitForTimeout(500);
  fs.mkdirSync(OUT, { recursive: true });
  await page.screenshot({ path: path.join(OUT, "dashboard.png"), fullPage: true });
  await page.setViewportSize({ width: 820, height: 1180 });  // a tablet in portrait
  await page.waitForTimeout(300);
  const overflow = await page.evaluate(() => document.documentElement.scrollWidth - document.documentElement.clientWidth);
  assert.ok(overflow <= 0, `no horizontal scrolling on a tablet (${overflow} px)`);
  await page.screenshot({ path: path.join(OUT, "dashboard-tablet.png"), fullPage: true });
  assert.deepEqual(consoleErrors, []);
});

test("the page reconnects by itself when the server comes back", async () => {
  const port = new URL(base).port;
  server.kill("SIGTERM");
  await new Promise((r) => server.once("exit", r));
  await until("the page to notice", async () => /reconnecting/.test(await page.textContent("#st-conn")), 15000);
  await startServer(port);
  await until("the page to reconnect", async () => (await page.textContent("#st-conn")) === "connected", 30000);
  // While the server was away, the only errors are the refused connections.
  const others = consoleErrors.filter((e) => !/ERR_CONNECTION_REFUSED|WebSocket connection .* failed/.test(e));
  assert.deepEqual(others, []);
});

test("with --api-token the page asks for the token once and then changes the rig", async () => {
  const port = new URL(base).port;
  server.kill("SIGTERM");
  await new Promise((r) => server.once("exit", r));
  await startServer(port, "--api-token", "t0k");
  await until("the page to reconnect", async () => (await page.textContent("#st-conn")) === "connected", 30000);
  const asked = [];
  page.once("dialog", (d) => { asked.push(d.message()); d.accept("t0k"); });
  expected401 = 1;  // the first POST, before the token
  await page.click("#btn-start");
  await until("the run to start", async () => (await call("GET", "/api/rig")).body.status.running, 10000);
  assert.equal(asked.length, 1);
  assert.match(asked[0], /API token/);
  assert.equal(expected401, 0, "exactly one request was refused");
  const others = consoleErrors.filter((e) => !/ERR_CONNECTION_REFUSED|WebSocket connection .* failed/.test(e));
  assert.deepEqual(others, []);
});
