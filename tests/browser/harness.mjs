// Shared by the browser tests: a hydroarm-server on a loopback port with a fresh store, Debian's
// Chromium through playwright-core, bounded waits, and checks of what is *visible* (computed
// style, bounding boxes inside the viewport, canvas pixels), not only of the DOM.
//
// env: HYDROARM_BUILD (build dir), HYDROARM_SOURCE (source dir), HYDROARM_TEST_OUTPUT (screenshots)

import { spawn } from "node:child_process";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import { chromium } from "playwright-core";

export const BUILD = process.env.HYDROARM_BUILD || "build";
export const SOURCE = process.env.HYDROARM_SOURCE || ".";
export const OUT = process.env.HYDROARM_TEST_OUTPUT || path.join(BUILD, "test-output");
const CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
  "--disable-component-update", "--disable-sync", "--no-first-run",
  // e.g. --disable-dev-shm-usage in a container whose /dev/shm is 64 MB (docker/Dockerfile sets it)
  ...(process.env.HYDROARM_CHROMIUM_EXTRA_ARGS || "").split(" ").filter(Boolean)];

export async function until(what, pred, timeoutMs = 20000, everyMs = 100) {
  const t0 = Date.now();
  for (;;) {
    const v = await pred();
    if (v) return v;
    if (Date.now() - t0 > timeoutMs) throw new Error(`timed out after ${timeoutMs} ms waiting for ${what}`);
    await new Promise((r) => setTimeout(r, everyMs));
  }
}

export function readExperiment(name) {
  return JSON.parse(fs.readFileSync(path.join(SOURCE, "experiments", `${name}.json`), "utf8"));
}

// A server process with its own store in a temp dir; `start()` resolves its base URL. `restart()`
// stops it and starts it again on the same port with the same store.
export class Server {
  constructor({ experiment = readExperiment("swing_diarc_ls"), realtimeFactor = 2 } = {}) {
    this.tmp = fs.mkdtempSync(path.join(os.tmpdir(), "hydroarm-browser-"));
    fs.writeFileSync(path.join(this.tmp, "exp.json"), JSON.stringify(experiment));
    this.realtimeFactor = realtimeFactor;
    this.base = null;
  }

  start(extra = [], port = this.base ? new URL(this.base).port : "0") {
    const args = ["--port", port, "--db", path.join(this.tmp, "hydroarm.db"), "--web-root", path.join(SOURCE, "web"),
      "--experiment", path.join(this.tmp, "exp.json"), "--realtime-factor", String(this.realtimeFactor), ...extra];
    const p = spawn(path.join(BUILD, "server", "hydroarm-server"), args, { stdio: ["ignore", "pipe", "pipe"] });
    this.proc = p;
    const log = fs.createWriteStream(path.join(this.tmp, "server.log"), { flags: "a" });
    p.stderr.pipe(log);
    return new Promise((resolve, reject) => {
      let seen = "";
      const timer = setTimeout(() => reject(new Error(`server did not start: ${seen}`)), 20000);
      p.stdout.on("data", (d) => {
        seen += d;
        log.write(d);
        const m = seen.match(/http:\/\/127\.0\.0\.1:(\d+)/);
        if (m && !this.startedOnce?.has(p)) {
          (this.startedOnce ??= new Set()).add(p);
          clearTimeout(timer);
          this.base = `http://127.0.0.1:${m[1]}`;
          resolve(this.base);
        }
      });
      p.once("exit", (code) => { clearTimeout(timer); if (!this.startedOnce?.has(p)) reject(new Error(`server exited ${code}: ${seen}`)); });
    });
  }

  async stop() {
    const p = this.proc;
    if (!p || p.exitCode !== null) return;
    p.kill("SIGTERM");
    await new Promise((r) => p.once("exit", r));
  }

  async restart(extra = []) {
    await this.stop();
    return this.start(extra);
  }

  async call(method, p, body) {
    const res = await fetch(this.base + p, { method, headers: body ? { "Content-Type": "application/json" } : {},
      body: body ? JSON.stringify(body) : undefined });
    const type = res.headers.get("Content-Type") || "";
    return { status: res.status, body: type.includes("json") ? await res.json() : await res.text() };
  }

  async cleanup() {
    await this.stop();
    fs.rmSync(this.tmp, { recursive: true, force: true });
  }
}

