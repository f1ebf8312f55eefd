// New run: pick an environment, a method (or a preset of the paper), write helper rewards with live
// validation and a value preview, set the budget and any hyperparameter, and press "Start run".

import {
  ApiError,
  createRun,
  estimateRun,
  evaluateHelperReward,
  getEnvSamples,
  listHelperFunctions,
  validateHelperReward,
} from "../api.js";
import { describeEnv, getEnvs, getMethods, getPresets, getRegisteredEnvIds } from "../catalog.js";
import { drawHistogram } from "../charts.js";
import { debounce, field, h, setChildren, uid } from "../dom.js";
import { formatDuration, formatSteps, formatValue } from "../format.js";
import { histogram } from "../stats.js";

const VALIDATE_DEBOUNCE_MS = 300;
const PREVIEW_SAMPLES = 256;
const DEFAULT_HELPER = { name: "upright", expression: "" };

export async function mount(root, { navigate, query }) {
  document.title = "New run · RewardLab";
  const [envs, methods, presets] = await Promise.all([getEnvs(), getMethods(), getPresets()]);
  const page = new NewRunPage(root, { envs, methods, presets, navigate, env: query?.get("env") });
  return () => page.destroy();
}

class NewRunPage {
  constructor(root, { envs, methods, presets, navigate, env }) {
    this.root = root;
    this.envs = envs;
    this.initialEnv = env || envs[0]?.id || "CartPole-v1";
    this.envSequence = 0;
    this.methods = methods;
    this.presets = presets;
    this.navigate = navigate;
    this.rows = [];
    this.lastFocusedRow = null;
    this.samplesByEnv = new Map();
    this.previewUnavailable = null; // a message once the server is known to lack the samples endpoint
    this.configValues = {}; // hyperparameter name -> value typed by the user or set by a preset
    this.destroyed = false;
    this.render();
    this.addRow(DEFAULT_HELPER);
    this.onEnvChange();
    this.onMethodChange();
    this.loadFunctions();
    this.scheduleEstimate();
  }

  /** How long the run would take here, from this service's earlier runs of the env (nothing is stored). */
  async updateEstimate() {
    const sequence = (this.estimateSequence = (this.estimateSequence ?? 0) + 1);
    let estimate;
    try {
      // Helpers change neither the planned steps nor the basis: a half-typed one must not hide the estimate.
      estimate = await estimateRun({ ...this.body(), helpers: [] });
    } catch {
      if (sequence === this.estimateSequence && !this.destroyed) this.estimateHint.textContent = "";
      return; // an invalid form: its errors show where they are
    }
    if (sequence !== this.estimateSequence || this.destroyed) return;
    const rounded = estimate.planned_steps !== Number(this.stepsInput.value) ? ` It trains ${estimate.planned_steps.toLocaleString("en-US")} steps: whole rollouts.` : "";
    this.estimateHint.textContent =
      estimate.seconds === null
        ? `No estimate yet: ${estimate.basis}.${rounded}`
        : `About ${formatDuration(estimate.seconds)} here at ${formatSteps(estimate.steps_per_second)} steps/s (${estimate.basis}).${rounded}`;
  }

  get env() {
    return this.envSelect.value.trim();
  }

  get method() {
    return this.methods.find((m) => m.id === this.methodSelect.value);
  }

