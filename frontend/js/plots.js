// uPlot wrappers: stacked plots with a shared cursor and zoom, event markers, and live plots
// that draw at display rate from bounded ring buffers.
import uPlot from "/vendor/uplot/uPlot.esm.js";

const INK = ["#1f1f1f", "#2a4f7a", "#8a8a8a", "#6b3fa0", "#b86e00"];
const DASH = [[], [6, 3], [2, 2], [], []];

// Vertical markers: [{x, label, alarm}] drawn over the plot.
function markersPlugin(getMarkers) {
  return {
    hooks: {
      draw: (u) => {
        const marks = getMarkers() || [];
        const { ctx } = u;
        const { top, height } = u.bbox;
        ctx.save();
        for (const m of marks) {
          const x = u.valToPos(m.x, "x", true);
          if (x < u.bbox.left || x > u.bbox.left + u.bbox.width) continue;
          ctx.strokeStyle = m.alarm ? "#c0141c" : "#6d6d6d";
          ctx.lineWidth = m.alarm ? 2 : 1;
          ctx.setLineDash(m.alarm ? [] : [4, 3]);
          ctx.beginPath(); ctx.moveTo(x, top); ctx.lineTo(x, top + height); ctx.stroke();
          ctx.fillStyle = ctx.strokeStyle;
          ctx.font = `${11 * devicePixelRatio}px sans-serif`;
          ctx.fillText(m.label, x + 3, top + 12 * devicePixelRatio);
        }
        ctx.restore();
      },
    },
  };
}

function seriesOpts(names) {
  return [{ label: "t (s)", value: (u, v) => (v == null ? "—" : v.toFixed(3)) }].concat(
    names.map((n, i) => ({
      label: n, stroke: INK[i % INK.length], width: 1.4, dash: DASH[i % DASH.length],
      value: (u, v) => (v == null ? "—" : v.toPrecision(4)),
    }))
  );
}

export function plotWidth(el) { return Math.max(320, (el.clientWidth || el.parentElement?.clientWidth || 800) - 4); }

// A stack of plots sharing their x axis: one cursor, one zoom. panels: [{title, series: [names], unit}]
export class StackedPlots {
  constructor(container, panels, { height = 170, syncKey = "gf-" + Math.random().toString(36).slice(2), onCursor } = {}) {
    this.container = container;
    this.panels = panels;
    this.markers = [];
    this.plots = [];
    this.syncKey = syncKey;
    const sync = uPlot.sync(syncKey);
    for (const p of panels) {
      const div = document.createElement("div");
      div.className = "plot";
      container.append(div);
      const opts = {
        title: p.title, width: plotWidth(container), height,
        cursor: { sync: { key: syncKey, setSeries: false }, drag: { x: true, y: false } },
        scales: { x: { time: false } },
        axes: [{ label: "time (s)", stroke: "#333", grid: { stroke: "#d0d0d0" } }, { label: p.unit, stroke: "#333", grid: { stroke: "#d0d0d0" } }],
        series: seriesOpts(p.series),
        plugins: [markersPlugin(() => this.markers)],
        hooks: {
          setScale: [(u, key) => { if (key === "x") this._syncScale(u); }],
          setCursor: [(u) => { if (onCursor && u.cursor.idx != null) onCursor(u.cursor.idx, u); }],
        },
      };
      const data = [[], ...p.series.map(() => [])];
      const plot = new uPlot(opts, data, div);
      sync.sub(plot);
      this.plots.push(plot);
    }
    this._ro = new ResizeObserver(() => this.resize());
    this._ro.observe(container);
  }
  _syncScale(src) {
    if (this._syncing) return;
    this._syncing = true;
    const { min, max } = src.scales.x;
    for (const p of this.plots) if (p !== src) p.setScale("x", { min, max });
    this._syncing = false;
  }
  // data: {t: [...], <series name>: [...]}
  setData(data, resetScales = true) {
    this.plots.forEach((plot, i) => {
      const cols = [data.t, ...this.panels[i].series.map((n) => data[n] || new Array(data.t.length).fill(null))];
      plot.setData(cols, resetScales);
    });
  }
  setMarkers(m) { this.markers = m; this.plots.forEach((p) => p.redraw(false)); }
  zoom(min, max) { this.plots[0].setScale("x", { min, max }); }
  setCursorTime(t) {
    const p = this.plots[0];
    const xs = p.data[0];
    if (!xs || !xs.length) return;
    let lo = 0, hi = xs.length - 1;
    while (lo < hi) { const mid = (lo + hi) >> 1; if (xs[mid] < t) lo = mid + 1; else hi = mid; }
    p.setCursor({ left: p.valToPos(xs[lo], "x"), top: 10 });
  }
  resize() { const w = plotWidth(this.container); for (const p of this.plots) p.setSize({ width: w, height: p.height }); }
  destroy() { this._ro.disconnect(); for (const p of this.plots) p.destroy(); this.plots = []; }
}

