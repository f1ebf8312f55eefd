// The pure parts of the run page's map of z over two state variables (pages/zMapPanel.js draws it): the
// diverging colour of a value, the legend's and the axes' ticks, and where grid cells and states fall in pixels.
// No DOM here, so node tests it (tests/frontend/test_z_map.py).

/** RdBu's five stops: flipped (z < 0) red, 0 near-white, trusted (z > 0) blue; position in [-1, 1]. */
export const DIVERGING_STOPS = [
  [-1, [178, 24, 43]],
  [-0.5, [239, 138, 98]],
  [0, [247, 247, 247]],
  [0.5, [103, 169, 207]],
  [1, [33, 102, 172]],
];
/** A value that is not a number (never expected of z) is drawn grey. */
export const MISSING_COLOR = [160, 160, 160];

/** `[r, g, b]` of `value` on the scale from -bound (red) through 0 (white) to +bound (blue), clamped beyond. */
export function zColor(value, bound) {
  if (typeof value !== "number" || Number.isNaN(value) || !(bound > 0)) return MISSING_COLOR;
  const t = Math.max(-1, Math.min(1, value / bound));
  for (let k = 1; k < DIVERGING_STOPS.length; k += 1) {
    const [right, high] = DIVERGING_STOPS[k];
    if (t <= right) {
      const [left, low] = DIVERGING_STOPS[k - 1];
      const f = (t - left) / (right - left);
      return low.map((c, i) => Math.round(c + f * (high[i] - c)));
    }
  }
  return DIVERGING_STOPS[DIVERGING_STOPS.length - 1][1];
}

/** "rgb(r, g, b)" */
export function cssColor([r, g, b]) {
  return `rgb(${r}, ${g}, ${b})`;
}

/** A CSS linear-gradient (left to right) of the scale: the legend's bar. */
export function legendGradient() {
  return `linear-gradient(to right, ${DIVERGING_STOPS.map(([p, rgb]) => `${cssColor(rgb)} ${((p + 1) / 2) * 100}%`).join(", ")})`;
}

/** A short label of a tick value: up to 3 significant digits, "−" for minus, "0" for zero. */
export function tickLabel(value) {
  if (Math.abs(value) < 1e-12) return "0";
  const abs = Math.abs(value);
  const text = abs >= 1e4 || abs < 1e-3 ? value.toExponential(1) : String(Number(value.toPrecision(3)));
  return text.replace("-", "−");
}

/** The legend's five ticks, -bound, -bound/2, 0, bound/2, bound: `{value, label, position}`, position in [0, 1]. */
export function legendTicks(bound) {
  return [-1, -0.5, 0, 0.5, 1].map((f) => ({ value: f * bound, label: tickLabel(f * bound), position: (f + 1) / 2 }));
}

/** Round ticks inside [low, high] (about `count` of them, steps of 1, 2 or 5 times a power of ten). */
export function niceTicks(low, high, count = 5) {
  if (!(high > low) || !Number.isFinite(low) || !Number.isFinite(high)) return [];
  const raw = (high - low) / Math.max(1, count);
  const power = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((m) => m * power).find((s) => s >= raw) ?? 10 * power;
  const ticks = [];
  for (let v = Math.ceil(low / step - 1e-9) * step; v <= high + step * 1e-9; v += step) {
    ticks.push(Math.abs(v) < step * 1e-9 ? 0 : Number(v.toPrecision(12)));
  }
  return ticks;
}

/** `[first, last]` edges of cells centred on ascending, evenly spaced `values` (±0.5 around a single value). */
export function gridExtent(values) {
  if (values.length === 0) return [0, 1];
  if (values.length === 1) return [values[0] - 0.5, values[0] + 0.5];
  const half = (values[values.length - 1] - values[0]) / (values.length - 1) / 2;
  return [values[0] - half, values[values.length - 1] + half];
}

/** The pixel of `value` along an axis of `length` pixels spanning `extent`; `flip`: the extent's low end at
 * the far side (a y axis, whose values grow upward while pixels grow downward). */
export function valueToPixel(value, [low, high], length, { flip = false } = {}) {
  const f = (value - low) / (high - low);
  return (flip ? 1 - f : f) * length;
}

/** The rectangle `{x, y, w, h}` of cell (column i, row j) of an nx × ny grid drawn in `width` × `height`
 * pixels, row 0 (the lowest y value) at the bottom. Edges are whole pixels, so cells tile with no seams. */
export function cellRect(i, j, nx, ny, width, height) {
  const x0 = Math.round((i * width) / nx);
  const x1 = Math.round(((i + 1) * width) / nx);
  const top = Math.round(((ny - j - 1) * height) / ny);
  const bottom = Math.round(((ny - j) * height) / ny);
  return { x: x0, y: top, w: x1 - x0, h: bottom - top };
}

/** The pair a map opens with: CartPole's theta and theta_dot, else the first two variables. */
export function defaultVariables(names) {
  if (names.includes("theta") && names.includes("theta_dot")) return ["theta", "theta_dot"];
  return [names[0], names[1]];
}
