// Compare (#/compare?runs=1,2,3, or #/compare?sweep=4 for every run of a sweep): overlay runs, group them by
// any config keys with seeds collapsed (a sweep: by its axes), draw each group's IQM with its 95% bootstrap
// interval (or mean +- standard error: the Statistic selector), and
// tabulate final value and area under the curve per group and per run.

import { cancelSweep, getHelperWeights, getRun, getRunMetrics, getSweep, listRuns, listSweeps } from "../api.js";
import { getDefaultsByMethod } from "../catalog.js";
import { LineChart, displayPoints, legendSwatch, scheduleRedraw, smoothingSlider } from "../charts.js";
import { COMPARE_METRICS, FINAL_POINTS, compareChartData, groupColor } from "../chartSpecs.js";
import { field, h, holdUntilReady, latestOnly, setChildren } from "../dom.js";
import { events } from "../events.js";
import { formatValue, formatWeight } from "../format.js";
import {
  aggregateSeries,
  debiasedEma,
  differingKeys,
  finalValue,
  groupRuns,
  iqmInterval,
  meanAndStandardError,
  normalizedAreaUnderCurve,
  seedAgreement,
} from "../stats.js";
import { statusBadge, verdictBadge } from "./runs.js";
import { MAX_WATCHED } from "./watch.js";

const BASE_KEYS = ["env", "method", "helpers", "delay", "total_steps"];
const VERDICT_REFRESH_MS = 10000;

/**
 * A run's series as the page holds it: `total` points at full resolution; `reduced` when the server sent a
 * reduction of them, and then the server's exact `final` value and `area` per step (undefined: the page
 * computes them from the points it has; null: no finite value). A reduced series whose summary went stale is
 * reloaded (see reloadRun).
 */
function seriesState(s) {
  if (!s) return { steps: [], values: [], reduced: false, total: 0, final: undefined, area: undefined };
  const reduced = s.points !== null && s.points !== undefined;
  const total = reduced ? s.points : s.steps.length; // points at full resolution
  return { steps: s.steps, values: s.values, reduced, total, final: reduced ? s.final : undefined, area: reduced ? s.area : undefined };
}

export async function mount(root, { query, navigate }) {
  document.title = "Compare · RewardLab";
  performance.clearMarks("compare-page:first-chart-draw"); // benchmarks/dashboard_draw.py --page compare
  performance.mark("compare-page:mount");
  const sweepId = Number(query.get("sweep"));
  if (Number.isInteger(sweepId) && sweepId > 0) {
    const page = new ComparePage(root, [], query, navigate, sweepId);
    await page.start();
    return () => page.destroy();
  }
  const ids = (query.get("runs") || "")
    .split(",")
    .map((s) => Number(s.trim()))
    .filter((n) => Number.isInteger(n) && n > 0);
  if (!ids.length) {
    await renderPicker(root, navigate);
    return undefined;
  }
  const page = new ComparePage(root, ids, query, navigate);
  await page.start();
  return () => page.destroy();
}

async function renderPicker(root, navigate) {
  const [{ data: runs }, { data: sweeps }] = await Promise.all([listRuns({ limit: 200 }), listSweeps({ limit: 50 })]);
  const chosen = new Set();
  const button = h("button", { type: "button", class: "btn btn-primary", disabled: true, onclick: () => navigate(`/compare?runs=${[...chosen].sort((a, b) => a - b).join(",")}`) }, "Compare");
  setChildren(
    root,
    h("header", { class: "page-header" }, h("div", {}, h("h1", {}, "Compare"), h("p", { class: "subtitle" }, "Pick runs to overlay, or select them on the Runs page.")), h("div", { class: "header-actions" }, button)),
    sweeps.length
      ? h(
          "section",
          { class: "card picker", "aria-label": "Sweeps" },
          h("h2", { class: "card-title" }, "Sweeps"),
          h(
            "ul",
            { class: "picker-list" },
            sweeps.map((sweep) => h("li", {}, h("a", { href: `#/compare?sweep=${sweep.id}` }, `Sweep ${sweep.id} · ${sweep.name} · ${sweep.num_runs} runs `), statusBadge(sweep.status))),
          ),
        )
      : null,
    runs.length
      ? h(
          "section",
          { class: "card picker" },
          h(
            "ul",
            { class: "picker-list" },
            runs.map((run) =>
              h(
                "li",
                {},
                h(
                  "label",
                  {},
                  h("input", {
                    type: "checkbox",
                    onchange: (e) => {
                      if (e.target.checked) chosen.add(run.id);
                      else chosen.delete(run.id);
                      button.disabled = chosen.size === 0;
                    },
                  }),
                  ` Run ${run.id} · ${run.env} · ${run.method} · seed ${run.seed} `,
                  statusBadge(run.status),
                ),
              ),
            ),
          ),
        )
      : h("p", { class: "empty-state" }, "No runs yet. ", h("a", { href: "#/new" }, "Start one.")),
  );
}

