// Column ring buffer for the live stream, and min/max decimation of a time window to the pixel
// width of a plot. Holds `capacity` samples (10 min at 1 kHz by default) of the columns it is
// given; values are Float32 (enough for mm, rad and Pa at plot resolution), time Float64.
//
// Decimation: a window of n samples drawn w pixels wide gets 2 points per pixel bucket (the
// bucket's min and max at its first and last time), so peaks are never lost. Buckets of many
// samples read precomputed block min/max (kBlock samples per block) instead of the raw data, so
// a 10 min window costs the same as a 10 s one. Blocks also hold the sum, the sum of squares and
// the count of finite samples, so the statistics of a window (min/max/mean/RMS of the raw
// samples) cost O(blocks) too.
//
// Whole run: a ring of capacity >= 100 000 keeps a coarse companion (`coarse`, itself a
// ColumnRing): every kGroup raw samples become two coarse rows, the group's per-column min (at
// its first time) and max (at its last time), so peaks survive. Its capacity is 0.6 x capacity
// rows: with the default 600 000 that is 360 000 rows = 7.2 M samples = 2 h at 1 kHz (the fine
// ring holds the last 10 min). `window()` and `stats()` read the coarse ring when the window
// starts before the fine ring's oldest sample (statistics there are over the coarse min/max rows:
// approximate).

const kBlock = 64;
export const kGroup = 40;

// Widens m = [min, max] by the entries g in [s, e) of the circular array a (a[g % n]).
function scan(a, n, s, e, m) {
  if (e <= s) return;
  let i = s % n, j = i + (e - s), lo = m[0], hi = m[1];
  if (j > n) {  // wraps: [i, n) then [0, j - n)
    for (let k = i; k < n; k++) { const y = a[k]; if (y < lo) lo = y; if (y > hi) hi = y; }
    i = 0;
    j -= n;
  }
  for (let k = i; k < j; k++) { const y = a[k]; if (y < lo) lo = y; if (y > hi) hi = y; }
  m[0] = lo;
  m[1] = hi;
}

// uPlot data arrays: Float64Array (no boxing, no garbage per value) unless a value is missing,
// then an Array with null (uPlot's gap).
function finishColumn(y) {
  for (let k = 0; k < y.length; k++) {
    if (!Number.isFinite(y[k])) return Array.from(y, (v) => (Number.isFinite(v) ? v : null));
  }
  return y;
}

// Adds the finite entries g in [s, e) of a (circular, length n) to acc = [sum, sumsq, count].
function accum(a, n, s, e, acc) {
  for (let g = s; g < e; g++) {
    const y = a[g % n];
    if (y === y && y !== Infinity && y !== -Infinity) { acc[0] += y; acc[1] += y * y; acc[2]++; }
  }
}

export class ColumnRing {
  constructor(columns, capacity, { coarse = capacity >= 100000 } = {}) {
    this.columns = columns;                 // names, in the order rows are pushed
    this.capacity = capacity;
    this.t = new Float64Array(capacity);
    this.v = columns.map(() => new Float32Array(capacity));
    const blocks = Math.ceil(capacity / kBlock) + 1;
    this.bmin = columns.map(() => new Float32Array(blocks));
    this.bmax = columns.map(() => new Float32Array(blocks));
    this.bsum = columns.map(() => new Float64Array(blocks));
    this.bsq = columns.map(() => new Float64Array(blocks));
    this.bn = columns.map(() => new Uint8Array(blocks));
    this.blocks = blocks;
    this.extent = new Float64Array(2);  // scratch [min, max] of the decimation
    this.coarse = coarse ? new ColumnRing(columns, Math.round(0.6 * capacity), { coarse: false }) : null;
    if (this.coarse) {
      this.gmin = new Float32Array(columns.length);
      this.gmax = new Float32Array(columns.length);
    }
    this.clear();
  }

  clear() {
    this.total = 0;  // samples ever pushed; sample g lives at g % capacity while g >= total - size
    this.size = 0;
    this.coarse?.clear();
  }

