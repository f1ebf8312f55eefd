"""Runs: submit, list, read, label, cancel, delete; and their metrics, as JSON, CSV and helper weights."""

from __future__ import annotations

import asyncio
import csv
import io
import logging
import shutil
import statistics
from collections import OrderedDict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse
from sqlalchemy.orm import Session

import core
from app.api.deps import (
    MAX_ROW_NUMBER,
    RUN_NOT_FOUND,
    EngineDep,
    Offset,
    ReadSessionDep,
    RunId,
    RunnerDep,
    SessionDep,
    SettingsDep,
    run_or_404,
)
from app.api.openapi import created_response
from app.db.crud import metrics as metric_store
from app.db.crud import queue as run_queue
from app.db.crud import runs as run_store
from app.db.crud.driver import runs_version
from app.db.crud.runs import NewRun
from app.db.engine import read_only
from app.db.models import ACTIVE_STATUSES
from app.downsample import final_value, min_max_reduce, normalized_area_under_curve
from app.run_config import AcceptedRun, validate_run_request
from app.run_summary import planned_steps
from app.schemas import (
    ErrorMessage,
    HelperVerdictPublic,
    HelperWeightSeries,
    HelperWeightsPublic,
    MetricSeries,
    MetricsPublic,
    RunCreate,
    RunEstimate,
    RunPublic,
    RunsPublic,
    RunStatus,
    RunUpdate,
    ValidationErrorBody,
    VerdictBands,
)
from app.series_cache import SeriesCache

logger = logging.getLogger(__name__)

router = APIRouter(prefix="/runs", tags=["runs"])

_NOT_FOUND_RESPONSE: dict[int | str, dict[str, Any]] = {
    status.HTTP_404_NOT_FOUND: {"description": RUN_NOT_FOUND}
}


def accept_run(run_in: RunCreate, *, check_device: bool) -> AcceptedRun:
    """``validate_run_request`` on a request body (a RunValidationError is the 422 that lists them all)."""
    return validate_run_request(
        env=run_in.env,
        method=run_in.method,
        helpers=[(h.name, h.expression) for h in run_in.helpers],
        total_steps=run_in.total_steps,
        seed=run_in.seed,
        delay=run_in.delay,
        config=run_in.config,
        device=run_in.device,
        strict_helpers=run_in.strict_helpers,
        check_device=check_device,
    )


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    responses={
        **created_response("run"),
        status.HTTP_422_UNPROCESSABLE_CONTENT: {
            "model": ValidationErrorBody,
            "description": "Nothing was stored. ``detail`` lists every problem, each with ``loc`` naming "
            "the field (``['body', 'helpers', 0, 'expression']``), ``msg`` and ``type``; helper "
            "expression errors add ``position``/``end_position`` (0-based character offsets) and "
            "``helper_index``; unknown config keys add ``valid``.",
        },
    },
)
def create_run(
    run_in: RunCreate,
    session: SessionDep,
    runner: RunnerDep,
    settings: SettingsDep,
    response: Response,
) -> RunPublic:
    """Queue a run. It is validated completely first (env, method, helpers, hyperparameters, ranges,
    device), and its whole config (``resolved_config``: every hyperparameter) is built once and stored."""
    accepted = accept_run(run_in, check_device=settings.backend == "local")
    with session.begin():
        run = run_store.create_run(
            session=session,
            run=NewRun(
                env=run_in.env,
                method=run_in.method,
                helpers=[h.model_dump() for h in run_in.helpers],
                total_steps=run_in.total_steps,
                seed=run_in.seed,
                delay=run_in.delay,
                config=accepted.config,
                resolved_config=accepted.resolved_config,
                tags=run_in.tags,
                notes=run_in.notes,
            ),
        )
        public = RunPublic.model_validate(run, from_attributes=True)
    runner.start(public.id)
    response.headers["Location"] = f"/api/runs/{public.id}"
    return public


