// Browser tests of the scope-grade plots (web/js/plots.js): what is *visible* at 1440 x 900 after
// real mouse and keyboard gestures on the live plots, over known synthetic samples pushed into the
// page's ring (window.hydroarm.ring); then zoom on a stored run's plots.
//
//   node --test tests/browser/scope.test.mjs   (env: HYDROARM_BUILD, HYDROARM_SOURCE, HYDROARM_TEST_OUTPUT)
//
// Every wait is bounded; the page must log no console error and throw no exception.

import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import fs from "node:fs";
import path from "node:path";
import { Server, Browser, until, visibility, canvasPixels, readExperiment, OUT } from "./harness.mjs";

let server, browser, page;
// The tracking error chart (found by its title): its series' ring columns and labels, read from
// the page; its second series is lifted by 3 so that hiding it rescales y.
let E, SEL, COLS, LABELS, UNIT;
let BIG = -1;
const COLORS = ["#1f6feb", "#e8710a", "#2e9d4f"];
const kRate = 1000, kSeconds = 60;

// The synthetic value of ring column c at sample k (t = k / 1000 s), as the ring stores it (Float32).
function value(c, k) {
  const t = k / 1000;  // 1 kHz
  const v = (c === BIG ? 3 : 0) + (c % 3 === 0 ? Math.sin((2 * Math.PI * t) / 10) : c % 3 === 1 ? 2 + 0.5 * Math.cos((2 * Math.PI * t) / 7) : -2 + (k % 1000) / 1000) +
    0.05 * (c % 5);  // columns differ (P1 and P2 would draw over each other)
  return Math.fround(v);
}
const VALUE_SRC = () => value.toString().replace("c === BIG", `c === ${BIG}`);

async function fill(seconds = kSeconds, from = 0) {
  await page.evaluate(([src, n, k0]) => {
    const value = eval(`(${src})`);
    const { ring, plots } = window.hydroarm;
    if (k0 === 0) ring.clear();
    const row = new Array(ring.columns.length);
    for (let k = k0; k < k0 + n; k++) {
      for (let c = 0; c < row.length; c++) row[c] = value(c, k);
      ring.push(k / 1000, row);
    }
    plots.dirty = true;
  }, [VALUE_SRC(), seconds * kRate, from * kRate]);
  await settle();
}

// Two animation frames: the page's draw loop and uPlot's paint have run.
async function settle() {
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(() => setTimeout(r, 80)))));
  await page.evaluate(() => { window.hydroarm.plots.draw(); });
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => setTimeout(r, 20))));
}

const view = () => page.evaluate(() => ({ ...window.hydroarm.plots.view, range: window.hydroarm.plots.range() }));
const scales = () => page.evaluate(() => window.hydroarm.plots.charts.map((c) => ({ min: c.u.scales.x.min, max: c.u.scales.x.max,
  n: c.u.data[0].length, ymin: c.u.scales.y.min, ymax: c.u.scales.y.max })));
// The plotting area of chart i in CSS px of the page, and its x scale.
const area = (i = E) => page.evaluate((k) => {
  const c = window.hydroarm.plots.charts[k], r = c.u.over.getBoundingClientRect();
  return { x: r.x, y: r.y, w: r.width, h: r.height, min: c.u.scales.x.min, max: c.u.scales.x.max };
}, i);
const tAtPx = (a, px) => a.min + ((px - a.x) / a.w) * (a.max - a.min);
const pxWorth = (a) => (a.max - a.min) / a.w;

before(async () => {
  const exp = readExperiment("swing_diarc_ls");
  exp.duration_s = 4;
  server = new Server({ experiment: exp, realtimeFactor: 0 });
  const base = await server.start();
  browser = await Browser.launch(server.tmp);
  page = browser.page;
  await page.goto(base + "/");
  await page.waitForFunction(() => window.hydroarm?.plots?.charts.length === 8, null, { timeout: 20000 });
  const found = await page.evaluate(() => {
    const p = window.hydroarm.plots, i = p.charts.findIndex((c) => /^Tracking error/.test(c.title));
    p.drawHidden = true;
    // The synthetic samples belong to no run: a pretend run id keeps main.js's status line sane.
    if (window.hydroarm.state && window.hydroarm.state.runId == null) window.hydroarm.state.runId = -1;
    p.charts[i].series.forEach((_, k) => p.setSeriesShown(i, k, true));  // all joints shown
    return { i, cols: p.colsOf(p.charts[i]), labels: p.charts[i].series.map((x) => x.label), unit: p.charts[i].unit };
  });
  E = found.i;
  SEL = `#live-plots [data-chart="${E}"]`;
  COLS = found.cols;
  LABELS = found.labels;
  UNIT = found.unit.match(/\[[^\]]*\]/)[0];
  BIG = COLS[1];
  assert.equal(COLS.length, 3);
  await fill();
  await page.evaluate((sel) => document.querySelector(sel).scrollIntoView({ block: "center" }), SEL);
  await settle();
});

