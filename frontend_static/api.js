// The service's HTTP API, one async function per endpoint. JSON bodies keep the API's snake_case field
// names; everything else here is camelCase. Errors become ApiError with the status and FastAPI's `detail`.

const TOKEN_KEY = "rewardlab.token";

/** The bearer token of a service started with one (kept in this browser's localStorage). */
export function getToken() {
  try {
    return window.localStorage.getItem(TOKEN_KEY) || "";
  } catch {
    return "";
  }
}

export function setToken(token) {
  window.localStorage.setItem(TOKEN_KEY, token.trim());
}

export class ApiError extends Error {
  /**
   * @param {number} status HTTP status (0 when the server could not be reached)
   * @param {unknown} detail FastAPI's `detail`: a string, or a list of `{loc, msg, type, ...}` items
   */
  constructor(status, detail) {
    super(ApiError.describe(status, detail));
    this.name = "ApiError";
    this.status = status;
    this.detail = detail;
  }

  /** Detail items as a list (a string detail becomes one item). */
  get items() {
    if (Array.isArray(this.detail)) return this.detail;
    return [{ msg: String(this.detail ?? this.message), loc: [] }];
  }

  static describe(status, detail) {
    if (status === 0) return "The server cannot be reached.";
    if (typeof detail === "string") return detail;
    if (Array.isArray(detail)) return detail.map((d) => d.msg).join("; ");
    return `HTTP ${status}`;
  }
}

function withQuery(path, params = {}) {
  const search = new URLSearchParams();
  for (const [key, value] of Object.entries(params)) {
    if (value === undefined || value === null || value === "") continue;
    if (Array.isArray(value)) value.forEach((v) => search.append(key, String(v)));
    else search.append(key, String(value));
  }
  const query = search.toString();
  return query ? `${path}?${query}` : path;
}

/** A URL the browser opens itself (links, EventSource), carrying the token as `?token=` when there is one. */
function browserUrl(path, params = {}) {
  const token = getToken();
  return withQuery(path, token ? { ...params, token } : params);
}

/** The answer index.html asked for early to this GET, once (then later requests ask the server again). */
function takeEarlyAnswer(url) {
  const early = window.rewardlabEarlyAnswers;
  const answer = early?.get(url);
  if (answer) early.delete(url);
  return answer;
}

async function request(method, path, { body, params, signal } = {}) {
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const token = getToken();
  if (token) headers.Authorization = `Bearer ${token}`;
  const url = withQuery(path, params);
  let response;
  try {
    const early = method === "GET" && !signal ? takeEarlyAnswer(url) : undefined;
    response = await (early ??
      fetch(url, {
        method,
        headers,
        body: body === undefined ? undefined : JSON.stringify(body),
        signal,
      }));
  } catch (error) {
    if (error.name === "AbortError") throw error;
    throw new ApiError(0, String(error));
  }
  if (response.status === 204) return null;
  const text = await response.text();
  let data = null;
  if (text) {
    try {
      data = JSON.parse(text);
    } catch {
      data = text;
    }
  }
  if (!response.ok) throw new ApiError(response.status, data && data.detail !== undefined ? data.detail : data);
  return data;
}

// --- catalog -------------------------------------------------------------------------------------------

/** GET /api/health -> {"status": "ok"} */
export function getHealth(options) {
  return request("GET", "/api/health", options);
}

/**
 * GET /api/envs -> {"data": [{id, action_kind, obs_dim, action_dim, variables: [{name, index, description}],
 * builtin_variables: [{name, width, description}]}]}; width null: one number per step (a discrete action).
 */
export function listEnvs(options) {
  return request("GET", "/api/envs", options);
}

/** GET /api/envs/registered -> {"data": [every registered id, the listed first], "listed": [...], "count"} */
export function listRegisteredEnvIds(options) {
  return request("GET", "/api/envs/registered", options);
}

/** GET /api/envs/{id}: any registered env, described (404 with a "did you mean", or 422 saying why it cannot be used). */
export function getEnv(envId, options) {
  return request("GET", `/api/envs/${encodeURIComponent(envId)}`, options);
}

/**
 * GET /api/envs/{id}/samples: real transitions of the env under random actions, for the helper preview.
 * Not in the service yet (requested): a 404 means the preview cannot run on this server.
 * Expected -> {"env", "seed", "samples": [{obs, action, next_obs, t, done}]}
 */
