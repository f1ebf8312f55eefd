// What the dashboard's charts draw, as data: the run page's charts (which metric keys, labels, colours, axes),
// the curves each hands to a LineChart (smoothed, raw underneath, banded), the compare page's curves on one x
// grid, and the uPlot series, bands, scales and axes a LineChart is built from. No DOM and no fetch, so node
// tests it (tests/frontend/test_chart_specs.py); charts.js and the pages do the drawing.

import { formatSteps, formatValue } from "./format.js";
import { alignSeries, debiasedEma, placeOnGrid, unionSorted } from "./stats.js";

export const PALETTE = ["#2563eb", "#ea580c", "#16a34a", "#dc2626", "#9333ea", "#0891b2", "#ca8a04", "#db2777"];

/** `#rrggbb` with an alpha. */
export function withAlpha(hex, alpha) {
  const n = parseInt(hex.slice(1), 16);
  return `rgba(${(n >> 16) & 255}, ${(n >> 8) & 255}, ${n & 255}, ${alpha})`;
}

/** The primary (true, undelayed) return: the run page's first chart and its "latest return". */
export const PRIMARY_RETURN = "rollout/episode_return";

/** Each episode's primary return, at the step it ended: streamed as episodes end, before their iteration. */
export const EPISODE_RETURN = "episode/return";

/** The metrics the compare page offers, its default first (index.html asks for that one early). */
export const COMPARE_METRICS = [
  ["rollout/episode_return", "Primary return (per iteration)"],
  ["episode/return", "Primary return (every episode)"],
  ["rollout/shaped_return", "Shaped return"],
  ["rollout/episode_length", "Episode length"],
  ["shaping/learned_gamma", "Learned discount γ_φ"],
  ["shaping/bonus_reward_mean", "Bonus f_φ mean"],
  ["train/policy_loss", "Policy loss"],
  ["train/value_loss", "Value loss"],
  ["train/entropy", "Entropy"],
  ["train/approx_kl", "Approximate KL"],
  ["time/steps_per_second", "Steps per second"],
];

/** A run's final value on the compare page: the mean of its last this many points. */
export const FINAL_POINTS = 10;

/** Helper `index`'s colour on the run page, its z chart and its r_h curve alike (the returns take the first two). */
export function helperColor(index) {
  return PALETTE[(index + 2) % PALETTE.length];
}

/** The fraction of states where a helper's weight z is negative (the helper is flipped there). */
export const FLIPPED_COLOR = PALETTE[3];

/** Group `index`'s colour on the compare page: its curve, its runs' curves and its swatches in the tables. */
export function groupColor(index) {
  return PALETTE[index % PALETTE.length];
}

/**
 * The charts of a run page, in page order. A chart's series name metric keys: `key` the curve, `lower` and
 * `upper` (or `std`, for mean +- std) its band; `scale: "y2"` puts a curve on the right axis (`rightScale`),
 * `faintless` draws no raw curve under it, `width` is the line's (1.75 px by default). Helper charts name their `helper` (its verdict shows beside it).
 *
 * @param {string[]} helperNames the run's helpers, in its order
 */