  render() {
    this.presetSelect = h("select", { id: "preset" }, h("option", { value: "" }, "None: start from scratch"));
    const byExperiment = new Map();
    for (const preset of this.presets) {
      if (!byExperiment.has(preset.experiment)) byExperiment.set(preset.experiment, []);
      byExperiment.get(preset.experiment).push(preset);
    }
    for (const [experiment, items] of byExperiment) {
      this.presetSelect.append(
        h(
          "optgroup",
          { label: experiment },
          items.map((p) => h("option", { value: p.id }, p.title)),
        ),
      );
    }
    this.presetSelect.addEventListener("change", () => this.applyPreset(this.presetSelect.value));
    this.presetHint = h("p", { class: "field-hint preset-description" });

    // Any registered Gymnasium id: the listed environments first in the suggestions, then every other one.
    this.envOptions = h("datalist", { id: "env-options" }, this.envs.map((e) => h("option", { value: e.id })));
    this.envSelect = h("input", {
      id: "env",
      type: "text",
      list: "env-options",
      value: this.initialEnv,
      autocomplete: "off",
      spellcheck: "false",
      "aria-describedby": "env-status",
    });
    this.envStatus = h("p", { class: "field-hint", id: "env-status", role: "status" });
    this.envSelect.addEventListener("change", () => this.onEnvChange());
    getRegisteredEnvIds().then((ids) => {
      const listed = new Set(this.envs.map((e) => e.id));
      this.envOptions.append(...ids.filter((id) => !listed.has(id)).map((id) => h("option", { value: id })));
    });
    this.methodSelect = h(
      "select",
      { id: "method" },
      this.methods.map((m) => h("option", { value: m.id }, m.id)),
    );
    const implicit = this.methods.find((m) => m.id === "implicit");
    if (implicit) this.methodSelect.value = implicit.id;
    this.methodSelect.addEventListener("change", () => this.onMethodChange());

    this.rowsHost = h("div", { class: "helper-rows" });
    this.helpersNote = h("p", { class: "note", hidden: true });
    const addButton = h(
      "button",
      { type: "button", class: "btn btn-secondary", onclick: () => this.addRow({ name: this.freshName(), expression: "" }, true) },
      "Add helper",
    );

    this.stepsInput = h("input", { id: "total-steps", type: "number", min: "1", step: "1", value: "100000" });
    this.estimateHint = h("p", { class: "field-hint run-estimate", "data-testid": "run-estimate", "aria-live": "polite" });
    this.scheduleEstimate = debounce(() => this.updateEstimate(), 400);
    this.stepsInput.addEventListener("input", () => this.scheduleEstimate());
    this.seedInput = h("input", { id: "seed", type: "number", min: "0", step: "1", value: "1" });
    this.delayInput = h("input", { id: "delay", type: "number", min: "0", step: "1", value: "0" });
    // Where to train (auto: CUDA when the worker has it) and whether a broken helper fails the run.
    this.deviceInput = h("input", { id: "device", type: "text", value: "auto", list: "device-options", spellcheck: "false" });
    this.deviceOptions = h("datalist", { id: "device-options" }, ["auto", "cpu", "cuda", "cuda:0"].map((d) => h("option", { value: d })));
    this.strictInput = h("input", { id: "strict-helpers", type: "checkbox" });
    this.tagsInput = h("input", { id: "tags", type: "text", placeholder: "e.g. sweep-1, baseline" });
    this.notesInput = h("textarea", { id: "notes", rows: "2", placeholder: "What this run is for" });

    this.advancedHost = h("div", { class: "advanced-groups" });
    this.advanced = h(
      "details",
      { class: "card advanced" },
      h("summary", {}, h("span", { class: "card-title" }, "Advanced: every hyperparameter"), h("span", { class: "summary-count" })),
      h(
        "p",
        { class: "card-intro" },
        "Defaults are PPO's (CleanRL / Stable-Baselines3) and the method's own. Only values you change are sent.",
      ),
      this.advancedHost,
      h("button", { type: "button", class: "btn btn-link", onclick: () => this.resetAdvanced() }, "Reset all to defaults"),
    );

    this.submitErrors = h("div", { class: "submit-errors", role: "alert" });
    this.submitButton = h("button", { type: "submit", class: "btn btn-primary btn-large" }, "Start run");
    const form = h(
      "form",
      { class: "new-run-form", novalidate: true, onsubmit: (event) => this.submit(event) },
      h(
        "section",
        { class: "card" },
        h("h2", { class: "card-title" }, "Experiment"),
        field("Preset", this.presetSelect, { hint: "The paper's experiments, ready to run. Pick one to fill the form." }),
        this.presetHint,
        h(
          "div",
          { class: "field-row" },
          h("div", { class: "field-stack" }, field("Environment", this.envSelect), this.envStatus, this.envOptions),
          field("Method", this.methodSelect),
        ),
        (this.methodHint = h("p", { class: "field-hint method-description" })),
      ),
      h(
        "section",
        { class: "card" },
        h(
          "div",
          { class: "card-header" },
          h("h2", { class: "card-title" }, "Helper rewards"),
          addButton,
        ),
        h(
          "p",
          { class: "card-intro" },
          "Each helper is an expression of the transition, checked as you type and previewed on real transitions. The learner decides how much to trust it.",
        ),
        this.helpersNote,
        this.rowsHost,
      ),
      h(
        "section",
        { class: "card" },
        h("h2", { class: "card-title" }, "Budget"),
        h(
          "div",
          { class: "field-row three" },
          h("div", { class: "field-stack" }, field("Steps", this.stepsInput, { hint: "Environment steps to train for." }), this.estimateHint),
          field("Seed", this.seedInput, { hint: "Same seed, same run (on CPU)." }),
          field("Delay", this.delayInput, { hint: "Release the primary reward every n steps (0: none; the paper uses 20)." }),
        ),
        h(
          "div",
          { class: "field-row" },
          h("div", { class: "field-stack" }, field("Device", this.deviceInput, { hint: "auto, cpu, cuda or cuda:N (auto: CUDA when the worker has it)." }), this.deviceOptions),
          field("Strict helpers", this.strictInput, {
            hint: "Fail the run, saying which helper and why, when a helper is NaN or infinite on more than 1% of steps (otherwise those values count as 0 and the run is flagged).",
          }),
        ),
        h("div", { class: "field-row" }, field("Tags", this.tagsInput, { hint: "Comma-separated." }), field("Notes", this.notesInput)),
      ),
      this.advanced,
      h("div", { class: "submit-bar" }, this.submitErrors, this.submitButton),
    );

    this.variablesHost = h("div", { class: "variables" });
    this.functionsHost = h("div", { class: "functions" }, h("p", { class: "muted" }, "Loading…"));
    const aside = h(
      "aside",
      { class: "editor-aside", "aria-label": "Expression reference" },
      h("section", { class: "card" }, (this.variablesTitle = h("h2", { class: "card-title" }, "Variables")), this.variablesHost),
      h("section", { class: "card" }, h("h2", { class: "card-title" }, "Functions"), this.functionsHost),
    );

    setChildren(
      this.root,
      h(
        "header",
        { class: "page-header" },
        h("div", {}, h("h1", {}, "New run"), h("p", { class: "subtitle" }, "Design helper rewards and let the learner keep, fade or flip them.")),
      ),
      h("div", { class: "new-run-grid" }, form, aside),
    );
  }