  // `row` values in this.columns order; `t` the sample time [s].
  push(t, row) {
    const g = this.total, i = g % this.capacity, b = Math.floor(g / kBlock) % this.blocks;
    const first = g % kBlock === 0;
    this.t[i] = t;
    for (let c = 0; c < row.length; c++) {
      const x = row[c];
      this.v[c][i] = x;
      if (first) {
        this.bmin[c][b] = Infinity; this.bmax[c][b] = -Infinity;
        this.bsum[c][b] = 0; this.bsq[c][b] = 0; this.bn[c][b] = 0;
      }
      if (x < this.bmin[c][b]) this.bmin[c][b] = x;
      if (x > this.bmax[c][b]) this.bmax[c][b] = x;
      if (x === x && x !== Infinity && x !== -Infinity) { this.bsum[c][b] += x; this.bsq[c][b] += x * x; this.bn[c][b]++; }
    }
    this.total++;
    if (this.size < this.capacity) this.size++;
    if (this.coarse) {
      const k = g % kGroup, mn = this.gmin, mx = this.gmax;
      if (k === 0) { this.gt0 = t; mn.fill(NaN); mx.fill(NaN); }
      for (let c = 0; c < row.length; c++) {
        const x = row[c];
        if (x === x) {
          if (!(mn[c] <= x)) mn[c] = x;
          if (!(mx[c] >= x)) mx[c] = x;
        }
      }
      if (k === kGroup - 1) { this.coarse.push(this.gt0, mn); this.coarse.push(t, mx); }
    }
  }

  get oldest() { return this.total - this.size; }
  timeAt(g) { return this.t[g % this.capacity]; }
  latest(c) { return this.size ? this.v[c][(this.total - 1) % this.capacity] : NaN; }
  get tFirst() { return this.size ? this.timeAt(this.oldest) : NaN; }
  get tLast() { return this.size ? this.timeAt(this.total - 1) : NaN; }
  // The earliest time held (the coarse ring reaches further back than the fine one).
  get tStart() {
    const c = this.coarse;
    return c && c.size && c.tFirst < this.tFirst ? c.tFirst : this.tFirst;
  }

  // The ring that covers [t0, ...]: this one, or the coarse companion when t0 is older.
  source(t0) {
    const c = this.coarse;
    return c && c.size && t0 < this.tFirst && c.tFirst < this.tFirst ? c : this;
  }

  // First global index with time >= t (binary search; time increases within a run).
  lowerBound(t) {
    let lo = this.oldest, hi = this.total;
    while (lo < hi) {
      const mid = (lo + hi) >>> 1;
      if (this.timeAt(mid) < t) lo = mid + 1; else hi = mid;
    }
    return lo;
  }

  // The raw value of column c at the sample nearest to time t (NaN when empty).
  valueAt(c, t) {
    const r = this.source(t);
    if (!r.size) return NaN;
    let g = r.lowerBound(t);
    if (g >= r.total) g = r.total - 1;
    else if (g > r.oldest && t - r.timeAt(g - 1) < r.timeAt(g) - t) g--;
    return r.v[c][g % r.capacity];
  }

  // Raw samples over [t0, t1]: { t: Float64Array, ys: [Float32Array per column] } (from the
  // coarse ring when the window starts before the fine one).
  slice(cols, t0, t1) {
    const r = this.source(t0);
    const g0 = r.lowerBound(t0), g1 = r.lowerBound(t1 + 1e-12), n = Math.max(0, g1 - g0);
    const t = new Float64Array(n), ys = cols.map(() => new Float32Array(n));
    for (let k = 0; k < n; k++) {
      const i = (g0 + k) % r.capacity;
      t[k] = r.t[i];
      for (let c = 0; c < cols.length; c++) ys[c][k] = r.v[cols[c]][i];
    }
    return { t, ys, coarse: r !== this };
  }

