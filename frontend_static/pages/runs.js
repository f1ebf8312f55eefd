// Runs: a live table of every run (status, progress, latest return, steps/s), filtered and sorted, with tags
// and notes editing and a selection to compare. Rows update from the event stream without refetching.

import { ApiError, listRuns, updateRun } from "../api.js";
import { getEnvs, getMethods } from "../catalog.js";
import { debounce, field, h, latestOnly, setChildren } from "../dom.js";
import { events } from "../events.js";
import { formatRelativeTime, formatSteps, formatValue, formatDateTime } from "../format.js";

const STATUSES = ["queued", "running", "finished", "failed", "cancelled", "interrupted"];
const COLUMNS = [
  { key: "id", label: "Run", sort: (r) => r.id },
  { key: "status", label: "Status", sort: (r) => r.status },
  { key: "env", label: "Environment", sort: (r) => r.env },
  { key: "method", label: "Method", sort: (r) => r.method },
  { key: "helpers", label: "Helpers", sort: (r) => r.helpers.map((x) => x.name).join(",") },
  { key: "progress", label: "Progress", sort: (r) => r.env_steps / Math.max(1, r.total_steps) },
  { key: "return", label: "Latest return", sort: (r) => r.summary.latest_return ?? -Infinity, numeric: true },
  { key: "sps", label: "Steps/s", sort: (r) => r.summary.steps_per_second ?? -Infinity, numeric: true },
  { key: "created", label: "Created", sort: (r) => r.created_at },
  { key: "tags", label: "Tags & notes", sort: (r) => r.tags.join(",") },
];

export async function mount(root, { navigate, query }) {
  document.title = "Runs · RewardLab";
  const [envs, methods] = await Promise.all([getEnvs(), getMethods()]);
  const page = new RunsPage(root, { envs, methods, navigate, query });
  await page.load();
  return () => page.destroy();
}

export function statusBadge(status) {
  return h("span", { class: `badge badge-${status}` }, status);
}

/** A helper's verdict (keep, fade or flip) as the coloured badge the run and compare pages show. */
export function verdictBadge(verdict) {
  return h("span", { class: `verdict-badge verdict-badge-${verdict}` }, verdict);
}

export function progressBar(run) {
  const fraction = Math.min(1, run.env_steps / Math.max(1, run.total_steps));
  const percent = Math.round(fraction * 100);
  return h(
    "div",
    {
      class: `progress progress-${run.status}`,
      role: "progressbar",
      "aria-label": `Run ${run.id} progress`,
      "aria-valuemin": "0",
      "aria-valuemax": "100",
      "aria-valuenow": String(percent),
      "aria-valuetext": `${formatSteps(run.env_steps)} of ${formatSteps(run.total_steps)} steps`,
    },
    h("div", { class: "progress-track" }, h("div", { class: "progress-fill", style: { width: `${percent}%` } })),
    h(
      "span",
      {
        class: "progress-text",
        title:
          run.planned_steps && run.planned_steps !== run.total_steps
            ? `Training runs whole rollouts: ${formatSteps(run.total_steps)} steps asked for, ${formatSteps(run.planned_steps)} trained.`
            : null,
      },
      `${formatSteps(run.env_steps)} / ${formatSteps(run.total_steps)}`,
    ),
  );
}

