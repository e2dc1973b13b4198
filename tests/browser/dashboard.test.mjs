// Browser tests of the dashboard's views, settings form, status and layout: playwright-core
// drives Debian's Chromium (headless) against a hydroarm-server this test starts on a loopback
// port with a fresh store. What is asserted is what a user sees: the active view inside the
// viewport and the others not displayed, series drawn (canvas pixels), inputs showing their
// whole value, the form equal to the server's settings. Plot gestures: scope.test.mjs; stored
// runs and the paper view: runs.test.mjs.
//
//   node --test tests/browser/dashboard.test.mjs   (env: HYDROARM_BUILD, HYDROARM_SOURCE, HYDROARM_TEST_OUTPUT)
//
// Every wait is bounded; the page must log no console error and throw no exception.

import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import fs from "node:fs";
import path from "node:path";
import { Server, Browser, until, visibility, canvasPixels, cutOffInputs, readExperiment } from "./harness.mjs";

const exp = readExperiment("swing_diarc_ls");
exp.duration_s = 120;
const srv = new Server({ experiment: exp, realtimeFactor: 2 });
let b, page;
const call = (...a) => srv.call(...a);
const JOINT_COLORS = ["#1f6feb", "#e8710a", "#2e9d4f"];
const plot = (k) => `#live-plots > .plot:nth-child(${k + 1})`;  // 0: tracking error, 1: payload

before(async () => {
  await srv.start();
  b = await Browser.launch(srv.tmp);
  page = b.page;
});

after(async () => {
  await b?.close();
  await srv.cleanup();
});

async function rigValueShown(path) {
  return page.evaluate((p) => {
    const f = document.querySelector(`[data-field="${p}"]`);
    const i = f.querySelector("input, select");
    return i.type === "checkbox" ? i.checked : i.value;
  }, path);
}

test("the page loads, connects, and its form shows the server's settings with human labels", async () => {
  await page.goto(srv.base + "/");
  await until("the stream to connect", () => page.evaluate(() => document.querySelector("#st-conn").textContent === "connected"));
  await until("the settings form", () => page.locator('[data-field="payload_kg"] input').count());
  const rig = (await call("GET", "/api/rig")).body;
  assert.equal(await rigValueShown("payload_kg"), String(rig.settings.payload_kg));
  assert.equal(await rigValueShown("estimator"), rig.settings.estimator);
  const labels = await page.evaluate(() => [...document.querySelectorAll("#settings-fields .field > label")].map((l) => l.textContent));
  assert.ok(labels.length > 30, `every setting has a field (${labels.length})`);
  for (const l of labels) assert.doesNotMatch(l, /_/, `no raw API key as a label: "${l}"`);
  assert.match(labels.find((l) => /^payload/.test(l)), /^payload mL \[kg\]$/);
  assert.ok(!labels.some((l) => /joints?\s*\[?0\]?/.test(l)), "joints are 1-based");
  const tips = await page.evaluate(() => [...document.querySelectorAll("#status dt")].map((d) => d.title));
  assert.ok(tips.every((t) => t.length > 20), "every status figure explains itself in a tooltip");
});

test("the address's hash selects the view, also when it changes in an open page", async () => {
  for (const name of ["trends", "runs", "live"]) {
    await page.evaluate((n) => { location.hash = n; }, `#${name}`);
    await until(`the ${name} view`, () => page.evaluate((n) => getComputedStyle(document.querySelector(`#view-${n}`)).display !== "none" &&
      document.querySelector(`nav [data-view="${n}"]`).getAttribute("aria-selected") === "true", name), 5000);
  }
});

test("each tab shows its own view in the viewport and hides the others", async () => {
  const content = { live: "#live-plots", runs: "#runs-table", trends: "#trends-info", paper: "#paper-root" };
  for (const name of ["runs", "trends", "paper", "live"]) {
    await page.click(`nav [data-view="${name}"]`);
    await page.waitForTimeout(300);
    for (const [other] of Object.entries(content)) {
      const display = await page.evaluate((id) => getComputedStyle(document.querySelector(`#view-${id}`)).display, other);
      if (other === name) assert.notEqual(display, "none", `${name}: its view is displayed`);
      else assert.equal(display, "none", `${name}: the ${other} view is not displayed`);
    }
    if (name !== "paper") {  // the paper view may be empty before any run
      const v = await visibility(page, content[name], 0.01);
      assert.ok(v.shown && v.inside > 0 && v.rect.y < 900, `${name}: its content starts inside the viewport (${JSON.stringify(v)})`);
    }
    await b.screenshot(`dashboard-view-${name}.png`);
  }
});

