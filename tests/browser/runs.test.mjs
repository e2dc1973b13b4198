// Browser tests of the stored runs: playback (slider, Play 10x, pose), compare of three runs, the
// difference plot, the Paper view (the paper's bounds and its table), the runs table's width.
// What is asserted is what is visible at 1440x900 (the Paper view also at 1280x720).
//
//   node --test tests/browser/runs.test.mjs   (env: HYDROARM_BUILD, HYDROARM_SOURCE, HYDROARM_TEST_OUTPUT)

import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { Server, Browser, until, visibility, canvasPixels, readExperiment } from "./harness.mjs";

let server, browser, page;
let ids = {};  // ls, gradient, ls2: completed 61 s batch runs of the swing experiment

const RUN_COLORS = ["#1f6feb", "#e8710a", "#2e9d4f", "#c2185b"];
const BAND = "#c62828", PAYLOAD = "#2e7d32";

before(async () => {
  server = new Server();
  await server.start();
  browser = await Browser.launch(server.tmp);
  page = browser.page;
});

after(async () => {
  await browser?.close();
  await server?.cleanup();
});

async function openPaper() {
  await page.click('nav [data-view="paper"]');
}

const pixelsHash = (sel) => page.evaluate((s) => {
  const c = document.querySelector(s), d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
  let h = 0;
  for (let i = 0; i < d.length; i += 7) h = (h * 31 + d[i]) >>> 0;
  return h;
}, sel);

test("the Paper view without a swing run says how to make one", async () => {
  await page.goto(server.base + "/");
  await until("the page to start", () => page.evaluate(() => !!window.hydroarm));
  await openPaper();
  await until("the empty note", () => page.evaluate(() => !document.querySelector("#paper-empty").hidden));
  const text = await page.textContent("#paper-empty");
  assert.match(text, /Start run/);
  assert.match(text, /\/api\/experiments/);
  assert.ok((await visibility(page, "#paper-empty")).visible);
});

test("queue the swing experiment with least squares and gradient, and a second seed", async () => {
  const exp = readExperiment("swing_diarc_ls");
  // And a short run with a long name and a scheduled estimator switch (a wide row; not the paper's).
  const odd = { ...exp, name: "a rather long experiment name for the runs table", duration_s: 4,
    trajectory: { ...exp.trajectory, cycles: 1 }, events: [{ t_s: 2, estimator: "gradient" }] };
  const q = await server.call("POST", "/api/experiments", { experiments: [odd, exp, { ...exp, estimator: "gradient" }, { ...exp, seed: 2 }] });
  assert.equal(q.status, 202);
  [ids.odd, ids.ls, ids.gradient, ids.ls2] = q.body.run_ids;
  await until("the runs to complete", async () => {
    const rs = await Promise.all(q.body.run_ids.map((id) => server.call("GET", `/api/runs/${id}`)));
    return rs.every((r) => r.body.status === "completed");
  }, 120000, 250);
});

test("the runs table fits 1440 px with its actions visible", async () => {
  await page.click('nav [data-view="runs"]');
  await page.locator(`#runs-table tr[data-id="${ids.ls}"]`).waitFor({ timeout: 10000 });
  assert.match(await page.textContent(`#runs-table tr[data-id="${ids.odd}"]`), /→ gradient/);
  const w = await page.evaluate(() => {
    const wrap = document.querySelector("#view-runs .table-wrap");
    return { scroll: wrap.scrollWidth, client: wrap.clientWidth, doc: document.documentElement.scrollWidth, vw: document.documentElement.clientWidth };
  });
  assert.ok(w.scroll <= w.client, `table ${w.scroll} px in ${w.client} px`);
  assert.ok(w.doc <= w.vw, `no page scrolling sideways (${w.doc} > ${w.vw})`);
  for (const act of ["open", "delete"]) {
    const v = await visibility(page, `#runs-table tr[data-id="${ids.ls}"] [data-act="${act}"]`, 1);
    assert.ok(v.visible, `${act} visible: ${JSON.stringify(v)}`);
  }
  await browser.screenshot("runs-table.png");
});