export function runChartSpecs(helperNames) {
  const specs = [
    {
      id: "return",
      title: "Return",
      subtitle: "Primary return (true, undelayed) and the shaped return the agent trained on",
      wide: true,
      always: true,
      height: 260,
      series: [
        { key: PRIMARY_RETURN, label: "primary return", color: PALETTE[0] },
        { key: "rollout/shaped_return", label: "shaped return", color: PALETTE[1] },
        // Thin, under the iteration means: the first returns show within a second of the run's start.
        { key: EPISODE_RETURN, label: "episode returns", color: withAlpha(PALETTE[0], 0.45), width: 1, faintless: true },
      ],
    },
  ];
  helperNames.forEach((name, i) => {
    specs.push({
      id: `helper-${name}`,
      helper: name,
      title: `Helper weight z: ${name}`,
      subtitle: "Mean over states, 10-90 % band; dashed: fraction of states where z < 0 (flipped), right axis",
      rightScale: { min: 0, max: 1 },
      series: [
        {
          key: `shaping/helper_weight_mean/${name}`,
          lower: `shaping/helper_weight_p10/${name}`,
          upper: `shaping/helper_weight_p90/${name}`,
          label: "z mean",
          color: helperColor(i),
        },
        {
          key: `shaping/helper_weight_flipped_fraction/${name}`,
          label: "flipped fraction",
          color: FLIPPED_COLOR,
          scale: "y2",
          dash: [5, 4],
          faintless: true,
        },
      ],
    });
  });
  if (helperNames.length) {
    specs.push({
      id: "helper-rewards",
      title: "Helper rewards r_h",
      subtitle: "Mean helper value per step, before weighting",
      series: helperNames.map((name, i) => ({ key: `shaping/helper_reward_mean/${name}`, label: name, color: helperColor(i) })),
    });
  }
  specs.push(
    {
      id: "gamma",
      title: "Learned discount γ_φ",
      series: [{ key: "shaping/learned_gamma", label: "γ_φ", color: PALETTE[4] }],
    },
    {
      id: "bonus",
      title: "Bonus reward f_φ",
      subtitle: "Mean, with ± one standard deviation",
      series: [
        { key: "shaping/bonus_reward_mean", std: "shaping/bonus_reward_std", label: "f mean", color: PALETTE[5] },
      ],
    },
    {
      id: "policy-loss",
      title: "Policy loss",
      series: [{ key: "train/policy_loss", label: "policy loss", color: PALETTE[0] }],
    },
    {
      id: "value-loss",
      title: "Value loss",
      series: [{ key: "train/value_loss", label: "value loss", color: PALETTE[1] }],
    },
    {
      id: "entropy",
      title: "Entropy and approximate KL",
      subtitle: "KL on the right axis",
      rightScale: {},
      series: [
        { key: "train/entropy", label: "entropy", color: PALETTE[2] },
        { key: "train/approx_kl", label: "approx. KL", color: PALETTE[6], scale: "y2" },
      ],
    },
    {
      id: "sps",
      title: "Steps per second",
      series: [{ key: "time/steps_per_second", label: "steps/s", color: PALETTE[7] }],
    },
  );
  return specs;
}

/** Every metric key a chart reads: its curves' and their bands'. */
export function specKeys(spec) {
  return spec.series.flatMap((s) => [s.key, s.lower, s.upper, s.std].filter(Boolean));
}

/**
 * What a run-page chart draws of the points loaded so far, for LineChart.setData; null while none of its
 * curves has a point. Each curve is smoothed (de-biased EMA of weight `smoothing`) with its raw curve faint
 * underneath while smoothing; its band is the smoothed lower and upper curves, or the mean +- the smoothed std.
 *
 * @param {object} spec one of runChartSpecs
 * @param {Map<string, {steps: number[], values: Array<number|null>}>} seriesByKey the points, by metric key
 * @param {number} smoothing in [0, 1)
 */
export function runChartData(spec, seriesByKey, smoothing) {
  const present = spec.series.filter((s) => seriesByKey.get(s.key)?.steps.length);
  if (!present.length) return null;
  const keys = specKeys(spec).filter((k) => seriesByKey.has(k));
  const aligned = alignSeries(keys.map((k) => seriesByKey.get(k)));
  const column = (key) => (key && keys.includes(key) ? aligned.ys[keys.indexOf(key)] : null);
  const series = present.map((s) => {
    const raw = column(s.key);
    const out = { label: s.label, color: s.color, scale: s.scale, dash: s.dash, width: s.width, values: debiasedEma(raw, smoothing) };
    if (smoothing > 0 && !s.faintless) out.faint = raw;
    const lower = column(s.lower);
    const upper = column(s.upper);
    const std = column(s.std);
    if (lower && upper) {
      out.lower = debiasedEma(lower, smoothing);
      out.upper = debiasedEma(upper, smoothing);
    } else if (std) {
      const sd = debiasedEma(std, smoothing);
      out.lower = out.values.map((v, i) => (v === null || sd[i] === null ? null : v - sd[i]));
      out.upper = out.values.map((v, i) => (v === null || sd[i] === null ? null : v + sd[i]));
    }
    return out;
  });
  return { x: aligned.x, series };
}

/**
 * The compare chart's data: each group's aggregate curve with its band and, when `showRuns` and the group has
 * more than one run, its runs' smoothed curves, thin and unlabelled, all on one x grid (the union of their steps).
 *
 * @param {Array<{group: {label: string}, color: string, agg: {steps, mean, lower, upper},
 *   curves: Array<{run: {id: number}, steps: number[], smooth: Array<number|null>}>}>} lines the groups with points
 * @param {{showRuns: boolean}} options
 */
