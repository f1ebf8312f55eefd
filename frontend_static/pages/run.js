// Run page (#/runs/<id>): live charts from the event stream, the learned helper weights z with their 10-90 %
// band and flipped fraction, gamma_phi, the bonus f, losses and speed; a smoothing control with the raw
// curves faint underneath; cancel, delete, CSV download, the run's config, helpers, tags and notes.

import {
  ApiError,
  cancelRun,
  resumeRun,
  createRollout,
  deleteRun,
  getRollout,
  getEnv,
  getHelperWeights,
  getRun,
  getRunMetrics,
  rolloutUrls,
  runMetricsCsvUrl,
  updateRun,
} from "../api.js";
import { getDefaultsByMethod } from "../catalog.js";
import { LineChart, displayPoints, scheduleRedraw, smoothingSlider } from "../charts.js";
import { EPISODE_RETURN, PRIMARY_RETURN, runChartData, runChartSpecs, specKeys } from "../chartSpecs.js";
import { field, h, holdUntilReady, latestOnly, nextPaint, setChildren } from "../dom.js";
import { events } from "../events.js";
import { formatDateTime, formatDuration, formatSteps, formatValue, formatWeight } from "../format.js";
import { progressBar, statusBadge, verdictBadge } from "./runs.js";
import { ZMapPanel } from "./zMapPanel.js";

const SMOOTHING_KEY = "rewardlab.smoothing";
const ACTIVE = new Set(["queued", "running"]);
const ROLLOUT_POLL_MS = 250;
const VERDICT_REFRESH_MS = 5000;
const VERDICT_WORDS = {
  keep: "Keep: the learner uses it at least at half its written weight",
  fade: "Fade: the learner has turned it (nearly) off",
  flip: "Flip: the learner reverses it: it hurts the primary return as written",
};
const VIEWER_LABEL = "Open 3D view";

export async function mount(root, { params, navigate }) {
  performance.clearMarks("run-page:first-chart-draw");
  performance.mark("run-page:mount");
  const page = new RunPage(root, Number(params.id), navigate);
  await page.start();
  return () => page.destroy();
}

class RunPage {
  constructor(root, runId, navigate) {
    this.root = root;
    this.runId = runId;
    this.navigate = navigate;
    this.series = new Map();
    this.loadedUpTo = -1;
    this.refreshRunLatest = latestOnly(() => this.refreshRun()); // a getRun begun before an event never answers last
    this.charts = new Map();
    this.scheduleRedraw = scheduleRedraw(() => this.redraw());
    this.destroyed = false;
    this.smoothing = readSmoothing();
    this.verdictHosts = new Map();
    this.verdictTimer = null;
    this.verdictFetchedAt = 0;
    // Events that arrive while the page loads are replayed once it has (see load).
    this.liveEvents = holdUntilReady((event) => this.onEvent(event));
    this.unsubscribe = events.subscribe((event) => this.liveEvents.handle(event));
  }

