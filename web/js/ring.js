// Column ring buffer for the live stream, and min/max decimation of a time window to the pixel
// width of a plot. Holds `capacity` samples (10 min at 1 kHz by default) of the columns it is
// given; values are Float32 (enough for mm, rad and Pa at plot resolution), time Float64.
//
// Decimation: a window of n samples drawn w pixels wide gets 2 points per pixel bucket (the
// bucket's min and max at its first and last time), so peaks are never lost. Buckets of many
// samples read precomputed block min/max (kBlock samples per block) instead of the raw data, so
// a 10 min window costs the same as a 10 s one.

const kBlock = 64;

// Widens m = [min, max] by the entries g in [s, e) of the circular array a (a[g % n]).
function scan(a, n, s, e, m) {
  for (let g = s; g < e; g++) {
    const y = a[g % n];
    if (y < m[0]) m[0] = y;
    if (y > m[1]) m[1] = y;
  }
}

export class ColumnRing {
  constructor(columns, capacity) {
    this.columns = columns;                 // names, in the order rows are pushed
    this.capacity = capacity;
    this.t = new Float64Array(capacity);
    this.v = columns.map(() => new Float32Array(capacity));
    const blocks = Math.ceil(capacity / kBlock) + 1;
    this.bmin = columns.map(() => new Float32Array(blocks));
    this.bmax = columns.map(() => new Float32Array(blocks));
    this.blocks = blocks;
    this.extent = new Float64Array(2);  // scratch [min, max] of the decimation
    this.clear();
  }

  clear() {
    this.total = 0;  // samples ever pushed; sample g lives at g % capacity while g >= total - size
    this.size = 0;
  }

  // `row` values in this.columns order; `t` the sample time [s].
  push(t, row) {
    const g = this.total, i = g % this.capacity, b = Math.floor(g / kBlock) % this.blocks;
    const first = g % kBlock === 0;
    this.t[i] = t;
    for (let c = 0; c < row.length; c++) {
      const x = row[c];
      this.v[c][i] = x;
      if (first || x < this.bmin[c][b]) this.bmin[c][b] = x;
      if (first || x > this.bmax[c][b]) this.bmax[c][b] = x;
    }
    this.total++;
    if (this.size < this.capacity) this.size++;
  }

  get oldest() { return this.total - this.size; }
  timeAt(g) { return this.t[g % this.capacity]; }
  latest(c) { return this.size ? this.v[c][(this.total - 1) % this.capacity] : NaN; }
  get tFirst() { return this.size ? this.timeAt(this.oldest) : NaN; }
  get tLast() { return this.size ? this.timeAt(this.total - 1) : NaN; }

  // First global index with time >= t (binary search; time increases within a run).
  lowerBound(t) {
    let lo = this.oldest, hi = this.total;
    while (lo < hi) {
      const mid = (lo + hi) >>> 1;
      if (this.timeAt(mid) < t) lo = mid + 1; else hi = mid;
    }
    return lo;
  }

  // uPlot data [x, ...ys] of columns `cols` over [t0, t1] for a plot `width` pixels wide.
  window(cols, t0, t1, width) {
    const g0 = this.lowerBound(t0), g1 = this.lowerBound(t1 + 1e-12);
    const n = g1 - g0;
    const w = Math.max(16, Math.floor(width));
    if (n <= 2 * w) {  // raw
      const x = new Float64Array(n), ys = cols.map(() => new Array(n));
      for (let k = 0; k < n; k++) {
        const i = (g0 + k) % this.capacity;
        x[k] = this.t[i];
        for (let c = 0; c < cols.length; c++) {
          const y = this.v[cols[c]][i];
          ys[c][k] = Number.isFinite(y) ? y : null;  // uPlot: null is a gap
        }
      }
      return [x, ...ys];
    }
    const per = n / w;  // samples per pixel bucket
    const useBlocks = per >= 4 * kBlock;
    const x = new Float64Array(2 * w), ys = cols.map(() => new Array(2 * w));
    // Long windows: inner bucket edges snap to block edges (a shift of under 1/4 bucket), so only
    // the window's two ends read raw samples.
    const snap = (g) => (useBlocks ? Math.min(g1, Math.max(g0, Math.round(g / kBlock) * kBlock)) : g);
    for (let k = 0; k < w; k++) {
      const a = k === 0 ? g0 : snap(g0 + Math.floor(k * per));
      const b = k === w - 1 ? g1 : snap(Math.min(g1, g0 + Math.floor((k + 1) * per)));  // [a, b)
      x[2 * k] = this.timeAt(a);
      x[2 * k + 1] = this.timeAt(Math.max(a, b - 1));
      for (let c = 0; c < cols.length; c++) {
        const col = this.v[cols[c]], m = this.extent;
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
        ys[c][2 * k] = lo === Infinity ? null : lo;  // no finite sample in the bucket: a gap
        ys[c][2 * k + 1] = hi === -Infinity ? null : hi;
      }
    }
    return [x, ...ys];
  }
}
