// One helper reward of the new-run form: its name, the expression editor (checked as it is typed, the error
// marked in place) and a histogram of its values on real transitions of the env.

import { ApiError, evaluateHelperReward, getEnvSamples, validateHelperReward } from "../api.js";
import { drawHistogram } from "../charts.js";
import { debounce, h, setChildren, uid } from "../dom.js";
import { formatValue } from "../format.js";
import { histogram } from "../stats.js";

const VALIDATE_DEBOUNCE_MS = 300;
const PREVIEW_SAMPLES = 256;
const PREVIEW_UNAVAILABLE = "Preview unavailable: this server does not serve sample transitions yet (GET /api/envs/{id}/samples).";

/**
 * Real transitions of each env for the previews, fetched once per env and shared by every row:
 * `(env) => Promise<samples | null>`, null when the server serves none (one older than the samples endpoint).
 */
export function previewSamples() {
  const byEnv = new Map();
  return (env) => {
    if (!byEnv.has(env)) {
      const promise = getEnvSamples(env, { count: PREVIEW_SAMPLES })
        .then((r) => r.samples)
        .catch((error) => {
          byEnv.delete(env);
          if (error instanceof ApiError && error.status === 404) return null;
          throw error;
        });
      byEnv.set(env, promise);
    }
    return byEnv.get(env);
  };
}

/** One helper: name, expression editor with the error marked in place, and the value preview. */
export class HelperRow {
  /**
   * @param {{name: string, expression: string}} helper what the row starts with
   * @param {object} form what the row needs of its form
   * @param {() => string} form.env the env the expression is checked and previewed in
   * @param {(env: string) => Promise<object[] | null>} form.samplesFor transitions to preview on (see previewSamples)
   * @param {(row: HelperRow) => void} form.onRemove its Remove button was pressed
   * @param {(row: HelperRow) => void} form.onFocus its expression got the focus (a variable's click inserts there)
   */
  constructor({ name, expression }, { env, samplesFor, onRemove, onFocus }) {
    this.currentEnv = env;
    this.samplesFor = samplesFor;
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
    this.removeButton = h("button", { type: "button", class: "btn btn-icon", onclick: () => onRemove(this) }, "Remove");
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
    this.textarea.addEventListener("focus", () => onFocus(this));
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
    const env = this.currentEnv();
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
    try {
      const samples = await this.samplesFor(env);
      if (sequence !== this.sequence || this.destroyed) return;
      this.preview.hidden = false;
      if (!samples) {
        this.previewCanvas.hidden = true;
        this.previewRange.replaceChildren();
        this.previewSummary.textContent = PREVIEW_UNAVAILABLE;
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