  async start() {
    document.title = `Run ${this.runId} · RewardLab`;
    // Only the series the charts draw (not the per-episode ones, nor diagnostics no chart shows), each
    // reduced to what the widest chart can show (2 points per pixel column); the full resolution follows.
    // The charts every run has are asked for with the run itself; its helpers' charts once it names them.
    const firstPaint = { maxPoints: displayPoints() };
    const baseKeys = runChartSpecs([]).flatMap(specKeys);
    let run;
    let metrics;
    let defaults;
    try {
      [run, defaults, metrics] = await Promise.all([getRun(this.runId), getDefaultsByMethod(), getRunMetrics(this.runId, { keys: baseKeys, ...firstPaint })]);
    } catch (error) {
      if (error instanceof ApiError && error.status === 404) {
        setChildren(
          this.root,
          h("h1", {}, `Run ${this.runId}`),
          h("p", { class: "empty-state" }, "This run does not exist (it may have been deleted). ", h("a", { href: "#/runs" }, "Back to the runs.")),
        );
        return;
      }
      throw error;
    }
    if (this.destroyed) return;
    performance.mark("run-page:data-loaded");
    this.run = run;
    this.defaults = defaults[run.method] || {};
    this.ingestMetrics(metrics);
    this.render();
    this.redraw({ only: "return" }); // the first paint: nothing else is built before it
    await nextPaint();
    if (this.destroyed) return;
    this.showBelowCharts();
    const keys = this.specs.flatMap(specKeys);
    const helperKeys = keys.filter((key) => !baseKeys.includes(key));
    const answers = [metrics];
    if (helperKeys.length) {
      let helperMetrics = null;
      try {
        helperMetrics = await getRunMetrics(this.runId, { keys: helperKeys, ...firstPaint });
      } catch {
        // drawn once the full resolution arrives, or at the next page load
      }
      if (this.destroyed) return;
      if (helperMetrics) {
        this.ingestMetrics(helperMetrics);
        answers.push(helperMetrics);
      }
    }
    // Live points are held until every series is loaded, so none lands before its history.
    this.liveEvents.ready();
    this.scheduleRedraw();
    // The answers above may predate the event stream (index.html asks for them while the page loads): once
    // the stream is live, one more request brings what a run still training stored in between.
    if (ACTIVE.has(this.run.status)) events.whenLive().then(() => this.destroyed || this.refresh());
    if (answers.some((answer) => Object.values(answer.series).some((s) => s.points !== null && s.points !== undefined))) {
      this.loadFullResolution(keys);
    }
    this.refreshVerdicts();
    this.describeViewer();
    this.zMap.start();
  }

  /** Replace the first paint's reduced series by every point, so zoom and smoothing see all of them. */
  async loadFullResolution(keys) {
    let full;
    try {
      full = await getRunMetrics(this.runId, { keys });
    } catch {
      return; // the reduced series stay drawn; reloading the page asks again
    }
    if (this.destroyed) return;
    const drawn = this.series;
    this.series = new Map();
    this.ingestMetrics(full);
    // Then what was drawn: only its points newer than the answer (those that arrived live) are added.
    this.ingestMetrics({ series: Object.fromEntries(drawn) });
    this.scheduleRedraw();
  }

  /** Say before any rollout how the viewer draws this env; with no scene, the button is off and says why. */
  async describeViewer() {
    let viewer;
    try {
      ({ viewer } = await getEnv(this.run.env));
    } catch {
      return; // the button stays; a refused rollout says why when clicked
    }
    if (this.destroyed || !viewer) return;
    this.viewerScene = viewer.scene;
    if (viewer.scene === null) {
      this.viewerButton.disabled = true;
      this.viewerButton.title = viewer.reason;
      setChildren(this.rolloutLinks, viewer.reason.charAt(0).toUpperCase() + viewer.reason.slice(1) + ".");
      this.rolloutLinks.dataset.testid = "no-3d-view";
      this.rolloutLinks.hidden = false;
    } else if (viewer.scene === "frames") {
      this.viewerButton.title =
        "Roll out the latest checkpoint (seed 0) and watch the frames the env's own renderer draws " +
        "beside the reward panels, in a new tab";
    }
  }

  /** The step of a series' newest point (-Infinity when it has none). */
  lastStep(key) {
    const s = this.series.get(key);
    return s && s.steps.length ? s.steps[s.steps.length - 1] : -Infinity;
  }

  ingestMetrics(metrics) {
    for (const [key, s] of Object.entries(metrics.series)) {
      const existing = this.series.get(key);
      if (!existing) this.series.set(key, { steps: s.steps, values: s.values });
      else {
        const last = this.lastStep(key);
        s.steps.forEach((step, i) => {
          if (step > last) {
            existing.steps.push(step);
            existing.values.push(s.values[i]);
          }
        });
      }
    }
    if (metrics.last_step !== null && metrics.last_step !== undefined) {
      this.loadedUpTo = Math.max(this.loadedUpTo, metrics.last_step);
    }
  }

  /** Forget every point after ``step`` (a resumed run records them again). */
  truncateAfter(step) {
    for (const s of this.series.values()) {
      let keep = s.steps.length;
      while (keep > 0 && s.steps[keep - 1] > step) keep -= 1;
      s.steps.length = keep;
      s.values.length = keep;
    }
    this.loadedUpTo = Math.min(this.loadedUpTo, step);
    this.scheduleRedraw();
  }

