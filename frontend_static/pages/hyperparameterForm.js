// The "Advanced" card of the new-run form: every hyperparameter of the chosen method, grouped (PPO's, then the
// method's own), each a control fitted to its type with its doc and default; only changed values are sent.

import { h, setChildren } from "../dom.js";

export class HyperparameterForm {
  constructor() {
    this.values = {}; // hyperparameter name -> value typed by the user or set by a preset, kept across methods
    this.inputs = new Map(); // hyperparameter name -> its control, reader and error line
    this.method = null;
    this.groupsHost = h("div", { class: "advanced-groups" });
    this.count = h("span", { class: "summary-count" });
    this.el = h(
      "details",
      { class: "card advanced" },
      h("summary", {}, h("span", { class: "card-title" }, "Advanced: every hyperparameter"), this.count),
      h(
        "p",
        { class: "card-intro" },
        "Defaults are PPO's (CleanRL / Stable-Baselines3) and the method's own. Only values you change are sent.",
      ),
      this.groupsHost,
      h("button", { type: "button", class: "btn btn-link", onclick: () => this.reset() }, "Reset all to defaults"),
    );
  }

  /** Show the fields of `method` (none for no method), filled from the values kept so far. */
  render(method) {
    this.method = method;
    this.inputs = new Map();
    if (!method) {
      setChildren(this.groupsHost);
      return;
    }
    const groups = new Map();
    for (const p of method.hyperparameters) {
      if (!groups.has(p.group)) groups.set(p.group, []);
      groups.get(p.group).push(p);
    }
    setChildren(
      this.groupsHost,
      [...groups].map(([group, params]) =>
        h(
          "fieldset",
          { class: "hp-group" },
          h("legend", {}, group === "ppo" ? "PPO" : `${group} (method)`),
          h("div", { class: "hp-grid" }, params.map((p) => this.fieldFor(p))),
        ),
      ),
    );
    this.updateCount();
  }

  /** Replace the values kept (a preset's config, a cloned run's); the next render shows them. */
  setValues(values) {
    this.values = { ...values };
  }

  /** One hyperparameter's field, a control fitted to its type; `read()` parses the control back to a value. */
  fieldFor(param) {
    const id = `hp-${param.name}`;
    const literal = /^Literal\[(.*)\]$/.exec(param.type);
    const current = Object.hasOwn(this.values, param.name) ? this.values[param.name] : param.default;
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
      if (isChanged()) this.values[param.name] = read();
      else delete this.values[param.name];
      wrapper.classList.toggle("changed", isChanged());
      error.hidden = true;
      this.updateCount();
    };
    control.addEventListener("input", onChange);
    control.addEventListener("change", onChange);
    wrapper.classList.toggle("changed", isChanged());
    this.inputs.set(param.name, { control, read, isChanged, error, wrapper, param });
    return wrapper;
  }

  /** How many of the shown hyperparameters differ from their defaults. */
  changedCount() {
    return [...this.inputs.values()].filter((i) => i.isChanged()).length;
  }

  updateCount() {
    const changed = this.changedCount();
    this.count.textContent = changed ? `${changed} changed` : "all defaults";
  }

  reset() {
    this.values = {};
    this.render(this.method);
  }

  /** The values that differ from their defaults: the run's `config`. */
  config() {
    const config = {};
    for (const [name, input] of this.inputs) if (input.isChanged()) config[name] = input.read();
    return config;
  }

  /** Say under hyperparameter `name`'s field why the API refused it, opening the card; false if it has none. */
  showError(name, message) {
    const input = this.inputs.get(name);
    if (!input) return false;
    input.error.textContent = message;
    input.error.hidden = false;
    this.el.open = true;
    return true;
  }

  clearErrors() {
    for (const input of this.inputs.values()) input.error.hidden = true;
  }
}

function formatDefault(value) {
  if (value === null || value === undefined) return "None";
  if (Array.isArray(value)) return value.join(", ");
  return String(value);
}
