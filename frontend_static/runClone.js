// "Clone run": a stored run (GET /api/runs/{id}) as the new-run form's values, and what of the run the form
// cannot carry, so a clone never differs from its original without the page saying so. Pure (no DOM): tested
// under node (tests/frontend/test_run_clone.py).

/** The resolved config's settings the form has a field for (the rest are listed as not carried). */
const CARRIED_SETTINGS = new Set([
  "env_id",
  "method",
  "helpers",
  "total_steps",
  "seed",
  "delay",
  "device",
  "strict_helpers",
  "ppo",
  "method_config",
]);

/**
 * The form's values for a clone of `run`, and what the form cannot carry.
 *
 * Hyperparameters come from `run.resolved_config` when the run has one: every value it trained with, not just
 * the ones its request changed, so a default changed since then does not change the clone. A run stored
 * before RewardLab kept resolved configs gives only its changed hyperparameters (`run.config`).
 *
 * @param {object} run the run as GET /api/runs/{id} answers (RunPublic)
 * @param {object} offer what this service offers
 * @param {{id: string}[]} offer.methods the methods of GET /api/methods
 * @param {string[] | null} [offer.envIds] every env id the form can train; null or [] when the server cannot say
 * @returns {{
 *   sourceId: number,
 *   values: {env: string, method: string | null, helpers: {name: string, expression: string}[], total_steps: number,
 *            seed: number, delay: number, device: string | null, strict_helpers: boolean | null, tags: string[],
 *            notes: string},
 *   hyperparameters: Record<string, unknown>,
 *   notCarried: {name: string, value: unknown, reason: string}[],
 *   problems: string[],
 * }} `method` null: not offered here; `device`/`strict_helpers` null: the run did not store them (the form's
 *   defaults stay). `notCarried`: the run's settings outside the form's fields (hyperparameters the chosen
 *   method does not list are :func:`hyperparametersNotCarried`'s). `problems`: what keeps the clone from
 *   training as the original did until the designer picks something else.
 */
export function cloneOfRun(run, { methods, envIds = null }) {
  const resolved = run.resolved_config ?? null;
  const problems = [];
  const notCarried = [];
  const methodOffered = methods.some((m) => m.id === run.method);
  if (!methodOffered) {
    problems.push(`Run #${run.id} trained with the method ${run.method}, which this service no longer offers: pick another method.`);
  }
  if (envIds?.length && !envIds.includes(run.env)) {
    problems.push(`Run #${run.id} trained on the environment ${run.env}, which this service does not offer: pick another environment.`);
  }
  let hyperparameters;
  if (resolved) {
    hyperparameters = { ...(resolved.ppo ?? {}), ...(resolved.method_config ?? {}) };
    for (const [name, value] of Object.entries(resolved)) {
      if (!CARRIED_SETTINGS.has(name)) notCarried.push({ name, value, reason: "set by the service for each run, not by the form" });
    }
  } else {
    hyperparameters = { ...(run.config ?? {}) };
    const reason = "not stored with this run, which predates resolved configs: the form's defaults are used";
    notCarried.push({ name: "device", value: undefined, reason }, { name: "strict_helpers", value: undefined, reason });
    notCarried.push({
      name: "unchanged hyperparameters",
      value: undefined,
      reason: "this run stored only the hyperparameters its request changed: the others take today's defaults",
    });
  }
  const helpers = resolved?.helpers ?? run.helpers ?? [];
  return {
    sourceId: run.id,
    values: {
      env: resolved?.env_id ?? run.env,
      method: methodOffered ? run.method : null,
      helpers: helpers.map(({ name, expression }) => ({ name, expression })),
      total_steps: resolved?.total_steps ?? run.total_steps,
      seed: resolved?.seed ?? run.seed,
      delay: resolved?.delay ?? run.delay,
      device: resolved ? resolved.device : null,
      strict_helpers: resolved ? Boolean(resolved.strict_helpers) : null,
      tags: [...(run.tags ?? [])],
      notes: run.notes ?? "",
    },
    hyperparameters,
    notCarried,
    problems,
  };
}

/**
 * The cloned hyperparameters that `method` does not list (so its form has no field for them and the new run
 * does not get them), in their order: all of them when there is no method.
 *
 * @param {Record<string, unknown>} hyperparameters name -> value, as :func:`cloneOfRun` gives them
 * @param {{hyperparameters: {name: string}[]} | null | undefined} method one method of GET /api/methods
 * @returns {{name: string, value: unknown}[]}
 */
export function hyperparametersNotCarried(hyperparameters, method) {
  const listed = new Set((method?.hyperparameters ?? []).map((p) => p.name));
  return Object.entries(hyperparameters)
    .filter(([name]) => !listed.has(name))
    .map(([name, value]) => ({ name, value }));
}

/**
 * The run's settings the form has no field for, in one sentence grouped by reason ("" when there are none):
 * "Not carried: torch_threads 1, run_dir (set by the service for each run, not by the form)."
 *
 * @param {{name: string, value: unknown, reason: string}[]} notCarried as :func:`cloneOfRun` gives them
 */
export function notCarriedSentence(notCarried) {
  const byReason = new Map();
  for (const { name, value, reason } of notCarried) {
    if (!byReason.has(reason)) byReason.set(reason, []);
    byReason.get(reason).push(value === undefined || value === null ? name : `${name} ${describeValue(value)}`);
  }
  if (!byReason.size) return "";
  return `Not carried: ${[...byReason].map(([reason, names]) => `${names.join(", ")} (${reason})`).join("; ")}.`;
}

/** A setting's value in a sentence: JSON, but lists as "64, 64" and strings bare. */
export function describeValue(value) {
  if (value === undefined) return "";
  if (Array.isArray(value)) return value.map(describeValue).join(", ");
  if (typeof value === "string") return value;
  return JSON.stringify(value);
}