  push(key, step, value) {
    let s = this.series.get(key);
    if (!s) {
      s = { steps: [], values: [] };
      this.series.set(key, s);
    }
    s.steps.push(step);
    s.values.push(value);
  }

  // --- layout -------------------------------------------------------------------------------------------

  render() {
    const run = this.run;
    this.title = h("h1", {}, `Run ${run.id}`);
    this.badgeHost = h("span", { class: "badge-host" });
    this.progressHost = h("div", { class: "run-progress" });
    this.cancelButton = h("button", { type: "button", class: "btn btn-secondary", onclick: () => this.cancel() }, "Cancel run");
    this.deleteButton = h("button", { type: "button", class: "btn btn-danger", onclick: () => this.confirmDelete() }, "Delete run");
    // An interrupted or failed service run (its worker was lost) continues from its newest checkpoint.
    this.resumeButton = h("button", { type: "button", class: "btn btn-primary", hidden: true, onclick: () => this.resume() }, "Resume run");
    // The 3D rollout viewer: rolls out the latest checkpoint (seed 0) in the service's rollout worker, then
    // opens the live viser viewer in a new tab; links to the rollout's .viser recording appear below.
    this.viewerButton = h(
      "button",
      {
        type: "button",
        class: "btn btn-secondary",
        id: "open-3d-view",
        dataset: { slot: "rollout-viewer" },
        title: "Roll out the latest checkpoint (seed 0) and watch it in the 3D viewer, in a new tab",
        onclick: () => this.openViewer(),
      },
      VIEWER_LABEL,
    );
    this.rolloutLinks = h("p", { class: "rollout-links muted small", role: "status", hidden: true });
    this.actionError = h("p", { class: "field-error", role: "alert", hidden: true });
    this.errorBox = h("div", { class: "run-error", role: "alert", hidden: true });
    this.warningBox = h("div", { class: "run-warning", role: "alert", hidden: true, "data-testid": "run-warnings" });
    this.statsHost = h("dl", { class: "stat-strip" });

    const smoothing = smoothingSlider("smoothing", this.smoothing, (weight) => {
      this.smoothing = weight;
      writeSmoothing(weight);
      this.scheduleRedraw();
    });

    this.chartGrid = h("div", { class: "chart-grid" });
    // The map of a helper's z over two state variables, for methods that learn helper weights.
    this.zMap = new ZMapPanel(run);
    this.specs = runChartSpecs(run.helpers.map((x) => x.name));
    for (const spec of this.specs) {
      const body = h("div", { class: "chart-body" });
      const verdictHost = spec.helper ? h("div", { class: "verdict-host", dataset: { verdict: spec.helper }, role: "status" }) : null;
      if (verdictHost) this.verdictHosts.set(spec.helper, verdictHost);
      const card = h(
        "section",
        { class: `card chart-card${spec.wide ? " wide" : ""}`, "aria-label": spec.title, dataset: { chart: spec.id }, hidden: !spec.always },
        h("header", { class: "chart-header" }, h("h2", { class: "card-title" }, spec.title), spec.subtitle ? h("p", { class: "chart-subtitle" }, spec.subtitle) : null, verdictHost),
        body,
      );
      this.chartGrid.append(card);
      const chart = new LineChart(body, {
        height: spec.height ?? 200,
        rightScale: spec.rightScale,
        ariaLabel: `${spec.title} against env steps`,
        emptyText: spec.always ? "Waiting for the first episodes…" : "No data",
        onFirstDraw:
          spec.id === "return"
            ? () => {
                performance.mark("run-page:first-chart-draw");
                performance.measure("run-page:mount-to-first-draw", "run-page:mount", "run-page:first-chart-draw");
              }
            : undefined,
      });
      this.charts.set(spec.id, { spec, chart, card });
    }

    this.deleteDialog = h(
      "dialog",
      { class: "dialog", "aria-label": "Delete run" },
      h(
        "form",
        { method: "dialog" },
        h("h2", { class: "card-title" }, `Delete run ${run.id}?`),
        h("p", {}, "Its metrics, events and checkpoints are removed for good."),
        h(
          "div",
          { class: "dialog-actions" },
          h("button", { type: "button", class: "btn btn-secondary", onclick: () => this.deleteDialog.close() }, "Keep it"),
          h("button", { type: "button", class: "btn btn-danger", onclick: () => this.delete() }, "Delete"),
        ),
      ),
    );

    this.tagsInput = h("input", { id: "run-tags", type: "text", value: run.tags.join(", ") });
    this.notesInput = h("textarea", { id: "run-notes", rows: "3" });
    this.notesInput.value = run.notes;
    this.labelStatus = h("span", { class: "muted small", role: "status" });
    this.detailsHost = h("dl", { class: "details-list" });
    this.configHost = h("div", { class: "config-table-host" });
    this.provenanceHost = h("p", { class: "muted small provenance", "data-testid": "provenance" });

    setChildren(
      this.root,
      h(
        "header",
        { class: "page-header run-header" },
        h(
          "div",
          { class: "run-title" },
          h("div", { class: "title-line" }, this.title, this.badgeHost),
          h("p", { class: "subtitle" }, `${run.env} · ${run.method} · seed ${run.seed}${run.delay ? ` · delay ${run.delay}` : ""}`),
        ),
        h(
          "div",
          { class: "header-actions" },
          this.viewerButton,
          // Edit and rerun: the new-run form, filled with this run's settings (it fetches the run itself).
          h("a", { class: "btn btn-secondary", href: `#/new?clone=${run.id}`, title: "Open the new-run form filled with this run's settings" }, "Clone run"),
          h("a", { class: "btn btn-secondary", href: runMetricsCsvUrl(run.id), download: `run-${run.id}-metrics.csv` }, "Download CSV"),
          this.resumeButton,
          this.cancelButton,
          this.deleteButton,
        ),
      ),
      this.actionError,
      this.rolloutLinks,
      this.errorBox,
      this.warningBox,
      h("section", { class: "card run-overview" }, this.progressHost, this.statsHost),
      h(
        "div",
        { class: "toolbar" },
        h("label", { for: "smoothing" }, "Smoothing"),
        smoothing.input,
        smoothing.output,
        h("span", { class: "muted small" }, "de-biased EMA (TensorBoard's); raw curves faint underneath · drag to zoom, double-click to reset"),
      ),
      this.chartGrid,
      this.deleteDialog,
    );
    // Below the charts: attached after the first paint (showBelowCharts), so that paint lays out only the
    // header and the charts, and reading the run's dates in the user's locale (which loads ICU's data, tens
    // of ms in a new tab) waits for it too.
    this.belowCharts = [
      this.zMap.element,
      h(
        "div",
        { class: "run-info-grid" },
        h("section", { class: "card" }, h("h2", { class: "card-title" }, "Helpers"), this.helpersBlock()),
        h("section", { class: "card" }, h("h2", { class: "card-title" }, "Configuration"), this.configHost, this.provenanceHost),
        h(
          "section",
          { class: "card" },
          h("h2", { class: "card-title" }, "Tags and notes"),
          h(
            "form",
            { class: "labels-form", onsubmit: (e) => this.saveLabels(e) },
            field("Tags", this.tagsInput, { hint: "Comma-separated." }),
            field("Notes", this.notesInput),
            h("div", { class: "form-actions" }, h("button", { type: "submit", class: "btn btn-secondary" }, "Save tags and notes"), this.labelStatus),
          ),
          h("h3", { class: "section-title" }, "Details"),
          this.detailsHost,
        ),
      ),
    ];
    this.renderConfig();
    this.renderStatus();
  }