@router.post(
    "/estimate",
    responses={
        status.HTTP_422_UNPROCESSABLE_CONTENT: {
            "model": ValidationErrorBody,
            "description": "The run would be refused: the same items as ``POST /api/runs``.",
        }
    },
)
def estimate_run(run_in: RunCreate, session: ReadSessionDep) -> RunEstimate:
    """How long the run would take on this service: its planned steps at the median speed of the latest
    finished runs of the same env and method here (of the same env, when there are none). Stores nothing."""
    accepted = accept_run(run_in, check_device=False)
    ppo = accepted.resolved_config["ppo"]
    planned = planned_steps(
        run_in.total_steps, num_envs=ppo["num_envs"], num_steps=ppo["num_steps"]
    )
    with session.begin():
        speeds = run_store.recent_speeds(session=session, env=run_in.env, method=run_in.method)
        basis = f"{run_in.env} with {run_in.method}"
        if not speeds:
            speeds = run_store.recent_speeds(session=session, env=run_in.env, method=None)
            basis = f"{run_in.env} (any method)"
    if not speeds:
        return RunEstimate(
            planned_steps=planned,
            steps_per_second=None,
            seconds=None,
            basis=f"no finished run of {run_in.env} on this service yet",
        )
    speed = statistics.median(speeds)
    return RunEstimate(
        planned_steps=planned,
        steps_per_second=speed,
        seconds=planned / speed,
        basis=f"median of the {len(speeds)} latest finished run{'s' if len(speeds) > 1 else ''} of {basis}",
    )


class RunListCache:
    """Serialized ``GET /api/runs`` responses, served again while the store's version is unchanged.

    Dashboards poll the list; while runs train it changes a few times a second, and between changes every
    poll would rebuild the same JSON. The version (:func:`app.db.crud.driver.runs_version`) is read in the
    same snapshot as the list, so a cached body is exactly what a fresh query returned. Concurrent misses for
    one query share a single rebuild: otherwise each change would make every waiting poller rebuild the list
    at once. Used from the event loop only (no lock needed).
    """

    def __init__(self, size: int = 64) -> None:
        self._entries: OrderedDict[tuple[Any, ...], tuple[tuple[Any, ...], bytes]] = OrderedDict()
        self._building: dict[tuple[Any, ...], asyncio.Future[bytes]] = {}
        self._size = size

    async def get(
        self,
        key: tuple[Any, ...],
        version: tuple[Any, ...],
        build: Callable[[], tuple[tuple[Any, ...], bytes]],
    ) -> bytes:
        """The body for ``key`` at ``version`` or later, building it in the thread pool if needed."""
        entry = self._entries.get(key)
        if entry is not None and entry[0] == version:
            self._entries.move_to_end(key)
            return entry[1]
        pending = self._building.get(key)
        if pending is not None:  # a rebuild is under way (begun at most one rebuild ago): share it
            return await asyncio.shield(pending)
        future: asyncio.Future[bytes] = asyncio.get_running_loop().create_future()
        self._building[key] = future
        try:
            built_version, body = await run_in_threadpool(build)
            self._entries[key] = (built_version, body)
            self._entries.move_to_end(key)
            while len(self._entries) > self._size:
                self._entries.popitem(last=False)
            future.set_result(body)
            return body
        except BaseException as error:  # any end, cancellation included, must wake the waiters
            future.set_exception(error)
            future.exception()  # retrieved: waiters re-raise it; none waiting is not an error
            raise
        finally:
            del self._building[key]


async def get_series_cache(request: Request) -> SeriesCache:
    return request.app.state.series_cache


SeriesCacheDep = Annotated[SeriesCache, Depends(get_series_cache)]


async def get_run_list_cache(request: Request) -> RunListCache:
    return request.app.state.run_list_cache