class ComparePage {
  /** "Watch side by side" for 2 to MAX_WATCHED runs of one env that the 3D viewer draws; else nothing. */
  watchLink() {
    const runs = this.runs.filter((r) => r.status === "finished" || r.status === "running");
    if (this.sweep || runs.length < 2 || runs.length > MAX_WATCHED) return null;
    if (new Set(runs.map((r) => r.env)).size !== 1) return null;
    return h("a", { class: "btn btn-secondary", href: `#/watch?runs=${runs.map((r) => r.id).join(",")}`, title: "Roll out each run's latest checkpoint and play them in 3D, side by side" }, "Watch side by side");
  }

  constructor(root, ids, query, navigate, sweepId = null) {
    this.root = root;
    this.ids = ids;
    this.sweepId = sweepId;
    this.sweep = null;
    this.query = query;
    this.navigate = navigate;
    this.metric = query.get("metric") || COMPARE_METRICS[0][0];
    this.smoothing = query.has("smoothing") ? Number(query.get("smoothing")) : 0.6;
    this.showRuns = query.get("individual") !== "0";
    this.statistic = query.get("statistic") === "mean" ? "mean" : "iqm";
    this.series = new Map(); // run id -> seriesState: {steps, values, reduced, final, area}
    this.fullResolution = false;
    this.reloads = new Map(); // run id -> its reduced series' reload, one at a time
    // The runs refetched one fetch at a time, the last after the last status event (see latestOnly).
    this.refreshRunsSoon = latestOnly(() => this.refreshRuns().catch(() => {})); // the next event tries again
    this.destroyed = false;
    this.scheduleRedraw = scheduleRedraw(() => this.redraw());
    this.verdicts = new Map(); // run id -> {byHelper: Map(name -> verdict), bands}
    this.verdictTimer = null;
    // Events that arrive while the page loads are replayed once it has (see load).
    this.liveEvents = holdUntilReady((event) => this.onEvent(event));
    this.unsubscribe = events.subscribe((event) => this.liveEvents.handle(event));
  }

  /** Every run's helper verdicts (GET /api/runs/{id}/helper-weights), for the per-group verdict table. */
  async loadVerdicts() {
    const withHelpers = this.runs.filter((run) => run.helpers.length);
    const results = await Promise.all(withHelpers.map((run) => getHelperWeights(run.id, { series: false }).catch(() => null)));
    if (this.destroyed) return;
    withHelpers.forEach((run, i) => {
      const result = results[i];
      if (!result || !result.learns_helper_weights) return;
      const byHelper = new Map(result.helpers.filter((x) => x.verdict).map((x) => [x.name, x.verdict]));
      this.verdicts.set(run.id, { byHelper, bands: result.bands });
    });
    this.scheduleRedraw();
  }

  scheduleVerdicts() {
    if (this.verdictTimer !== null) return;
    this.verdictTimer = setTimeout(() => {
      this.verdictTimer = null;
      this.loadVerdicts();
    }, VERDICT_REFRESH_MS);
  }

  async loadRuns() {
    if (this.sweepId === null) {
      const runs = await Promise.all(this.ids.map((id) => getRun(id).catch(() => null)));
      this.missing = this.ids.filter((_, i) => runs[i] === null);
      return runs.filter(Boolean);
    }
    const [sweep, runs] = await Promise.all([getSweep(this.sweepId), this.sweepRuns()]);
    this.sweep = sweep;
    this.ids = runs.map((r) => r.id);
    this.missing = [];
    return runs;
  }

  /** The sweep's runs, in one request however many there are. */
  async sweepRuns() {
    return (await listRuns({ sweep: this.sweepId, limit: 1000, sort: "id" })).data;
  }

