// uPlot wrappers: stacked plots with one cursor and one zoom and event markers; live plots drawn at
// display rate from bounded buffers; x-y plots (frequency responses, compliance) with marker crosses.
import uPlot from "/vendor/uplot/uPlot.esm.js";

// ISA-101: dark ink on gray for normal values; the reference dashed, predictions muted. Red only for alarms.
export const STYLE = {
  r: { label: "r desired (N)", stroke: "#5c5c5c", dash: [7, 4], width: 1.5 },
  r_cmd: { label: "r commanded, prefiltered (N)", stroke: "#35689e", dash: [3, 2], width: 1.2 },
  y: { label: "y measured (N)", stroke: "#111111", width: 1.6 },
  psi: { label: "ψ predicted (N)", stroke: "#4a6a8f", dash: [2, 3], width: 1.3 },
  e: { label: "e = y − r (N)", stroke: "#111111", width: 1.3 },
  u: { label: "u correction (mm)", stroke: "#111111", width: 1.4 },
  d: { label: "d disturbance (mm)", stroke: "#7a7a7a", dash: [5, 3], width: 1.2 },
  force: { label: "true force (N)", stroke: "#7a7a7a", width: 1 },
  position: { label: "position (mm)", stroke: "#7a7a7a", width: 1 },
};
// Several runs overlaid need telling apart: muted hues, each with its own dash.
export const PALETTE = ["#111111", "#35689e", "#9a5b13", "#2e7a6a", "#6b4c9a", "#7a7a7a", "#8c3b55", "#55702c"];
const DASHES = [[], [8, 3], [3, 3], [10, 3, 2, 3], [1, 3], [14, 4], [6, 2, 2, 2], [4, 6]];
const ALARM = "#c0141c";
const AXIS = { stroke: "#333", grid: { stroke: "#c9c9c9", width: 1 }, ticks: { stroke: "#b5b5b5", width: 1 } };

export function runStyle(i) { return { stroke: PALETTE[i % PALETTE.length], dash: DASHES[i % DASHES.length], width: 1.5 }; }

const num = (v, d = 4) => (v == null || Number.isNaN(v) ? "—" : Number(v.toPrecision(d)).toString());

// Vertical markers over the plot: [{x, label, alarm}] (state changes dashed gray, trips solid red).
function markersPlugin(getMarkers, labels) {
  return {
    hooks: {
      draw: (u) => {
        const marks = getMarkers() || [];
        if (!marks.length) return;
        const { ctx } = u;
        const { left, top, width, height } = u.bbox;
        ctx.save();
        ctx.font = `${11 * devicePixelRatio}px "DejaVu Sans", sans-serif`;
        ctx.textAlign = "left";
        ctx.textBaseline = "top";
        let lastEnd = -Infinity, line = 0;
        for (const m of marks) {
          const x = Math.round(u.valToPos(m.x, "x", true));
          if (x < left || x > left + width) continue;
          // labels that would overlap the previous one go a line lower; near the right edge, to the left
          const w = ctx.measureText(m.label.replace("_", " ")).width;
          line = x < lastEnd ? line + 1 : 0;
          const right = x + 3 * devicePixelRatio + w > left + width;
          const tx = right ? x - 3 * devicePixelRatio - w : x + 3 * devicePixelRatio;
          lastEnd = right ? x : tx + w + 4 * devicePixelRatio;
          ctx.strokeStyle = m.alarm ? ALARM : "#6d6d6d";
          ctx.lineWidth = (m.alarm ? 2 : 1) * devicePixelRatio;
          ctx.setLineDash(m.alarm ? [] : [4 * devicePixelRatio, 3 * devicePixelRatio]);
          ctx.beginPath(); ctx.moveTo(x, top); ctx.lineTo(x, top + height); ctx.stroke();
          if (labels) {
            ctx.fillStyle = m.alarm ? ALARM : "#4a4a4a";
            ctx.fillText(m.label.replace("_", " "), tx, top + (2 + 13 * line) * devicePixelRatio);
          }
        }
        ctx.restore();
      },
    },
  };
}

export function plotWidth(el) { return Math.max(300, Math.floor((el.clientWidth || el.parentElement?.clientWidth || 800) - 2)); }

function seriesOf(spec) {
  const s = typeof spec === "string" ? { key: spec } : spec;
  const base = STYLE[s.key] || {};
  return { label: s.label || base.label || s.key, stroke: s.stroke || base.stroke || "#111", dash: s.dash || base.dash,
    width: s.width || base.width || 1.4, key: s.key, value: (u, v) => num(v), spanGaps: false, points: { show: false } };
}