after(async () => {
  await browser?.close();
  await server?.cleanup();
});

test("the page starts without errors and follows the live edge over the window", async () => {
  const v = await view();
  assert.equal(v.follow, true);
  assert.ok(Math.abs(v.range[0] - (kSeconds - 30 - 1e-3)) < 1e-9 && v.range[1] === (kSeconds * kRate - 1) / kRate, JSON.stringify(v));
  for (const s of await scales()) assert.ok(s.n > 0 && Math.abs(s.min - v.range[0]) < 1e-9, JSON.stringify(s));
  assert.equal((await visibility(page, SEL)).visible, true);
  await browser.screenshot("scope_follow.png");
  assert.deepEqual(browser.errors, []);
});

test("drag zoom: every synced plot draws data over the dragged span; double-click follows again", async () => {
  const a = await area();
  const x0 = a.x + 0.3 * a.w, x1 = a.x + 0.6 * a.w, y = a.y + a.h / 2;
  await page.mouse.move(x0, y);
  await page.mouse.down();
  await page.mouse.move(x1, y, { steps: 8 });
  await page.mouse.up();
  await settle();
  const v = await view();
  const want = [tAtPx(a, x0), tAtPx(a, x1)];
  assert.equal(v.follow, false);
  assert.ok(Math.abs(v.t0 - want[0]) <= pxWorth(a) && Math.abs(v.t1 - want[1]) <= pxWorth(a), `${JSON.stringify(v)} vs ${want}`);
  const sc = await scales();
  sc.forEach((s, i) => {
    assert.ok(Number.isFinite(s.min) && Math.abs(s.min - v.t0) < 1e-9 && Math.abs(s.max - v.t1) < 1e-9, `chart ${i}: ${JSON.stringify(s)}`);
    assert.ok(s.n > 100, `chart ${i} draws ${s.n} points`);
  });
  for (let i = 0; i < 8; i++) {
    const color = await page.evaluate((k) => window.hydroarm.plots.charts[k].series[0].stroke, i);
    const n = await canvasPixels(page, `#live-plots [data-chart="${i}"]`, color);
    assert.ok(n > 30, `chart ${i}: ${n} pixels of ${color}`);
  }
  await browser.screenshot("scope_drag_zoom.png");
  const b = await area();
  await page.mouse.dblclick(b.x + b.w / 2, b.y + b.h / 2);
  await settle();
  const f = await view();
  assert.equal(f.follow, true);
  assert.equal((await scales())[E].max, (kSeconds * kRate - 1) / kRate);
});

test("wheel zoom narrows the span about the pointer", async () => {
  await page.evaluate(() => window.hydroarm.plots.zoom(20, 40));
  await settle();
  const a = await area();
  const px = a.x + 0.25 * a.w, y = a.y + a.h / 2;
  const tp = tAtPx(a, px);
  await page.mouse.move(px, y);
  await page.mouse.wheel(0, -100);
  await settle();
  const b = await area();
  const v = await view();
  assert.ok(v.t1 - v.t0 < 20 * 0.9, `span ${v.t1 - v.t0}`);
  assert.ok(Math.abs(tAtPx(b, px) - tp) <= pxWorth(b), `${tAtPx(b, px)} vs ${tp}`);
  assert.ok(v.t0 > 20 && v.t1 < 40);
  await page.mouse.wheel(0, 100);
  await settle();
  const c = await view();
  assert.ok(Math.abs(c.t1 - c.t0 - 20) < 1e-6, `back out: ${c.t1 - c.t0}`);
});

