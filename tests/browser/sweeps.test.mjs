// Browser tests of the Sweeps view (issue 14): a real server runs a small sweep (POST /api/sweeps,
// 4 members of a 1 s experiment on the local executor); the view shows it. What is asserted is
// what is visible: the view on screen with the other views hidden, the progress at N / N done,
// the members' table with N rows, the scatter plot's points drawn (canvas pixels of the points'
// colour), a change of the figure select redrawing the plot, the points coloured by a second axis
// with a legend, a member's run link opening the run in Runs, live progress from the stream's
// sweep_progress messages for a sweep started while the page is open, no horizontal scrolling,
// and screenshots at 1440x900 and 390x844.
//
//   node --test tests/browser/sweeps.test.mjs   (env: HYDROARM_BUILD, HYDROARM_SOURCE, HYDROARM_TEST_OUTPUT)

import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { Server, Browser, until, visibility, canvasPixels, readExperiment } from "./harness.mjs";

let server, browser, page, id;
const POINTS = "#1f6feb";  // web/js/sweeps.js kPointColor
const SECOND = "#d1242f";  // web/js/sweeps.js kGroupColors[1]: the second group's points
const N = 4;

function spec(name, seeds) {
  const base = { ...readExperiment("swing_diarc_ls"), duration_s: 1.0, events: [] };
  if (seeds) return { name, base, axes: [{ field: "seed", values: seeds }] };
  return { name, base, axes: [{ field: "payload_kg", values: [10, 20] }, { field: "estimator", values: ["ls", "gradient"] }] };
}

async function waitDone(sid) {
  return until(`sweep ${sid} done`, async () => {
    const r = await server.call("GET", `/api/sweeps/${sid}`);
    return r.body.state !== "running" && r.body;
  }, 120000, 250);
}

before(async () => {
  server = new Server();
  await server.start();
  const r = await server.call("POST", "/api/sweeps", { spec: spec("ui_grid") });
  assert.equal(r.status, 202, JSON.stringify(r.body));
  id = r.body.id;
  const d = await waitDone(id);
  assert.equal(d.state, "done");
  assert.equal(d.done, N);
  browser = await Browser.launch(server.tmp);
  page = browser.page;
});

after(async () => {
  await browser?.close();
  await server?.cleanup();
});

const sideways = () => page.evaluate(() => document.documentElement.scrollWidth - document.documentElement.clientWidth);
const points = () => canvasPixels(page, "#sweep-plot", POINTS, 30);
const plotImage = () => page.evaluate(() => document.querySelector("#sweep-plot canvas")?.toDataURL() || "");

async function openSweeps() {
  await page.click('nav [data-view="sweeps"]');
  await until("the members' rows", () => page.evaluate((n) => document.querySelectorAll("#sweep-members tbody tr[data-index]").length === n, N), 15000);
}

test("the Sweeps tab shows its view in the viewport with the sweep done, its table and its plot", async () => {
  await page.goto(server.base + "/");
  await until("the page to start", () => page.evaluate(() => !!window.hydroarm));
  await openSweeps();
  assert.equal(await page.evaluate(() => location.hash), "#sweeps");
  assert.equal(await page.getAttribute('nav [data-view="sweeps"]', "aria-selected"), "true");
  for (const other of ["live", "runs", "trends", "paper", "health"])
    assert.equal(await page.evaluate((o) => getComputedStyle(document.querySelector(`#view-${o}`)).display, other), "none", `${other} hidden`);
  for (const sel of ["#sweep-pick", "#sweep-progress", "#sweep-progress-text", "#sweep-figure", "#sweep-axis", "#sweep-plot"]) {
    const v = await visibility(page, sel, 0.99);
    assert.ok(v.visible, `${sel} on the first screen: ${JSON.stringify(v)}`);
  }
  assert.equal(await page.inputValue("#sweep-pick"), id);
  assert.match(await page.textContent("#sweep-progress-text"), new RegExp(`^${N} / ${N} done · 0 failed`));
  assert.equal(await page.textContent("#sweep-state"), "done");
  assert.deepEqual(await page.evaluate(() => [document.querySelector("#sweep-progress").value, document.querySelector("#sweep-progress").max]), [N, N]);
  // The table: one row per member, its axis values as columns.
  const heads = await page.evaluate(() => [...document.querySelectorAll("#sweep-members thead th")].map((t) => t.textContent));
  assert.deepEqual(heads.slice(0, 3), ["#", "payload_kg", "estimator"]);
  const rows = await page.evaluate(() => [...document.querySelectorAll("#sweep-members tbody tr[data-index]")].map((r) => [...r.cells].map((c) => c.textContent)));
  assert.deepEqual(rows.map((r) => r.slice(0, 4)), [["0", "10", "ls", "completed"], ["1", "10", "gradient", "completed"],
    ["2", "20", "ls", "completed"], ["3", "20", "gradient", "completed"]]);
  const firstRow = await visibility(page, '#sweep-members tbody tr[data-index="0"]', 0.99);
  assert.ok(firstRow.visible, `the first member's row on screen: ${JSON.stringify(firstRow)}`);
  // The plot: payload_kg (numeric) on x, its points drawn.
  assert.equal(await page.inputValue("#sweep-axis"), "payload_kg");
  const n = await points();
  assert.ok(n > 50, `the plot's points are drawn (${n} px of ${POINTS})`);
  assert.deepEqual(browser.errors, []);
});