  // --- environment, method, preset ---------------------------------------------------------------------

  async onEnvChange() {
    const id = this.env;
    const sequence = ++this.envSequence;
    let env = this.envs.find((e) => e.id === id);
    this.envStatus.textContent = "";
    this.envSelect.removeAttribute("aria-invalid");
    if (!env && id) {
      try {
        env = await describeEnv(id);
      } catch (error) {
        if (sequence !== this.envSequence || this.destroyed) return;
        this.envStatus.textContent = error.message || String(error);
        this.envSelect.setAttribute("aria-invalid", "true");
        this.renderVariables(null);
        return;
      }
      if (sequence !== this.envSequence || this.destroyed) return;
      this.envStatus.textContent = "Not one of RewardLab's listed environments: it trains by name, with the variables below.";
    }
    this.renderVariables(env);
    for (const row of this.rows) row.scheduleValidation(0);
    this.scheduleEstimate?.();
  }

  renderVariables(env) {
    this.variablesTitle.textContent = env ? `Variables of ${env.id}` : "Variables";
    if (!env) {
      setChildren(this.variablesHost);
      return;
    }
    const actions =
      env.action_kind === "discrete"
        ? `discrete, ${env.num_actions} actions`
        : `continuous, ${env.action_dim} dimension${env.action_dim === 1 ? "" : "s"}`;
    setChildren(
      this.variablesHost,
      h("p", { class: "muted small" }, `Observation: ${env.obs_dim} numbers. Action: ${actions}. Click a name to insert it.`),
      h(
        "table",
        { class: "reference-table" },
        h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Name"), h("th", { scope: "col" }, "What it measures"))),
        h(
          "tbody",
          {},
          env.variables.map((v) =>
            h(
              "tr",
              {},
              h(
                "td",
                {},
                h(
                  "button",
                  {
                    type: "button",
                    class: "code-chip",
                    title: `obs[${v.index}]: insert into the expression`,
                    onclick: () => this.insertIntoExpression(v.name),
                  },
                  v.name,
                ),
              ),
              h("td", {}, v.description, h("span", { class: "muted" }, ` · obs[${v.index}]`)),
            ),
          ),
        ),
      ),
    );
  }

  async loadFunctions() {
    try {
      const response = await listHelperFunctions();
      if (this.destroyed) return;
      setChildren(
        this.functionsHost,
        h(
          "dl",
          { class: "function-list" },
          response.data.map((f) => [
            h("dt", {}, h("button", { type: "button", class: "code-chip", onclick: () => this.insertIntoExpression(`${f.name}(`) }, f.signature)),
            h("dd", {}, f.description),
          ]),
        ),
      );
    } catch (error) {
      if (this.destroyed) return;
      const message =
        error instanceof ApiError && error.status === 404
          ? "This server does not list the expression language's functions yet (GET /api/helper-rewards/functions)."
          : `The function list could not be loaded: ${error.message}`;
      setChildren(this.functionsHost, h("p", { class: "muted small" }, message));
    }
  }