export function compareChartData(lines, { showRuns }) {
  const inputs = [];
  for (const line of lines) {
    inputs.push({ kind: "group", line, steps: line.agg.steps });
    if (showRuns && line.curves.length > 1) {
      for (const c of line.curves) inputs.push({ kind: "run", line, curve: c, steps: c.steps });
    }
  }
  const x = unionSorted(inputs.map((i) => i.steps));
  const series = inputs.map(({ kind, line, curve, steps }) => {
    if (kind === "run") {
      return { label: `run ${curve.run.id}`, color: withAlpha(line.color, 0.45), values: placeOnGrid(x, steps, curve.smooth), width: 1, hideInLegend: true };
    }
    const { agg } = line;
    return {
      label: `${line.group.label} (n=${line.curves.length})`,
      color: line.color,
      values: placeOnGrid(x, agg.steps, agg.center),
      lower: placeOnGrid(x, agg.steps, agg.lower),
      upper: placeOnGrid(x, agg.steps, agg.upper),
      width: 2,
    };
  });
  return { x, series };
}

// --- uPlot options of a LineChart ------------------------------------------------------------------------

const AXIS_STYLE = {
  stroke: "#6b7280",
  font: "11px system-ui, -apple-system, 'Segoe UI', Roboto, sans-serif",
  grid: { stroke: "#eef0f3", width: 1 },
  ticks: { stroke: "#e5e7eb", width: 1, size: 4 },
};
const TRANSPARENT = "rgba(0,0,0,0)";

/** What a LineChart rebuilds its plot for when it changes (anything else only needs new columns). */
export function seriesSignature(curves) {
  return JSON.stringify(curves.map((s) => [s.label, s.color, Boolean(s.faint), Boolean(s.lower), s.scale || "y", s.dash || null]));
}

/** uPlot's data columns: x, then for each curve its faint raw curve, its values, its band's lower and upper. */
export function plotColumns({ x, series }) {
  const columns = [x];
  for (const s of series) {
    if (s.faint) columns.push(s.faint);
    columns.push(s.values);
    if (s.lower) columns.push(s.lower, s.upper);
  }
  return columns;
}

/** Whether uPlot marks the points: only while a curve has too few to draw a line. */
export function showsPoints(pointCount) {
  return pointCount < 3;
}

/**
 * uPlot's series and bands for the curves, in plotColumns' order: a faint raw curve at alpha 0.22, the curve,
 * and a band as two invisible edge series filled between at alpha 0.16. `mainIndex[k]` is curve k's series.
 */
export function plotSeries(curves, xLabel = "env steps") {
  const series = [{ label: xLabel }];
  const bands = [];
  const mainIndex = [];
  for (const s of curves) {
    const base = { scale: s.scale || "y", spanGaps: true, points: { show: (u) => showsPoints(u.data[0].length), size: 5 } };
    if (s.faint) series.push({ ...base, label: `${s.label} (raw)`, stroke: withAlpha(s.color, 0.22), width: 1 });
    mainIndex.push(series.length);
    series.push({ ...base, label: s.label, stroke: s.color, width: s.width ?? 1.75, dash: s.dash });
    if (s.lower) {
      const lower = series.length;
      series.push({ ...base, label: `${s.label} lower`, stroke: TRANSPARENT, width: 0 });
      series.push({ ...base, label: `${s.label} upper`, stroke: TRANSPARENT, width: 0 });
      bands.push({ series: [lower + 1, lower], fill: withAlpha(s.color, 0.16) });
    }
  }
  return { series, bands, mainIndex };
}

/** A scale's range: the data's, with the ends `limits` fixes. */
export function rangeWithin(limits, min, max) {
  return [limits.min ?? min, limits.max ?? max];
}

/**
 * uPlot's scales and axes: env steps on x, values on the left y axis (fixed ends: `leftRange`), and with
 * `rightScale` a second axis "y2" on the right, without grid lines.
 *
 * @param {{leftRange?: {min?: number, max?: number}, rightScale?: {min?: number, max?: number}}} options
 */
export function plotScales({ leftRange, rightScale } = {}) {
  const scales = {
    x: { time: false },
    y: leftRange ? { range: (_u, min, max) => rangeWithin(leftRange, min, max) } : { auto: true },
  };
  const axes = [
    { ...AXIS_STYLE, values: (_u, ticks) => ticks.map(formatSteps), size: 34 },
    { ...AXIS_STYLE, values: (_u, ticks) => ticks.map((t) => formatValue(t, 3)), size: 56 },
  ];
  if (rightScale) {
    const fixed = rightScale.min !== undefined || rightScale.max !== undefined;
    scales.y2 = fixed ? { range: (_u, min, max) => rangeWithin(rightScale, min, max) } : { auto: true };
    axes.push({
      ...AXIS_STYLE,
      scale: "y2",
      side: 1,
      grid: { show: false },
      size: 44,
      values: (_u, ticks) => ticks.map((t) => formatValue(t, 2)),
    });
  }
  return { scales, axes };
}