@router.get("", response_model=RunsPublic)
async def read_runs(
    engine: EngineDep,
    cache: Annotated[RunListCache, Depends(get_run_list_cache)],
    status_filter: Annotated[
        list[RunStatus] | None,
        Query(
            alias="status",
            description="Only runs in these statuses (repeat the parameter for several).",
        ),
    ] = None,
    env: Annotated[str | None, Query(description="Only runs on this env id.")] = None,
    method: Annotated[str | None, Query(description="Only runs of this method.")] = None,
    tag: Annotated[str | None, Query(description="Only runs with this tag.")] = None,
    sweep: Annotated[
        int | None, Query(ge=0, le=MAX_ROW_NUMBER, description="Only runs of this sweep.")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Offset = 0,
    sort: Annotated[
        run_store.RunSort, Query(description="Field to sort by; a leading - sorts descending.")
    ] = ("-created_at"),
) -> Response:
    """Runs, newest first by default, filtered and paged; ``count`` is the number matching the filters."""
    key = (tuple(status_filter or ()), env, method, tag, sweep, limit, offset, sort)

    def build() -> tuple[tuple[Any, ...], bytes]:
        # Version and list from one snapshot, so the body is exactly the state the version names.
        with Session(read_only(engine)) as session, session.begin():
            connection = session.connection()
            version = runs_version(
                dbapi_connection=connection.connection.dbapi_connection, dialect=connection.dialect
            )
            runs, count = run_store.read_runs(
                session=session,
                status=status_filter or (),
                env=env,
                method=method,
                tag=tag,
                sweep_id=sweep,
                limit=limit,
                offset=offset,
                sort=sort,
            )
            public = RunsPublic(
                data=[RunPublic.model_validate(run, from_attributes=True) for run in runs],
                count=count,
            )
        return version, public.model_dump_json().encode()

    # The version check is a sub-millisecond read that never waits (readers do not wait in WAL mode), so it
    # runs on the event loop and holds no connection across an await: under many concurrent pollers the
    # thread-pool hops and GIL hand-offs would cost more than the read. A rebuild goes to the thread pool.
    dbapi_connection = engine.raw_connection()
    try:
        version = runs_version(dbapi_connection=dbapi_connection, dialect=engine.dialect)
    finally:
        dbapi_connection.close()  # back to the pool
    body = await cache.get(key, version, build)
    return Response(content=body, media_type="application/json")


@router.get("/{run_id}", responses=_NOT_FOUND_RESPONSE)
def read_run(run_id: RunId, session: ReadSessionDep) -> RunPublic:
    with session.begin():
        return RunPublic.model_validate(run_or_404(session, run_id), from_attributes=True)


@router.patch("/{run_id}", responses=_NOT_FOUND_RESPONSE)
def update_run(run_id: RunId, run_in: RunUpdate, session: SessionDep) -> RunPublic:
    """Change a run's tags and/or notes (any status)."""
    with session.begin():
        run = run_or_404(session, run_id)
        run_store.update_run_labels(session=session, run=run, tags=run_in.tags, notes=run_in.notes)
        return RunPublic.model_validate(run, from_attributes=True)


@router.post(
    "/{run_id}/cancel",
    responses={
        **_NOT_FOUND_RESPONSE,
        status.HTTP_409_CONFLICT: {
            "description": "The run already ended (finished, failed, interrupted)."
        },
    },
)
def cancel_run(run_id: RunId, session: SessionDep, runner: RunnerDep) -> RunPublic:
    """Cancel a run: a queued one at once; a running one stops within seconds (poll it or watch its events)."""
    with session.begin():
        run = run_or_404(session, run_id)
        if run.status in ("finished", "failed", "interrupted"):
            raise HTTPException(
                status_code=status.HTTP_409_CONFLICT,
                detail=f"Run already ended: it is {run.status}",
            )
        flagged = run_queue.request_cancel(session=session, run_id=run_id)
        assert flagged is not None  # it exists: read above, in the same write transaction
        public = RunPublic.model_validate(flagged, from_attributes=True)
    runner.cancel(run_id)
    return public


@router.post(
    "/{run_id}/resume",
    status_code=status.HTTP_202_ACCEPTED,
    responses={
        **_NOT_FOUND_RESPONSE,
        status.HTTP_409_CONFLICT: {
            "model": ErrorMessage,
            "description": "The run is not interrupted or failed (a queued, running, cancelled or "
            "finished run cannot resume), or it was trained by ``rewardlab train`` rather than by the "
            "service.",
        },
    },
)
def resume_run(run_id: RunId, session: SessionDep, runner: RunnerDep) -> RunPublic:
    """Queue an interrupted or failed run again; it continues from its newest checkpoint (or from the start
    if it saved none). What it recorded after that checkpoint is dropped, so every step is recorded once; live
    streams get a ``resumed`` event with ``from_step``."""
    with session.begin():
        run = run_or_404(session, run_id)
        if run.source != "api":
            raise HTTPException(
                status_code=status.HTTP_409_CONFLICT,
                detail=f"Run {run_id} was trained by `rewardlab train`, not by the service: "
                "the service cannot resume it",
            )
        try:
            resumed = run_queue.resume_run(
                session=session, run_id=run_id, checkpoint_usable=core.checkpoint_resumable
            )
        except run_queue.NotResumableError as error:
            raise HTTPException(status_code=status.HTTP_409_CONFLICT, detail=str(error)) from None
        assert resumed is not None  # it exists: read above, in the same write transaction
        public = RunPublic.model_validate(resumed.run, from_attributes=True)
    runner.start(run_id)
    return public


@router.delete("/{run_id}", status_code=status.HTTP_204_NO_CONTENT, responses=_NOT_FOUND_RESPONSE)
def delete_run(
    run_id: RunId, session: SessionDep, runner: RunnerDep, settings: SettingsDep
) -> Response:
    """Delete a run: its worker is stopped first, then its metrics, events and (service runs') files."""
    with session.begin():
        run = run_or_404(session, run_id)
        if run.status in ("queued", "running"):
            # Re-read: the scheduler may have started the run since it was read above.
            run = run_queue.request_cancel(session=session, run_id=run_id) or run
        active = run.status == "running"
        run_dir = run.run_dir if run.owns_run_dir else None
    if active:
        runner.cancel(run_id, force=True)
    with session.begin():
        run_store.delete_run(session=session, run_id=run_id)
    if run_dir is not None:
        _remove_run_dir(Path(run_dir), Path(settings.artifact_root))
    return Response(status_code=status.HTTP_204_NO_CONTENT)


def _remove_run_dir(run_dir: Path, runs_dir: Path) -> None:
    # Only ever a folder inside the service's runs_dir: a stored path is not trusted to point elsewhere.
    try:
        if (
            run_dir.resolve().is_relative_to(runs_dir.resolve())
            and run_dir.resolve() != runs_dir.resolve()
        ):
            shutil.rmtree(run_dir, ignore_errors=True)
    except OSError:
        logger.exception("could not delete %s", run_dir)


def _parse_keys(keys: str | None) -> list[str] | None:
    if keys is None:
        return None
    return [k.strip() for k in keys.split(",") if k.strip()]


@router.get("/{run_id}/metrics", responses=_NOT_FOUND_RESPONSE)
def read_run_metrics(
    run_id: RunId,
    session: ReadSessionDep,
    cache: SeriesCacheDep,
    keys: Annotated[
        str | None,
        Query(
            description="Comma-separated metric keys (default: all, plus episode/return and episode/length)."
        ),
    ] = None,
    after: Annotated[
        int | None,
        Query(
            ge=-MAX_ROW_NUMBER,
            le=MAX_ROW_NUMBER,
            description="Only points with step > after (a cursor).",
        ),
    ] = None,
    max_points: Annotated[
        int | None,
        Query(
            ge=4,
            le=MAX_ROW_NUMBER,
            description="Reduce each longer series to at most this many points for drawing: the first and "
            "last point exactly, and between them each bucket's lowest and highest (2 per pixel column of "
            "a chart). Default: full resolution.",
        ),
    ] = None,
    final_points: Annotated[
        int | None,
        Query(
            ge=1,
            le=MAX_ROW_NUMBER,
            description="Also give each series' final value (the mean of its last final_points values) "
            "and its area under the curve per step, both at full resolution (of the points after "
            "``after``), so that a reduced series still tabulates exactly.",
        ),
    ] = None,
) -> MetricsPublic:
    """Series by key: ``{"series": {key: {"steps": [...], "values": [...]}}}``, full resolution unless
    ``max_points`` asks for a reduction (a reduced series says how many points it has in ``points``).

    Steps are env steps. Besides core's metric keys, ``episode/return`` and ``episode/length`` hold one point
    per finished episode (its true primary return), at the env steps when it ended.
    """
    wanted = _parse_keys(keys)
    with session.begin():
        run = run_or_404(session, run_id)
        if wanted is None:  # every key: a script's export, not a page's (pages name their keys)
            series = metric_store.read_series_arrays(session=session, run_id=run_id)
        else:
            series = cache.read(session=session, run=run, keys=wanted)
    public = {}
    for key, (all_steps, all_values) in series.items():
        start = 0 if after is None else int(np.searchsorted(all_steps, after, side="right"))
        steps, values = all_steps[start:], all_values[start:]
        if not steps.size:
            continue
        if max_points is not None and steps.size > max_points:
            drawn_steps, drawn_values = min_max_reduce(steps, values, max_points)
            points = int(steps.size)
        else:
            drawn_steps, drawn_values, points = steps.tolist(), values.tolist(), None
        public[key] = MetricSeries.model_construct(
            steps=drawn_steps,
            values=drawn_values,
            points=points,
            final=None if final_points is None else final_value(values, final_points),
            area=None if final_points is None else normalized_area_under_curve(steps, values),
        )
    last_step = max((s.steps[-1] for s in public.values()), default=None)
    return MetricsPublic.model_construct(series=dict(sorted(public.items())), last_step=last_step)


@router.get(
    "/{run_id}/metrics.csv",
    response_class=StreamingResponse,
    responses={**_NOT_FOUND_RESPONSE, 200: {"content": {"text/csv": {}}}},
)
def read_run_metrics_csv(run_id: RunId, session: ReadSessionDep) -> StreamingResponse:
    """Every stored point, one per line: ``key,step,value`` (the metric keys, then the episode series)."""
    with session.begin():
        run_or_404(session, run_id)
        rows = list(metric_store.iter_metric_rows(session=session, run_id=run_id))

    def lines() -> Iterator[str]:
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["key", "step", "value"])
        for start in range(0, len(rows), 5000):
            writer.writerows(
                (key, step, repr(value)) for key, step, value in rows[start : start + 5000]
            )
            yield buffer.getvalue()
            buffer.seek(0)
            buffer.truncate()
        yield buffer.getvalue()

    return StreamingResponse(
        lines(),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="run-{run_id}-metrics.csv"'},
    )