test("a run started in the page streams into the live plots, the swing's error drawn", async () => {
  await page.click("#btn-start");
  await until("samples in the live buffer", () => page.evaluate(() => window.hydroarm.ring.size > 3000));
  await until("the tracking error drawn in joint 1's colour", async () => (await canvasPixels(page, plot(0), JOINT_COLORS[0], 30)) > 50, 10000);
  await until("the payload estimate drawn", async () => (await canvasPixels(page, plot(1), "#6e40c9", 30)) > 50, 10000);
  for (const k of [0, 1]) assert.ok((await visibility(page, plot(k), 0.95)).visible, `plot ${k} is on screen`);
  const shown = await page.evaluate(() => window.hydroarm.plots.charts[0].u.series.slice(1).map((s) => s.show));
  assert.deepEqual(shown, [true, false, false], "the tracking error shows the moving joint (swing); the held ones are toggled off");
  assert.equal(await canvasPixels(page, plot(0), JOINT_COLORS[1], 20), 0, "no boom error drawn while it is toggled off");
  assert.match(await page.textContent("#st-rtf"), /^\d\.\d{3} \(target 2\)$/);
  // "whole run" follows the run: the window starts at the run's start and grows with it.
  await page.selectOption("#win-span", "Infinity");
  const r0 = await page.evaluate(() => window.hydroarm.plots.range());
  await page.waitForTimeout(1500);
  const r1 = await page.evaluate(() => window.hydroarm.plots.range());
  assert.ok(r0[0] < 0.01 && r1[0] < 0.01 && r1[1] > r0[1] + 0.5, `whole run grows: ${r0} then ${r1}`);
  await page.click("#btn-pause");
  const paused = await page.evaluate(() => window.hydroarm.plots.range());
  assert.ok(paused[0] >= 0, `a paused window does not start before the run (${paused})`);
  await page.click("#btn-pause");
  await page.selectOption("#win-span", "30");
  assert.match(await page.textContent("#st-overruns"), /^\d+ \(\d+\.\d\d %\)/);
  const health = await page.getAttribute("#st-jitter", "data-health");
  assert.ok(health === "healthy" || health === "degraded", `jitter read as healthy or degraded (${health})`);
});

test("typed values are parsed strictly: 1,5 and 12abc are refused at the field, nothing is sent", async () => {
  for (const [typed, msg] of [["1,5", /"1,5" is not a number \(use a point for decimals: 1\.5\)/], ["12abc", /"12abc" is not a number/], ["", /a number is needed/]]) {
    await page.fill('[data-field="payload_kg"] input', typed);
    await page.click("#btn-apply");
    const err = page.locator('[data-field="payload_kg"] .field-error');
    await err.waitFor({ timeout: 5000 });
    assert.match(await err.textContent(), msg);
    assert.equal(await page.inputValue('[data-field="payload_kg"] input'), typed, "what was typed stays as typed");
    assert.equal((await call("GET", "/api/rig")).body.settings.payload_kg, 22.5, "nothing changed on the server");
    assert.ok((await visibility(page, '[data-field="payload_kg"] .field-error', 0.9)).visible, "the error is on screen");
  }
  await page.click("#btn-revert");
  await until("the form reverted", async () => (await rigValueShown("payload_kg")) === "22.5");
});

test("every field error of a refused change is shown at its field, each with its one allowed range", async () => {
  await page.click("details.group >> text=Trajectory");
  for (const payload of ["-5", "80"]) {
    await page.fill('[data-field="payload_kg"] input', payload);
    await page.fill('[data-field="trajectory.move_time_s"] input', "-1");
    b.expect(422);
    await page.click("#btn-apply");
    const e1 = page.locator('[data-field="payload_kg"] .field-error');
    const e2 = page.locator('[data-field="trajectory.move_time_s"] .field-error');
    await e1.waitFor({ timeout: 5000 });
    await e2.waitFor({ timeout: 5000 });
    assert.match(await e1.textContent(), new RegExp(`payload_kg = ${payload} is out of range; allowed \\[0, 50\\] kg`));
    assert.match(await e2.textContent(), /move_time_s = -1 is out of range; allowed \[0\.1, 100\] s/);
    assert.match(await page.textContent("#apply-message"), /2 field errors; nothing changed/);
    const rig = (await call("GET", "/api/rig")).body;
    assert.equal(rig.settings.payload_kg, 22.5, "a refused change changes nothing");
    assert.equal(rig.settings.trajectory.move_time_s, 2);
  }
  await page.click("#btn-revert");
  await until("the errors cleared", async () => (await page.locator(".field-error").count()) === 0);
});

