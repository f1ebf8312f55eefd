// The run page's map of a helper's learned weight z over two state variables, at one checkpoint
// (GET /api/runs/{id}/helper-weights/map): a heat map on a <canvas> with a diverging scale centred at 0,
// the states the policy visited drawn over it, selects for the helper and the two variables, and a slider
// over the run's checkpoints. Only for runs whose method learns helper weights, once they have a checkpoint.

import { getHelperWeightMap, getHelperWeights, getRunCheckpoints } from "../api.js";
import { debounce, field, h, setChildren } from "../dom.js";
import { formatSteps, formatValue, formatWeight } from "../format.js";
import {
  cellRect,
  cssColor,
  defaultVariables,
  gridExtent,
  legendGradient,
  legendTicks,
  niceTicks,
  tickLabel,
  valueToPixel,
  zColor,
} from "../zMap.js";

const CANVAS_WIDTH = 560;
const CANVAS_HEIGHT = 420;
const MARGIN = { left: 58, right: 12, top: 10, bottom: 42 };
const CHECKPOINT_POLL_MS = 5000;
const ACTION_NOTE =
  "At each state of the grid the action is the policy's own deterministic action there (what the agent would do); " +
  "the other variables are held at their median over the visited states.";

export class ZMapPanel {
  /** `run`: the run as GET /api/runs/{id} has it. `element` is the panel's host (empty until there is a map). */
  constructor(run) {
    this.run = run;
    this.element = h("div", { class: "z-map-host" });
    this.destroyed = false;
    this.checkpoints = [];
    this.polls = 0;
    this.requested = 0;
    this.lastPoll = 0;
    this.load = debounce(() => this.fetchMap(), 120);
  }

  /** Decide whether the run gets a map at all, then draw the latest checkpoint's. */
  async start() {
    if (!this.run.helpers.length) return;
    let weights;
    try {
      weights = await getHelperWeights(this.run.id);
    } catch {
      return;
    }
    if (this.destroyed || !weights.learns_helper_weights) return;
    this.learns = true;
    this.build();
    await this.refreshCheckpoints({ force: true });
  }

  /** Look for new checkpoints (at most every CHECKPOINT_POLL_MS unless forced); extend the slider. */
  async refreshCheckpoints({ force = false } = {}) {
    if (!this.learns || this.destroyed) return;
    if (!force && Date.now() - this.lastPoll < CHECKPOINT_POLL_MS) return;
    this.lastPoll = Date.now();
    const poll = ++this.polls;
    let listing;
    try {
      listing = await getRunCheckpoints(this.run.id);
    } catch {
      return;
    }
    // A slower, older answer must not shrink the list a newer one gave (the run's last poll is forced).
    if (this.destroyed || poll !== this.polls) return;
    const steps = listing.data.map((c) => c.env_steps);
    if (steps.length <= this.checkpoints.length) return;
    const atLatest = !this.checkpoints.length || Number(this.slider.value) === this.checkpoints.length - 1;
    this.setCheckpoints(steps, atLatest ? steps.length - 1 : Number(this.slider.value));
    this.body.hidden = !steps.length;
    this.note.hidden = Boolean(steps.length);
    if (steps.length && (atLatest || !this.map)) this.fetchMap();
  }

  setCheckpoints(steps, index) {
    this.checkpoints = steps;
    this.slider.max = String(Math.max(0, steps.length - 1));
    this.slider.value = String(Math.max(0, Math.min(index, steps.length - 1)));
    this.slider.disabled = steps.length < 2;
    this.showCheckpoint();
  }

  showCheckpoint() {
    const step = this.checkpoints[Number(this.slider.value)];
    this.sliderOutput.textContent = step === undefined ? "–" : `${formatSteps(step)} steps (${Number(this.slider.value) + 1} of ${this.checkpoints.length})`;
  }