test("opening a run plays it back: plots in view with series, slider moves cursors and pose, Play 10x", async () => {
  await page.locator(`#runs-table tr[data-id="${ids.ls}"] [data-act="open"]`).click();
  await until("the playback plots", () => page.evaluate(() => window.hydroarmRuns?.history?.playback?.set?.charts.length === 4));
  await page.waitForTimeout(300);
  for (let k = 1; k <= 4; k++) {
    const sel = `#run-playback .rp-plots .plot:nth-child(${k})`;
    const v = await visibility(page, sel, 0.95);
    assert.ok(v.visible, `plot ${k} inside the viewport: ${JSON.stringify(v)}`);
  }
  assert.ok((await visibility(page, "#run-playback .rp-pose canvas", 0.95)).visible, "the pose in view");
  assert.ok((await visibility(page, "#run-playback .rp-slider", 1)).visible, "the slider in view");
  // Series drawn: the joint colours of the tracking error, the estimate's purple.
  assert.ok(await canvasPixels(page, "#run-playback .rp-plots .plot:nth-child(1)", "#1f6feb") > 50, "joint 1 error drawn");
  assert.ok(await canvasPixels(page, "#run-playback .rp-plots .plot:nth-child(3)", "#6e40c9") > 50, "payload estimate drawn");
  await browser.screenshot("runs-playback.png");

  // Click on the slider at 30 % of its width: every plot's cursor and the pose follow.
  const pose0 = await pixelsHash("#run-playback .rp-pose canvas");
  const box = await page.locator("#run-playback .rp-slider").boundingBox();
  await page.mouse.click(box.x + 0.3 * box.width, box.y + box.height / 2);
  const t = await page.evaluate(() => window.hydroarmRuns.history.playback.shownT);
  assert.ok(t > 10 && t < 25, `slider at ~30 % of 61 s (${t})`);
  const cursors = await page.evaluate(() => {
    const pb = window.hydroarmRuns.history.playback;
    return [...pb.set.charts, ...pb.diffSet.charts].map((c) => {
      const line = c.lines.play, m = /translateX\((-?[\d.]+)px\)/.exec(line.style.transform);
      return { hidden: line.hidden || !line.checkVisibility(), t: m ? c.u.posToVal(Number(m[1]), "x") : null, dx: c.u.bbox.width / devicePixelRatio };
    });
  });
  const span = 61;
  for (const c of cursors) {
    assert.ok(!c.hidden, "the cursor line shows");
    assert.ok(Math.abs(c.t - t) <= 2 * span / c.dx, `cursor at ${c.t} s, slider at ${t} s`);
  }
  assert.notEqual(await pixelsHash("#run-playback .rp-pose canvas"), pose0, "the pose changed");
  assert.match(await page.textContent("#run-playback .rp-time"), new RegExp(`t = ${t.toFixed(3)} s`));

  // Play at 10x: the slider advances about ten sim seconds per wall second.
  const t0 = await page.evaluate(() => window.hydroarmRuns.history.playback.t);
  const w0 = Date.now();
  await page.click("#run-playback button[data-speed='10']");
  await page.waitForTimeout(1500);
  const [t1, w1] = [await page.evaluate(() => window.hydroarmRuns.history.playback.t), Date.now()];
  await page.click("#run-playback button[data-speed='0']");
  const rate = (t1 - t0) / ((w1 - w0) / 1000);
  assert.ok(rate > 4 && rate < 12, `10x plays at ${rate.toFixed(1)} sim s per wall s`);
  const sliderT = Number(await page.inputValue("#run-playback .rp-slider"));
  assert.ok(sliderT > t0 + 5, `the slider moved (${t0} → ${sliderT})`);
  await browser.screenshot("runs-playback-played.png");
});

test("the difference of a run with itself is zero", async () => {
  const r = await page.evaluate(() => {
    const pb = window.hydroarmRuns.history.playback;
    return { a: pb.diffA.value, b: pb.diffB.value, max: pb.diffMax, n: pb.diffRing.size };
  });
  assert.equal(r.a, r.b);
  assert.ok(r.n > 1000);
  assert.equal(r.max, 0);
});