test("switching the figure or the axis redraws the plot; a non-numeric axis plots as categories", async () => {
  await openSweeps();
  const figures = await page.evaluate(() => [...document.querySelector("#sweep-figure").options].map((o) => o.value));
  assert.ok(figures.includes("payload_error_pct") && figures.includes("rms_error_mm[0]"), figures.join(", "));
  const before = await plotImage();
  const yRange = () => page.evaluate(() => { const y = window.hydroarm.sweeps.chart.scales.y; return [y.min, y.max]; });
  const y0 = await yRange();
  await page.selectOption("#sweep-figure", "payload_error_pct");
  await until("the plot redrawn", async () => (await plotImage()) !== before, 5000);
  assert.ok((await points()) > 50, "points drawn for payload_error_pct");
  assert.notDeepEqual(await yRange(), y0, "the y scale changed with the figure");
  await page.selectOption("#sweep-axis", "estimator");
  assert.match(await page.textContent("#sweep-plot-note"), /estimator as categories: 0 = ls, 1 = gradient/);
  assert.ok((await points()) > 50, "points drawn against the categories");
  await browser.screenshot("sweeps-categories-1440x900.png");
  await page.selectOption("#sweep-axis", "payload_kg");
});

test("the points are coloured by the second axis, with a legend; a member's run link opens that run", async () => {
  await openSweeps();
  // Against payload_kg, coloured by the estimator by default: ls in the first colour, gradient in the second.
  assert.equal(await page.inputValue("#sweep-axis"), "payload_kg");
  assert.equal(await page.inputValue("#sweep-group"), "estimator");
  assert.ok((await points()) > 20, "ls points in the first colour");
  const second = await canvasPixels(page, "#sweep-plot", SECOND, 30);
  assert.ok(second > 20, `gradient points in the second colour (${second} px of ${SECOND})`);
  const legend = await page.evaluate(() => [...document.querySelectorAll("#sweep-plot .u-legend .u-series")].map((e) => e.textContent.trim()).filter(Boolean));
  assert.ok(legend.some((t) => t.includes("estimator = ls")) && legend.some((t) => t.includes("estimator = gradient")), legend.join(" | "));
  const v = await visibility(page, "#sweep-plot .u-legend", 0.99);
  assert.ok(v.visible, `the legend on screen: ${JSON.stringify(v)}`);
  // "nothing": one colour again.
  await page.selectOption("#sweep-group", "");
  await until("one colour", async () => (await canvasPixels(page, "#sweep-plot", SECOND, 30)) === 0, 5000);
  assert.ok((await points()) > 50, "every point in the first colour");
  await page.selectOption("#sweep-group", "estimator");
  // Member 2's run link: the Runs view with that run open.
  const runId = await page.evaluate(() => document.querySelector('#sweep-members tbody tr[data-index="2"] a[data-run]').dataset.run);
  await page.click(`#sweep-members tbody tr[data-index="2"] a[data-run]`);
  await until("the Runs view", () => page.evaluate(() => !document.querySelector("#view-runs").hidden), 5000);
  assert.equal(await page.evaluate(() => location.hash), `#runs/${runId}`);
  await until(`run ${runId} open`, () => page.evaluate((id) => (document.querySelector("#view-runs").textContent || "").includes(`Run ${id}:`), runId), 15000);
  assert.equal(await page.evaluate(() => getComputedStyle(document.querySelector("#view-sweeps")).display), "none", "sweeps hidden");
  assert.deepEqual(browser.errors, []);
  await page.click('nav [data-view="sweeps"]');
});