test("pan: shift+drag, drag on the time axis and arrow keys shift the window", async () => {
  await page.evaluate(() => window.hydroarm.plots.zoom(20, 40));
  await settle();
  const a = await area();
  const y = a.y + a.h / 2, dx = a.w / 4;
  await page.keyboard.down("Shift");
  await page.mouse.move(a.x + a.w / 2, y);
  await page.mouse.down();
  await page.mouse.move(a.x + a.w / 2 + dx, y, { steps: 6 });
  await page.mouse.up();
  await page.keyboard.up("Shift");
  await settle();
  let v = await view();
  assert.ok(Math.abs(v.t0 - (20 - 5)) < 2 * pxWorth(a) && Math.abs(v.t1 - v.t0 - 20) < 1e-6, JSON.stringify(v));
  // The time axis below the plot area.
  const ax = await page.evaluate((k) => { const r = window.hydroarm.plots.charts[k].u.root.querySelector(".u-axis").getBoundingClientRect();
    return { x: r.x, y: r.y, w: r.width, h: r.height }; }, E);
  await page.mouse.move(ax.x + ax.w / 2, ax.y + ax.h / 2);
  await page.mouse.down();
  await page.mouse.move(ax.x + ax.w / 2 - dx, ax.y + ax.h / 2, { steps: 6 });
  await page.mouse.up();
  await settle();
  v = await view();
  assert.ok(Math.abs(v.t0 - 20) < 2 * pxWorth(a), `axis pan: ${JSON.stringify(v)}`);
  await page.focus(SEL);
  await page.keyboard.press("ArrowRight");
  await settle();
  v = await view();
  assert.ok(Math.abs(v.t0 - 22) < 2 * pxWorth(a) && Math.abs(v.t1 - 42) < 2 * pxWorth(a), `arrow: ${JSON.stringify(v)}`);
  await page.keyboard.press("f");
  await settle();
  v = await view();
  assert.deepEqual([v.t0, v.t1], [0, (kSeconds * kRate - 1) / kRate], "f fits the whole run");
  await page.keyboard.press("l");
  await settle();
  assert.equal((await view()).follow, true);
});

test("legend entries toggle their series: its colour's pixels go and come back, y rescales", async () => {
  await page.evaluate(() => window.hydroarm.plots.zoom(10, 50));
  await settle();
  const entry = `${SEL} .u-legend .u-series:nth-child(3) th`;  // e2 (orange), after the time entry
  assert.equal((await visibility(page, entry)).visible, true);
  const before = await canvasPixels(page, SEL, COLORS[1]);
  const yBefore = (await scales())[E].ymax;
  assert.ok(before > 50, `${before} orange pixels`);
  await page.click(entry);
  await settle();
  assert.equal(await canvasPixels(page, SEL, COLORS[1]), 0);
  assert.ok(await page.$eval(entry, (e) => e.closest(".u-series").classList.contains("u-off")));
  const yHidden = (await scales())[E].ymax;
  assert.ok(yHidden < 1.5 && yBefore > 5, `y max ${yBefore} -> ${yHidden} (e2 is 4.5..5.5)`);
  assert.ok(await canvasPixels(page, SEL, COLORS[0]) > 50, "e1 still drawn");
  await browser.screenshot("scope_legend_off.png");
  await page.click(entry);
  await settle();
  assert.ok(await canvasPixels(page, SEL, COLORS[1]) > 50);
  // The same through the API.
  await page.evaluate((k) => window.hydroarm.plots.setSeriesShown(k, 0, false), E);
  await settle();
  assert.equal(await canvasPixels(page, SEL, COLORS[0]), 0);
  await page.evaluate((k) => window.hydroarm.plots.setSeriesShown(k, 0, true), E);
  await settle();
  assert.ok(await canvasPixels(page, SEL, COLORS[0]) > 50);
});