  /** The helpers, the configuration, the labels, the details and the z map, under the charts. */
  showBelowCharts() {
    if (this.belowChartsShown) return;
    this.belowChartsShown = true;
    this.chartGrid.after(...this.belowCharts);
    this.renderDetails();
  }

  /** What trained the run (its worker records it at the start): device, versions, git commit. */
  renderProvenance() {
    const p = this.run.provenance;
    if (!p) {
      setChildren(this.provenanceHost, this.run.resolved_config ? "Trained by: not started yet." : "");
      return;
    }
    const versions = ["rewardlab", "torch", "gymnasium", "mujoco"].map((name) => `${name} ${p.versions[name] ?? "?"}`);
    const commit = p.git_commit ? `commit ${p.git_commit.slice(0, 10)}${p.git_commit.endsWith("+dirty") ? " (with uncommitted changes)" : ""}` : "no git commit (installed package)";
    setChildren(this.provenanceHost, `Trained on ${p.device} by ${versions.join(", ")}, Python ${p.versions.python}; ${commit}.`);
  }

  helpersBlock() {
    if (!this.run.helpers.length) return h("p", { class: "muted" }, "No helper rewards: the agent trains on the primary reward.");
    this.fixedWeightHosts = new Map(this.run.helpers.map((x) => [x.name, h("span", { class: "muted small fixed-weight" })]));
    return h(
      "ul",
      { class: "helper-list" },
      this.run.helpers.map((x) =>
        h("li", {}, h("span", { class: "helper-name" }, x.name), this.fixedWeightHosts.get(x.name), h("code", { class: "expression" }, x.expression)),
      ),
    );
  }

