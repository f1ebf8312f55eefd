// Line charts on uPlot (vendored, MIT): curves against env steps, each optionally with a faint raw curve
// underneath and a shaded band (10-90 % of z, mean +- standard error, mean +- std); the redraw scheduler and
// smoothing control the chart pages share; the helper preview's histogram.
//
// A chart is given ready-made numbers (smoothing and aggregation happen in stats.js and chartSpecs.js, called by
// the pages), so it only draws: `chart.setData({x, series: [{label, color, values, faint?, lower?, upper?, scale?}]})`.
// Its uPlot options come from chartSpecs.js, which node tests without a browser.

import uPlot from "./vendor/uplot/uPlot.esm.js";
import { PALETTE, plotColumns, plotScales, plotSeries, seriesSignature } from "./chartSpecs.js";
import { h, setChildren } from "./dom.js";
import { formatSteps, formatValue } from "./format.js";

/** Points per series worth sending for a first paint: two per device pixel across the window (see
 * GET /api/runs/{id}/metrics?max_points=, a min/max reduction that draws the same picture). */
export function displayPoints() {
  return Math.max(512, 2 * Math.ceil(window.innerWidth * (window.devicePixelRatio || 1)));
}

/**
 * `draw` at the next animation frame, however often this is called before it: a burst of metrics events (or a
 * dragged slider) redraws once per frame. `schedule.cancel()` drops a pending draw (a page being left).
 */
export function scheduleRedraw(draw) {
  let frame = null;
  const schedule = () => {
    if (frame !== null) return;
    frame = requestAnimationFrame(() => {
      frame = null;
      draw();
    });
  };
  schedule.cancel = () => {
    if (frame !== null) cancelAnimationFrame(frame);
    frame = null;
  };
  return schedule;
}

/** The coloured square before a curve's name, in a legend or a table row. */
export function legendSwatch(color) {
  return h("span", { class: "legend-swatch", style: { background: color } });
}

/**
 * The smoothing control: a 0-0.99 slider and its value beside it. `onInput(weight)` after each move.
 *
 * @returns {{input: HTMLInputElement, output: HTMLOutputElement}}
 */
export function smoothingSlider(id, weight, onInput) {
  const input = h("input", { id, type: "range", min: "0", max: "0.99", step: "0.01", value: String(weight) });
  const output = h("output", { for: id, class: "smoothing-value" }, weight.toFixed(2));
  input.addEventListener("input", () => {
    const value = Number(input.value);
    output.textContent = value.toFixed(2);
    onInput(value);
  });
  return { input, output };
}

export class LineChart {
  /**
   * @param {HTMLElement} container where the plot goes (its width is followed)
   * @param {object} options
   * @param {number} [options.height]
   * @param {string} [options.xLabel]
   * @param {{min?: number, max?: number, label?: string}} [options.rightScale] a second y axis, on the right
   * @param {{min?: number, max?: number}} [options.leftRange] a fixed range of the left y axis
   * @param {(chart: LineChart) => void} [options.onFirstDraw] once, when the first data point is drawn
   * @param {(chart: LineChart) => void} [options.onZoom] when the user drags out a range to zoom into
   * @param {string} [options.ariaLabel]
   */
  constructor(container, options = {}) {
    this.container = container;
    this.options = options;
    this.height = options.height ?? 210;
    this.plot = null;
    this.signature = "";
    this.firstDrawn = false;
    this.data = { x: [], series: [] };
    this.plotHost = h("div", { class: "chart-plot", role: "img", "aria-label": options.ariaLabel || "chart" });
    this.legend = h("div", { class: "chart-legend" });
    this.readout = h("div", { class: "chart-readout", "aria-hidden": "true" });
    this.empty = h("div", { class: "chart-empty" }, options.emptyText || "Waiting for data…");
    container.classList.add("chart");
    container.append(this.legend, this.plotHost, this.readout, this.empty);
    this.resizeObserver = new ResizeObserver(() => this.resize());
    this.resizeObserver.observe(container);
  }

  /** Number of x points drawn. */
  get pointCount() {
    return this.data.x.length;
  }