  async start() {
    let runs;
    let defaults;
    // Runs named in the address: their series are asked for with the runs themselves.
    const fetched = this.sweepId === null ? this.fetchMetric(this.ids) : null;
    try {
      [runs, defaults] = await Promise.all([this.loadRuns(), getDefaultsByMethod()]);
    } catch (error) {
      if (this.sweepId === null) throw error;
      setChildren(this.root, h("header", { class: "page-header" }, h("h1", {}, "Compare")), h("p", { class: "empty-state", role: "alert" }, `Sweep ${this.sweepId}: ${error.message}`));
      return;
    }
    if (this.destroyed) return;
    this.runs = runs;
    this.defaults = defaults;
    const hyper = new Set();
    for (const run of this.runs) for (const key of Object.keys(run.config || {})) hyper.add(key);
    const axes = this.sweep ? this.sweep.axes.map((a) => a.name).filter((name) => name !== "seed") : [];
    this.candidateKeys = [...new Set([...axes, ...BASE_KEYS, ...[...hyper].sort()])];
    this.groupKeys = this.query.has("group")
      ? this.query.get("group").split(",").filter((k) => this.candidateKeys.includes(k))
      : this.sweep
        ? this.sweep.axes.filter((a) => a.name !== "seed" && a.values.length > 1).map((a) => a.name)
        : differingKeys(this.runs, this.candidateKeys, this.defaults);
    this.render();
    await this.loadMetric({ fetched });
    // After the first draw: the verdicts' requests would compete with the series' for the server.
    await this.loadVerdicts();
    // A short run can start and finish while the page loads: replay what arrived meanwhile, then refetch the
    // runs once the event stream is live, so that nothing missed before it connected stays stale.
    this.liveEvents.ready();
    events.whenLive().then(() => this.refreshRunsSoon());
  }

  /**
   * Every run's answer for the metric (run id -> {series}): reduced to what the chart can show (the server
   * keeps each bucket's lowest and highest point), with its final value and area under the curve computed by
   * the server at full resolution, so the tables stay exact. `full` asks for every point instead (a zoom).
   */
  async fetchMetric(ids, { full = false } = {}) {
    const request = full ? { keys: [this.metric] } : { keys: [this.metric], maxPoints: displayPoints(), finalPoints: FINAL_POINTS };
    const answers = await Promise.all(ids.map((id) => getRunMetrics(id, request).catch(() => ({ series: {} }))));
    return new Map(ids.map((id, i) => [id, answers[i]]));
  }

  /** The runs' series of the metric (fetched now, or the answers of a fetch begun earlier), then a redraw. */
  async loadMetric({ full = false, fetched = null } = {}) {
    const metric = this.metric;
    const answers = await (fetched ?? this.fetchMetric(this.runs.map((run) => run.id), { full }));
    if (this.destroyed || metric !== this.metric) return;
    this.series.clear();
    for (const run of this.runs) this.series.set(run.id, seriesState(answers.get(run.id)?.series[metric]));
    this.fullResolution = full || [...this.series.values()].every((s) => !s.reduced);
    this.redraw({ keepZoom: full });
  }

  /** One run's reduced series and exact summary again, after live points made its summary stale. */
  async reloadRun(runId) {
    const metric = this.metric;
    let result;
    try {
      result = await getRunMetrics(runId, { keys: [metric], maxPoints: displayPoints(), finalPoints: FINAL_POINTS });
    } catch {
      return; // the next live point asks again
    }
    const s = this.series.get(runId);
    if (this.destroyed || metric !== this.metric || !s || !s.reduced) return;
    const fresh = seriesState(result.series[metric]);
    // Points that arrived live after the answer stay drawn; each asked for a reload of its own, still to come.
    const last = fresh.steps.length ? fresh.steps[fresh.steps.length - 1] : -Infinity;
    s.steps.forEach((step, i) => {
      if (step > last) {
        fresh.steps.push(step);
        fresh.values.push(s.values[i]);
        fresh.total += 1;
      }
    });
    this.series.set(runId, fresh);
    this.scheduleRedraw();
  }

  /** The helpers' names over all the runs compared, each once. */
  helperNames() {
    return [...new Set(this.runs.flatMap((r) => r.helpers.map((x) => x.name)))];
  }

