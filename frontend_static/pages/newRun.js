// New run: pick an environment, a method (or a preset of the paper), write helper rewards with live
// validation and a value preview, set the budget and any hyperparameter, and press "Start run".
// #/new?clone=<run id> opens it filled with that run's settings ("Clone run" on the run page); starting it
// makes a new run.

import { ApiError, createRun, estimateRun, getRun, listHelperFunctions } from "../api.js";
import { describeEnv, getEnvs, getMethods, getPresets, getRegisteredEnvIds } from "../catalog.js";
import { debounce, field, h, setChildren } from "../dom.js";
import { formatDuration, formatSteps } from "../format.js";
import { cloneOfRun, describeValue, hyperparametersNotCarried, notCarriedSentence } from "../runClone.js";
import { HelperRow, previewSamples } from "./helperRow.js";
import { HyperparameterForm } from "./hyperparameterForm.js";

const DEFAULT_HELPER = { name: "upright", expression: "" };

export async function mount(root, { navigate, query }) {
  const cloneId = query?.get("clone") || null;
  document.title = cloneId ? `Clone of run ${cloneId} · RewardLab` : "New run · RewardLab";
  const [envs, methods, presets, clone] = await Promise.all([getEnvs(), getMethods(), getPresets(), cloneId && loadClone(cloneId)]);
  const page = new NewRunPage(root, { envs, methods, presets, navigate, env: query?.get("env"), clone });
  return () => page.destroy();
}

/** The run `runId` as the form's values (see runClone.js), or `{sourceId, missing}` when it cannot be read. */
async function loadClone(runId) {
  let run;
  try {
    run = await getRun(runId);
  } catch (error) {
    if (error instanceof ApiError && (error.status === 404 || error.status === 422)) {
      return { sourceId: runId, missing: `Run #${runId} was not found, so there is nothing to clone: the form starts from scratch.` };
    }
    throw error;
  }
  const [methods, envIds] = await Promise.all([getMethods(), getRegisteredEnvIds()]);
  return cloneOfRun(run, { methods, envIds });
}