  /** New curves; `keepZoom` leaves the x range the user zoomed into (else the plot fits the data). */
  setData(data, { keepZoom = false } = {}) {
    this.data = data;
    const hasPoints = data.x.length > 0;
    this.container.dataset.points = String(data.x.length);
    this.empty.hidden = hasPoints;
    const signature = seriesSignature(data.series);
    const columns = plotColumns(data);
    if (!this.plot || signature !== this.signature) {
      this.signature = signature;
      this.build(data, columns);
    } else {
      this.plot.setData(columns, !keepZoom);
    }
  }

  build(data, columns) {
    if (this.plot) this.plot.destroy();
    const { series, bands, mainIndex } = plotSeries(data.series, this.options.xLabel || "env steps");
    this.mainIndex = mainIndex;
    const { scales, axes } = plotScales({ leftRange: this.options.leftRange, rightScale: this.options.rightScale });
    const chart = this;
    const opts = {
      width: Math.max(200, this.plotHost.clientWidth || this.container.clientWidth || 400),
      height: this.height,
      series,
      bands,
      scales,
      axes,
      legend: { show: false },
      cursor: { drag: { x: true, y: false }, points: { size: 6 } },
      padding: [8, 8, 0, 0],
      hooks: {
        draw: [
          () => {
            if (!chart.firstDrawn && chart.data.x.length > 0) {
              chart.firstDrawn = true;
              chart.options.onFirstDraw?.(chart);
            }
          },
        ],
        setCursor: [(u) => chart.showReadout(u)],
        setSelect: [(u) => u.select.width > 0 && chart.options.onZoom?.(chart)],
      },
    };
    this.plot = new uPlot(opts, columns, this.plotHost);
    this.renderLegend(data);
  }

  renderLegend(data) {
    setChildren(
      this.legend,
      data.series
        .filter((s) => !s.hideInLegend)
        .map((s) => h("span", { class: "legend-item" }, legendSwatch(s.color), s.label)),
    );
  }

  showReadout(u) {
    const idx = u.cursor.idx;
    if (idx === null || idx === undefined || !this.data.x.length) {
      this.readout.textContent = "";
      return;
    }
    const parts = [`step ${formatSteps(this.data.x[idx])}`];
    this.data.series.forEach((s, k) => {
      if (s.hideInLegend) return;
      const v = u.data[this.mainIndex[k]][idx];
      if (v !== null && v !== undefined) parts.push(`${s.label} ${formatValue(v)}`);
    });
    this.readout.textContent = parts.join(" · ");
  }

  resize() {
    if (!this.plot) return;
    const width = Math.max(200, this.plotHost.clientWidth);
    if (Math.abs(width - this.plot.width) > 1) this.plot.setSize({ width, height: this.height });
  }

  destroy() {
    this.resizeObserver.disconnect();
    if (this.plot) this.plot.destroy();
    this.plot = null;
  }
}

/**
 * A histogram on a plain canvas (the helper preview): bars, the value range under it, the zero line.
 *
 * @param {HTMLCanvasElement} canvas
 * @param {{edges: number[], counts: number[]}} hist from stats.histogram
 */
export function drawHistogram(canvas, hist, { color = PALETTE[0] } = {}) {
  const ratio = window.devicePixelRatio || 1;
  const width = canvas.clientWidth || 320;
  const height = canvas.clientHeight || 90;
  canvas.width = Math.round(width * ratio);
  canvas.height = Math.round(height * ratio);
  const ctx = canvas.getContext("2d");
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  ctx.clearRect(0, 0, width, height);
  if (!hist.counts.length) return;
  const maxCount = Math.max(...hist.counts);
  const lo = hist.edges[0];
  const hi = hist.edges[hist.edges.length - 1];
  const xOf = (v) => ((v - lo) / (hi - lo)) * (width - 2) + 1;
  const plotHeight = height - 4;
  ctx.fillStyle = color;
  hist.counts.forEach((count, i) => {
    if (!count) return;
    const x0 = xOf(hist.edges[i]);
    const x1 = xOf(hist.edges[i + 1]);
    const barHeight = Math.max(1, (count / maxCount) * plotHeight);
    ctx.fillRect(x0 + 0.5, height - barHeight, Math.max(1, x1 - x0 - 1), barHeight);
  });
  if (lo < 0 && hi > 0) {
    ctx.strokeStyle = "#9ca3af";
    ctx.setLineDash([3, 3]);
    ctx.beginPath();
    ctx.moveTo(xOf(0), 0);
    ctx.lineTo(xOf(0), height);
    ctx.stroke();
  }
}