  renderConfig() {
    const run = this.run;
    const rows = [
      ["total_steps", run.total_steps, null],
      ["seed", run.seed, null],
      ["delay", run.delay, null],
      ...(run.resolved_config ? [["device", run.resolved_config.device, null]] : []),
    ];
    const names = new Set([...Object.keys(this.defaults), ...Object.keys(run.config)]);
    const changed = [];
    const unchanged = [];
    for (const name of names) {
      const value = Object.hasOwn(run.config, name) ? run.config[name] : this.defaults[name];
      const isChanged = Object.hasOwn(run.config, name) && JSON.stringify(run.config[name]) !== JSON.stringify(this.defaults[name]);
      (isChanged ? changed : unchanged).push([name, value, isChanged ? this.defaults[name] : undefined]);
    }
    const table = (items) =>
      h(
        "table",
        { class: "config-table" },
        h("tbody", {}, items.map(([name, value, def]) =>
          h(
            "tr",
            { class: def !== undefined && def !== null ? "changed" : "" },
            h("th", { scope: "row" }, h("code", {}, name)),
            h("td", {}, showValue(value), def !== undefined && def !== null ? h("span", { class: "muted small" }, ` (default ${showValue(def)})`) : null),
          ),
        )),
      );
    setChildren(
      this.configHost,
      table([...rows, ...changed]),
      unchanged.length ? h("details", { class: "config-defaults" }, h("summary", {}, `${unchanged.length} hyperparameters at their defaults`), table(unchanged)) : null,
    );
  }

  renderStatus() {
    const run = this.run;
    this.renderProvenance();
    setChildren(this.badgeHost, statusBadge(run.status));
    setChildren(this.progressHost, progressBar(run));
    this.cancelButton.disabled = !ACTIVE.has(run.status) || run.cancel_requested;
    this.cancelButton.textContent = run.cancel_requested && ACTIVE.has(run.status) ? "Cancelling…" : "Cancel run";
    this.resumeButton.hidden = !((run.status === "interrupted" || run.status === "failed") && run.source === "api");
    this.resumeButton.disabled = false;
    const warnings = run.warnings || [];
    this.warningBox.hidden = !warnings.length;
    if (warnings.length) {
      setChildren(this.warningBox, h("strong", {}, "Broken helper: "), warnings.length === 1 ? warnings[0] : h("ul", {}, warnings.map((w) => h("li", {}, w))));
    }
    if (run.error) {
      setChildren(this.errorBox, h("strong", {}, `Run ${run.status}: `), run.error);
      this.errorBox.hidden = false;
    } else this.errorBox.hidden = true;
    const s = run.summary;
    const stat = (label, value, title) => h("div", { class: "stat", title }, h("dt", {}, label), h("dd", {}, value));
    setChildren(
      this.statsHost,
      stat("Latest return", formatValue(s.latest_return)),
      stat("Final return", formatValue(s.final_return), "Mean primary return of the run's last 20 episodes, once it finished"),
      stat("Episodes", String(s.episodes ?? 0)),
      stat("Steps/s", s.steps_per_second ? formatSteps(s.steps_per_second) : "–"),
      stat("Elapsed", formatDuration(s.elapsed_seconds)),
      run.status === "running" ? stat("Left", formatDuration(run.eta_seconds)) : null,
      stat("Iteration", String(run.iteration)),
    );
    this.renderDetails();
  }