  build() {
    const names = this.run.helpers.map((x) => x.name);
    this.helperSelect = h("select", { id: "z-map-helper", onchange: () => this.fetchMap() }, names.map((n) => h("option", { value: n }, n)));
    this.xSelect = h("select", { id: "z-map-x", onchange: () => this.fetchMap() });
    this.ySelect = h("select", { id: "z-map-y", onchange: () => this.fetchMap() });
    this.slider = h("input", {
      id: "z-map-checkpoint",
      type: "range",
      min: "0",
      max: "0",
      step: "1",
      value: "0",
      oninput: () => {
        this.showCheckpoint();
        this.load();
      },
    });
    this.sliderOutput = h("output", { for: "z-map-checkpoint", class: "muted small", "data-testid": "z-map-checkpoint-label" });
    this.canvas = h("canvas", { class: "z-map-canvas", role: "img", "aria-label": "Heat map of z", "data-testid": "z-map-canvas" });
    this.sizeCanvas();
    this.legend = h("div", { class: "z-map-legend", "data-testid": "z-map-legend" });
    this.caption = h("p", { class: "muted small z-map-caption", "data-testid": "z-map-caption" });
    this.status = h("p", { class: "field-error", role: "alert", hidden: true });
    this.note = h("p", { class: "muted small", "data-testid": "z-map-note" }, "The map of z appears once the run has saved a checkpoint.");
    this.body = h(
      "div",
      { class: "z-map-body", hidden: true },
      h(
        "div",
        { class: "z-map-controls" },
        field("Helper", this.helperSelect),
        field("x", this.xSelect),
        field("y", this.ySelect),
        h("div", { class: "field z-map-slider" }, h("label", { for: "z-map-checkpoint" }, "Checkpoint"), this.slider, this.sliderOutput),
      ),
      h("div", { class: "z-map-figure" }, this.canvas, this.legend),
      this.status,
      this.caption,
    );
    setChildren(
      this.element,
      h(
        "section",
        { class: "card chart-card wide z-map-card", "aria-label": "z over the state space", dataset: { chart: "z-map" } },
        h(
          "header",
          { class: "chart-header" },
          h("h2", { class: "card-title" }, "z over the state space"),
          h("p", { class: "chart-subtitle" }, "The learned weight z of a helper at a checkpoint: red where the learner flips it, blue where it trusts it; dots are the states one deterministic episode (seed 0) visited."),
        ),
        this.note,
        this.body,
      ),
    );
  }

  sizeCanvas() {
    const ratio = window.devicePixelRatio || 1;
    this.canvas.width = Math.round(CANVAS_WIDTH * ratio);
    this.canvas.height = Math.round(CANVAS_HEIGHT * ratio);
    this.canvas.style.width = `${CANVAS_WIDTH}px`;
    this.canvas.style.height = `${CANVAS_HEIGHT}px`;
    this.ratio = ratio;
  }

  async fetchMap() {
    if (this.destroyed || !this.checkpoints.length) return;
    const request = ++this.requested;
    if (this.xSelect.value && this.xSelect.value === this.ySelect.value) {
      this.status.textContent = "Pick two different variables for x and y.";
      this.status.hidden = false;
      return;
    }
    const params = {
      helper: this.helperSelect.value,
      x: this.xSelect.value || undefined,
      y: this.ySelect.value || undefined,
      checkpoint: this.checkpoints[Number(this.slider.value)],
    };
    let map;
    try {
      map = await getHelperWeightMap(this.run.id, params);
    } catch (error) {
      if (request !== this.requested || this.destroyed) return;
      this.status.textContent = `No map: ${error.message}`;
      this.status.hidden = false;
      return;
    }
    if (request !== this.requested || this.destroyed) return; // a newer request is on its way
    this.status.hidden = true;
    this.map = map;
    if (!this.xSelect.options.length) this.fillVariables(map.variables, map.x, map.y);
    // The service saved checkpoints since the last poll: take them, and follow to the newest when the
    // slider sat at the latest one (as TensorBoard follows new steps).
    const follow = map.checkpoints.length > this.checkpoints.length && Number(this.slider.value) === this.checkpoints.length - 1;
    if (map.checkpoints.length > this.checkpoints.length) this.setCheckpoints(map.checkpoints, follow ? map.checkpoints.length - 1 : map.checkpoints.indexOf(map.checkpoint));
    this.draw(map);
    if (follow) this.fetchMap();
  }

  fillVariables(names, x, y) {
    const [defaultX, defaultY] = defaultVariables(names);
    for (const [select, chosen] of [
      [this.xSelect, x ?? defaultX],
      [this.ySelect, y ?? defaultY],
    ]) {
      setChildren(select, names.map((n) => h("option", { value: n }, n)));
      select.value = chosen;
    }
  }