test("no input cuts off its value (all groups open, gains of 1e6 included)", async () => {
  await page.evaluate(() => document.querySelectorAll("#settings-fields details").forEach((d) => { d.open = true; }));
  await page.fill('[data-field="gains.k2_nm_s_rad"] input >> nth=0', "1000000");
  const cut = await cutOffInputs(page, "#controls");
  assert.deepEqual(cut, [], "every input shows its whole value");
  await page.click("#btn-revert");
  await b.screenshot("dashboard-form-open.png");
});

test("payload and estimator changed in the page reach the rig and the stream, marked on the time axis", async () => {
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
  const kinds = await page.evaluate(() => window.hydroarm.state.events.map((e) => e.kind));
  assert.ok(kinds.includes("payload") && kinds.includes("estimator"), `both changes are time-axis events (${kinds})`);
});

test("a page opened during the run shows the run's history from the store and continues live", async () => {
  const second = await b.ctx.newPage();
  try {
    const sim = (await call("GET", "/api/rig")).body.status.sim_time_s;
    assert.ok(sim > 5, `the run is under way (${sim} s)`);
    await second.goto(srv.base + "/");
    await until("history and live samples", () => second.evaluate(() => {
      const r = window.hydroarm?.ring;
      return r && r.size > 0 && r.tFirst < 0.5 && window.hydroarm.state.frames > 5;
    }), 20000);
    const r = await second.evaluate(() => ({ first: window.hydroarm.ring.tFirst, last: window.hydroarm.ring.tLast, backfilled: window.hydroarm.state.backfilled }));
    assert.ok(r.last > sim, `continues live past ${sim} s (${r.last})`);
    assert.ok(r.backfilled?.rows > 100, "the history came from the store");
    const kinds = await second.evaluate(() => window.hydroarm.state.events.map((e) => e.kind));
    assert.ok(kinds.includes("payload"), `the run's stored events are markers (${kinds})`);
    await second.evaluate(() => { window.hydroarm.plots.view = { ...window.hydroarm.plots.view, follow: true, span: 600 }; window.hydroarm.plots.dirty = true; });
    await until("the whole history drawn", async () => (await canvasPixels(second, plot(1), "#6e40c9", 30)) > 100, 10000);
  } finally {
    await second.close();
  }
});

test("the finished run appears in the history, its CSV downloads, and a reload shows its plots", async () => {
  const runId = (await call("GET", "/api/rig")).body.status.run_id;
  await page.click("#btn-stop");
  await until("the run to stop", async () => (await call("GET", `/api/runs/${runId}`)).body.status === "stopped");
  await until("the message says so", async () => new RegExp(`run #${runId} stopped`).test(await page.textContent("#run-message")), 5000);
  await page.click('nav [data-view="runs"]');
  const row = page.locator(`#runs-table tr[data-id="${runId}"]`);
  await row.waitFor({ timeout: 10000 });
  assert.match(await row.textContent(), /stopped/);
  const [download] = await Promise.all([page.waitForEvent("download", { timeout: 10000 }), row.locator('[data-act="csv"]').click()]);
  const file = path.join(srv.tmp, "run.csv");
  await download.saveAs(file);
  const lines = fs.readFileSync(file, "utf8").trim().split("\n");
  assert.match(lines[0], /^t_s,q1_rad,/);
  const run = (await call("GET", `/api/runs/${runId}`)).body;
  assert.equal(lines.length - 1, run.sample_count, "every stored sample is in the CSV");
  await page.click('nav [data-view="live"]');
  await page.reload();
  await until("the finished run's history in the plots", () => page.evaluate((id) => window.hydroarm?.state.backfilled?.run === id && window.hydroarm.ring.size > 100, runId), 15000);
  await until("drawn", async () => (await canvasPixels(page, plot(1), "#6e40c9", 30)) > 50, 10000);
});