test("y lock holds while data grows; typed min/max; empty both: autoscale", async () => {
  await page.evaluate(() => window.hydroarm.plots.follow());
  await settle();
  const s0 = (await scales())[E];
  await page.click(`${SEL} [data-act=ylock]`);
  assert.equal(await page.$eval(`${SEL} [data-act=ylock]`, (b) => b.getAttribute("aria-pressed")), "true");
  // Samples far outside the locked range keep arriving.
  await page.evaluate(() => {
    const { ring, plots } = window.hydroarm;
    const row = new Array(ring.columns.length).fill(50);
    for (let k = 0; k < 3000; k++) ring.push(ring.tLast + 1e-3, row);
    plots.dirty = true;
  });
  await settle();
  const s1 = (await scales())[E];
  assert.deepEqual([s1.ymin, s1.ymax], [s0.ymin, s0.ymax]);
  assert.ok(s1.max > s0.max, "time moved on");
  await page.fill(`${SEL} input[data-act=ymin]`, "-3");
  await page.fill(`${SEL} input[data-act=ymax]`, "4");
  await page.press(`${SEL} input[data-act=ymax]`, "Enter");
  await settle();
  const s2 = (await scales())[E];
  assert.deepEqual([s2.ymin, s2.ymax], [-3, 4]);
  // A bound that is not a whole number, or a min not below the max, is refused at its box.
  for (const [lo, hi, bad] of [["1,5", "4", "ymin"], ["12abc", "4", "ymin"], ["5", "4", "ymax"]]) {
    await page.fill(`${SEL} input[data-act=ymin]`, lo);
    await page.fill(`${SEL} input[data-act=ymax]`, hi);
    await page.press(`${SEL} input[data-act=ymax]`, "Enter");
    await settle();
    const s = (await scales())[E];
    assert.deepEqual([s.ymin, s.ymax], [-3, 4], `${lo} / ${hi} changes nothing`);
    assert.equal(await page.$eval(`${SEL} input[data-act=${bad}]`, (i) => i.getAttribute("aria-invalid")), "true", `${lo} / ${hi}: ${bad} refused`);
    assert.match(await page.$eval(`${SEL} input[data-act=${bad}]`, (i) => i.title), /not a number|must be below/);
  }
  await page.fill(`${SEL} input[data-act=ymin]`, "");
  await page.fill(`${SEL} input[data-act=ymax]`, "");
  await page.press(`${SEL} input[data-act=ymax]`, "Enter");
  await settle();
  const s3 = (await scales())[E];
  assert.ok(s3.ymax >= 50, `autoscale again: ${JSON.stringify(s3)}`);
  await fill();  // back to the known samples
});

test("statistics over the visible window match the raw samples", async () => {
  await page.evaluate(() => window.hydroarm.plots.zoom(12.5, 37.25));
  await settle();
  const got = await page.evaluate((k) => window.hydroarm.plots.stats(k), E);
  const k0 = 12500, k1 = 37250;
  for (let s = 0; s < 3; s++) {
    const xs = [];
    for (let k = k0; k <= k1; k++) xs.push(value(COLS[s], k));
    const mean = xs.reduce((a, x) => a + x, 0) / xs.length;
    const rms = Math.sqrt(xs.reduce((a, x) => a + x * x, 0) / xs.length);
    const g = got[s];
    assert.equal(g.label, LABELS[s]);
    assert.equal(g.n, xs.length);
    assert.equal(g.min, Math.min(...xs));
    assert.equal(g.max, Math.max(...xs));
    assert.ok(Math.abs(g.mean - mean) < 1e-9 && Math.abs(g.rms - rms) < 1e-9, `${JSON.stringify(g)} vs ${mean} ${rms}`);
  }
  // The table shows them.
  await page.click(`${SEL} [data-act=stats]`);
  await settle();
  assert.equal((await visibility(page, `${SEL} .scope-stats`)).visible, true);
  const cells = await page.$$eval(`${SEL} .scope-stats tr:nth-child(2) td`, (t) => t.map((x) => x.textContent));
  assert.equal(cells[0], LABELS[0]);
  assert.equal(Number(cells[5]), k1 - k0 + 1);
  await browser.screenshot("scope_stats.png");
  await page.click(`${SEL} [data-act=stats]`);
});

