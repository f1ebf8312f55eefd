// Building DOM from data without HTML strings: text always goes in through textContent / text nodes, so
// nothing the server sends (expressions, notes, error messages) is ever parsed as markup.

/**
 * `h("button", {class: "btn", onclick: fn, "aria-label": "Remove"}, "text", childNode, [more])`.
 * Attributes: `class`, `dataset`, `style` (object), `on<event>` (listener), booleans, and anything else as an
 * attribute; `null`/`undefined`/`false` values are skipped. Children: strings (text nodes), nodes, arrays.
 */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === null || value === undefined || value === false) continue;
    if (key === "class") el.className = value;
    else if (key === "dataset") Object.assign(el.dataset, value);
    else if (key === "style" && typeof value === "object") Object.assign(el.style, value);
    else if (key.startsWith("on") && typeof value === "function") el.addEventListener(key.slice(2), value);
    else if (key === "value") el.value = value;
    else if (key === "checked") el.checked = Boolean(value);
    else if (key === "text") el.textContent = value;
    else if (value === true) el.setAttribute(key, "");
    else el.setAttribute(key, String(value));
  }
  append(el, children);
  return el;
}

function append(el, children) {
  for (const child of children) {
    if (child === null || child === undefined || child === false) continue;
    if (Array.isArray(child)) append(el, child);
    else if (child instanceof Node) el.appendChild(child);
    else el.appendChild(document.createTextNode(String(child)));
  }
}

/** Replace the children of `el`. */
export function setChildren(el, ...children) {
  el.replaceChildren();
  append(el, children);
  return el;
}

let nextId = 0;
/** A unique element id with a readable prefix (labels and descriptions need ids). */
export function uid(prefix = "id") {
  nextId += 1;
  return `${prefix}-${nextId}`;
}

/** `fn` called once `ms` after the last call. */
export function debounce(fn, ms) {
  let timer = null;
  const debounced = (...args) => {
    clearTimeout(timer);
    timer = setTimeout(() => fn(...args), ms);
  };
  debounced.cancel = () => clearTimeout(timer);
  return debounced;
}

/**
 * `fn` (async) one call at a time: a call while one is in flight makes one more run after it, however many
 * came. A refetch asked for after an event thus always starts after that event, and an older answer arriving
 * late never has the last word. Returns the promise of the run in flight (or of the one queued after it).
 */
export function latestOnly(fn) {
  let running = null;
  let queued = null;
  const run = () => {
    running = Promise.resolve()
      .then(fn)
      .finally(() => {
        running = null;
      });
    return running;
  };
  return () => {
    if (!running) return run();
    if (!queued) {
      queued = running.catch(() => {}).then(() => {
        queued = null;
        return run();
      });
    }
    return queued;
  };
}

/**
 * A page's event handler that holds the events arriving before the page is `ready()`, then replays them in
 * order: a fast run can start and end while the page loads, and its events must neither be lost nor drawn on
 * a page with nothing to draw them on. Returns `{ handle(event), ready() }`; after `ready()` events pass
 * straight through.
 */
export function holdUntilReady(handler) {
  let held = [];
  return {
    handle(event) {
      if (held) held.push(event);
      else handler(event);
    },
    ready() {
      const replay = held || [];
      held = null;
      for (const event of replay) handler(event);
    },
  };
}

/**
 * Resolves once the browser has painted what the current task drew: a task queued from the next animation
 * frame runs after that frame's paint. Work that can wait (the parts of a page below the fold) waits for it,
 * so the first paint carries only what was drawn for it. A hidden tab runs no animation frames, so the
 * promise also resolves after `fallbackMs` (throttled there to a second or more, which is fine unseen).
 */
export function nextPaint(fallbackMs = 200) {
  return new Promise((resolve) => {
    requestAnimationFrame(() => setTimeout(resolve, 0));
    setTimeout(resolve, fallbackMs);
  });
}

/** A labelled form field: `<div class="field"><label for>Label</label>control<p hint/></div>`. */
export function field(label, control, { hint, className = "" } = {}) {
  if (!control.id) control.id = uid("field");
  const hintEl = hint ? h("p", { class: "field-hint", id: `${control.id}-hint` }, hint) : null;
  if (hintEl) control.setAttribute("aria-describedby", hintEl.id);
  return h("div", { class: `field ${className}`.trim() }, h("label", { for: control.id }, label), control, hintEl);
}