class RunsPage {
  constructor(root, { envs, methods, navigate, query }) {
    this.root = root;
    this.navigate = navigate;
    this.runs = [];
    this.count = 0;
    this.selected = new Set();
    this.sortKey = query.get("sort") || "created";
    this.sortDescending = query.get("order") !== "asc";
    this.rowsById = new Map();
    this.destroyed = false;
    // Debounced, then one load at a time (latestOnly): a load begun before an event never answers last.
    this.refetchSoon = debounce(latestOnly(() => this.load()), 250);

    this.statusFilter = h("select", { id: "filter-status" }, h("option", { value: "" }, "All"), STATUSES.map((s) => h("option", { value: s }, s)));
    this.envFilter = h("select", { id: "filter-env" }, h("option", { value: "" }, "All"), envs.map((e) => h("option", { value: e.id }, e.id)));
    this.methodFilter = h("select", { id: "filter-method" }, h("option", { value: "" }, "All"), methods.map((m) => h("option", { value: m.id }, m.id)));
    this.tagFilter = h("input", { id: "filter-tag", type: "text", placeholder: "any", value: query.get("tag") || "" });
    this.searchFilter = h("input", { id: "filter-search", type: "search", placeholder: "id, helper, notes…" });
    for (const control of [this.statusFilter, this.envFilter, this.methodFilter]) control.addEventListener("change", () => this.load());
    this.tagFilter.addEventListener("input", debounce(() => this.load(), 300));
    this.searchFilter.addEventListener("input", () => this.renderRows());

    this.compareButton = h("button", { type: "button", class: "btn btn-primary", disabled: true, onclick: () => this.compare() }, "Compare");
    this.selectionText = h("span", { class: "muted" });
    this.countText = h("span", { class: "muted" });
    this.headRow = h("tr");
    this.body = h("tbody");
    this.emptyState = h("div", { class: "empty-state", hidden: true });
    this.dialog = this.buildDialog();

    setChildren(
      root,
      h(
        "header",
        { class: "page-header" },
        h("div", {}, h("h1", {}, "Runs"), h("p", { class: "subtitle" }, "Every run of this service, live.")),
        h("div", { class: "header-actions" }, this.selectionText, this.compareButton, h("a", { class: "btn btn-secondary", href: "#/new" }, "New run")),
      ),
      h(
        "section",
        { class: "card filters", "aria-label": "Filters" },
        field("Status", this.statusFilter),
        field("Environment", this.envFilter),
        field("Method", this.methodFilter),
        field("Tag", this.tagFilter),
        field("Search", this.searchFilter),
        h("div", { class: "filters-count" }, this.countText),
      ),
      h(
        "section",
        { class: "card table-card" },
        h("table", { class: "runs-table" }, h("caption", { class: "visually-hidden" }, "Runs"), h("thead", {}, this.headRow), this.body),
        this.emptyState,
      ),
      this.dialog,
    );
    this.renderHead();
    this.unsubscribe = events.subscribe((event) => this.onEvent(event));
    this.clock = setInterval(() => this.refreshTimes(), 30000);
  }

  async load() {
    try {
      const response = await listRuns({
        status: this.statusFilter.value || undefined,
        env: this.envFilter.value || undefined,
        method: this.methodFilter.value || undefined,
        tag: this.tagFilter.value.trim() || undefined,
        limit: 500,
      });
      if (this.destroyed) return;
      this.runs = response.data;
      this.count = response.count;
      const ids = new Set(this.runs.map((r) => r.id));
      for (const id of [...this.selected]) if (!ids.has(id)) this.selected.delete(id);
      this.renderRows();
    } catch (error) {
      if (this.destroyed) return;
      if (error instanceof ApiError && error.status === 401) throw error;
      this.showEmpty(`The runs could not be loaded: ${error.message}`);
    }
  }

  renderHead() {
    const selectAll = h("input", { type: "checkbox", "aria-label": "Select all runs", onchange: (e) => this.selectAll(e.target.checked) });
    this.selectAllBox = selectAll;
    setChildren(
      this.headRow,
      h("th", { scope: "col", class: "col-select" }, selectAll),
      COLUMNS.map((column) => {
        const active = this.sortKey === column.key;
        const th = h(
          "th",
          { scope: "col", class: column.numeric ? "numeric" : "", "aria-sort": active ? (this.sortDescending ? "descending" : "ascending") : "none" },
          h(
            "button",
            { type: "button", class: "sort-button", onclick: () => this.sortBy(column.key) },
            column.label,
            h("span", { class: "sort-arrow", "aria-hidden": "true" }, active ? (this.sortDescending ? "▼" : "▲") : ""),
          ),
        );
        return th;
      }),
    );
  }

  sortBy(key) {
    if (this.sortKey === key) this.sortDescending = !this.sortDescending;
    else {
      this.sortKey = key;
      this.sortDescending = key === "created" || key === "id" || key === "return" || key === "sps";
    }
    this.renderHead();
    this.renderRows();
  }