test("two cursors: Δt equals the clicked times' difference within a pixel", async () => {
  await page.evaluate(() => window.hydroarm.plots.zoom(20, 40));
  await settle();
  const a = await area();
  const y = a.y + a.h / 2, xa = a.x + 0.2 * a.w, xb = a.x + 0.7 * a.w;
  await page.mouse.click(xa, y);
  await page.keyboard.down("Shift");
  await page.mouse.click(xb, y);
  await page.keyboard.up("Shift");
  await page.waitForTimeout(400);
  const c = await page.evaluate((k) => window.hydroarm.plots.cursors(k), E);
  const dt = tAtPx(a, xb) - tAtPx(a, xa);
  assert.ok(Math.abs(c.dt - dt) <= pxWorth(a), `${c.dt} vs ${dt}`);
  assert.ok(Math.abs(c.a - tAtPx(a, xa)) <= pxWorth(a));
  assert.equal((await view()).follow, false, "clicks do not change the view");
  // Δy of e2 from the raw samples at the cursors.
  const ka = Math.round(c.a * kRate), kb = Math.round(c.b * kRate);
  assert.ok(Math.abs(c.values[1].dy - (value(COLS[1], kb) - value(COLS[1], ka))) < 1e-6);
  const text = await page.$eval(`${SEL} .scope-readout`, (e) => e.textContent);
  assert.match(text, /Δt/);
  // Both lines are visible on every plot at the clicked positions.
  for (const k of ["a", "b"]) {
    const r = await page.$eval(`${SEL} .scope-line-${k}`, (e) => { const b = e.getBoundingClientRect(); return { x: b.x, hidden: e.hidden }; });
    assert.equal(r.hidden, false);
    assert.ok(Math.abs(r.x - (k === "a" ? xa : xb)) <= 1.5, `${k}: ${r.x}`);
  }
  await browser.screenshot("scope_cursors.png");
  // The toolbar's B toggle: a plain click then sets cursor B.
  await page.click(`${SEL} [data-act=cursorB]`);
  const xc = a.x + 0.9 * a.w;
  await page.mouse.click(xc, y);
  await page.waitForTimeout(400);
  const c2 = await page.evaluate((k) => window.hydroarm.plots.cursors(k), E);
  assert.ok(Math.abs(c2.b - tAtPx(a, xc)) <= pxWorth(a) && c2.a === c.a, JSON.stringify(c2));
  await page.click(`${SEL} [data-act=cursorB]`);
  await page.focus(SEL);
  await page.keyboard.press("Escape");
  assert.equal((await page.evaluate((k) => window.hydroarm.plots.cursors(k), E)).a, null);
});

test("playback cursor: a line and the legend's values at t, no re-decimation", async () => {
  await page.evaluate(() => window.hydroarm.plots.zoom(20, 40));
  await settle();
  await page.mouse.move(5, 5);  // not hovering a plot
  const r = await page.evaluate((k) => {
    const p = window.hydroarm.plots, c = p.charts[k], data = c.u.data;
    p.setCursor(31.25);
    return { same: c.u.data === data, text: [...c.box.querySelectorAll(".u-legend .u-value")].map((e) => e.textContent) };
  }, E);
  assert.equal(r.same, true);
  assert.equal(r.text[0], "31.250");
  assert.equal(Number(r.text[1]), Number(value(COLS[0], 31250).toPrecision(5)));
  assert.equal(Number(r.text[2]), Number(value(COLS[1], 31250).toPrecision(5)));
  const a = await area();
  const line = await page.$eval(`${SEL} .scope-line-play`, (e) => ({ x: e.getBoundingClientRect().x, hidden: e.hidden }));
  assert.equal(line.hidden, false);
  assert.ok(Math.abs(line.x - (a.x + ((31.25 - 20) / 20) * a.w)) <= 1.5);
  await page.evaluate(() => window.hydroarm.plots.setCursor(null));
  assert.equal(await page.$eval(`${SEL} .scope-line-play`, (e) => e.hidden), true);
});

test("CSV export of the visible window holds exactly its raw samples of the shown series", async () => {
  await page.evaluate(() => window.hydroarm.plots.zoom(10.0005, 12));
  await settle();
  await page.evaluate((k) => window.hydroarm.plots.setSeriesShown(k, 1, false), E);
  const csv = await page.evaluate((k) => window.hydroarm.plots.exportCsv(k), E);
  await page.evaluate((k) => window.hydroarm.plots.setSeriesShown(k, 1, true), E);
  const lines = csv.trim().split("\n");
  assert.equal(lines[0], `t [s],${LABELS[0]} ${UNIT},${LABELS[2]} ${UNIT}`);
  const rows = lines.slice(1).map((l) => l.split(",").map(Number));
  assert.equal(rows.length, 12000 - 10001 + 1);
  rows.forEach((row, i) => {
    const k = 10001 + i;
    assert.equal(row[0], k / kRate);
    assert.equal(Math.fround(row[1]), value(COLS[0], k));
    assert.equal(Math.fround(row[2]), value(COLS[2], k));
  });
  // The button downloads the same.
  const [dl] = await Promise.all([page.waitForEvent("download", { timeout: 10000 }), page.click(`${SEL} [data-act=csv]`)]);
  const file = path.join(OUT, "scope_export.csv");
  fs.mkdirSync(OUT, { recursive: true });
  await dl.saveAs(file);
  assert.equal(fs.readFileSync(file, "utf8").trim().split("\n").length, 12000 - 10001 + 2);
});

