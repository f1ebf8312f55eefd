// The dashboard's entry point: a hash router (bookmarkable URLs such as /#/runs/12), the shared event
// stream, the connection indicator and the token prompt for services started with a token.
//
// Routes: #/new (New run), #/runs (Runs), #/runs/<id> (Run), #/compare?runs=1,2,3 (Compare),
// #/watch?runs=1,2 (3D viewers side by side).
// A page module exports `mount(root, {params, query, navigate})` and may return a cleanup function.

import { ApiError, getToken, setToken } from "./api.js";
import { h, setChildren } from "./dom.js";
import { events } from "./events.js";

performance.mark("app:start");

const ROUTES = [
  { pattern: /^\/new$/, name: "new", load: () => import("./pages/newRun.js") },
  { pattern: /^\/runs$/, name: "runs", load: () => import("./pages/runs.js") },
  { pattern: /^\/runs\/(\d+)$/, name: "runs", keys: ["id"], load: () => import("./pages/run.js") },
  { pattern: /^\/compare$/, name: "compare", load: () => import("./pages/compare.js") },
  { pattern: /^\/watch$/, name: "compare", load: () => import("./pages/watch.js") },
];

const view = document.getElementById("view");
let cleanup = null;
let generation = 0;

/** Go to a dashboard path such as "/runs/12" or "/compare?runs=1,2". */
export function navigate(path) {
  const target = `#${path}`;
  if (window.location.hash === target) route();
  else window.location.hash = target;
}

function parseHash() {
  const raw = window.location.hash.replace(/^#/, "") || "/runs";
  const [path, queryString = ""] = raw.split("?");
  return { path: path || "/runs", query: new URLSearchParams(queryString) };
}

async function route() {
  const current = ++generation;
  if (cleanup) {
    try {
      cleanup();
    } finally {
      cleanup = null;
    }
  }
  const { path, query } = parseHash();
  if (path === "/" || path === "") {
    navigate("/runs");
    return;
  }
  const match = ROUTES.map((r) => ({ r, m: r.pattern.exec(path) })).find((x) => x.m);
  for (const link of document.querySelectorAll(".nav-links a")) {
    if (match && link.dataset.route === match.r.name) link.setAttribute("aria-current", "page");
    else link.removeAttribute("aria-current");
  }
  if (!match) {
    setChildren(view, notFound(path));
    return;
  }
  const params = {};
  (match.r.keys || []).forEach((key, i) => (params[key] = match.m[i + 1]));
  const page = h("div", { class: "page" });
  setChildren(view, page);
  try {
    const module = await match.r.load();
    if (current !== generation) return;
    const result = await module.mount(page, { params, query, navigate });
    if (current !== generation) {
      if (typeof result === "function") result();
      return;
    }
    cleanup = typeof result === "function" ? result : null;
  } catch (error) {
    if (current !== generation) return;
    setChildren(view, errorView(error));
  }
}

function notFound(path) {
  return h(
    "div",
    { class: "page" },
    h("h1", {}, "Page not found"),
    h("p", {}, `Nothing lives at #${path}. `, h("a", { href: "#/runs" }, "Go to the runs.")),
  );
}

function errorView(error) {
  if (error instanceof ApiError && error.status === 401) return tokenForm();
  return h(
    "div",
    { class: "page" },
    h("h1", {}, "Something went wrong"),
    h("p", { class: "error-text", role: "alert" }, error.message || String(error)),
    h("p", {}, h("button", { class: "btn", type: "button", onclick: () => route() }, "Try again")),
  );
}

function tokenForm() {
  const input = h("input", { type: "password", id: "token-input", autocomplete: "off", value: getToken() });
  const form = h(
    "form",
    {
      class: "card token-form",
      onsubmit: (event) => {
        event.preventDefault();
        setToken(input.value);
        window.location.reload();
      },
    },
    h("h1", {}, "This service needs a token"),
    h("p", {}, "It was started with REWARDLAB_TOKEN. The token is kept in this browser only."),
    h("div", { class: "field" }, h("label", { for: input.id }, "Token"), input),
    h("button", { class: "btn btn-primary", type: "submit" }, "Save token"),
  );
  return h("div", { class: "page" }, form);
}

function showConnection(state) {
  const box = document.querySelector(".connection");
  if (!box) return;
  box.dataset.state = state;
  box.querySelector(".connection-text").textContent =
    state === "live" ? "Live" : state === "reconnecting" ? "Reconnecting…" : "Connecting…";
}

events.onState(showConnection);
events.start();
window.addEventListener("hashchange", route);
route();