test("compare three runs: each run's series drawn in its colour, legend names them, LS − gradient is not zero", async () => {
  for (const id of [ids.gradient, ids.ls2]) {
    await page.locator(`#runs-table tr[data-id="${id}"] [data-act="compare"]`).check();
    await until(`run ${id} in the comparison`, () => page.evaluate((n) => window.hydroarmRuns.history.playback.runs?.length === n,
      id === ids.gradient ? 2 : 3));
  }
  await page.waitForTimeout(400);
  const legend = await page.textContent("#run-playback .rp-legend");
  for (const id of [ids.ls, ids.gradient, ids.ls2]) assert.match(legend, new RegExp(`run ${id}`));
  assert.match(legend, /least squares/);
  assert.match(legend, /gradient/);
  assert.ok((await visibility(page, "#run-playback .rp-plots .plot:nth-child(1)", 0.95)).visible);
  // The tracking error of joint 1: one colour per run.
  for (let r = 0; r < 3; r++) {
    const n = await canvasPixels(page, "#run-playback .rp-plots .plot:nth-child(1)", RUN_COLORS[r], 30);
    assert.ok(n > 30, `run ${r + 1}'s series (${RUN_COLORS[r]}) drawn: ${n} px`);
  }
  await browser.screenshot("runs-compare.png");
  // A = LS, B = gradient: the payload estimates differ.
  await page.selectOption("#run-playback select[name=diff-signal]", "payload_hat_kg");
  await page.selectOption("#run-playback select[name=diff-a]", String(ids.ls));
  await page.selectOption("#run-playback select[name=diff-b]", String(ids.gradient));
  const max = await page.evaluate(() => window.hydroarmRuns.history.playback.diffMax);
  assert.ok(max > 0.1, `LS − gradient payload estimate: ${max} kg`);
  await page.locator("#run-playback .rp-diff").scrollIntoViewIfNeeded();
  assert.ok(await canvasPixels(page, "#run-playback .rp-diff-plots .plot", "#c2185b") > 50, "the difference drawn");
  await browser.screenshot("runs-difference.png");
});

for (const vp of [{ width: 1440, height: 900 }, { width: 1280, height: 720 }]) {
  test(`the Paper view at ${vp.width}x${vp.height}: bounds on the plots, the table from the summary, all on one screen`, async () => {
    await page.setViewportSize(vp);
    await page.goto(server.base + "/");
    await until("the page to start", () => page.evaluate(() => !!window.hydroarm));
    await openPaper();
    await until("the paper table", () => page.locator("#paper-table tbody tr").count());
    await page.waitForTimeout(400);
    const picked = Number(await page.inputValue("#paper-run"));
    assert.equal(picked, ids.ls2, "the newest completed swing run (LS) is shown");
    const options = await page.evaluate(() => [...document.querySelectorAll("#paper-run option")].map((o) => Number(o.value)));
    assert.deepEqual(options.sort(), [ids.ls, ids.ls2].sort(), "only the LS swing runs are offered");
    for (const sel of ['#paper-plots .plot[data-fig="2"]', '#paper-plots .plot[data-fig="4"]', "#paper-table"]) {
      const v = await visibility(page, sel, 0.99);
      assert.ok(v.visible, `${sel} on the screen: ${JSON.stringify(v)}`);
    }
    assert.ok(await canvasPixels(page, '#paper-plots .plot[data-fig="2"]', BAND, 30) > 50, "the ±0.8 mm band drawn");
    assert.ok(await canvasPixels(page, '#paper-plots .plot[data-fig="4"]', PAYLOAD, 30) > 50, "the 22.5 kg line drawn");
    // The table's run figures are the run's summary.
    const run = (await server.call("GET", `/api/runs/${picked}`)).body;
    const paper = JSON.parse(await page.evaluate(() => fetch("/data/paper_swing.json").then((r) => r.text())));
    const cells = await page.evaluate(() => Object.fromEntries([...document.querySelectorAll("#paper-table tbody tr")]
      .map((tr) => [tr.dataset.key, { v: tr.querySelector("td.num").dataset.value, text: tr.querySelector("td.num").textContent,
        verdict: tr.querySelector("td.verdict").textContent }])));
    for (const row of paper.rows) {
      const want = Array.isArray(run.summary[row.key]) ? run.summary[row.key][row.joint ?? 0] : run.summary[row.key];
      assert.equal(Number(cells[row.key].v), want, row.key);
      assert.equal(cells[row.key].text, want.toFixed(row.digits), `${row.key} shown`);
      assert.match(cells[row.key].verdict, row.check.op === "reference" ? /for reference/ : /reproduce/);
    }
    assert.match(cells.max_abs_error_mm.verdict, run.summary.max_abs_error_mm[0] <= 0.8 ? /✓ reproduces/ : /does not/);
    await browser.screenshot(`paper-${vp.width}x${vp.height}.png`);
  });
}

test("no console errors", () => {
  assert.deepEqual(browser.errors, []);
});