@router.get("/{run_id}/helper-weights", responses=_NOT_FOUND_RESPONSE)
def read_run_helper_weights(
    run_id: RunId,
    session: ReadSessionDep,
    cache: SeriesCacheDep,
    series: Annotated[
        bool,
        Query(
            description="false: only the verdicts (each helper's series lists come back empty), for a "
            "page that tabulates many runs' verdicts."
        ),
    ] = True,
) -> HelperWeightsPublic:
    """Per helper, the learned weight z over training (mean, std, 10th and 90th percentile, fraction flipped)
    and the verdict so far: keep, fade or flip, with its 95% interval and confidence.

    From the ``shaping/helper_weight_*/<name>`` metrics; methods with fixed weights report none (empty lists,
    no verdict). The verdict reads the last quarter of the outer steps logged so far; ``final`` says whether
    the run has stopped.
    """
    with session.begin():
        run = run_or_404(session, run_id)
        helpers = metric_store.read_helper_weights(
            session=session,
            run=run,
            read_series=lambda keys: {
                key: (steps.tolist(), values.tolist())
                for key, (steps, values) in cache.read(session=session, run=run, keys=keys).items()
            },
        )
        final = run.status not in ACTIVE_STATUSES
        method = core.METHODS.get(run.method)
    return HelperWeightsPublic(
        helpers=[
            HelperWeightSeries(
                **_helper_series_fields(h, with_series=series),
                verdict=HelperVerdictPublic.model_validate(h["verdict"]) if h["verdict"] else None,
            )
            for h in helpers
        ],
        bands=VerdictBands(
            keep_at_least=core.VERDICT_KEEP_AT_LEAST,
            flip_at_most=core.VERDICT_FLIP_AT_MOST,
            window_fraction=core.VERDICT_WINDOW_FRACTION,
        ),
        final=final,
        learns_helper_weights=method is not None and method.learns_helper_weights,
        fixed_helper_weight=method.fixed_helper_weight if method is not None else None,
    )


def _helper_series_fields(helper: dict[str, Any], *, with_series: bool) -> dict[str, Any]:
    """A helper's name and series as read (or empty series: the verdicts were asked for alone)."""
    return {
        key: value if with_series or key == "name" else []
        for key, value in helper.items()
        if key != "verdict"
    }