  draw(map) {
    const context = this.canvas.getContext("2d");
    context.setTransform(this.ratio, 0, 0, this.ratio, 0, 0);
    context.clearRect(0, 0, CANVAS_WIDTH, CANVAS_HEIGHT);
    const width = CANVAS_WIDTH - MARGIN.left - MARGIN.right;
    const height = CANVAS_HEIGHT - MARGIN.top - MARGIN.bottom;
    const nx = map.x_values.length;
    const ny = map.y_values.length;
    context.save();
    context.translate(MARGIN.left, MARGIN.top);
    for (let j = 0; j < ny; j += 1) {
      for (let i = 0; i < nx; i += 1) {
        const cell = cellRect(i, j, nx, ny, width, height);
        context.fillStyle = cssColor(zColor(map.z[j][i], map.colour_bound));
        context.fillRect(cell.x, cell.y, cell.w, cell.h);
      }
    }
    const xExtent = gridExtent(map.x_values);
    const yExtent = gridExtent(map.y_values);
    // The visited states, a small dot each (clipped to the grid): dense where the policy spends its time.
    context.beginPath();
    context.rect(0, 0, width, height);
    context.clip();
    context.fillStyle = "rgba(17, 24, 39, 0.7)";
    context.strokeStyle = "rgba(255, 255, 255, 0.8)";
    context.lineWidth = 0.75;
    for (const [vx, vy] of map.visited) {
      context.beginPath();
      context.arc(valueToPixel(vx, xExtent, width), valueToPixel(vy, yExtent, height, { flip: true }), 2, 0, 2 * Math.PI);
      context.fill();
      context.stroke();
    }
    context.restore();
    this.drawAxes(context, map, width, height, xExtent, yExtent);
    this.drawLegend(map);
    const held = Object.entries(map.held).map(([name, value]) => `${name} = ${formatValue(value, 3)}`).join(", ");
    setChildren(
      this.caption,
      `Checkpoint ${formatSteps(map.checkpoint)} steps · z̄ ${formatWeight(map.base_weight)} · z on the grid ${formatWeight(Math.min(...map.z.flat()))} to ${formatWeight(Math.max(...map.z.flat()))} · episode return ${formatValue(map.episode_return)} (${map.visited.length} states). `,
      held ? `Held: ${held}. ` : "",
      ACTION_NOTE,
      map.state_dependent ? "" : " This run learns one weight per helper (state_dependent_weights off): z is z̄ everywhere, so the map is flat.",
    );
    this.canvas.setAttribute("aria-label", `Heat map of z for ${map.helper} over ${map.x} and ${map.y} at ${map.checkpoint} steps`);
    this.canvas.dataset.checkpoint = String(map.checkpoint);
  }

  drawAxes(context, map, width, height, xExtent, yExtent) {
    context.save();
    context.fillStyle = "#374151";
    context.strokeStyle = "#9ca3af";
    context.font = "11px system-ui, sans-serif";
    context.strokeRect(MARGIN.left + 0.5, MARGIN.top + 0.5, width - 1, height - 1);
    context.textAlign = "center";
    context.textBaseline = "top";
    for (const tick of niceTicks(xExtent[0], xExtent[1], 5)) {
      const px = MARGIN.left + valueToPixel(tick, xExtent, width);
      context.beginPath();
      context.moveTo(px, MARGIN.top + height);
      context.lineTo(px, MARGIN.top + height + 4);
      context.stroke();
      context.fillText(tickLabel(tick), px, MARGIN.top + height + 6);
    }
    context.textAlign = "right";
    context.textBaseline = "middle";
    for (const tick of niceTicks(yExtent[0], yExtent[1], 5)) {
      const py = MARGIN.top + valueToPixel(tick, yExtent, height, { flip: true });
      context.beginPath();
      context.moveTo(MARGIN.left - 4, py);
      context.lineTo(MARGIN.left, py);
      context.stroke();
      context.fillText(tickLabel(tick), MARGIN.left - 6, py);
    }
    context.font = "600 12px system-ui, sans-serif";
    context.textAlign = "center";
    context.textBaseline = "bottom";
    context.fillText(map.x, MARGIN.left + width / 2, CANVAS_HEIGHT - 2);
    context.translate(12, MARGIN.top + height / 2);
    context.rotate(-Math.PI / 2);
    context.textBaseline = "middle";
    context.fillText(map.y, 0, 0);
    context.restore();
  }

  drawLegend(map) {
    const bar = h("div", { class: "z-map-legend-bar", style: { background: legendGradient() } });
    const ticks = legendTicks(map.colour_bound).map((t) => h("span", { class: "z-map-legend-tick", style: { left: `${t.position * 100}%` } }, t.label));
    setChildren(
      this.legend,
      h("div", { class: "z-map-legend-title" }, `z of ${map.helper}`),
      bar,
      h("div", { class: "z-map-legend-ticks" }, ticks),
      h("div", { class: "z-map-legend-ends muted small" }, h("span", {}, "← flipped (z < 0)"), h("span", {}, "trusted (z > 0) →")),
    );
  }

  destroy() {
    this.destroyed = true;
    this.load.cancel();
  }
}