  metricOptions() {
    const options = [...COMPARE_METRICS];
    const helperNames = this.helperNames();
    for (const name of helperNames) {
      options.push([`shaping/helper_weight_mean/${name}`, `Helper weight z mean: ${name}`]);
      options.push([`shaping/helper_weight_flipped_fraction/${name}`, `Fraction flipped: ${name}`]);
    }
    return options;
  }

  render() {
    this.metricSelect = h("select", { id: "compare-metric" }, this.metricOptions().map(([key, label]) => h("option", { value: key }, label)));
    this.metricSelect.value = this.metric;
    this.metricSelect.addEventListener("change", () => {
      this.metric = this.metricSelect.value;
      this.syncUrl();
      this.loadMetric();
    });
    const smoothing = smoothingSlider("compare-smoothing", this.smoothing, (weight) => {
      this.smoothing = weight;
      this.scheduleRedraw();
    });
    smoothing.input.addEventListener("change", () => this.syncUrl());
    this.statisticSelect = h(
      "select",
      { id: "compare-statistic" },
      h("option", { value: "iqm" }, "IQM [95% CI]"),
      h("option", { value: "mean" }, "mean ± s.e."),
    );
    this.statisticSelect.value = this.statistic;
    this.statisticSelect.addEventListener("change", () => {
      this.statistic = this.statisticSelect.value;
      this.syncUrl();
      this.scheduleRedraw();
    });
    this.showRunsBox = h("input", { id: "compare-individual", type: "checkbox", checked: this.showRuns });
    this.showRunsBox.addEventListener("change", () => {
      this.showRuns = this.showRunsBox.checked;
      this.syncUrl();
      this.scheduleRedraw();
    });
    const groupBoxes = this.candidateKeys.map((key) => {
      const box = h("input", { type: "checkbox", id: `group-${key}`, checked: this.groupKeys.includes(key) });
      box.addEventListener("change", () => {
        this.groupKeys = this.candidateKeys.filter((k) => document.getElementById(`group-${k}`)?.checked);
        this.syncUrl();
        this.scheduleRedraw();
      });
      return h("label", { class: "check", for: box.id }, box, " ", key);
    });
    const chartBody = h("div", { class: "chart-body" });
    this.chartTitle = h("h2", { class: "card-title" });
    this.chartSubtitle = h("p", { class: "chart-subtitle" });
    this.summaryHost = h("div", { class: "table-scroll" });
    this.runsHost = h("div", { class: "table-scroll" });
    this.verdictHost = h("div", { class: "table-scroll", dataset: { slot: "verdicts" } });
    this.sweepHost = h("div", { class: "sweep-status", dataset: { sweep: this.sweepId ?? "" } });
    this.cancelSweepButton = h("button", { type: "button", class: "btn btn-danger", onclick: () => this.cancelSweep() }, "Cancel sweep");
    const title = this.sweep ? `Sweep ${this.sweep.id}: ${this.sweep.name}` : "Compare";
    const subtitle = this.sweep
      ? `${this.runs.length} runs over ${this.sweep.axes.map((a) => `${a.name} (${a.values.length})`).join(" × ")}; seeds are collapsed into their group.`
      : `${this.runs.length} run${this.runs.length === 1 ? "" : "s"}${this.missing.length ? ` (not found: ${this.missing.join(", ")})` : ""}; seeds are always collapsed into their group.`;
    setChildren(
      this.root,
      h(
        "header",
        { class: "page-header" },
        h("div", {}, h("h1", {}, title), h("p", { class: "subtitle" }, subtitle), this.sweep ? this.sweepHost : null),
        h("div", { class: "header-actions" }, this.sweep ? this.cancelSweepButton : null, this.watchLink(), h("a", { class: "btn btn-secondary", href: this.sweep ? `#/runs?tag=sweep:${this.sweep.id}` : "#/runs" }, this.sweep ? "Runs of this sweep" : "Change selection")),
      ),
      h(
        "section",
        { class: "card compare-controls" },
        field("Metric", this.metricSelect),
        h("fieldset", { class: "group-by" }, h("legend", {}, "Group by"), h("div", { class: "check-list" }, groupBoxes)),
        h("div", { class: "field" }, h("label", { for: "compare-smoothing" }, "Smoothing"), h("div", { class: "inline" }, smoothing.input, smoothing.output)),
        h("div", { class: "field" }, h("label", { class: "check", for: "compare-individual" }, this.showRunsBox, " Show individual runs")),
        field("Statistic", this.statisticSelect),
      ),
      h(
        "section",
        { class: "card chart-card wide", "aria-label": "Comparison chart", dataset: { chart: "compare" } },
        h("header", { class: "chart-header" }, this.chartTitle, this.chartSubtitle),
        chartBody,
      ),
      h("section", { class: "card" }, h("h2", { class: "card-title" }, "Summary by group"), this.summaryHost),
      h(
        "section",
        { class: "card", "aria-label": "Helper verdicts", hidden: !this.runs.some((run) => run.helpers.length) },
        h("h2", { class: "card-title" }, "Helper verdicts"),
        this.verdictHost,
      ),
      h("section", { class: "card" }, h("h2", { class: "card-title" }, "Runs"), this.runsHost),
    );
    this.chart = new LineChart(chartBody, {
      height: 320,
      ariaLabel: "Runs compared against env steps",
      emptyText: "No points yet",
      // Zooming into a reduced drawing: every point, so that the range zoomed into is drawn exactly.
      onZoom: () => {
        if (!this.fullResolution) {
          this.fullResolution = true;
          this.loadMetric({ full: true });
        }
      },
      onFirstDraw: () => {
        if (!performance.getEntriesByName("compare-page:first-chart-draw").length) {
          performance.mark("compare-page:first-chart-draw");
          performance.measure("compare-page:mount-to-first-draw", "compare-page:mount", "compare-page:first-chart-draw");
        }
      },
    });
  }

