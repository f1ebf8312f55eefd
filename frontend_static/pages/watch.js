// Watch (#/watch?runs=3,4): the latest checkpoint of each run rolled out (seed 0) and played side by side,
// each in its own live 3D viewer (the service opens one viser server per rollout, so they play apart).

import { createRollout, getRollout, getRun, getRunCheckpoints, listRollouts, rolloutUrls } from "../api.js";
import { h, setChildren } from "../dom.js";
import { formatSteps, formatValue } from "../format.js";

const ROLLOUT_POLL_MS = 250;
export const MAX_WATCHED = 4;

/** The run ids of `?runs=`, in order, without repeats; at most MAX_WATCHED. */
export function watchedRunIds(query) {
  const ids = (query.get("runs") || "")
    .split(",")
    .map((s) => Number(s.trim()))
    .filter((n) => Number.isInteger(n) && n > 0);
  return [...new Set(ids)].slice(0, MAX_WATCHED);
}

export async function mount(root, { query }) {
  const ids = watchedRunIds(query);
  let destroyed = false;
  const panes = ids.map((id) => ({ id, host: h("section", { class: "card watch-pane", dataset: { run: id } }, h("p", { class: "muted" }, `Run ${id}: rolling out…`)) }));
  setChildren(
    root,
    h(
      "header",
      { class: "page-header" },
      h("div", {}, h("h1", {}, "Watch side by side"), h("p", { class: "subtitle" }, "Each run's latest checkpoint, seed 0, in a 3D viewer of its own. Play, scrub and orbit each one apart.")),
      h("div", { class: "header-actions" }, ids.length ? h("a", { class: "btn btn-secondary", href: `#/compare?runs=${ids.join(",")}` }, "Compare these runs") : null),
    ),
    ids.length
      ? h("div", { class: "watch-grid", style: `grid-template-columns: repeat(${ids.length}, minmax(0, 1fr))` }, panes.map((p) => p.host))
      : h("p", { class: "empty-state" }, "No runs chosen. Pick two on the ", h("a", { href: "#/runs" }, "Runs"), " page and open Compare."),
  );

  async function show(pane) {
    try {
      const [run, rollouts, checkpoints] = await Promise.all([getRun(pane.id), listRollouts(pane.id), getRunCheckpoints(pane.id)]);
      // A ready rollout of the latest checkpoint (seed 0) is reused: each visit need not roll out again.
      const latest = checkpoints.data.at(-1)?.env_steps;
      let rollout =
        rollouts.data.find((r) => r.status === "ready" && r.seed === 0 && r.checkpoint_step === latest) ??
        (await createRollout(pane.id, { checkpoint: "latest", seed: 0 }));
      while (rollout.status === "pending" || rollout.status === "running") {
        await new Promise((resolve) => setTimeout(resolve, ROLLOUT_POLL_MS));
        if (destroyed) return;
        rollout = await getRollout(pane.id, rollout.id);
      }
      if (rollout.status !== "ready") throw new Error(`the rollout failed: ${rollout.error ?? rollout.status}`);
      if (destroyed) return;
      const urls = rolloutUrls(rollout);
      setChildren(
        pane.host,
        h("h2", {}, h("a", { href: `#/runs/${run.id}` }, `Run ${run.id}`), ` · ${run.method} · ${run.env}`),
        h("p", { class: "muted small" }, `checkpoint ${formatSteps(rollout.checkpoint_step)} steps · ${rollout.num_steps} steps · return ${formatValue(rollout.episode_return)} · `, h("a", { href: urls.viewer, target: "_blank", rel: "noopener" }, "open in its own tab")),
        h("iframe", { class: "watch-viewer", src: urls.viewer, title: `3D view of run ${run.id}` }),
      );
    } catch (error) {
      setChildren(pane.host, h("p", { class: "run-error", role: "alert" }, `Run ${pane.id}: ${error.message}`));
    }
  }

  panes.forEach(show);
  return () => {
    destroyed = true;
  };
}