// A stack of plots sharing their x axis: one cursor and one zoom for all. panels: [{title, unit, series}]
// where series are keys of STYLE or {key, label, stroke, dash}.
export class StackedPlots {
  constructor(container, panels, { height = 170, onCursor = null, xRange = null, drag = true, xlabel = "time (s)", labels = true } = {}) {
    this.container = container;
    this.panels = panels.map((p) => ({ ...p, series: p.series.map(seriesOf) }));
    this.markers = [];
    this.plots = [];
    this.onCursor = onCursor;
    const key = "gf-" + Math.random().toString(36).slice(2);
    this.panels.forEach((p, i) => {
      const div = document.createElement("div");
      div.className = "plot";
      container.append(div);
      const last = i === this.panels.length - 1;
      const opts = {
        title: p.title, width: plotWidth(container), height: p.height || height,
        cursor: { sync: { key, setSeries: false }, drag: { x: drag, y: false, setScale: drag }, points: { size: 6 }, y: false },
        legend: { live: true },
        scales: { x: { time: false, ...(xRange ? { range: xRange } : {}) }, y: p.yRange ? { range: p.yRange } : {} },
        axes: [
          { ...AXIS, label: last ? xlabel : "", size: last ? 44 : 30, labelSize: last ? 18 : 0 },
          { ...AXIS, label: p.unit, size: 58, labelSize: 18 },
        ],
        series: [{ label: "t (s)", value: (u, v) => (v == null ? "—" : v.toFixed(3)) }, ...p.series],
        plugins: [markersPlugin(() => this.markers, labels && i === 0)],
        hooks: {
          setScale: [(u, k) => { if (k === "x") this._syncScale(u); }],
          setCursor: [(u) => { if (this.onCursor && u.cursor.idx != null && u === this._cursorSource(u)) this.onCursor(u.cursor.idx, u.data[0][u.cursor.idx]); }],
        },
      };
      this.plots.push(new uPlot(opts, [[], ...p.series.map(() => [])], div));
    });
    this._ro = new ResizeObserver(() => this.resize());
    this._ro.observe(container);
  }
  _cursorSource(u) { return u; }
  _syncScale(src) {
    if (this._syncing) return;
    this._syncing = true;
    const { min, max } = src.scales.x;
    for (const p of this.plots) if (p !== src && (p.scales.x.min !== min || p.scales.x.max !== max)) p.setScale("x", { min, max });
    this._syncing = false;
  }
  // data: {t: [...], <key>: [...]}; a missing key is drawn as a gap.
  setData(data, resetScales = true) {
    this.data = data;
    this.plots.forEach((plot, i) => {
      const cols = [data.t, ...this.panels[i].series.map((s) => data[s.key] || new Array(data.t.length).fill(null))];
      plot.setData(cols, resetScales);
    });
  }
  setMarkers(m) { this.markers = m; this.plots.forEach((p) => p.redraw(false, false)); }
  zoom(min, max) { this.plots[0].setScale("x", { min, max }); }
  xRange() { const s = this.plots[0].scales.x; return [s.min, s.max]; }
  resetZoom() {
    const xs = this.plots[0].data[0];
    if (xs && xs.length) this.zoom(xs[0], xs[xs.length - 1]);
  }
  // Put the shared cursor at time t (the nearest sample); the other plots follow through the sync.
  setCursorTime(t) {
    const p = this.plots[0];
    const xs = p.data[0];
    if (!xs || !xs.length) return;
    let lo = 0, hi = xs.length - 1;
    while (lo < hi) { const mid = (lo + hi) >> 1; if (xs[mid] < t) lo = mid + 1; else hi = mid; }
    const { min, max } = p.scales.x;
    if (xs[lo] < min || xs[lo] > max) {  // keep the cursor on screen when zoomed
      const w = max - min;
      this.zoom(Math.max(xs[0], xs[lo] - w / 2), Math.max(xs[0], xs[lo] - w / 2) + w);
    }
    this._quiet = true;
    p.setCursor({ left: p.valToPos(xs[lo], "x"), top: Math.max(1, p.bbox.height / devicePixelRatio / 2) }, true, true); // fire hooks, publish to the sync
    this._quiet = false;
  }
  resize() {
    const w = plotWidth(this.container);
    for (const p of this.plots) if (Math.abs(p.width - w) > 1) p.setSize({ width: w, height: p.height });
  }
  redraw() { for (const p of this.plots) p.redraw(false, true); }
  destroy() { this._ro.disconnect(); for (const p of this.plots) p.destroy(); this.plots = []; }
}