  renderSweepStatus() {
    if (!this.sweep) return;
    const counts = {};
    for (const run of this.runs) counts[run.status] = (counts[run.status] || 0) + 1;
    const active = (counts.queued || 0) + (counts.running || 0);
    setChildren(
      this.sweepHost,
      Object.entries(counts)
        .sort()
        .map(([status, n]) => h("span", { class: "sweep-count" }, statusBadge(status), ` ${n} `)),
    );
    this.cancelSweepButton.disabled = active === 0;
  }

  async cancelSweep() {
    this.cancelSweepButton.disabled = true;
    try {
      this.sweep = await cancelSweep(this.sweep.id);
    } catch (error) {
      this.cancelSweepButton.disabled = false;
      throw error;
    }
    await this.refreshRunsSoon();
  }

  syncUrl() {
    const params = new URLSearchParams({
      ...(this.sweep ? { sweep: String(this.sweep.id) } : { runs: this.ids.join(",") }),
      metric: this.metric,
      group: this.groupKeys.join(","),
      smoothing: String(this.smoothing),
    });
    if (!this.showRuns) params.set("individual", "0");
    if (this.statistic === "mean") params.set("statistic", "mean");
    history.replaceState(null, "", `#/compare?${params.toString()}`);
  }

  onEvent(event) {
    if (this.destroyed) return;
    if (event.kind === "reconnected") {
      this.refreshRunsSoon();
      this.loadMetric();
      return;
    }
    const data = event.data;
    const run = this.runs.find((r) => r.id === data.run_id);
    if (!run) return;
    if (event.kind === "metrics") {
      const s = this.series.get(run.id);
      const last = s && s.steps.length ? s.steps[s.steps.length - 1] : -Infinity;
      if (this.metric === "episode/return") {
        for (const e of data.episodes || []) {
          if (e.env_steps > last) {
            s.steps.push(e.env_steps);
            s.values.push(e.return);
            s.total += 1;
          }
        }
      } else if (s && this.metric in data.values && data.env_steps > last) {
        s.steps.push(data.env_steps);
        s.values.push(data.values[this.metric]);
        s.total += 1;
      }
      if (s && s.steps.length && s.steps[s.steps.length - 1] > last) this.summaryStale(run.id, s);
      run.env_steps = data.env_steps;
      this.scheduleVerdicts();
      this.scheduleRedraw();
    } else if (event.kind === "status") {
      run.status = data.status;
      if (data.status !== "running" && data.status !== "queued") this.loadVerdicts();
      this.scheduleRedraw();
      // The event may be a replayed, older one: the store has the last word.
      this.refreshRunsSoon();
    }
  }