test("a sweep started while the page is open shows its progress live and ends N / N done", async () => {
  await openSweeps();
  const seeds = [11, 12, 13, 14, 15, 16];
  // A JSON-protocol client of its own in the page: the sweep_progress messages as they come.
  await page.evaluate(() => new Promise((resolve) => {
    window.__progress = [];
    const ws = new WebSocket(`ws://${location.host}/ws`);
    ws.onmessage = (e) => { const m = JSON.parse(e.data); if (m.type === "sweep_progress") window.__progress.push({ ...m, at: performance.now() }); };
    ws.onopen = resolve;
  }));
  const r = await server.call("POST", "/api/sweeps", { spec: spec("ui_live", seeds) });
  assert.equal(r.status, 202, JSON.stringify(r.body));
  const sid = r.body.id;
  // The view picks up the new sweep from its first sweep_progress message (or a refresh).
  await until("the new sweep in the picker", () => page.evaluate((s) => [...document.querySelector("#sweep-pick").options].some((o) => o.value === s), sid), 15000);
  if ((await page.inputValue("#sweep-pick")) !== sid) await page.selectOption("#sweep-pick", sid);
  await until("the live sweep done in the page", async () =>
    (await page.textContent("#sweep-progress-text")).startsWith(`${seeds.length} / ${seeds.length} done`), 120000, 200);
  await until("its rows", () => page.evaluate((n) => document.querySelectorAll("#sweep-members tbody tr[data-index]").length === n, seeds.length), 10000);
  assert.equal(await page.textContent("#sweep-state"), "done");
  // The stream: the final message always; the others at most 2 per second (500 ms apart).
  const msgs = await until("the final sweep_progress", () => page.evaluate((s) => {
    const m = window.__progress.filter((x) => x.id === s);
    return m.length && m[m.length - 1].state === "done" && m;
  }, sid), 10000);
  const last = msgs[msgs.length - 1];
  assert.deepEqual([last.done, last.failed, last.total], [seeds.length, 0, seeds.length]);
  const running = msgs.filter((m) => m.state === "running");
  for (let k = 1; k < running.length; k++)
    assert.ok(running[k].at - running[k - 1].at >= 400, `sweep_progress ${k} came ${running[k].at - running[k - 1].at} ms after the one before`);
  assert.equal(await page.inputValue("#sweep-axis"), "seed");
  assert.ok((await points()) > 50, "points drawn");
  await page.selectOption("#sweep-pick", id);
  await until("the first sweep again", () => page.evaluate((n) => document.querySelectorAll("#sweep-members tbody tr[data-index]").length === n, N), 10000);
});

test("at 1440x900 and 390x844: the view on screen, no horizontal scrolling, screenshots; another tab hides it", async () => {
  for (const [w, h] of [[1440, 900], [390, 844]]) {
    await page.setViewportSize({ width: w, height: h });
    await openSweeps();
    await page.evaluate(() => window.scrollTo(0, 0));
    await page.waitForTimeout(400);
    for (const sel of ["#sweep-pick", "#sweep-progress"]) {
      const v = await visibility(page, sel, 0.99);
      assert.ok(v.visible, `${sel} at ${w}x${h}: ${JSON.stringify(v)}`);
    }
    const over = await sideways();
    assert.ok(over <= 0, `no horizontal scrolling at ${w}x${h} (${over} px)`);
    const canvasFits = await page.evaluate(() => {
      const c = document.querySelector("#sweep-plot canvas").getBoundingClientRect();
      return c.right <= document.documentElement.clientWidth + 1 && c.width > 200;
    });
    assert.ok(canvasFits, `the plot fits the width at ${w}x${h}`);
    assert.ok((await points()) > 30, `points drawn at ${w}x${h}`);
    await browser.screenshot(`sweeps-${w}x${h}.png`);
    await page.evaluate(() => document.querySelector("#sweep-plot").scrollIntoView());
    await browser.screenshot(`sweeps-${w}x${h}-plot.png`);
  }
  await page.setViewportSize({ width: 1440, height: 900 });
  await page.click('nav [data-view="runs"]');
  await until("the runs view", () => page.evaluate(() => getComputedStyle(document.querySelector("#view-runs")).display !== "none"), 5000);
  assert.equal(await page.evaluate(() => getComputedStyle(document.querySelector("#view-sweeps")).display), "none");
  const v = await visibility(page, "#runs-table", 0.01);
  assert.ok(v.shown && v.inside > 0, `the runs table on screen: ${JSON.stringify(v)}`);
  assert.deepEqual(browser.errors, []);
});