  visibleRuns() {
    const text = this.searchFilter.value.trim().toLowerCase();
    let runs = this.runs;
    if (text) {
      runs = runs.filter((r) =>
        [String(r.id), r.env, r.method, r.notes, ...r.tags, ...r.helpers.flatMap((x) => [x.name, x.expression])]
          .join(" ")
          .toLowerCase()
          .includes(text),
      );
    }
    const column = COLUMNS.find((c) => c.key === this.sortKey) || COLUMNS[8];
    const sign = this.sortDescending ? -1 : 1;
    return [...runs].sort((a, b) => {
      const x = column.sort(a);
      const y = column.sort(b);
      return (x < y ? -1 : x > y ? 1 : b.id - a.id) * sign;
    });
  }

  renderRows() {
    const runs = this.visibleRuns();
    this.rowsById.clear();
    setChildren(this.body, runs.map((run) => this.renderRow(run)));
    this.countText.textContent = this.count > this.runs.length ? `${this.runs.length} of ${this.count} runs` : `${runs.length} run${runs.length === 1 ? "" : "s"}`;
    if (this.runs.length === 0) this.showEmpty(null);
    else this.emptyState.hidden = true;
    this.updateSelection();
  }

  showEmpty(message) {
    setChildren(
      this.emptyState,
      message
        ? h("p", { class: "error-text" }, message)
        : [h("p", {}, "No runs yet."), h("p", {}, h("a", { class: "btn btn-primary", href: "#/new" }, "Start your first run"))],
    );
    this.emptyState.hidden = false;
  }

  renderRow(run) {
    const row = h("tr", { dataset: { runId: String(run.id) } });
    this.rowsById.set(run.id, row);
    this.fillRow(row, run);
    return row;
  }

  fillRow(row, run) {
    const box = h("input", {
      type: "checkbox",
      "aria-label": `Select run ${run.id}`,
      checked: this.selected.has(run.id),
      onchange: (e) => {
        if (e.target.checked) this.selected.add(run.id);
        else this.selected.delete(run.id);
        this.updateSelection();
      },
    });
    // The service decides which helpers are broken (core's threshold); the fraction is for the words.
    const broken = new Set(run.broken_helpers || []);
    const fractions = run.summary.helper_nonfinite_fraction || {};
    const helpers = run.helpers.length
      ? run.helpers.map((x) => {
          if (!broken.has(x.name)) return h("code", { class: "helper-chip", title: x.expression }, x.name);
          const fraction = fractions[x.name] ?? 0;
          const why = `${x.name} was NaN or infinite on ${Math.round(100 * fraction)}% of the steps (those values became 0)`;
          return h("code", { class: "helper-chip helper-broken", title: why, "aria-label": `${x.name}: broken, ${why}` }, `⚠ ${x.name}`);
        })
      : h("span", { class: "muted" }, "none");
    setChildren(
      row,
      h("td", { class: "col-select" }, box),
      h("td", {}, h("a", { href: `#/runs/${run.id}`, class: "run-link" }, `Run ${run.id}`)),
      h("td", {}, statusBadge(run.status)),
      h("td", {}, run.env),
      h("td", {}, run.method),
      h("td", { class: "col-helpers" }, helpers),
      h("td", { class: "col-progress" }, progressBar(run)),
      h("td", { class: "numeric" }, formatValue(run.summary.latest_return)),
      h("td", { class: "numeric" }, run.summary.steps_per_second ? formatSteps(run.summary.steps_per_second) : "–"),
      h("td", { class: "col-created", title: formatDateTime(run.created_at), dataset: { time: run.created_at } }, formatRelativeTime(run.created_at)),
      h(
        "td",
        { class: "col-tags" },
        h(
          "div",
          { class: "tags-cell" },
          run.tags.map((t) => h("span", { class: "tag" }, t)),
          run.notes ? h("span", { class: "notes-preview", title: run.notes }, run.notes) : null,
          h("button", { type: "button", class: "btn btn-link btn-small", "aria-label": `Edit tags and notes of run ${run.id}`, onclick: () => this.edit(run) }, "Edit"),
        ),
      ),
    );
  }

  refreshTimes() {
    for (const cell of this.body.querySelectorAll(".col-created")) cell.textContent = formatRelativeTime(cell.dataset.time);
  }