  renderDetails() {
    if (!this.belowChartsShown) return;
    const run = this.run;
    const detail = (label, value) => [h("dt", {}, label), h("dd", {}, value)];
    setChildren(
      this.detailsHost,
      detail("Created", formatDateTime(run.created_at)),
      detail("Started", formatDateTime(run.started_at)),
      detail("Finished", formatDateTime(run.finished_at)),
      detail("Source", run.source),
      run.worker_pid ? detail("Worker", `pid ${run.worker_pid}`) : null,
      run.resumes ? detail("Resumed", `${run.resumes}× from a checkpoint`) : null,
      run.run_dir ? detail("Folder", run.run_dir) : null,
    );
  }

  // --- live data ----------------------------------------------------------------------------------------

  onEvent(event) {
    if (this.destroyed || this.deleting) return;
    if (event.kind === "reconnected") {
      this.refresh();
      return;
    }
    const data = event.data;
    if (data.run_id !== this.runId) return;
    switch (event.kind) {
      case "metrics": {
        // Each series takes the points newer than its own last one: the first paint's series come in answers
        // of different moments, so a point can be in one answer and missing from another.
        for (const [key, value] of Object.entries(data.values)) {
          if (data.env_steps > this.lastStep(key)) this.push(key, data.env_steps, value);
        }
        const returnsUpTo = this.lastStep(EPISODE_RETURN);
        const lengthsUpTo = this.lastStep("episode/length");
        for (const episode of data.episodes || []) {
          if (episode.env_steps > returnsUpTo) this.push(EPISODE_RETURN, episode.env_steps, episode.return);
          if (episode.env_steps > lengthsUpTo) this.push("episode/length", episode.env_steps, episode.length);
        }
        this.scheduleRedraw();
        this.loadedUpTo = Math.max(this.loadedUpTo, data.env_steps);
        if (data.env_steps <= (this.run.env_steps ?? -1)) return; // the run as fetched already counts it
        this.scheduleVerdicts();
        this.zMap?.refreshCheckpoints();
        Object.assign(this.run, {
          env_steps: data.env_steps,
          iteration: data.iteration,
          summary: {
            ...this.run.summary,
            latest_return: data.values[PRIMARY_RETURN] ?? this.run.summary.latest_return,
            steps_per_second: data.values["time/steps_per_second"] ?? this.run.summary.steps_per_second,
            elapsed_seconds: data.values["time/elapsed_seconds"] ?? this.run.summary.elapsed_seconds,
            episodes: (this.run.summary.episodes ?? 0) + (data.episodes || []).length,
          },
        });
        this.renderStatus();
        break;
      }
      case "status":
        this.run.status = data.status;
        this.run.error = data.error;
        this.renderStatus();
        if (!ACTIVE.has(data.status) || data.status === "running") this.refreshRunSoon();
        if (!ACTIVE.has(data.status)) this.refreshVerdicts();
        if (!ACTIVE.has(data.status)) this.zMap?.refreshCheckpoints({ force: true });
        break;
      case "resumed":
        // The store dropped the points after the checkpoint the run resumes from: drop them here too.
        this.truncateAfter(data.from_step);
        this.refresh();
        break;
      case "updated":
        this.run.tags = data.tags;
        this.run.notes = data.notes;
        if (document.activeElement !== this.tagsInput) this.tagsInput.value = data.tags.join(", ");
        if (document.activeElement !== this.notesInput) this.notesInput.value = data.notes;
        break;
      case "deleted":
        setChildren(this.root, h("h1", {}, `Run ${this.runId}`), h("p", { class: "empty-state" }, "This run was deleted. ", h("a", { href: "#/runs" }, "Back to the runs.")));
        this.destroy();
        break;
      default:
        break;
    }
  }

  // --- verdicts -------------------------------------------------------------------------------------------

  /** Refetch the verdicts at most every VERDICT_REFRESH_MS while metrics arrive. */
  scheduleVerdicts() {
    if (!this.verdictHosts.size || this.verdictTimer !== null) return;
    const wait = Math.max(0, this.verdictFetchedAt + VERDICT_REFRESH_MS - Date.now());
    this.verdictTimer = setTimeout(() => {
      this.verdictTimer = null;
      this.refreshVerdicts();
    }, wait);
  }

