// Pure numeric helpers of the dashboard: smoothing, alignment, grouping, mean and standard error, area under
// the curve, histograms. No DOM here, so `node` can test every function (tests/frontend/).

/**
 * TensorBoard's smoothing: an exponential moving average, de-biased like Adam's moments.
 *
 * `last = last * w + (1 - w) * y; smoothed = last / (1 - w ** n)` with `n` the number of finite points so
 * far, so the first point is not dragged towards 0. Non-finite and missing points are passed through
 * unchanged and do not advance the average; a constant series is returned as it is (no rounding noise).
 * Same as TensorBoard's `resmoothDataset`: the x spacing is ignored.
 *
 * @param {ArrayLike<number|null>} values
 * @param {number} weight in [0, 1): 0 returns the values, larger is smoother.
 * @returns {Array<number|null>}
 */
export function debiasedEma(values, weight) {
  const n = values.length;
  const out = new Array(n);
  if (!(weight > 0)) {
    for (let i = 0; i < n; i++) out[i] = values[i];
    return out;
  }
  let first = null;
  let constant = true;
  for (let i = 0; i < n; i++) {
    const v = values[i];
    if (v === null || v === undefined) continue;
    if (first === null) first = v;
    else if (v !== first) {
      constant = false;
      break;
    }
  }
  let last = 0;
  let count = 0;
  let debias = 1;
  for (let i = 0; i < n; i++) {
    const v = values[i];
    if (constant || v === null || v === undefined || !Number.isFinite(v)) {
      out[i] = v;
      continue;
    }
    last = last * weight + (1 - weight) * v;
    count++;
    debias *= weight; // weight ** count, without a pow per point
    out[i] = weight === 1 ? last : last / (1 - debias);
  }
  return out;
}

/**
 * Put several series on one x axis: the sorted union of their steps, `null` where a series has no point.
 *
 * @param {Array<{steps: number[], values: number[]}>} seriesList each with strictly increasing steps
 * @returns {{x: number[], ys: Array<Array<number|null>>}}
 */
export function alignSeries(seriesList) {
  if (seriesList.length === 0) return { x: [], ys: [] };
  const first = seriesList[0].steps;
  const same = seriesList.every(
    (s) => s.steps === first || (s.steps.length === first.length && s.steps.every((v, i) => v === first[i])),
  );
  if (same) return { x: Array.from(first), ys: seriesList.map((s) => Array.from(s.values)) };
  const x = unionSorted(seriesList.map((s) => s.steps));
  return { x, ys: seriesList.map((s) => placeOnGrid(x, s.steps, s.values)) };
}

/** `values` (at sorted `steps`, every one of them in the sorted `grid`) spread over `grid`, null elsewhere. */
export function placeOnGrid(grid, steps, values) {
  const out = new Array(grid.length).fill(null);
  let j = 0;
  for (let i = 0; i < grid.length && j < steps.length; i++) {
    if (steps[j] === grid[i]) out[i] = values[j++];
  }
  return out;
}

/** The sorted union of sorted number arrays, without duplicates. */
export function unionSorted(arrays) {
  const all = [];
  for (const a of arrays) for (const v of a) all.push(v);
  all.sort((a, b) => a - b);
  const out = [];
  for (const v of all) if (out.length === 0 || out[out.length - 1] !== v) out.push(v);
  return out;
}

/**
 * Mean and standard error of the mean of the finite numbers given.
 *
 * `se = s / sqrt(n)` with `s` the sample standard deviation (n - 1 in the denominator); `se` is NaN for fewer
 * than two numbers (one run says nothing about the spread), `mean` is NaN for none.
 *
 * @param {Array<number|null>} samples
 * @returns {{mean: number, se: number, n: number}}
 */
export function meanAndStandardError(samples) {
  let n = 0;
  let sum = 0;
  for (const v of samples) {
    if (v !== null && v !== undefined && Number.isFinite(v)) {
      n++;
      sum += v;
    }
  }
  if (n === 0) return { mean: NaN, se: NaN, n: 0 };
  const mean = sum / n;
  if (n < 2) return { mean, se: NaN, n };
  let squares = 0;
  for (const v of samples) {
    if (v !== null && v !== undefined && Number.isFinite(v)) squares += (v - mean) ** 2;
  }
  return { mean, se: Math.sqrt(squares / (n - 1)) / Math.sqrt(n), n };
}

/**
 * Values of a piecewise-linear curve at sorted `grid` points; `null` outside [first step, last step].
 *
 * @param {number[]} steps strictly increasing
 * @param {Array<number|null>} values
 * @param {number[]} grid sorted
 */