  updateRun(runId, changes) {
    const run = this.runs.find((r) => r.id === runId);
    if (!run) return false;
    Object.assign(run, changes);
    const row = this.rowsById.get(runId);
    if (row) this.fillRow(row, run);
    return true;
  }

  onEvent(event) {
    const data = event.data;
    if (event.kind === "reconnected") {
      this.refetchSoon();
      return;
    }
    const run = this.runs.find((r) => r.id === data.run_id);
    switch (event.kind) {
      case "status":
        if (!run) this.refetchSoon();
        else {
          this.updateRun(run.id, { status: data.status, error: data.error, env_steps: Math.max(run.env_steps, data.env_steps || 0) });
          if (this.statusFilter.value && this.statusFilter.value !== data.status) this.refetchSoon();
          if (data.status === "finished") this.refetchSoon(); // final summary
        }
        break;
      case "metrics":
        if (!run) break;
        this.updateRun(run.id, {
          env_steps: data.env_steps,
          iteration: data.iteration,
          summary: {
            ...run.summary,
            latest_return: data.values["rollout/episode_return"] ?? run.summary.latest_return,
            steps_per_second: data.values["time/steps_per_second"] ?? run.summary.steps_per_second,
          },
        });
        break;
      case "updated":
        if (run) this.updateRun(run.id, { tags: data.tags, notes: data.notes });
        break;
      case "deleted":
        if (run) {
          this.runs = this.runs.filter((r) => r.id !== data.run_id);
          this.selected.delete(data.run_id);
          this.renderRows();
        }
        break;
      default:
        break;
    }
  }

  selectAll(checked) {
    for (const run of this.visibleRuns()) {
      if (checked) this.selected.add(run.id);
      else this.selected.delete(run.id);
    }
    for (const box of this.body.querySelectorAll(".col-select input")) box.checked = checked;
    this.updateSelection();
  }

  updateSelection() {
    const n = this.selected.size;
    this.compareButton.disabled = n < 1;
    this.compareButton.textContent = n ? `Compare (${n})` : "Compare";
    this.selectionText.textContent = n ? `${n} selected` : "Select runs to compare";
    if (this.selectAllBox) this.selectAllBox.checked = n > 0 && n === this.runs.length;
  }

  compare() {
    const ids = [...this.selected].sort((a, b) => a - b);
    this.navigate(`/compare?runs=${ids.join(",")}`);
  }

  buildDialog() {
    this.tagsInput = h("input", { id: "edit-tags", type: "text" });
    this.notesInput = h("textarea", { id: "edit-notes", rows: "4" });
    this.dialogTitle = h("h2", { class: "card-title" });
    this.dialogError = h("p", { class: "field-error", role: "alert", hidden: true });
    const form = h(
      "form",
      { method: "dialog", onsubmit: (e) => this.saveEdit(e) },
      this.dialogTitle,
      field("Tags", this.tagsInput, { hint: "Comma-separated." }),
      field("Notes", this.notesInput),
      this.dialogError,
      h(
        "div",
        { class: "dialog-actions" },
        h("button", { type: "button", class: "btn btn-secondary", onclick: () => this.dialog.close() }, "Cancel"),
        h("button", { type: "submit", class: "btn btn-primary" }, "Save"),
      ),
    );
    return h("dialog", { class: "dialog", "aria-label": "Edit tags and notes" }, form);
  }

  edit(run) {
    this.editing = run.id;
    this.dialogTitle.textContent = `Tags and notes of run ${run.id}`;
    this.tagsInput.value = run.tags.join(", ");
    this.notesInput.value = run.notes;
    this.dialogError.hidden = true;
    this.dialog.showModal();
  }

  async saveEdit(event) {
    event.preventDefault();
    const tags = this.tagsInput.value.split(",").map((t) => t.trim()).filter(Boolean);
    try {
      const run = await updateRun(this.editing, { tags, notes: this.notesInput.value });
      this.updateRun(run.id, run);
      this.dialog.close();
    } catch (error) {
      this.dialogError.textContent = error.message;
      this.dialogError.hidden = false;
    }
  }

  destroy() {
    this.destroyed = true;
    this.unsubscribe();
    clearInterval(this.clock);
    this.refetchSoon.cancel();
    if (this.dialog.open) this.dialog.close();
  }
}