  // Statistics of column c's finite raw samples over [t0, t1]: {min, max, mean, rms, n}.
  stats(c, t0, t1) {
    const r = this.source(t0);
    const g0 = r.lowerBound(t0), g1 = r.lowerBound(t1 + 1e-12);
    const m = [Infinity, -Infinity], acc = [0, 0, 0];
    const col = r.v[c], cap = r.capacity;
    const ba = Math.ceil(g0 / kBlock), bb = Math.floor(g1 / kBlock);
    if (bb <= ba) { scan(col, cap, g0, g1, m); accum(col, cap, g0, g1, acc); } else {
      scan(col, cap, g0, ba * kBlock, m); accum(col, cap, g0, ba * kBlock, acc);
      scan(col, cap, bb * kBlock, g1, m); accum(col, cap, bb * kBlock, g1, acc);
      const bmin = r.bmin[c], bmax = r.bmax[c], bs = r.bsum[c], bq = r.bsq[c], bn = r.bn[c], nb = r.blocks;
      for (let b = ba; b < bb; b++) {
        const j = b % nb;
        if (bmin[j] < m[0]) m[0] = bmin[j];
        if (bmax[j] > m[1]) m[1] = bmax[j];
        acc[0] += bs[j]; acc[1] += bq[j]; acc[2] += bn[j];
      }
    }
    const n = acc[2];
    return n ? { min: m[0], max: m[1], mean: acc[0] / n, rms: Math.sqrt(acc[1] / n), n, coarse: r !== this }
      : { min: NaN, max: NaN, mean: NaN, rms: NaN, n: 0, coarse: r !== this };
  }

  // uPlot data [x, ...ys] of columns `cols` over [t0, t1] for a plot `width` pixels wide.
  window(cols, t0, t1, width) {
    const r = this.source(t0);
    if (r !== this) return r.window(cols, t0, t1, width);
    const g0 = this.lowerBound(t0), g1 = this.lowerBound(t1 + 1e-12);
    const n = g1 - g0;
    const w = Math.max(16, Math.floor(width));
    if (n <= 2 * w) {  // raw
      const x = new Float64Array(n), ys = cols.map(() => new Float64Array(n));
      for (let k = 0; k < n; k++) {
        const i = (g0 + k) % this.capacity;
        x[k] = this.t[i];
        for (let c = 0; c < cols.length; c++) ys[c][k] = this.v[cols[c]][i];
      }
      return [x, ...ys.map(finishColumn)];  // uPlot: null is a gap
    }
    const per = n / w;  // samples per pixel bucket
    const useBlocks = per >= 4 * kBlock;
    const x = new Float64Array(2 * w), ys = cols.map(() => new Float64Array(2 * w));
    // Long windows: inner bucket edges snap to block edges (a shift of under 1/4 bucket), so only
    // the window's two ends read raw samples.
    const snap = (g) => (useBlocks ? Math.min(g1, Math.max(g0, Math.round(g / kBlock) * kBlock)) : g);
    const m = this.extent;
    for (let k = 0; k < w; k++) {
      const a = k === 0 ? g0 : snap(g0 + Math.floor(k * per));
      const b = k === w - 1 ? g1 : snap(Math.min(g1, g0 + Math.floor((k + 1) * per)));  // [a, b)
      x[2 * k] = this.timeAt(a);
      x[2 * k + 1] = this.timeAt(Math.max(a, b - 1));
      for (let c = 0; c < cols.length; c++) {
        const col = this.v[cols[c]];
        m[0] = Infinity;
        m[1] = -Infinity;
        if (useBlocks) {  // whole blocks inside [a, b); raw samples only at ragged ends
          const ba = Math.ceil(a / kBlock), bb = Math.floor(b / kBlock);
          if (bb <= ba) scan(col, this.capacity, a, b, m);
          else {
            scan(col, this.capacity, a, ba * kBlock, m);
            scan(this.bmin[cols[c]], this.blocks, ba, bb, m);
            scan(this.bmax[cols[c]], this.blocks, ba, bb, m);
            scan(col, this.capacity, bb * kBlock, b, m);
          }
        } else {
          scan(col, this.capacity, a, b, m);
        }
        const lo = m[0], hi = m[1];
        ys[c][2 * k] = lo === Infinity ? NaN : lo;  // no finite sample in the bucket: a gap
        ys[c][2 * k + 1] = hi === -Infinity ? NaN : hi;
      }
    }
    return [x, ...ys.map(finishColumn)];
  }
}