// Bounded per-channel buffers: plain arrays (what uPlot draws without a copy), trimmed to `capacity`
// samples in chunks so that appending stays O(1) amortised. NaN is stored as null (a gap).
export class LiveBuffers {
  constructor(channels, capacity = 32768) {
    this.channels = channels;
    this.capacity = capacity;
    this.clear();
  }
  clear() { this.data = Object.fromEntries(this.channels.map((c) => [c, []])); this.dropped = 0; }
  get length() { return this.data[this.channels[0]].length; }
  push(row) {
    for (const c of this.channels) { const v = row[c]; this.data[c].push(v === undefined || v === null || Number.isNaN(v) ? null : v); }
    const excess = this.length - this.capacity;
    if (excess > this.capacity / 8) {
      for (const c of this.channels) this.data[c].splice(0, excess);
      this.dropped += excess;
    }
  }
  last(c) { const a = this.data[c]; return a.length ? a[a.length - 1] : null; }
}

// The whole pass at a bounded size, for a plot that shows more samples than it can draw at display rate
// (10 minutes at 4 ms is 150,000): per bucket of `size` consecutive samples, each channel's minimum and
// maximum in the order they happened, drawn at the bucket's first and last time (a bucket is narrower than a
// pixel once the buckets fill the plot, so the drawing is the samples'). When there are more than
// `maxBuckets`, neighbours merge and `size` doubles: O(1) a sample, amortised. Every extreme is kept: a spike,
// a trip or a gap of one sample still shows. `t` is the x channel; a null value is a gap (a bucket of gaps
// only is null).
export class Envelope {
  constructor(channels, maxBuckets = 4096) {
    this.channels = channels.filter((c) => c !== "t");
    this.maxBuckets = maxBuckets;
    this.clear();
  }
  clear() {
    this.size = 1; this.count = 0; this.done = []; this.cur = null;
    // the drawable columns, two points a bucket (the partial last one too), updated in place as samples come
    // (the same arrays every redraw, as the full-rate buffers are)
    this.cols = { t: [] };
    for (const c of this.channels) this.cols[c] = [];
  }
  // one channel's extremes of a bucket: [vA, tA, vB, tB] with tA <= tB and {vA, vB} = {min, max}, or null
  static add(e, v, t) {
    if (v === null || v === undefined || Number.isNaN(v)) return e;
    if (e === null) return [v, t, v, t];
    let lo = e[0] <= e[2] ? [e[0], e[1]] : [e[2], e[3]], hi = e[0] <= e[2] ? [e[2], e[3]] : [e[0], e[1]];
    if (v < lo[0]) lo = [v, t];
    if (v > hi[0]) hi = [v, t];
    return lo[1] <= hi[1] ? [lo[0], lo[1], hi[0], hi[1]] : [hi[0], hi[1], lo[0], lo[1]];
  }
  static merge(a, b) {
    if (a === null) return b;
    if (b === null) return a;
    return Envelope.add(Envelope.add(a, b[0], b[1]), b[2], b[3]);
  }
  _write(i, b) {  // bucket b's two points at slots 2i, 2i + 1
    const cols = this.cols;
    cols.t[2 * i] = b.t0; cols.t[2 * i + 1] = b.t1;
    for (const c of this.channels) {
      const e = b.e[c];
      cols[c][2 * i] = e === null ? null : e[0];
      cols[c][2 * i + 1] = e === null ? null : e[2];
    }
  }
  push(row) {
    if (this.cur === null) this.cur = { t0: row.t, t1: row.t, n: 0, e: Object.fromEntries(this.channels.map((c) => [c, null])) };
    const b = this.cur;
    b.t1 = row.t; b.n++;
    for (const c of this.channels) b.e[c] = Envelope.add(b.e[c], row[c], row.t);
    this.count++;
    this._write(this.done.length, b);
    if (b.n >= this.size) {
      this.done.push(b); this.cur = null;
      if (this.done.length > this.maxBuckets) this._halve();
    }
  }
  _halve() {
    const out = [];
    for (let i = 0; i + 1 < this.done.length; i += 2) {
      const a = this.done[i], b = this.done[i + 1];
      out.push({ t0: a.t0, t1: b.t1, n: a.n + b.n, e: Object.fromEntries(this.channels.map((c) => [c, Envelope.merge(a.e[c], b.e[c])])) });
    }
    const odd = this.done.length % 2 ? this.done[this.done.length - 1] : null;
    this.size *= 2;
    this.done = out;
    if (odd) this.cur = odd;  // an odd last bucket starts the next, bigger one (cur is null: a bucket just ended)
    const n = this.done.length + (this.cur ? 1 : 0);
    for (const k of Object.keys(this.cols)) this.cols[k].length = 2 * n;
    this.done.forEach((b, i) => this._write(i, b));
    if (this.cur) this._write(this.done.length, this.cur);
  }
  // The drawable columns: {t: [...], channel: [...]}, two points a bucket, the partial last one too.
  columns() { return this.cols; }
}