export function interpolate(steps, values, grid) {
  const out = new Array(grid.length).fill(null);
  if (steps.length === 0) return out;
  let j = 0;
  for (let i = 0; i < grid.length; i++) {
    const x = grid[i];
    if (x < steps[0] || x > steps[steps.length - 1]) continue;
    while (j < steps.length - 1 && steps[j + 1] < x) j++;
    if (steps[j] === x) {
      out[i] = values[j];
    } else if (j < steps.length - 1 && steps[j + 1] === x) {
      out[i] = values[j + 1];
    } else {
      const x0 = steps[j];
      const x1 = steps[j + 1];
      const y0 = values[j];
      const y1 = values[j + 1];
      if (y0 === null || y1 === null || !Number.isFinite(y0) || !Number.isFinite(y1)) continue;
      out[i] = y0 + ((y1 - y0) * (x - x0)) / (x1 - x0);
    }
  }
  return out;
}

/**
 * Several runs' curves aggregated on one grid (the union of their steps, thinned to at most `maxPoints`). Each
 * run counts where the grid lies within its own steps (interpolated linearly), so runs of different lengths
 * can be overlaid; `n` says how many runs each point aggregates.
 *
 * `statistic` "mean" (the default): `center` is the mean and the band ± one standard error. "iqm": `center` is
 * the interquartile mean and the band its 95% bootstrap interval at each point (as the reproduction's figures
 * draw it), from `replicates` resamples on at most 250 points by default: a band needs fewer resamples than a
 * table and no finer grid than the eye, and is recomputed on every redraw.
 *
 * @param {Array<{steps: number[], values: Array<number|null>}>} seriesList
 * @param {{maxPoints?: number, statistic?: "mean"|"iqm", replicates?: number}} [options]
 * @returns {{steps: number[], center: number[], se: number[], lower: number[], upper: number[], n: number[]}}
 */
export function aggregateSeries(seriesList, { statistic = "mean", maxPoints = statistic === "iqm" ? 250 : 1000, replicates = 200 } = {}) {
  const grid = thin(unionSorted(seriesList.map((s) => s.steps)), maxPoints);
  const columns = seriesList.map((s) => interpolate(s.steps, s.values, grid));
  const result = { steps: grid, center: [], se: [], lower: [], upper: [], n: [] };
  for (let i = 0; i < grid.length; i++) {
    const column = columns.map((c) => c[i]);
    const { mean, se, n } = meanAndStandardError(column);
    result.se.push(se);
    result.n.push(n);
    if (statistic === "iqm") {
      const { value, low, high } = n > 1 ? iqmInterval(column, { replicates }) : { value: mean, low: mean, high: mean };
      result.center.push(value);
      result.lower.push(low);
      result.upper.push(high);
    } else {
      const spread = Number.isFinite(se) ? se : 0;
      result.center.push(mean);
      result.lower.push(mean - spread);
      result.upper.push(mean + spread);
    }
  }
  return result;
}

/** At most `maxPoints` entries of a sorted array, evenly spaced by index, always keeping the last one. */
export function thin(sorted, maxPoints) {
  if (sorted.length <= maxPoints || maxPoints < 2) return sorted;
  const out = [];
  const stride = (sorted.length - 1) / (maxPoints - 1);
  for (let k = 0; k < maxPoints; k++) out.push(sorted[Math.round(k * stride)]);
  return out;
}

/**
 * Area under a curve by the trapezoidal rule (non-finite points are skipped).
 *
 * @param {number[]} steps
 * @param {Array<number|null>} values
 */
export function areaUnderCurve(steps, values) {
  let area = 0;
  let prevX = null;
  let prevY = null;
  for (let i = 0; i < steps.length; i++) {
    const y = values[i];
    if (y === null || y === undefined || !Number.isFinite(y)) continue;
    if (prevX !== null) area += ((steps[i] - prevX) * (prevY + y)) / 2;
    prevX = steps[i];
    prevY = y;
  }
  return area;
}

/**
 * The area under the curve divided by the steps it spans: the curve's average height over training, in the
 * units of the metric (a single point gives its value; no point gives NaN).
 */
export function normalizedAreaUnderCurve(steps, values) {
  const finite = [];
  for (let i = 0; i < steps.length; i++) {
    if (values[i] !== null && values[i] !== undefined && Number.isFinite(values[i])) finite.push(i);
  }
  if (finite.length === 0) return NaN;
  if (finite.length === 1) return values[finite[0]];
  const span = steps[finite[finite.length - 1]] - steps[finite[0]];
  return span > 0 ? areaUnderCurve(steps, values) / span : values[finite[finite.length - 1]];
}