  insertIntoExpression(text) {
    const row = this.lastFocusedRow && this.rows.includes(this.lastFocusedRow) ? this.lastFocusedRow : this.rows[0];
    if (row) row.insert(text);
  }

  onMethodChange() {
    this.scheduleEstimate?.();
    const method = this.method;
    this.methodHint.textContent = method ? method.description : "";
    const usesHelpers = method ? method.uses_helpers : true;
    this.helpersNote.hidden = usesHelpers;
    this.helpersNote.textContent = usesHelpers ? "" : `${method.id} trains on the primary reward only: helpers are stored with the run but not used.`;
    this.renderAdvanced();
  }

  applyPreset(presetId) {
    const preset = this.presets.find((p) => p.id === presetId);
    this.presetHint.textContent = preset ? preset.description : "";
    if (!preset) return;
    const run = preset.run;
    this.envSelect.value = run.env;
    this.methodSelect.value = run.method;
    this.stepsInput.value = String(run.total_steps);
    this.seedInput.value = String(run.seed);
    this.delayInput.value = String(run.delay);
    this.deviceInput.value = run.device || "auto";
    this.strictInput.checked = Boolean(run.strict_helpers);
    this.tagsInput.value = (run.tags || []).join(", ");
    this.notesInput.value = run.notes || "";
    this.configValues = { ...(run.config || {}) };
    for (const row of [...this.rows]) row.remove();
    this.rows = [];
    const helpers = run.helpers.length ? run.helpers : [DEFAULT_HELPER];
    for (const helper of helpers) this.addRow(helper);
    this.onMethodChange();
    this.onEnvChange();
  }

  // --- helper rows --------------------------------------------------------------------------------------

  freshName() {
    const names = new Set(this.rows.map((r) => r.nameInput.value));
    for (let i = this.rows.length + 1; ; i++) if (!names.has(`helper_${i}`)) return `helper_${i}`;
  }

  addRow(helper, focus = false) {
    const row = new HelperRow(this, helper);
    this.rows.push(row);
    this.rowsHost.append(row.el);
    this.renumberRows();
    if (focus) row.textarea.focus();
    return row;
  }

  removeRow(row) {
    row.remove();
    this.rows = this.rows.filter((r) => r !== row);
    this.renumberRows();
  }

  renumberRows() {
    this.rows.forEach((row, i) => row.setIndex(i));
  }

  /** Real transitions of the env for the preview, fetched once per env (null when the server has none). */
  samplesFor(env) {
    if (!this.samplesByEnv.has(env)) {
      const promise = getEnvSamples(env, { count: PREVIEW_SAMPLES })
        .then((r) => r.samples)
        .catch((error) => {
          this.samplesByEnv.delete(env);
          if (error instanceof ApiError && error.status === 404) {
            this.previewUnavailable =
              "Preview unavailable: this server does not serve sample transitions yet (GET /api/envs/{id}/samples).";
            return null;
          }
          throw error;
        });
      this.samplesByEnv.set(env, promise);
    }
    return this.samplesByEnv.get(env);
  }

  // --- hyperparameters ----------------------------------------------------------------------------------

  renderAdvanced() {
    const method = this.method;
    this.advancedInputs = new Map();
    if (!method) {
      setChildren(this.advancedHost);
      return;
    }
    const groups = new Map();
    for (const p of method.hyperparameters) {
      if (!groups.has(p.group)) groups.set(p.group, []);
      groups.get(p.group).push(p);
    }
    setChildren(
      this.advancedHost,
      [...groups].map(([group, params]) =>
        h(
          "fieldset",
          { class: "hp-group" },
          h("legend", {}, group === "ppo" ? "PPO" : `${group} (method)`),
          h("div", { class: "hp-grid" }, params.map((p) => this.hyperparameterField(p))),
        ),
      ),
    );
    this.updateAdvancedCount();
  }