// Live plots: samples go into bounded buffers as they arrive; the plots redraw on the next animation
// frame when something new came (at display rate, never per sample). `window_s` limits the x span to the
// last seconds (a strip chart, from the full-rate buffers: 131 s at 4 ms); null shows the whole pass (its
// expected length when known): every sample while there are at most `drawLimit`, then the pass's envelope
// (Envelope: its extremes at a bounded size), so a 10-minute pass at 4 ms is drawn whole, at display rate.
export class LivePlots {
  constructor(container, panels, channels, { capacity = 32768, height = 150, window_s = null, drawLimit = 8192 } = {}) {
    this.window_s = window_s;
    this.expected_s = null;
    this.drawLimit = drawLimit;
    this.envelope = new Envelope(channels, drawLimit / 2);
    this.drawn = "samples";  // what the last redraw drew: "samples" or "envelope"
    this.buffers = new LiveBuffers(channels, capacity);
    this.stack = new StackedPlots(container, panels, { height, drag: false, labels: true });
    this.dirty = false;
    this.stats = { frames: 0, draws: 0, drawMs: 0, maxDrawMs: 0, samples: 0 };
    const loop = () => {
      if (this._stopped) return;
      this.stats.frames++;
      if (this.dirty) {
        this.dirty = false;
        const t0 = performance.now();
        this._draw();
        const ms = performance.now() - t0;
        this.stats.draws++; this.stats.drawMs += ms; this.stats.maxDrawMs = Math.max(this.stats.maxDrawMs, ms);
      }
      this._raf = requestAnimationFrame(loop);
    };
    this._raf = requestAnimationFrame(loop);
  }
  // The x span: the last window_s seconds (filling from the left), or the whole pass as expected.
  xSpan() {
    const t = this.buffers.data.t;
    const first = this.envelope.count > this.buffers.length ? this._first : null;  // the buffers lost the start
    const lo = first ?? (t.length ? t[0] : 0), hi = t.length ? t[t.length - 1] : 0;
    if (this.window_s) { const a = Math.max(lo, hi - this.window_s); return [a, Math.max(hi, a + this.window_s)]; }
    return [lo, Math.max(hi, this.expected_s || 0, lo + 1)];
  }
  // Full-rate samples while the pass has at most drawLimit of them, or for a strip chart the buffers cover
  // (uPlot draws only the samples in the span); else the envelope of the whole pass.
  _source(min) {
    const d = this.buffers.data, t = d.t;
    if (!t.length || this.envelope.count <= this.drawLimit) return d;
    if (this.window_s && t[0] <= min) return d;
    return this.envelope.columns();
  }
  _draw() {
    const [min, max] = this.xSpan();
    const d = this._source(min);
    this.drawn = d === this.buffers.data ? "samples" : "envelope";
    for (const p of this.stack.plots) p.batch(() => {
      const i = this.stack.plots.indexOf(p);
      p.setData([d.t, ...this.stack.panels[i].series.map((s) => d[s.key])], false);
      p.setScale("x", { min, max });
    });
  }
  push(row) {
    if (this.envelope.count === 0) this._first = row.t;
    this.buffers.push(row); this.envelope.push(row); this.stats.samples++; this.dirty = true;
  }
  clear() { this.buffers.clear(); this.envelope.clear(); this._first = null; this.dirty = true; }
  setMarkers(m) { this.stack.setMarkers(m); }
  setWindow(s) { this.window_s = s; this.dirty = true; }
  destroy() { this._stopped = true; cancelAnimationFrame(this._raf); this.stack.destroy(); }
}