// Chromium with a fresh profile. Console errors and uncaught exceptions are collected in
// `errors`, except responses the test announced with `expect(status, n)` (Chromium logs every
// non-2xx response as a console error).
export class Browser {
  static async launch(tmp, viewport = { width: 1440, height: 900 }) {
    const b = new Browser();
    b.ctx = await chromium.launchPersistentContext(path.join(tmp, `chromium-profile-${Date.now()}`), {
      executablePath: "/usr/bin/chromium", headless: true, args: CHROMIUM_ARGS, viewport, acceptDownloads: true,
    });
    b.page = b.ctx.pages()[0] || (await b.ctx.newPage());
    b.errors = [];
    b.allowed = new Map();
    b.page.on("console", (m) => {
      if (m.type() !== "error") return;
      for (const [status, n] of b.allowed) {
        if (n > 0 && new RegExp(`status of ${status}`).test(m.text())) { b.allowed.set(status, n - 1); return; }
      }
      if (b.offline && /ERR_CONNECTION_REFUSED|WebSocket connection .* failed/.test(m.text())) return;
      b.errors.push(m.text());
    });
    b.page.on("pageerror", (e) => b.errors.push(`uncaught: ${e.message}`));
    return b;
  }

  expect(status, n = 1) { this.allowed.set(status, (this.allowed.get(status) || 0) + n); }

  async screenshot(name) {
    fs.mkdirSync(OUT, { recursive: true });
    await this.page.screenshot({ path: path.join(OUT, name) });
  }

  close() { return this.ctx?.close(); }
}

// In the page: is the element displayed (every ancestor too) and is at least `minFraction` of
// its box inside the viewport, and is its centre not covered by another element?
export function visibility(page, selector, minFraction = 0.5) {
  return page.evaluate(([sel, frac]) => {
    const el = document.querySelector(sel);
    if (!el) return { exists: false, visible: false };
    const shown = el.checkVisibility({ checkOpacity: true, checkVisibilityCSS: true });
    const r = el.getBoundingClientRect();
    const vw = document.documentElement.clientWidth, vh = document.documentElement.clientHeight;
    const ix = Math.max(0, Math.min(r.right, vw) - Math.max(r.left, 0));
    const iy = Math.max(0, Math.min(r.bottom, vh) - Math.max(r.top, 0));
    const inside = r.width * r.height > 0 ? (ix * iy) / (r.width * r.height) : 0;
    const cx = Math.min(vw - 1, Math.max(0, (Math.max(r.left, 0) + Math.min(r.right, vw)) / 2));
    const cy = Math.min(vh - 1, Math.max(0, (Math.max(r.top, 0) + Math.min(r.bottom, vh)) / 2));
    const hit = document.elementFromPoint(cx, cy);
    const onTop = !!hit && (el === hit || el.contains(hit) || hit.contains(el));
    return { exists: true, shown, inside, onTop, rect: { x: r.x, y: r.y, w: r.width, h: r.height },
      visible: shown && inside >= frac && onTop };
  }, [selector, minFraction]);
}

// In the page: how many pixels of the canvas under `selector` (inside its plotting area when it
// is a uPlot chart) have the colour `hex` (within `tol` per channel): a drawn series.
export function canvasPixels(page, selector, hex, tol = 40) {
  return page.evaluate(([sel, color, t]) => {
    const canvas = document.querySelector(sel)?.querySelector("canvas") || document.querySelector(sel);
    if (!canvas || !canvas.getContext) return -1;
    const ctx = canvas.getContext("2d");
    const { data } = ctx.getImageData(0, 0, canvas.width, canvas.height);
    const want = [1, 3, 5].map((k) => parseInt(color.slice(k, k + 2), 16));
    let n = 0;
    for (let i = 0; i < data.length; i += 4) {
      if (data[i + 3] < 128) continue;
      if (Math.abs(data[i] - want[0]) <= t && Math.abs(data[i + 1] - want[1]) <= t && Math.abs(data[i + 2] - want[2]) <= t) n++;
    }
    return n;
  }, [selector, hex, tol]);
}

// Inputs (text, number, select) under `root` whose value does not fit: [{name, value}].
export function cutOffInputs(page, root = "body") {
  return page.evaluate((r) => [...document.querySelector(r).querySelectorAll("input:not([type=checkbox]), select")]
    .filter((i) => i.checkVisibility() && i.scrollWidth > i.clientWidth + 1)
    .map((i) => ({ name: i.name || i.id, value: i.value, scroll: i.scrollWidth, client: i.clientWidth })), root);
}