  hyperparameterField(param) {
    const id = `hp-${param.name}`;
    const literal = /^Literal\[(.*)\]$/.exec(param.type);
    const current = Object.hasOwn(this.configValues, param.name) ? this.configValues[param.name] : param.default;
    let control;
    let read;
    if (param.type === "bool") {
      control = h("input", { id, type: "checkbox", checked: Boolean(current) });
      read = () => control.checked;
    } else if (literal) {
      const options = literal[1].split(",").map((s) => s.trim().replace(/^['"]|['"]$/g, ""));
      control = h("select", { id }, options.map((o) => h("option", { value: o }, o)));
      control.value = String(current);
      read = () => control.value;
    } else if (param.type === "int" || param.type === "float" || param.type === "float | None" || param.type === "int | None") {
      const nullable = param.type.endsWith("| None");
      control = h("input", {
        id,
        type: "number",
        step: param.type.startsWith("int") ? "1" : "any",
        value: current === null || current === undefined ? "" : String(current),
        placeholder: nullable ? "None" : "",
      });
      read = () => {
        if (control.value.trim() === "") return nullable ? null : param.default;
        const n = Number(control.value);
        return Number.isFinite(n) ? n : control.value;
      };
    } else if (param.type.startsWith("tuple[int")) {
      control = h("input", { id, type: "text", value: Array.isArray(current) ? current.join(", ") : String(current ?? "") });
      read = () =>
        control.value
          .split(",")
          .map((s) => s.trim())
          .filter(Boolean)
          .map((s) => (Number.isFinite(Number(s)) ? Number(s) : s));
    } else {
      control = h("input", { id, type: "text", value: current === null || current === undefined ? "" : String(current) });
      read = () => (control.value === "" && param.default === null ? null : control.value);
    }
    const error = h("p", { class: "field-error", id: `${id}-error`, hidden: true });
    const wrapper = h(
      "div",
      { class: "field hp-field" },
      h("label", { for: id }, h("code", {}, param.name)),
      control,
      h("p", { class: "field-hint", id: `${id}-hint` }, param.doc, " ", h("span", { class: "hp-default" }, `Default: ${formatDefault(param.default)}`)),
      error,
    );
    control.setAttribute("aria-describedby", `${id}-hint ${id}-error`);
    const isChanged = () => JSON.stringify(read()) !== JSON.stringify(param.default);
    const onChange = () => {
      if (isChanged()) this.configValues[param.name] = read();
      else delete this.configValues[param.name];
      wrapper.classList.toggle("changed", isChanged());
      error.hidden = true;
      this.updateAdvancedCount();
    };
    control.addEventListener("input", onChange);
    control.addEventListener("change", onChange);
    wrapper.classList.toggle("changed", isChanged());
    this.advancedInputs.set(param.name, { control, read, isChanged, error, wrapper, param });
    return wrapper;
  }

  updateAdvancedCount() {
    const changed = [...this.advancedInputs.values()].filter((i) => i.isChanged()).length;
    this.advanced.querySelector(".summary-count").textContent = changed ? `${changed} changed` : "all defaults";
  }

  resetAdvanced() {
    this.configValues = {};
    this.renderAdvanced();
  }

  config() {
    const config = {};
    for (const [name, input] of this.advancedInputs) if (input.isChanged()) config[name] = input.read();
    return config;
  }

  // --- submit -------------------------------------------------------------------------------------------

  body() {
    return {
      env: this.env,
      method: this.methodSelect.value,
      helpers: this.rows.map((r) => ({ name: r.nameInput.value.trim(), expression: r.textarea.value })),
      total_steps: Number(this.stepsInput.value),
      seed: Number(this.seedInput.value),
      delay: Number(this.delayInput.value),
      device: this.deviceInput.value.trim() || "auto",
      strict_helpers: this.strictInput.checked,
      config: this.config(),
      tags: this.tagsInput.value
        .split(",")
        .map((t) => t.trim())
        .filter(Boolean),
      notes: this.notesInput.value,
    };
  }

  async submit(event) {
    event.preventDefault();
    setChildren(this.submitErrors);
    this.clearFieldErrors();
    for (const input of this.advancedInputs.values()) input.error.hidden = true;
    this.submitButton.disabled = true;
    this.submitButton.textContent = "Starting…";
    try {
      const run = await createRun(this.body());
      this.navigate(`/runs/${run.id}`);
    } catch (error) {
      this.showSubmitErrors(error);
    } finally {
      if (!this.destroyed) {
        this.submitButton.disabled = false;
        this.submitButton.textContent = "Start run";
      }
    }
  }

  /** The run's own fields, by the name the API gives them in an error's ``loc``, with their labels. */
  runFields() {
    return {
      env: [this.envSelect, "Environment"],
      method: [this.methodSelect, "Method"],
      total_steps: [this.stepsInput, "Steps"],
      seed: [this.seedInput, "Seed"],
      delay: [this.delayInput, "Delay"],
      device: [this.deviceInput, "Device"],
      strict_helpers: [this.strictInput, "Strict helpers"],
      tags: [this.tagsInput, "Tags"],
      notes: [this.notesInput, "Notes"],
    };
  }

  clearFieldErrors() {
    for (const [input] of Object.values(this.runFields())) {
      input.removeAttribute("aria-invalid");
      input.parentElement?.querySelector(":scope > .field-error")?.remove();
    }
  }

  /** Mark ``input`` invalid and say why under it. */
  showFieldError(input, message) {
    input.setAttribute("aria-invalid", "true");
    let box = input.parentElement.querySelector(":scope > .field-error");
    if (!box) {
      box = h("p", { class: "field-error", role: "alert" });
      input.insertAdjacentElement("afterend", box);
    }
    box.textContent = message;
  }

  showSubmitErrors(error) {
    const items = error instanceof ApiError ? error.items : [{ msg: String(error), loc: [] }];
    const messages = [];
    const fields = this.runFields();
    for (const item of items) {
      const loc = (item.loc || []).filter((part) => part !== "body");
      if (typeof loc[0] === "string" && fields[loc[0]] && loc.length <= 2) {
        const [input, label] = fields[loc[0]];
        const words = inWords(item);
        this.showFieldError(input, words);
        messages.push(`${label}: ${words}`);
        continue;
      }
      if (loc[0] === "helpers" && typeof loc[1] === "number" && this.rows[loc[1]]) {
        const row = this.rows[loc[1]];
        if (loc[2] === "expression") row.showErrors([item]);
        else row.showNameError(item.msg);
      } else if (loc[0] === "config" && this.advancedInputs.has(loc[1])) {
        const input = this.advancedInputs.get(loc[1]);
        input.error.textContent = item.msg;
        input.error.hidden = false;
        this.advanced.open = true;
      }
      messages.push(loc.length ? `${loc.join(".")}: ${item.msg}` : item.msg);
    }
    // The API checks a run's fields before its helpers, so a refusal for the steps says nothing of a broken
    // expression; the live check already found it, and it joins the list, so every error shows at once.
    this.rows.forEach((row, index) => {
      const mentioned = items.some((item) => item.loc?.[1] === "helpers" && item.loc?.[2] === index);
      if (mentioned || !row.errorItems?.length) return;
      const name = row.nameInput.value.trim() || `helper ${index + 1}`;
      for (const item of row.errorItems) messages.push(`Helper ${name}: ${item.msg}`);
    });
    setChildren(
      this.submitErrors,
      h("p", { class: "error-title" }, "The run was not started:"),
      h("ul", {}, messages.map((m) => h("li", {}, m))),
    );
  }

  destroy() {
    this.destroyed = true;
    this.scheduleEstimate.cancel();
    for (const row of this.rows) row.destroy();
  }
}

/** A validation item in the designer's words: "at most 10,000,000 (got 20,000,000)" rather than pydantic's. */
export function inWords(item) {
  const number = (value) => (typeof value === "number" ? value.toLocaleString("en-US") : JSON.stringify(value));
  const got = item.input !== undefined && item.input !== null && typeof item.input !== "object" ? ` (got ${number(item.input)})` : "";
  const ctx = item.ctx || {};
  switch (item.type) {
    case "less_than_equal":
      return `at most ${number(ctx.le)}${got}`;
    case "less_than":
      return `less than ${number(ctx.lt)}${got}`;
    case "greater_than_equal":
      return `at least ${number(ctx.ge)}${got}`;
    case "greater_than":
      return `more than ${number(ctx.gt)}${got}`;
    case "int_parsing":
    case "int_type":
    case "int_from_float":
      return `a whole number is needed${got}`;
    case "missing":
      return "required";
    case "string_too_long":
    case "too_long":
      return `too long: at most ${number(ctx.max_length)} ${item.type === "string_too_long" ? "characters" : "items"}`;
    default:
      return item.msg;
  }
}

function formatDefault(value) {
  if (value === null || value === undefined) return "None";
  if (Array.isArray(value)) return value.join(", ");
  return String(value);
}

/** One helper: name, expression editor with the error marked in place, and the value preview. */
class HelperRow {
  constructor(page, { name, expression }) {
    this.page = page;
    this.sequence = 0;
    this.controller = null;
    this.destroyed = false;
    const id = uid("helper");
    this.nameInput = h("input", { id: `${id}-name`, type: "text", value: name, autocomplete: "off", spellcheck: "false" });
    this.nameError = h("p", { class: "field-error", id: `${id}-name-error`, hidden: true });
    this.nameInput.setAttribute("aria-describedby", this.nameError.id);
    this.nameInput.addEventListener("input", () => (this.nameError.hidden = true));
    this.textarea = h("textarea", {
      id: `${id}-expression`,
      class: "expr-input",
      rows: "2",
      spellcheck: "false",
      autocomplete: "off",
      autocapitalize: "off",
      placeholder: "e.g. -0.1 * (abs(theta) < 0.05)",
    });
    this.textarea.value = expression;
    this.mirror = h("div", { class: "expr-mirror", "aria-hidden": "true" });
    this.error = h("div", { class: "field-error expr-error", id: `${id}-error`, hidden: true });
    this.status = h("span", { class: "expr-status", id: `${id}-status`, role: "status" });
    this.textarea.setAttribute("aria-describedby", `${this.error.id} ${this.status.id}`);
    this.previewCanvas = h("canvas", { class: "preview-canvas", role: "img", "aria-label": "Histogram of the helper's values" });
    this.previewSummary = h("p", { class: "preview-summary muted small" });
    this.previewRange = h("div", { class: "preview-range small muted" });
    this.preview = h(
      "div",
      { class: "preview", hidden: true },
      h("div", { class: "preview-title" }, "Preview on a random rollout"),
      this.previewCanvas,
      this.previewRange,
      this.previewSummary,
    );
    this.removeButton = h("button", { type: "button", class: "btn btn-icon", onclick: () => page.removeRow(this) }, "Remove");
    this.label = h("span", { class: "helper-index" });
    this.el = h(
      "div",
      { class: "helper-row" },
      h(
        "div",
        { class: "helper-row-head" },
        this.label,
        h("div", { class: "field helper-name-field" }, h("label", { for: this.nameInput.id }, "Helper name"), this.nameInput, this.nameError),
        this.removeButton,
      ),
      h(
        "div",
        { class: "field" },
        h("div", { class: "label-row" }, h("label", { for: this.textarea.id }, "Expression"), this.status),
        h("div", { class: "expr-editor" }, this.mirror, this.textarea),
        this.error,
      ),
      this.preview,
    );
    this.validateSoon = debounce(() => this.validate(), VALIDATE_DEBOUNCE_MS);
    this.textarea.addEventListener("input", () => {
      this.renderMirror(null);
      this.scheduleValidation();
    });
    this.textarea.addEventListener("scroll", () => (this.mirror.scrollTop = this.textarea.scrollTop));
    this.textarea.addEventListener("focus", () => (page.lastFocusedRow = this));
    this.renderMirror(null);
  }

  setIndex(index) {
    this.index = index;
    this.label.textContent = String(index + 1);
    this.removeButton.setAttribute("aria-label", `Remove helper ${index + 1}`);
  }

  insert(text) {
    const ta = this.textarea;
    const start = ta.selectionStart ?? ta.value.length;
    const end = ta.selectionEnd ?? ta.value.length;
    ta.value = ta.value.slice(0, start) + text + ta.value.slice(end);
    ta.focus();
    ta.selectionStart = ta.selectionEnd = start + text.length;
    ta.dispatchEvent(new Event("input"));
  }

  scheduleValidation(delay = VALIDATE_DEBOUNCE_MS) {
    this.sequence++;
    if (this.controller) this.controller.abort();
    if (!this.textarea.value.trim()) {
      this.validateSoon.cancel();
      this.setStatus("", "");
      this.clearErrors();
      this.preview.hidden = true;
      return;
    }
    this.setStatus("checking", "Checking…");
    if (delay === 0) {
      this.validateSoon.cancel();
      this.validate();
    } else {
      this.validateSoon();
    }
  }

  setStatus(state, text) {
    this.status.dataset.state = state;
    this.status.textContent = text;
  }

  async validate() {
    const sequence = ++this.sequence;
    const expression = this.textarea.value;
    const env = this.page.env;
    if (!expression.trim()) return;
    this.controller = new AbortController();
    try {
      await validateHelperReward(env, expression, { signal: this.controller.signal });
      if (sequence !== this.sequence || this.destroyed) return;
      this.clearErrors();
      this.setStatus("ok", "Valid");
      this.updatePreview(env, expression, sequence);
    } catch (error) {
      if (error.name === "AbortError" || sequence !== this.sequence || this.destroyed) return;
      if (error instanceof ApiError && error.status === 422) {
        this.showErrors(error.items);
      } else {
        this.setStatus("", "");
        this.showErrors([{ msg: `Could not check the expression: ${error.message}` }]);
      }
    }
  }

  clearErrors() {
    this.errorItems = [];
    this.error.hidden = true;
    setChildren(this.error);
    this.textarea.removeAttribute("aria-invalid");
    this.renderMirror(null);
  }

  /** Show refusal items under the field and mark [position, end_position) of the first in the text. */
  showErrors(items) {
    this.errorItems = items;
    const first = items[0];
    const hasSpan = Number.isInteger(first.position);
    this.setStatus("error", "Invalid");
    this.textarea.setAttribute("aria-invalid", "true");
    this.preview.hidden = true;
    const text = this.textarea.value;
    const start = hasSpan ? Math.min(first.position, text.length) : null;
    const end = hasSpan ? Math.max(start, Math.min(first.end_position ?? start, text.length)) : null;
    this.renderMirror(hasSpan ? [start, end] : null);
    setChildren(
      this.error,
      items.map((item) => h("p", { class: "expr-error-message" }, item.msg)),
      hasSpan ? h("p", { class: "expr-error-where" }, spanLabel(text, start, end)) : null,
    );
    this.error.hidden = false;
  }

  showNameError(message) {
    this.nameError.textContent = message;
    this.nameError.hidden = false;
  }

  /** The mirror behind the transparent textarea: the same text, with the offending characters in a <mark>. */
  renderMirror(span) {
    const text = this.textarea.value;
    if (!span) {
      setChildren(this.mirror, text, "\n");
      return;
    }
    const [start, end] = span;
    const marked = end > start ? text.slice(start, end) : "\u00a0";
    setChildren(
      this.mirror,
      text.slice(0, start),
      h("mark", { class: "expr-error-span" }, marked),
      text.slice(end > start ? end : start),
      "\n",
    );
  }

  async updatePreview(env, expression, sequence) {
    const page = this.page;
    try {
      const samples = await page.samplesFor(env);
      if (sequence !== this.sequence || this.destroyed) return;
      this.preview.hidden = false;
      if (!samples) {
        this.previewCanvas.hidden = true;
        this.previewRange.replaceChildren();
        this.previewSummary.textContent = page.previewUnavailable;
        return;
      }
      const result = await evaluateHelperReward(env, expression, samples);
      if (sequence !== this.sequence || this.destroyed) return;
      this.showPreview(result, samples.length);
    } catch (error) {
      if (sequence !== this.sequence || this.destroyed) return;
      this.preview.hidden = false;
      this.previewCanvas.hidden = true;
      this.previewRange.replaceChildren();
      this.previewSummary.textContent = `Preview failed: ${error.message}`;
    }
  }

  showPreview(result, count) {
    const values = result.values;
    const hist = histogram(values, 24);
    this.previewCanvas.hidden = false;
    drawHistogram(this.previewCanvas, hist);
    const mean = values.reduce((a, b) => a + b, 0) / Math.max(1, values.length);
    const nonZero = values.filter((v) => v !== 0).length;
    this.previewCanvas.setAttribute(
      "aria-label",
      `Histogram of ${values.length} helper values from ${formatValue(hist.min)} to ${formatValue(hist.max)}`,
    );
    setChildren(
      this.previewRange,
      h("span", {}, formatValue(hist.min)),
      h("span", {}, formatValue(hist.max)),
    );
    const extra = [];
    const brokenFraction = result.num_nonfinite / Math.max(1, values.length);
    if (result.num_nonfinite && !result.broken) extra.push(`${result.num_nonfinite} non-finite (become 0)`);
    if (result.num_clipped) extra.push(`${result.num_clipped} clipped`);
    setChildren(
      this.previewSummary,
      `${count} transitions under random actions: mean ${formatValue(mean)}, ` +
        `${Math.round((100 * nonZero) / Math.max(1, values.length))}% non-zero` +
        (extra.length ? `, ${extra.join(", ")}` : "") +
        ".",
      result.broken
        ? h(
            "span",
            { class: "preview-warning", role: "alert" },
            ` ⚠ NaN or infinite on ${Math.round(100 * brokenFraction)}% of these transitions: those values become 0, so the agent would not train on what you wrote.`,
          )
        : null,
    );
    this.preview.dataset.ready = "true";
  }

  remove() {
    this.destroy();
    this.el.remove();
  }

  destroy() {
    this.destroyed = true;
    this.validateSoon.cancel();
    if (this.controller) this.controller.abort();
  }
}

function spanLabel(text, start, end) {
  if (end <= start) return start >= text.length ? "At the end of the expression." : `At character ${start + 1}.`;
  if (end - start === 1) return `At character ${start + 1}: “${text.slice(start, end)}”.`;
  return `Characters ${start + 1}–${end}: “${text.slice(start, end)}”.`;
}