// Crosses and dots drawn over an x-y plot for series given as points (e.g. the sine tests of table 2).
function markerPlugin(series) {
  return {
    hooks: {
      draw: (u) => {
        const { ctx } = u;
        const { left, top, width, height } = u.bbox;
        ctx.save();
        ctx.beginPath(); ctx.rect(left, top, width, height); ctx.clip();
        series.forEach((s, si) => {
          if (!s.marker || !u.series[si + 1].show) return;
          const r = (s.marker === "cross" ? 5 : 2) * devicePixelRatio;
          ctx.strokeStyle = ctx.fillStyle = s.stroke;
          ctx.lineWidth = 1.6 * devicePixelRatio;
          ctx.beginPath();
          for (let i = 0; i < s.x.length; i++) {
            if (s.x[i] == null || s.y[i] == null) continue;
            const px = u.valToPos(s.x[i], "x", true), py = u.valToPos(s.y[i], "y", true);
            if (!Number.isFinite(px) || !Number.isFinite(py)) continue;
            if (s.marker === "cross") { ctx.moveTo(px - r, py - r); ctx.lineTo(px + r, py + r); ctx.moveTo(px - r, py + r); ctx.lineTo(px + r, py - r); }
            else { ctx.moveTo(px + r, py); ctx.arc(px, py, r, 0, 2 * Math.PI); }
          }
          if (s.marker === "cross") ctx.stroke(); else ctx.fill();
        });
        ctx.restore();
      },
    },
  };
}

// One plot with its own x (frequency, displacement): series [{label, x, y, marker: "cross"|"dot", bold, stroke,
// dash, gapAbove}]. Lines are drawn by uPlot on the union of their x; marker series (points, e.g. the sine
// tests or a hysteresis loop) are drawn by a hook from their own arrays, and the scales take them in.
// gapAbove: no line between neighbours further apart than this in y (the phase display's reset at -360°).
export function xyPlot(container, { title, xlabel, ylabel, series, height = 220, logx = false, yRange = null }) {
  const okx = (v) => v != null && Number.isFinite(v) && (!logx || v > 0);
  const styled = series.map((s, i) => ({ ...runStyle(i), ...s }));
  const rows = [];
  styled.forEach((s, si) => {
    if (s.marker) return;
    let prev = null;
    s.x.forEach((x, i) => {
      const y = s.y[i];
      if (!okx(x)) return;
      if (s.gapAbove && prev && y != null && prev[1] != null && Math.abs(y - prev[1]) > s.gapAbove) rows.push([(prev[0] + x) / 2, si, null]);
      rows.push([x, si, y]);
      prev = [x, y];
    });
  });
  const ext = (vals) => { let lo = Infinity, hi = -Infinity; for (const v of vals) if (v != null && Number.isFinite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; } return [lo, hi]; };
  // empty rows at the markers' extreme x, so that the auto-ranged x axis takes them in
  const lineX = ext(rows.map((r) => r[0]));
  const markX = ext(styled.filter((s) => s.marker).flatMap((s) => s.x.filter(okx)));
  if (markX[0] < lineX[0]) rows.push([markX[0], -1, null]);
  if (markX[1] > lineX[1]) rows.push([markX[1], -1, null]);
  rows.sort((a, b) => a[0] - b[0]);
  const xs = rows.map((r) => r[0]);
  const cols = styled.map((s, si) => rows.map((r) => (r[1] === si ? r[2] : null)));
  const allY = ext(styled.flatMap((s) => s.y));
  const pad = (lo, hi) => { const d = (hi - lo) || Math.abs(hi) || 1; return [lo - 0.05 * d, hi + 0.05 * d]; };
  const div = document.createElement("div");
  div.className = "plot";
  container.append(div);
  const opts = {
    title, width: plotWidth(container), height,
    cursor: { drag: { x: true, y: false }, points: { show: false } },
    scales: {
      x: { time: false, distr: logx ? 3 : 1 },
      y: { range: yRange || ((u, lo, hi) => pad(Math.min(lo ?? allY[0], allY[0]), Math.max(hi ?? allY[1], allY[1]))) },
    },
    axes: [{ ...AXIS, label: xlabel, size: 44, labelSize: 18 }, { ...AXIS, label: ylabel, size: 58, labelSize: 18 }],
    series: [{ label: xlabel, value: (u, v) => num(v) }].concat(styled.map((s) => ({
      label: s.label, stroke: s.stroke, width: s.bold ? 3.2 : (s.width || 1.3), dash: s.marker ? undefined : s.dash,
      spanGaps: !s.gapAbove, points: { show: false }, value: (u, v) => num(v),
      ...(s.marker ? { paths: () => null } : {}),
    }))),
    plugins: [markerPlugin(styled)],
  };
  const plot = new uPlot(opts, [xs, ...cols], div);
  const ro = new ResizeObserver(() => { const w = plotWidth(container); if (Math.abs(plot.width - w) > 1) plot.setSize({ width: w, height }); });
  ro.observe(container);
  const destroy = plot.destroy.bind(plot);
  plot.destroy = () => { ro.disconnect(); destroy(); };
  return plot;
}