export function getEnvSamples(envId, { count = 256, seed = 0, ...options } = {}) {
  return request("GET", `/api/envs/${encodeURIComponent(envId)}/samples`, { ...options, params: { count, seed } });
}

/** GET /api/methods -> {"data": [{id, description, uses_helpers, hyperparameters: [{name, default, type, doc, group}]}]} */
export function listMethods(options) {
  return request("GET", "/api/methods", options);
}

/** GET /api/presets -> {"data": [{id, experiment, title, description, run: <POST /api/runs body>}]} */
export function listPresets(options) {
  return request("GET", "/api/presets", options);
}

// --- helper rewards --------------------------------------------------------------------------------------

/**
 * GET /api/helper-rewards/functions: the expression language's functions (core's HELPER_FUNCTIONS).
 * Not in the service yet (requested). Expected -> {"data": [{name, signature, description}], "count"}
 */
export function listHelperFunctions(options) {
  return request("GET", "/api/helper-rewards/functions", options);
}

/** POST /api/helper-rewards/validate -> 200, or ApiError 422 with detail [{msg, position, end_position}] */
export function validateHelperReward(env, expression, options) {
  return request("POST", "/api/helper-rewards/validate", { ...options, body: { env, expression } });
}

/** POST /api/helper-rewards/evaluate -> {"values": [...], "num_nonfinite", "num_clipped"} */
export function evaluateHelperReward(env, expression, samples, { seed = 0, ...options } = {}) {
  return request("POST", "/api/helper-rewards/evaluate", { ...options, body: { env, expression, samples, seed } });
}

// --- runs ------------------------------------------------------------------------------------------------

/** POST /api/runs {env, method, helpers, total_steps, seed, delay, config, tags, notes} -> 201 RunPublic */
export function createRun(body, options) {
  return request("POST", "/api/runs", { ...options, body });
}

/** POST /api/runs/estimate (the body of POST /api/runs) -> {planned_steps, steps_per_second, seconds, basis}; stores nothing. */
export function estimateRun(body, options) {
  return request("POST", "/api/runs/estimate", { ...options, body });
}

/** GET /api/runs?status=&env=&method=&tag=&sweep=&limit=&offset=&sort= -> {"data": [RunPublic], "count"} */
export function listRuns({ status, env, method, tag, sweep, limit = 200, offset = 0, sort = "-created_at", ...options } = {}) {
  return request("GET", "/api/runs", { ...options, params: { status, env, method, tag, sweep, limit, offset, sort } });
}

// --- sweeps -------------------------------------------------------------------------------------------

/** GET /api/sweeps -> {"data": [SweepPublic], "count"} */
export function listSweeps({ limit = 100, offset = 0, ...options } = {}) {
  return request("GET", "/api/sweeps", { ...options, params: { limit, offset } });
}

/** GET /api/sweeps/{id} -> SweepPublic {id, name, status, axes, num_runs, status_counts, run_ids, spec} */
export function getSweep(sweepId, options) {
  return request("GET", `/api/sweeps/${sweepId}`, options);
}

/** POST /api/sweeps/{id}/cancel -> SweepPublic (every queued or running run of it is cancelled) */
export function cancelSweep(sweepId, options) {
  return request("POST", `/api/sweeps/${sweepId}/cancel`, options);
}

/** GET /api/runs/{id} -> RunPublic */
export function getRun(runId, options) {
  return request("GET", `/api/runs/${runId}`, options);
}

/** PATCH /api/runs/{id} {tags?, notes?} -> RunPublic */
export function updateRun(runId, { tags, notes }, options) {
  const body = {};
  if (tags !== undefined) body.tags = tags;
  if (notes !== undefined) body.notes = notes;
  return request("PATCH", `/api/runs/${runId}`, { ...options, body });
}

/** POST /api/runs/{id}/resume -> RunPublic, queued again (409 unless the run is interrupted) */
export function resumeRun(runId, options) {
  return request("POST", `/api/runs/${runId}/resume`, options);
}

/** POST /api/runs/{id}/cancel -> RunPublic (409 once the run has ended) */
export function cancelRun(runId, options) {
  return request("POST", `/api/runs/${runId}/cancel`, options);
}