test("the trends view names its indicators with units and flags the runs of a friction-growth sweep", async () => {
  const e = readExperiment("swing_diarc_ls");
  e.duration_s = 16;
  e.trajectory.cycles = 3;
  const k = 7;  // friction grows +15 % per run from the 7th run (as in test_service)
  const experiments = Array.from({ length: 12 }, (_, n) => ({ ...e, seed: n + 1,
    faults: { friction_factor: n + 1 < k ? 1 : 1 + 0.15 * (n + 2 - k) } }));
  const queued = await call("POST", "/api/experiments", { experiments });
  assert.equal(queued.status, 202);
  await until("the sweep to complete", async () => (await call("GET", "/api/runs?status=completed&limit=100")).body.total >= 12, 120000, 500);
  const ids = (await call("GET", "/api/runs?status=completed&order=id&dir=asc&limit=100")).body.runs.map((r) => r.id);
  await page.click('nav [data-view="trends"]');
  const chip = page.locator(".trend-chip.out_of_control", { hasText: "viscous friction estimate, joint 1 (swing) [N·s/m]" });
  await chip.waitFor({ timeout: 10000 });
  const box = page.locator('.plot.trend[data-indicator="friction_estimate_n_s_m_1"]');
  await box.waitFor({ timeout: 5000 });
  const flagged = (await box.locator(".flagged-run").allTextContents()).map(Number);
  assert.ok(flagged.length > 0, "flagged runs listed");
  assert.ok(flagged[0] >= ids[k - 1] && flagged[0] <= ids[k - 1] + 2, `first flagged ${flagged[0]} soon after run ${ids[k - 1]}`);
  assert.match(await box.textContent(), /plant's truth/, "the plant's friction is drawn beside the estimate");
  const ticks = await box.evaluate((el) => [...el.querySelectorAll(".u-axis")][0]?.textContent ?? "");
  assert.doesNotMatch(ticks, /\d\.\d/, "run ticks are integers");
  assert.ok((await visibility(page, '.plot.trend[data-indicator="friction_estimate_n_s_m_1"]', 0.3)).visible);
  await b.screenshot("dashboard-trends.png");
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
    plots.view = { ...plots.view, follow: true, span: 600 };
    plots.dirty = true;
    await new Promise((done) => setTimeout(done, 500));  // the page's own redraw loop
    const c = plots.charts[0].u;  // tracking error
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
});

test("layout: Fig. 2 and Fig. 4 on screen at 1280x720; plots first and the form folded on a phone; no overflow", async () => {
  await page.click('nav [data-view="live"]');
  await page.click("#btn-start");
  await until("live samples again", () => page.evaluate(() => window.hydroarm.state.frames > 20));
  await page.evaluate(() => window.scrollTo(0, 0));
  await page.setViewportSize({ width: 1280, height: 720 });
  await page.waitForTimeout(500);
  for (const k of [0, 1]) {
    const v = await visibility(page, plot(k), 0.99);
    assert.ok(v.visible, `plot ${k} (Fig. ${k ? 4 : 2}) wholly on screen at 1280x720: ${JSON.stringify(v)}`);
  }
  await b.screenshot("dashboard-1280x720.png");
  await page.setViewportSize({ width: 820, height: 1180 });  // a tablet in portrait
  await page.waitForTimeout(300);
  assert.ok(await page.evaluate(() => document.documentElement.scrollWidth <= document.documentElement.clientWidth), "no horizontal scrolling on a tablet");
  await b.screenshot("dashboard-tablet.png");
  // A phone: a fresh load decides the fold.
  await page.setViewportSize({ width: 390, height: 844 });
  await page.reload();
  await until("the form", () => page.locator('[data-field="payload_kg"] input').count());
  await until("drawn", async () => (await canvasPixels(page, plot(0), JOINT_COLORS[0], 30)) > 20, 10000);
  assert.ok((await visibility(page, plot(0), 0.9)).visible, "the first plot is on a phone's first screen");
  assert.equal(await page.evaluate(() => document.querySelector("#settings-fold").open), false, "the settings are folded away");
  const formTop = await page.evaluate(() => document.querySelector("#controls").getBoundingClientRect().top);
  const plotTop = await page.evaluate(() => document.querySelector("#live-plots").getBoundingClientRect().top);
  assert.ok(plotTop < formTop, "plots come before the form");
  assert.ok(await page.evaluate(() => document.documentElement.scrollWidth <= document.documentElement.clientWidth), "no horizontal scrolling on a phone");
  await b.screenshot("dashboard-phone.png");
  await page.setViewportSize({ width: 1440, height: 900 });
  await page.reload();
  await until("the stream", () => page.evaluate(() => window.hydroarm?.state.frames > 5));
  await b.screenshot("dashboard.png");
  assert.deepEqual(b.errors, []);
});

test("every view at 1440x900, 1280x720 and 390x844: its content on screen, no horizontal scrolling, a screenshot each", async () => {
  const content = { live: plot(0), runs: "#runs-table", trends: "#trends-info", paper: "#paper-root" };
  for (const [w, h] of [[1440, 900], [1280, 720], [390, 844]]) {
    await page.setViewportSize({ width: w, height: h });
    for (const name of ["live", "runs", "trends", "paper"]) {
      await page.click(`nav [data-view="${name}"]`);
      await page.evaluate(() => window.scrollTo(0, 0));
      await page.waitForTimeout(400);
      const v = await visibility(page, content[name], 0.01);
      assert.ok(v.shown && v.inside > 0, `${name} at ${w}x${h}: its content is on screen (${JSON.stringify(v)})`);
      const over = await page.evaluate(() => document.documentElement.scrollWidth - document.documentElement.clientWidth);
      assert.ok(over <= 0, `${name} at ${w}x${h}: no horizontal scrolling (${over} px)`);
      await b.screenshot(`dashboard-${name}-${w}x${h}.png`);
    }
  }
  await page.setViewportSize({ width: 1440, height: 900 });
  await page.click('nav [data-view="live"]');
});

test("a server outage shows a banner with its time and disables actions; after a restart the form equals the server's settings", async () => {
  const runId = (await call("GET", "/api/rig")).body.status.run_id;
  await page.click('nav [data-view="runs"]');  // rows to be disabled
  await page.locator('#runs-table [data-act="open"]').first().waitFor({ timeout: 10000 });
  await page.click('nav [data-view="live"]');
  b.offline = true;
  await srv.stop();
  const banner = page.locator("#banner");
  await until("the banner", async () => (await banner.isVisible()), 15000);
  assert.match(await banner.textContent(), /Server unreachable since \d\d:\d\d:\d\d/);
  assert.ok((await visibility(page, "#banner", 0.99)).visible, "the banner is on screen");
  assert.ok(await page.isDisabled("#btn-start") && await page.isDisabled("#btn-stop") && await page.isDisabled("#btn-apply"), "actions are disabled");
  assert.doesNotMatch(await page.textContent("#st-run"), /running/, "the page no longer claims a run is running");
  assert.ok(await page.isDisabled('[data-field="payload_kg"] input'), "the settings cannot be edited");
  await page.click('nav [data-view="runs"]');
  for (const sel of ["#runs-refresh", '#runs-table [data-act="delete"]', '#runs-table [data-act="open"]', '#runs-filter select[name="status"]'])
    assert.ok(await page.locator(sel).first().isDisabled(), `${sel} is disabled while the server is down`);
  await page.click('nav [data-view="live"]');
  await b.screenshot("dashboard-outage.png");
  // The server comes back with other settings: the form must show them, not the old ones.
  const other = { ...exp, payload_kg: 15, estimator: "gradient" };
  fs.writeFileSync(path.join(srv.tmp, "exp.json"), JSON.stringify(other));
  await srv.start();
  await until("the banner to go", async () => !(await banner.isVisible()), 30000);
  await until("the form to follow the server", async () => (await rigValueShown("payload_kg")) === "15", 10000);
  const rig = (await call("GET", "/api/rig")).body;
  assert.equal(await rigValueShown("estimator"), rig.settings.estimator);
  assert.equal(rig.settings.estimator, "gradient");
  assert.ok(!(await page.isDisabled("#btn-start")), "actions are enabled again");
  // The run the stop cut short is interrupted, not stopped.
  assert.equal((await call("GET", `/api/runs/${runId}`)).body.status, "interrupted");
  b.offline = false;
  assert.deepEqual(b.errors, []);
});

test("with --api-token the page asks for the token once and then changes the rig", async () => {
  b.offline = true;
  await srv.restart(["--api-token", "t0k"]);
  await until("the page to reconnect", async () => (await page.textContent("#st-conn")) === "connected", 30000);
  await until("actions enabled", async () => !(await page.isDisabled("#btn-start")), 10000);
  b.offline = false;
  const asked = [];
  page.once("dialog", (d) => { asked.push(d.message()); d.accept("t0k"); });
  b.expect(401);  // the first POST, before the token
  await page.click("#btn-start");
  await until("the run to start", async () => (await call("GET", "/api/rig")).body.status.running, 10000);
  assert.equal(asked.length, 1);
  assert.match(asked[0], /API token/);
  assert.equal(b.allowed.get(401), 0, "exactly one request was refused");
  assert.deepEqual(b.errors, []);
});