  /** New points: a full series recomputes its summary itself; a reduced one asks the server again. */
  summaryStale(runId, s) {
    if (!s.reduced) return; // its summary is computed from its points at each redraw
    let reload = this.reloads.get(runId);
    if (!reload) {
      reload = latestOnly(() => this.reloadRun(runId));
      this.reloads.set(runId, reload);
    }
    reload();
  }

  async refreshRuns() {
    // A sweep's runs in one request: a status event of a 100-run sweep must not cost 100 requests.
    const runs = this.sweepId === null ? await Promise.all(this.runs.map((r) => getRun(r.id).catch(() => r))) : await this.sweepRuns();
    if (this.destroyed) return;
    this.runs = runs;
    this.scheduleRedraw();
  }

  redraw({ keepZoom = false } = {}) {
    if (this.destroyed) return;
    const label = this.metricOptions().find(([k]) => k === this.metric)?.[1] || this.metric;
    this.chartTitle.textContent = label;
    this.chartSubtitle.textContent =
      this.statistic === "mean"
        ? "Each group: mean of its runs (smoothed first), shaded ± one standard error"
        : "Each group: interquartile mean of its runs (smoothed first), shaded by its 95% bootstrap interval";
    const groups = groupRuns(this.runs, this.groupKeys, this.defaults);
    const w = this.smoothing;
    const lines = [];
    const summaries = [];
    const perRun = [];
    groups.forEach((group, g) => {
      const color = groupColor(g);
      const curves = group.runs.map((run) => {
        const s = this.series.get(run.id) || seriesState(undefined);
        return { run, steps: s.steps, raw: s.values, smooth: debiasedEma(s.values, w), final: s.final, area: s.area, total: s.total };
      });
      const withData = curves.filter((c) => c.steps.length);
      if (withData.length) {
        const agg = aggregateSeries(
          withData.map((c) => ({ steps: c.steps, values: c.smooth })),
          { statistic: this.statistic },
        );
        lines.push({ group, color, agg, curves: withData });
      }
      // The server's exact numbers where it gave them (null: none finite), else from the points held.
      const finals = curves.map((c) => (c.final !== undefined ? (c.final ?? NaN) : finalValue(c.raw, FINAL_POINTS)));
      const aucs = curves.map((c) => (c.area !== undefined ? (c.area ?? NaN) : normalizedAreaUnderCurve(c.steps, c.raw)));
      summaries.push({
        group,
        color,
        final: this.statistic === "mean" ? meanAndStandardError(finals) : iqmInterval(finals),
        auc: this.statistic === "mean" ? meanAndStandardError(aucs) : iqmInterval(aucs),
        seeds: group.runs.map((r) => r.seed),
      });
      curves.forEach((c, i) => perRun.push({ run: c.run, group, color, final: finals[i], auc: aucs[i], points: c.total }));
    });
    this.chart.setData(compareChartData(lines, { showRuns: this.showRuns }), { keepZoom });
    this.renderSummary(summaries);
    this.renderVerdicts(groups);
    this.renderRuns(perRun);
    this.renderSweepStatus();
  }

  renderSummary(summaries) {
    const iqm = this.statistic === "iqm";
    const pm = (stat) => {
      if (stat.n === 0) return "–";
      if (iqm) return stat.n > 1 ? `${formatValue(stat.value)} [${formatValue(stat.low)}, ${formatValue(stat.high)}]` : formatValue(stat.value);
      return Number.isFinite(stat.se) ? `${formatValue(stat.mean)} ± ${formatValue(stat.se, 2)}` : formatValue(stat.mean);
    };
    const over = iqm ? "the interquartile mean over runs with its 95% bootstrap interval" : "mean ± standard error over runs";
    const label = iqm ? "IQM [95% CI]" : "mean ± s.e.";
    setChildren(
      this.summaryHost,
      h(
        "table",
        { class: "data-table summary-table" },
        h(
          "thead",
          {},
          h(
            "tr",
            {},
            h("th", { scope: "col" }, "Group"),
            h("th", { scope: "col", class: "numeric" }, "Runs"),
            h("th", { scope: "col" }, "Seeds"),
            h("th", { scope: "col", class: "numeric", title: `Mean of each run's last ${FINAL_POINTS} points, then ${over}` }, `Final (${label})`),
            h("th", { scope: "col", class: "numeric", title: `Area under each run's curve divided by the steps it spans (the curve's average), then ${over}` }, `AUC / steps (${label})`),
          ),
        ),
        h(
          "tbody",
          {},
          summaries.map((s) =>
            h(
              "tr",
              {},
              h("td", {}, legendSwatch(s.color), " ", s.group.label),
              h("td", { class: "numeric" }, String(s.group.runs.length)),
              h("td", {}, s.seeds.join(", ")),
              h("td", { class: "numeric" }, pm(s.final)),
              h("td", { class: "numeric" }, pm(s.auc)),
            ),
          ),
        ),
      ),
      h(
        "p",
        { class: "muted small" },
        `Final: mean of each run's last ${FINAL_POINTS} raw points. AUC: trapezoidal area under the raw curve divided by the env steps it spans. `,
        iqm
          ? "IQM: the mean of the middle 50% of the group's runs (robust to one outlier seed); the interval is the 2.5-97.5 percentile of the IQM over 2,000 bootstrap resamples of the runs (Agarwal et al. 2021)."
          : "s.e.: standard error over the group's runs (n − 1 in the variance).",
      ),
    );
  }