/** Mean of the last `count` finite values (NaN when there is none). */
export function finalValue(values, count = 10) {
  const tail = [];
  for (let i = values.length - 1; i >= 0 && tail.length < count; i--) {
    const v = values[i];
    if (v !== null && v !== undefined && Number.isFinite(v)) tail.push(v);
  }
  if (tail.length === 0) return NaN;
  return tail.reduce((a, b) => a + b, 0) / tail.length;
}

/**
 * The value of a grouping key for a run: its sweep point's label for the key, if it has one; else `env`,
 * `method`, `helpers`, `delay`, `total_steps`, or a hyperparameter name (the run's own value, else the
 * method's default; undefined when the method has none).
 *
 * @param {object} run a RunPublic
 * @param {string} key
 * @param {Record<string, Record<string, unknown>>} [defaultsByMethod] method id -> hyperparameter -> default
 */
export function runKeyValue(run, key, defaultsByMethod = {}) {
  // A sweep run carries its grid point: the axis labels the user wrote (a helper set's name, say), and
  // null where the axis did not apply to its method.
  if (run.sweep_point && Object.hasOwn(run.sweep_point, key)) return run.sweep_point[key] ?? undefined;
  switch (key) {
    case "env":
    case "method":
    case "delay":
    case "total_steps":
      return run[key];
    case "helpers":
      return run.helpers.map((h) => `${h.name} = ${h.expression}`).join("; ") || "(none)";
    default: {
      if (run.config && Object.hasOwn(run.config, key)) return run.config[key];
      const defaults = defaultsByMethod[run.method] || {};
      return Object.hasOwn(defaults, key) ? defaults[key] : undefined;
    }
  }
}

/** A key value as the user reads it. */
export function formatKeyValue(value) {
  if (value === undefined) return "n/a";
  if (typeof value === "string") return value;
  return JSON.stringify(value);
}

/**
 * Group runs by the values of `keys`; the seed is never a key, so runs differing only in seed collapse into
 * one group. Groups keep the order of their first run; with no keys every run is in one group.
 *
 * @param {object[]} runs RunPublic objects
 * @param {string[]} keys
 * @param {Record<string, Record<string, unknown>>} [defaultsByMethod]
 * @returns {Array<{id: string, label: string, values: Record<string, unknown>, runs: object[]}>}
 */
export function groupRuns(runs, keys, defaultsByMethod = {}) {
  const usable = keys.filter((k) => k !== "seed");
  const groups = new Map();
  for (const run of runs) {
    const values = {};
    for (const key of usable) values[key] = runKeyValue(run, key, defaultsByMethod);
    const id = JSON.stringify(usable.map((k) => [k, values[k] === undefined ? null : values[k]]));
    if (!groups.has(id)) {
      const label = usable.length
        ? usable.map((k) => `${k}=${formatKeyValue(values[k])}`).join(", ")
        : "all runs";
      groups.set(id, { id, label, values, runs: [] });
    }
    groups.get(id).runs.push(run);
  }
  return [...groups.values()];
}

/** Keys whose values differ between the runs (the natural default for grouping), seed excluded. */
export function differingKeys(runs, candidateKeys, defaultsByMethod = {}) {
  return candidateKeys.filter((key) => {
    if (key === "seed") return false;
    const seen = new Set(runs.map((r) => JSON.stringify(runKeyValue(r, key, defaultsByMethod) ?? null)));
    return seen.size > 1;
  });
}

/**
 * Counts of finite values in `bins` equal-width bins over [min, max] (the last bin is closed). All-equal
 * values give one bin of width 1 centred on the value.
 *
 * @returns {{edges: number[], counts: number[], min: number, max: number, count: number}}
 */
export function histogram(values, bins = 20) {
  const finite = values.filter((v) => v !== null && v !== undefined && Number.isFinite(v));
  if (finite.length === 0) return { edges: [], counts: [], min: NaN, max: NaN, count: 0 };
  let min = Infinity;
  let max = -Infinity;
  for (const v of finite) {
    if (v < min) min = v;
    if (v > max) max = v;
  }
  if (min === max) {
    return { edges: [min - 0.5, min + 0.5], counts: [finite.length], min, max, count: finite.length };
  }
  const width = (max - min) / bins;
  const edges = Array.from({ length: bins + 1 }, (_, i) => min + i * width);
  edges[bins] = max;
  const counts = new Array(bins).fill(0);
  for (const v of finite) counts[Math.min(bins - 1, Math.floor((v - min) / width))]++;
  return { edges, counts, min, max, count: finite.length };
}