  async refreshVerdicts() {
    if (!this.verdictHosts.size || this.destroyed) return;
    this.verdictFetchedAt = Date.now();
    let weights;
    try {
      weights = await getHelperWeights(this.runId);
    } catch {
      return; // the next metrics event tries again
    }
    if (this.destroyed) return;
    for (const helper of weights.helpers) {
      const host = this.verdictHosts.get(helper.name);
      if (host) setChildren(host, verdictLine(helper.verdict, weights));
    }
    if (weights.fixed_helper_weight !== null && weights.fixed_helper_weight !== undefined) {
      for (const host of this.fixedWeightHosts?.values() ?? []) host.textContent = ` · fixed weight ${weights.fixed_helper_weight} (not learned)`;
    }
  }

  /** Refetch the run shortly (a deletion's "deleted" event follows its status event: then nothing to fetch). */
  refreshRunSoon() {
    clearTimeout(this.refreshTimer);
    this.refreshTimer = setTimeout(() => this.refreshRunLatest(), 200);
  }

  async refreshRun() {
    if (this.destroyed || this.deleting) return;
    try {
      const run = await getRun(this.runId);
      if (this.destroyed) return;
      this.run = run;
      this.renderStatus();
    } catch {
      // the next event or reconnect tries again
    }
  }

  /** After a reconnect: the run, and every metric point newer than what is shown. */
  async refresh() {
    try {
      const keys = this.specs.flatMap(specKeys);
      const [run, metrics] = await Promise.all([
        getRun(this.runId),
        getRunMetrics(this.runId, { keys, after: this.loadedUpTo }),
      ]);
      if (this.destroyed) return;
      this.run = run;
      this.ingestMetrics(metrics);
      this.renderStatus();
      this.scheduleRedraw();
    } catch {
      // still down; the stream reconnects again
    }
  }

  /** Every chart from the points loaded (`only`: that chart alone). */
  redraw({ only } = {}) {
    if (this.destroyed) return;
    for (const { spec, chart, card } of this.charts.values()) {
      if (only && spec.id !== only) continue;
      const data = runChartData(spec, this.series, this.smoothing);
      card.hidden = !data && !spec.always;
      if (data) chart.setData(data);
      else if (spec.always) chart.setData({ x: [], series: [] });
    }
  }

  // --- actions ------------------------------------------------------------------------------------------

  async cancel() {
    this.actionError.hidden = true;
    this.cancelButton.disabled = true;
    try {
      this.run = await cancelRun(this.runId);
      this.renderStatus();
    } catch (error) {
      this.showActionError(error);
      this.renderStatus();
    }
  }

  async resume() {
    this.actionError.hidden = true;
    this.resumeButton.disabled = true;
    try {
      this.run = await resumeRun(this.runId);
      this.truncateAfter(this.run.env_steps);
      this.renderStatus();
    } catch (error) {
      this.showActionError(error);
      this.renderStatus();
    }
  }

  /** POST a rollout of the latest checkpoint, poll until it is ready, then open the viewer in a new tab. */
  async openViewer() {
    this.actionError.hidden = true;
    // Opened now, inside the click, so no popup blocker stops it; it is pointed at the viewer once ready.
    const tab = window.open("", "_blank");
    this.viewerButton.disabled = true;
    this.viewerButton.textContent = "Rolling out…";
    try {
      let rollout = await createRollout(this.runId, { checkpoint: "latest", seed: 0 });
      while (rollout.status === "pending" || rollout.status === "running") {
        await new Promise((resolve) => setTimeout(resolve, ROLLOUT_POLL_MS));
        if (this.destroyed) {
          tab?.close();
          return;
        }
        rollout = await getRollout(this.runId, rollout.id);
      }
      if (rollout.status !== "ready") throw new Error(`The rollout failed: ${rollout.error ?? rollout.status}`);
      const urls = rolloutUrls(rollout);
      if (tab) tab.location.href = urls.viewer;
      else window.open(urls.viewer, "_blank");
      this.showRolloutLinks(rollout, urls);
    } catch (error) {
      tab?.close();
      this.showActionError(error);
    } finally {
      this.viewerButton.disabled = this.viewerScene === null;
      this.viewerButton.textContent = VIEWER_LABEL;
    }
  }