test("PNG export is a valid PNG of the chart's size with its title and legend", async () => {
  await page.evaluate(() => window.hydroarm.plots.zoom(10, 50));
  await settle();
  const r = await page.evaluate(async (k) => {
    const p = window.hydroarm.plots, blob = await p.exportPng(k);
    const buf = new Uint8Array(await blob.arrayBuffer());
    let s = "";
    for (const b of buf) s += String.fromCharCode(b);
    const cv = p.charts[k].u.ctx.canvas;
    return { type: blob.type, b64: btoa(s), cw: cv.width, ch: cv.height };
  }, E);
  const png = Buffer.from(r.b64, "base64");
  assert.equal(r.type, "image/png");
  assert.deepEqual([...png.subarray(0, 8)], [0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]);
  assert.equal(png.subarray(12, 16).toString("latin1"), "IHDR");
  const w = png.readUInt32BE(16), h = png.readUInt32BE(20);
  assert.equal(w, r.cw);
  assert.ok(h > r.ch && h < r.ch + 120, `height ${h} (canvas ${r.ch})`);
  fs.mkdirSync(OUT, { recursive: true });
  fs.writeFileSync(path.join(OUT, "scope_export.png"), png);
});

test("event markers are drawn at the event times on every plot", async () => {
  await page.evaluate(() => window.hydroarm.plots.zoom(30, 50));
  const events = [{ t_s: 35, kind: "payload", text: "payload 30 kg" }, { t_s: 44.5, kind: "controller", text: "→ gradient" },
    { t_s: 49, kind: "rejected", text: "rejected" }];
  await page.evaluate((ev) => window.hydroarm.plots.setEvents(ev), events);
  await settle();
  const colors = { payload: "#b58900", controller: "#00a3a3", rejected: "#ff1744" };
  for (let i = 0; i < 8; i++) {
    for (const e of events) {
      const n = await page.evaluate(([k, t, hex]) => {
        const u = window.hydroarm.plots.charts[k].u, x = Math.round(u.valToPos(t, "x", true));
        const { data } = u.ctx.getImageData(x - 2, u.bbox.top, 5, u.bbox.height);
        const want = [1, 3, 5].map((j) => parseInt(hex.slice(j, j + 2), 16));
        let m = 0;
        for (let p = 0; p < data.length; p += 4) if (want.every((w, c) => Math.abs(data[p + c] - w) <= 40)) m++;
        return m;
      }, [i, e.t_s, colors[e.kind]]);
      assert.ok(n > 20, `chart ${i}, ${e.kind} at ${e.t_s}: ${n} marker pixels`);
    }
  }
  await browser.screenshot("scope_events.png");
});

test("nothing moves on hover", async () => {
  await page.evaluate(() => window.hydroarm.plots.zoom(10, 50));
  await settle();
  await page.mouse.move(5, 5);
  await settle();
  const boxes = () => page.evaluate(() => [...document.querySelectorAll("#live-plots .plot, #live-plots .plot > *, #live-plots .u-legend, #live-plots canvas")]
    .map((e) => { const r = e.getBoundingClientRect(); return [r.x, r.y, r.width, r.height].map((v) => Math.round(v * 10) / 10).join(","); }));
  const b0 = await boxes();
  const a = await area();
  for (const f of [0.1, 0.5, 0.9]) {
    await page.mouse.move(a.x + f * a.w, a.y + a.h / 2, { steps: 3 });
    await settle();
    const b1 = await boxes();
    assert.deepEqual(b1, b0, `hover at ${f}`);
    const vals = await page.$$eval(`${SEL} .u-legend .u-value`, (v) => v.map((e) => e.textContent));
    assert.ok(vals.every((v) => v !== "—"), `legend shows values: ${vals}`);
  }
  await browser.screenshot("scope_hover.png");
  await page.mouse.move(5, 5);
});