class NewRunPage {
  constructor(root, { envs, methods, presets, navigate, env, clone = null }) {
    this.root = root;
    this.envs = envs;
    this.initialEnv = env || envs[0]?.id || "CartPole-v1";
    this.envSequence = 0;
    this.methods = methods;
    this.presets = presets;
    this.navigate = navigate;
    this.rows = [];
    this.lastFocusedRow = null;
    this.samplesFor = previewSamples();
    this.destroyed = false;
    this.clone = clone && !clone.missing ? clone : null;
    this.render(clone);
    if (this.clone) this.applyClone(this.clone);
    else this.addRow(DEFAULT_HELPER);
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

  render(clone) {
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

    this.hyperparameters = new HyperparameterForm();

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
      this.hyperparameters.el,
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
      (this.cloneBannerEl = clone ? this.cloneBanner(clone) : null),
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
    const chip = (name, title) =>
      h("button", { type: "button", class: "code-chip", title, onclick: () => this.insertIntoExpression(name) }, name);
    // The language's own variables, as this env has them: whether action is one number (a discrete
    // index) or a vector is the server's word, so the panel and the compiler cannot disagree.
    const builtins = (env.builtin_variables ?? []).map((v) =>
      h("tr", {}, h("td", {}, chip(v.name, "insert into the expression")), h("td", {}, v.description)),
    );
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
              h("td", {}, chip(v.name, `obs[${v.index}]: insert into the expression`)),
              h("td", {}, v.description, h("span", { class: "muted" }, ` · obs[${v.index}]`)),
            ),
          ),
          builtins,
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
    this.hyperparameters.render(method);
    if (this.clone) {
      this.updateCloneNote(method);
      // Once: the clone's hyperparameters that differ from the defaults are in sight.
      if (!this.cloneCardShown && this.hyperparameters.changedCount() > 0) this.hyperparameters.el.open = true;
      this.cloneCardShown = true;
    }
  }

  applyPreset(presetId) {
    const preset = this.presets.find((p) => p.id === presetId);
    this.presetHint.textContent = preset ? preset.description : "";
    if (!preset) return;
    this.leaveClone();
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
    this.hyperparameters.setValues(run.config || {});
    for (const row of [...this.rows]) row.remove();
    this.rows = [];
    const helpers = run.helpers.length ? run.helpers : [DEFAULT_HELPER];
    for (const helper of helpers) this.addRow(helper);
    this.onMethodChange();
    this.onEnvChange();
  }

  // --- clone of a run -----------------------------------------------------------------------------------

  /** What the page says of a clone: where it comes from, what keeps it from training as its original did. */
  cloneBanner(clone) {
    if (clone.missing) {
      return h("section", { class: "clone-banner missing", "data-testid": "clone-banner", role: "alert" }, h("p", {}, clone.missing));
    }
    const id = clone.sourceId;
    const settings = notCarriedSentence(clone.notCarried);
    this.cloneHyperparametersNote = h("p", { class: "clone-not-carried", "data-testid": "clone-hyperparameters-not-carried", hidden: true });
    return h(
      "section",
      { class: "clone-banner", "data-testid": "clone-banner", "aria-label": `Clone of run ${id}` },
      h("p", { class: "clone-title" }, "Cloned from ", h("a", { href: `#/runs/${id}` }, `run #${id}`), " — edit and start."),
      h("p", { class: "muted small" }, `Starting makes a new run; run #${id} stays as it is.`),
      clone.problems.length ? h("ul", { class: "clone-problems", role: "alert" }, clone.problems.map((p) => h("li", {}, p))) : null,
      this.cloneHyperparametersNote,
      settings ? h("p", { class: "clone-not-carried muted small", "data-testid": "clone-settings-not-carried" }, settings) : null,
    );
  }

  /** Fill the form with the clone's values (its hyperparameters show once the method's card renders). */
  applyClone(clone) {
    const { values } = clone;
    this.envSelect.value = values.env;
    if (values.method) this.methodSelect.value = values.method;
    this.stepsInput.value = String(values.total_steps);
    this.seedInput.value = String(values.seed);
    this.delayInput.value = String(values.delay);
    if (values.device !== null) this.deviceInput.value = values.device;
    if (values.strict_helpers !== null) this.strictInput.checked = values.strict_helpers;
    this.tagsInput.value = values.tags.join(", ");
    this.notesInput.value = values.notes;
    this.hyperparameters.setValues(clone.hyperparameters);
    for (const helper of values.helpers) this.addRow(helper);
  }

  /** A preset replaces every field: the form is no longer a clone (nor is its URL). */
  leaveClone() {
    if (!this.cloneBannerEl) return;
    this.cloneBannerEl.remove();
    this.cloneBannerEl = null;
    this.clone = null;
    document.title = "New run · RewardLab";
    history.replaceState(null, "", "#/new");
  }

  /** Say which of the clone's hyperparameters the chosen method has no field for (the new run lacks them). */
  updateCloneNote(method) {
    if (!this.clone || !this.cloneHyperparametersNote) return;
    const left = hyperparametersNotCarried(this.clone.hyperparameters, method);
    this.cloneHyperparametersNote.hidden = left.length === 0;
    const methodName = method ? method.id : "the chosen method";
    this.cloneHyperparametersNote.textContent = left.length
      ? `Not carried: ${left.map(({ name, value }) => `${name} ${describeValue(value)}`).join(", ")} (${methodName} has no such hyperparameter).`
      : "";
  }

  // --- helper rows --------------------------------------------------------------------------------------

  freshName() {
    const names = new Set(this.rows.map((r) => r.nameInput.value));
    for (let i = this.rows.length + 1; ; i++) if (!names.has(`helper_${i}`)) return `helper_${i}`;
  }

  addRow(helper, focus = false) {
    const row = new HelperRow(helper, {
      env: () => this.env,
      samplesFor: this.samplesFor,
      onRemove: (r) => this.removeRow(r),
      onFocus: (r) => (this.lastFocusedRow = r),
    });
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
      config: this.hyperparameters.config(),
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
    this.hyperparameters.clearErrors();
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
      } else if (loc[0] === "config") {
        this.hyperparameters.showError(loc[1], item.msg);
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