  /** Per group and helper: the consensus of its seeds (band of their mean z̄) and how many seeds agree. */
  renderVerdicts(groups) {
    const helperNames = this.helperNames();
    if (!helperNames.length) return;
    const rule = [...this.verdicts.values()][0]?.bands;
    const cell = (group, name) => {
      const verdicts = group.runs.map((run) => this.verdicts.get(run.id)?.byHelper.get(name)).filter(Boolean);
      const bands = group.runs.map((run) => this.verdicts.get(run.id)?.bands).find(Boolean);
      const agreement = bands ? seedAgreement(verdicts, bands) : null;
      if (!agreement) return h("td", { class: "muted" }, "–");
      const spread = agreement.seeds > 1 ? ` ± ${agreement.standardError.toFixed(2)}` : "";
      return h(
        "td",
        { class: "verdict-cell", dataset: { verdict: agreement.verdict } },
        verdictBadge(agreement.verdict),
        ` ${agreement.agreeing}/${agreement.seeds} seeds`,
        h("span", { class: "muted small" }, ` · z̄ ${formatWeight(agreement.weight)}${spread}`),
      );
    };
    setChildren(
      this.verdictHost,
      h(
        "table",
        { class: "data-table verdict-table" },
        h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Group"), helperNames.map((name) => h("th", { scope: "col" }, name)))),
        h("tbody", {}, groups.map((group, g) => h("tr", {}, h("td", {}, legendSwatch(groupColor(g)), " ", group.label), helperNames.map((name) => cell(group, name))))),
      ),
      h(
        "p",
        { class: "muted small" },
        rule ? `Each seed's verdict reads its mean z over the last ${Math.round(rule.window_fraction * 100)} % of its outer steps: keep at z̄ ≥ ${rule.keep_at_least}, flip at z̄ ≤ ${String(rule.flip_at_most).replace("-", "−")}, fade in between. ` : "",
        "The group's verdict is the band of its seeds' mean z̄ (± standard error); the count says how many seeds agree. Methods that do not learn helper weights show –.",
      ),
    );
  }

  renderRuns(perRun) {
    setChildren(
      this.runsHost,
      h(
        "table",
        { class: "data-table" },
        h(
          "thead",
          {},
          h(
            "tr",
            {},
            ["Run", "Status", "Group", "Seed"].map((t) => h("th", { scope: "col" }, t)),
            ["Points", "Final", "AUC / steps"].map((t) => h("th", { scope: "col", class: "numeric" }, t)),
          ),
        ),
        h(
          "tbody",
          {},
          perRun.map((r) =>
            h(
              "tr",
              {},
              h("td", {}, h("a", { href: `#/runs/${r.run.id}` }, `Run ${r.run.id}`)),
              h("td", {}, statusBadge(r.run.status)),
              h("td", {}, legendSwatch(r.color), " ", r.group.label),
              h("td", {}, String(r.run.seed)),
              h("td", { class: "numeric" }, String(r.points)),
              h("td", { class: "numeric" }, formatValue(r.final)),
              h("td", { class: "numeric" }, formatValue(r.auc)),
            ),
          ),
        ),
      ),
    );
  }

  destroy() {
    this.destroyed = true;
    this.unsubscribe();
    clearTimeout(this.verdictTimer);
    this.scheduleRedraw.cancel();
    if (this.chart) this.chart.destroy();
  }
}

