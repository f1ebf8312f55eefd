// What the service offers (environments, methods, presets), fetched once per page load and shared by pages.

import { getEnv, listEnvs, listMethods, listPresets, listRegisteredEnvIds } from "./api.js";

let envsPromise = null;
let methodsPromise = null;
let presetsPromise = null;

function cached(promise, reset) {
  return promise.catch((error) => {
    reset();
    throw error;
  });
}

/** The environments, by id order of the API: [{id, action_kind, obs_dim, action_dim, variables, ...}]. */
export function getEnvs() {
  envsPromise ??= cached(listEnvs().then((r) => r.data), () => (envsPromise = null));
  return envsPromise;
}

let registeredPromise = null;
const describedEnvs = new Map();

/** Every registered env id, the listed ones first ([] when the server cannot say). */
export function getRegisteredEnvIds() {
  registeredPromise ??= listRegisteredEnvIds()
    .then((r) => r.data)
    .catch(() => {
      registeredPromise = null;
      return [];
    });
  return registeredPromise;
}

/** One env's description, listed or not, fetched once; rejects with the server's reason (404 / 422). */
export function describeEnv(envId) {
  if (!describedEnvs.has(envId)) {
    describedEnvs.set(
      envId,
      cached(getEnv(envId), () => describedEnvs.delete(envId)),
    );
  }
  return describedEnvs.get(envId);
}

/** The methods with their hyperparameters: [{id, description, uses_helpers, hyperparameters}]. */
export function getMethods() {
  methodsPromise ??= cached(listMethods().then((r) => r.data), () => (methodsPromise = null));
  return methodsPromise;
}

/** The paper's experiments as run bodies: [{id, experiment, title, description, run}]. */
export function getPresets() {
  presetsPromise ??= cached(listPresets().then((r) => r.data), () => (presetsPromise = null));
  return presetsPromise;
}

/** method id -> hyperparameter name -> default, for reading a run's effective config. */
export async function getDefaultsByMethod() {
  const methods = await getMethods();
  const defaults = {};
  for (const method of methods) {
    defaults[method.id] = Object.fromEntries(method.hyperparameters.map((p) => [p.name, p.default]));
  }
  return defaults;
}