// Fixed-capacity ring buffers per channel; the plot redraws at most every `intervalMs` (display rate).
export class LiveBuffers {
  constructor(channels, capacity = 4096) {
    this.channels = channels;
    this.capacity = capacity;
    this.buf = Object.fromEntries(channels.map((c) => [c, new Float64Array(capacity)]));
    this.start = 0;
    this.length = 0;
  }
  clear() { this.start = 0; this.length = 0; }
  push(row) { // row: {channel: value}
    const i = (this.start + this.length) % this.capacity;
    for (const c of this.channels) this.buf[c][i] = row[c] ?? NaN;
    if (this.length < this.capacity) this.length++; else this.start = (this.start + 1) % this.capacity;
  }
  // Ordered plain arrays (uPlot wants arrays in x order); NaN becomes null (a gap).
  arrays() {
    const out = {};
    for (const c of this.channels) {
      const src = this.buf[c], a = new Array(this.length);
      for (let j = 0; j < this.length; j++) { const v = src[(this.start + j) % this.capacity]; a[j] = Number.isFinite(v) ? v : null; }
      out[c] = a;
    }
    return out;
  }
}

export class LivePlots {
  constructor(container, panels, channels, { capacity = 4096, intervalMs = 100 } = {}) {
    this.stack = new StackedPlots(container, panels, { height: 150 });
    this.buffers = new LiveBuffers(channels, capacity);
    this.dirty = false;
    this.intervalMs = intervalMs;
    this.frames = 0;
    this._last = 0;
    const loop = (ts) => {
      if (this._stopped) return;
      if (this.dirty && ts - this._last >= this.intervalMs) {
        this._last = ts;
        this.dirty = false;
        this.stack.setData(this.buffers.arrays(), true);
        this.frames++;
      }
      this._raf = requestAnimationFrame(loop);
    };
    this._raf = requestAnimationFrame(loop);
  }
  push(row) { this.buffers.push(row); this.dirty = true; }
  clear() { this.buffers.clear(); this.dirty = true; }
  destroy() { this._stopped = true; cancelAnimationFrame(this._raf); this.stack.destroy(); }
}

// One plot with arbitrary x (e.g. frequency, displacement): [{label, x, y, points, bold}]
export function xyPlot(container, { title, xlabel, ylabel, series, height = 220, logx = false }) {
  const xs = Array.from(new Set(series.flatMap((s) => s.x))).sort((a, b) => a - b);
  const index = new Map(xs.map((x, i) => [x, i]));
  const cols = series.map((s) => { const a = new Array(xs.length).fill(null); s.x.forEach((x, i) => { a[index.get(x)] = s.y[i]; }); return a; });
  const div = document.createElement("div");
  div.className = "plot";
  container.append(div);
  const opts = {
    title, width: plotWidth(container), height,
    scales: { x: { time: false, distr: logx ? 3 : 1 } },
    axes: [{ label: xlabel, stroke: "#333", grid: { stroke: "#d0d0d0" } }, { label: ylabel, stroke: "#333", grid: { stroke: "#d0d0d0" } }],
    series: [{ label: xlabel }].concat(series.map((s, i) => ({
      label: s.label, stroke: INK[i % INK.length], width: s.bold ? 3 : 1.2, spanGaps: !s.points,
      points: s.points ? { show: true, size: 9, stroke: INK[i % INK.length], fill: "#fff" } : { show: false },
      paths: s.points ? () => null : undefined,
    }))),
  };
  return new uPlot(opts, [xs, ...cols], div);
}