test("whole run: fit covers more than the fine ring's 10 minutes", async () => {
  await fill(900);  // 15 min at 1 kHz
  await page.evaluate(() => window.hydroarm.plots.fit());
  await settle();
  const r = await page.evaluate(() => ({ ring: [window.hydroarm.ring.tStart, window.hydroarm.ring.tFirst], view: window.hydroarm.plots.view }));
  assert.ok(r.ring[0] < 1 && r.ring[1] > 290, JSON.stringify(r));
  assert.ok(r.view.t0 < 1 && r.view.t1 > 899.9);
  // Data drawn in the first (coarse) third of the plot.
  const n = await page.evaluate((k) => {
    const u = window.hydroarm.plots.charts[k].u, x1 = Math.round(u.valToPos(250, "x", true));
    const { data } = u.ctx.getImageData(u.bbox.left, u.bbox.top, x1 - u.bbox.left, u.bbox.height);
    let m = 0;
    for (let p = 0; p < data.length; p += 4) if (Math.abs(data[p] - 0x1f) < 40 && Math.abs(data[p + 1] - 0x6f) < 40 && Math.abs(data[p + 2] - 0xeb) < 40) m++;
    return m;
  }, E);
  assert.ok(n > 100, `${n} e1 pixels before t = 250 s`);
  await browser.screenshot("scope_whole_run.png");
  assert.deepEqual(browser.errors, []);
});

test("a stored run's plots zoom on drag and follow the whole run on double-click", async () => {
  const start = await server.call("POST", "/api/runs");
  assert.equal(start.status, 201, JSON.stringify(start.body));
  const id = start.body.run_id;
  await until("the run completes", async () => (await server.call("GET", `/api/runs/${id}`)).body.status === "completed", 60000, 250);
  await page.click("nav [data-view=runs]");
  await page.click(`#runs-table tr[data-id="${id}"] [data-act=open]`);
  const sel = `#view-runs [data-chart="0"]`;
  await page.waitForSelector(sel, { timeout: 20000 });
  await page.evaluate((s) => document.querySelector(s).scrollIntoView({ block: "center" }), sel);
  await until("the run's plots", async () => (await visibility(page, sel, 0.3)).visible && (await canvasPixels(page, sel, COLORS[0])) > 30)
    .catch(async (e) => { await browser.screenshot("scope_stored_run_failed.png"); throw e; });
  await page.evaluate((s) => document.querySelector(s).scrollIntoView({ block: "center" }), sel);
  const a = await page.evaluate((s) => {
    const c = document.querySelector(s).scope.chart, r = c.u.over.getBoundingClientRect();
    return { x: r.x, y: r.y, w: r.width, h: r.height, min: c.u.scales.x.min, max: c.u.scales.x.max };
  }, sel);
  const x0 = a.x + 0.2 * a.w, x1 = a.x + 0.5 * a.w, y = a.y + a.h / 2;
  await page.mouse.move(x0, y);
  await page.mouse.down();
  await page.mouse.move(x1, y, { steps: 8 });
  await page.mouse.up();
  await page.waitForTimeout(300);
  // The charts of the run's plot set (the one the first chart belongs to).
  const runScales = () => page.evaluate((s) => document.querySelector(s).scope.set.charts.map((c) => {
    const u = c.u;
    return { min: u.scales.x.min, max: u.scales.x.max, n: u.data[0].length };
  }), sel);
  const sc = await runScales();
  assert.ok(sc.length >= 4);
  const want = [tAtPx(a, x0), tAtPx(a, x1)];
  sc.forEach((s, i) => {
    assert.ok(Math.abs(s.min - want[0]) <= pxWorth(a) && Math.abs(s.max - want[1]) <= pxWorth(a), `run chart ${i}: ${JSON.stringify(s)} vs ${want}`);
    assert.ok(s.n > 10, `run chart ${i}: ${s.n} points`);
  });
  for (let i = 0; i < sc.length; i++) {
    // Some shown series' colour is drawn (the first series may be hidden or under another).
    const colors = await page.evaluate((k) => { const c = document.querySelector(`#view-runs [data-chart="${k}"]`).scope.chart;
      return c.series.filter((_, j) => c.u.series[j + 1].show).map((x) => x.stroke); }, i);
    const counts = [];
    for (const color of colors) counts.push(await canvasPixels(page, `#view-runs [data-chart="${i}"]`, color));
    assert.ok(Math.max(...counts) > 20, `run chart ${i} draws ${colors}: ${counts}`);
  }
  await browser.screenshot("scope_stored_run_zoom.png");
  await page.mouse.dblclick(a.x + a.w / 2, y);
  await page.waitForTimeout(300);
  const f = await runScales();
  assert.ok(f.every((s) => Math.abs(s.min - a.min) < 1e-6 && Math.abs(s.max - a.max) < 1e-6), `whole run again: ${JSON.stringify(f[0])} vs ${a.min}..${a.max}`);
  assert.deepEqual(browser.errors, []);
});