  showRolloutLinks(rollout, urls) {
    setChildren(
      this.rolloutLinks,
      `Rollout ${rollout.id}: checkpoint at ${formatSteps(rollout.checkpoint_step)} steps, seed ${rollout.seed}, `,
      `${rollout.num_steps} steps, return ${formatValue(rollout.episode_return)} · `,
      h("a", { href: urls.viewer, target: "_blank", rel: "noopener" }, "3D view"),
      " (a viewer of its own) · ",
      h("a", { href: urls.recording, download: `run-${rollout.run_id}-rollout-${rollout.id}.viser` }, "Download recording (.viser)"),
      " · ",
      h("a", { href: urls.replay, target: "_blank", rel: "noopener" }, "Replay recording"),
      " · ",
      // Rendered on the first request (seconds).
      h("a", { href: urls.video, download: `run-${rollout.run_id}-rollout-${rollout.id}.mp4` }, "Download video (.mp4)"),
    );
    this.rolloutLinks.hidden = false;
  }

  confirmDelete() {
    this.deleteDialog.showModal();
  }

  async delete() {
    this.deleteDialog.close();
    this.deleting = true;
    try {
      await deleteRun(this.runId);
      this.navigate("/runs");
    } catch (error) {
      this.deleting = false;
      this.showActionError(error);
    }
  }

  async saveLabels(event) {
    event.preventDefault();
    const tags = this.tagsInput.value.split(",").map((t) => t.trim()).filter(Boolean);
    try {
      const run = await updateRun(this.runId, { tags, notes: this.notesInput.value });
      this.run.tags = run.tags;
      this.run.notes = run.notes;
      this.labelStatus.textContent = "Saved.";
    } catch (error) {
      this.labelStatus.textContent = `Not saved: ${error.message}`;
    }
  }

  showActionError(error) {
    this.actionError.textContent = error.message;
    this.actionError.hidden = false;
  }

  destroy() {
    if (this.destroyed) return;
    this.destroyed = true;
    this.unsubscribe();
    clearTimeout(this.refreshTimer);
    clearTimeout(this.verdictTimer);
    this.scheduleRedraw.cancel();
    for (const { chart } of this.charts.values()) chart.destroy();
    this.zMap?.destroy();
    if (this.deleteDialog?.open) this.deleteDialog.close();
  }
}

/** "FLIP z̄ −0.82 [−0.95, −0.70] · 97% confident · last 12 outer steps", provisional while the run trains. */
function verdictLine(verdict, { final, learns_helper_weights: learns, fixed_helper_weight: fixed }) {
  if (!verdict) {
    const text = learns
      ? "A verdict after the first outer steps."
      : fixed !== null && fixed !== undefined
        ? `Fixed weight ${fixed}: this method adds the helper as written and learns no weight (so no verdict).`
        : "No verdict: this method does not learn helper weights.";
    return h("p", { class: "verdict verdict-none muted small" }, text);
  }
  const [low, high] = verdict.interval;
  return h(
    "p",
    { class: `verdict verdict-${verdict.verdict}`, title: VERDICT_WORDS[verdict.verdict] },
    verdictBadge(verdict.verdict),
    h("span", { class: "verdict-weight" }, ` z̄ ${formatWeight(verdict.weight)} [${formatWeight(low)}, ${formatWeight(high)}]`),
    h(
      "span",
      { class: "muted small" },
      ` · ${Math.round(verdict.confidence * 100)}% confident · last ${verdict.iterations} outer step${verdict.iterations === 1 ? "" : "s"}${final ? "" : " · provisional"}`,
    ),
  );
}

function showValue(value) {
  if (value === null || value === undefined) return "None";
  if (Array.isArray(value)) return `(${value.join(", ")})`;
  return String(value);
}

function readSmoothing() {
  try {
    const value = Number(window.localStorage.getItem(SMOOTHING_KEY));
    return window.localStorage.getItem(SMOOTHING_KEY) !== null && value >= 0 && value < 1 ? value : 0.6;
  } catch {
    return 0.6;
  }
}

function writeSmoothing(value) {
  try {
    window.localStorage.setItem(SMOOTHING_KEY, String(value));
  } catch {
    // private mode: the slider still works for this page
  }
}