/** DELETE /api/runs/{id} -> 204 */
export function deleteRun(runId, options) {
  return request("DELETE", `/api/runs/${runId}`, options);
}

/**
 * GET /api/runs/{id}/metrics?keys=&after=&max_points=&final_points= -> {"series": {key: {steps, values, points,
 * final, area}}, "last_step"}. With maxPoints, a longer series comes reduced for drawing (its first and last
 * point exact) and says in ``points`` how many it has at full resolution; with finalPoints, each series also
 * gives its mean over its last finalPoints values (``final``) and its area under the curve per step (``area``),
 * both at full resolution.
 */
export function getRunMetrics(runId, { keys, after, maxPoints, finalPoints, ...options } = {}) {
  const params = { keys: keys ? keys.join(",") : undefined, after, max_points: maxPoints, final_points: finalPoints };
  return request("GET", `/api/runs/${runId}/metrics`, { ...options, params });
}

/** GET /api/runs/{id}/metrics.csv: every stored point, for a download link. */
export function runMetricsCsvUrl(runId) {
  return browserUrl(`/api/runs/${runId}/metrics.csv`);
}

/**
 * GET /api/runs/{id}/helper-weights -> {"helpers": [{name, steps, mean, std, p10, p90, flipped_fraction,
 * verdict: {verdict, weight, interval, confidence, window_start_step, iterations} | null}], "bands", "final"}.
 * `series: false`: the verdicts only (the series lists come back empty).
 */
export function getHelperWeights(runId, { series, ...options } = {}) {
  return request("GET", `/api/runs/${runId}/helper-weights`, { ...options, params: { series } });
}

/**
 * GET /api/runs/{id}/helper-weights/map?helper=&x=&y=&checkpoint=&size= -> {helper, helpers, x, y, variables,
 * checkpoint, checkpoints, x_values, y_values, z: [row per y][column per x], visited: [[x, y]], held,
 * colour_bound, base_weight, state_dependent, seed, episode_return}
 */
export function getHelperWeightMap(runId, { helper, x, y, checkpoint, size, ...options } = {}) {
  return request("GET", `/api/runs/${runId}/helper-weights/map`, { ...options, params: { helper, x, y, checkpoint, size } });
}

/** GET /api/runs/{id}/checkpoints -> {"data": [{env_steps, size_bytes, episode_return, download_url}], count, latest, best} */
export function getRunCheckpoints(runId, options) {
  return request("GET", `/api/runs/${runId}/checkpoints`, options);
}

// --- rollouts (the 3D viewer) -------------------------------------------------------------------------

/** POST /api/runs/{id}/rollouts {checkpoint: "latest" | "best" | step, seed} -> 201 RolloutPublic (pending) */
export function createRollout(runId, { checkpoint = "latest", seed = 0 } = {}, options) {
  return request("POST", `/api/runs/${runId}/rollouts`, { ...options, body: { checkpoint, seed } });
}

/** GET /api/runs/{id}/rollouts/{rid} -> RolloutPublic ({status: pending | running | ready | failed, ...}) */
export function getRollout(runId, rolloutId, options) {
  return request("GET", `/api/runs/${runId}/rollouts/${rolloutId}`, options);
}

/** GET /api/runs/{id}/rollouts -> {"data": [RolloutPublic], "count"} */
export function listRollouts(runId, options) {
  return request("GET", `/api/runs/${runId}/rollouts`, options);
}

/** The URLs of a ready rollout a browser opens itself: the live viewer, the recording, viser's replay. */
export function rolloutUrls(rollout) {
  const recording = browserUrl(rollout.recording_url);
  return {
    viewer: browserUrl(rollout.viewer_url),
    recording,
    video: browserUrl(rollout.video_url),
    replay: withQuery("/viser-client/", { playbackPath: recording }),
  };
}

// --- events ----------------------------------------------------------------------------------------------

/** GET /api/events (Server-Sent Events of every run); `lastEventId` resumes after that event. */
export function eventsUrl(lastEventId) {
  return browserUrl("/api/events", { last_event_id: lastEventId });
}

/** GET /api/runs/{id}/events (one run's Server-Sent Events). */
export function runEventsUrl(runId, lastEventId) {
  return browserUrl(`/api/runs/${runId}/events`, { last_event_id: lastEventId });
}