/**
 * The band of a helper weight z̄ (core.shaping.verdict.verdict_of): "keep" at z̄ ≥ bands.keep_at_least,
 * "flip" at z̄ ≤ bands.flip_at_most, "fade" in between. `bands` is the API's (GET /api/runs/{id}/helper-weights).
 */
export function verdictOf(weight, bands) {
  if (weight >= bands.keep_at_least) return "keep";
  if (weight <= bands.flip_at_most) return "flip";
  return "fade";
}

/**
 * How many seeds agree on a helper (core.shaping.verdict.seed_agreement): the consensus is the band of the
 * mean z̄ over the seeds, the agreement the number of seeds whose own verdict is that band.
 *
 * @param {{verdict: string, weight: number}[]} verdicts one per seed (runs without a verdict left out)
 * @returns {{verdict: string, weight: number, standardError: number, agreeing: number, seeds: number} | null}
 */
export function seedAgreement(verdicts, bands) {
  if (!verdicts.length) return null;
  const { mean, se } = meanAndStandardError(verdicts.map((v) => v.weight));
  const verdict = verdictOf(mean, bands);
  return {
    verdict,
    weight: mean,
    standardError: verdicts.length > 1 ? se : 0,
    agreeing: verdicts.filter((v) => v.verdict === verdict).length,
    seeds: verdicts.length,
  };
}

/**
 * Interquartile mean (core.reproduce.statistics.interquartile_mean, rliable's aggregate_iqm): the mean of the
 * finite values left after cutting floor(n/4) from each end.
 */
export function interquartileMean(values) {
  const sorted = values.filter((v) => v !== null && v !== undefined && Number.isFinite(v)).sort((a, b) => a - b);
  if (!sorted.length) return NaN;
  const cut = Math.floor(0.25 * sorted.length);
  const kept = sorted.slice(cut, sorted.length - cut);
  return kept.reduce((sum, v) => sum + v, 0) / kept.length;
}

/** A small seeded generator (mulberry32), so the same runs always show the same interval. */
function seededRandom(seed) {
  let state = seed >>> 0;
  return () => {
    state = (state + 0x6d2b79f5) >>> 0;
    let t = state;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

function percentile(sorted, q) {
  const position = (sorted.length - 1) * q;
  const below = Math.floor(position);
  const above = Math.min(sorted.length - 1, below + 1);
  return sorted[below] + (sorted[above] - sorted[below]) * (position - below);
}

/**
 * IQM over runs with its 95% bootstrap interval (the runs resampled with replacement; one task, so the
 * stratified bootstrap of core.reproduce.statistics.bootstrap_interval).
 *
 * A resample is kept as how many copies of each sorted run it drew, so its IQM is one pass over the counts
 * with no sort: the compare chart draws an interval at every point of every group on each redraw.
 *
 * @returns {{value: number, low: number, high: number, n: number}}
 */
export function iqmInterval(values, { replicates = 2000, seed = 1 } = {}) {
  const sorted = values.filter((v) => v !== null && v !== undefined && Number.isFinite(v)).sort((a, b) => a - b);
  const n = sorted.length;
  if (n === 0) return { value: NaN, low: NaN, high: NaN, n: 0 };
  const random = seededRandom(seed);
  const cut = Math.floor(0.25 * n); // as interquartileMean: the lowest and highest `cut` of n are trimmed
  const counts = new Int32Array(n);
  const estimates = new Float64Array(replicates);
  for (let r = 0; r < replicates; r++) {
    counts.fill(0);
    for (let i = 0; i < n; i++) counts[Math.floor(random() * n)] += 1;
    let rank = 0; // ranks rank .. rank + counts[j] - 1 of the resample hold sorted[j]
    let sum = 0;
    for (let j = 0; j < n && rank < n - cut; j++) {
      const inside = Math.min(rank + counts[j], n - cut) - Math.max(rank, cut);
      if (inside > 0) sum += inside * sorted[j];
      rank += counts[j];
    }
    estimates[r] = sum / (n - 2 * cut);
  }
  estimates.sort(); // a Float64Array sorts by value
  return { value: interquartileMean(sorted), low: percentile(estimates, 0.025), high: percentile(estimates, 0.975), n };
}
