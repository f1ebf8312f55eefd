"""``create_app(settings)``: the FastAPI application, its lifespan, the API under /api and the dashboard at /."""

from __future__ import annotations

import asyncio
import functools
import gc
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.concurrency import run_in_threadpool
from fastapi.staticfiles import StaticFiles
from sqlalchemy import Engine
from sqlalchemy.orm import Session

import core
from app.api import api_router, documented_methods
from app.api.errors import install_error_handlers
from app.api.openapi import install_openapi, operation_id
from app.api.routes.runs import RunListCache
from app.config import Settings, get_settings
from app.dashboard_files import DashboardFiles
from app.db.crud.events import prune_events
from app.db.crud.queue import resume_interrupted_runs
from app.db.crud.rollouts import fail_unfinished_rollouts
from app.db.engine import make_engine
from app.db.schema import upgrade_schema
from app.series_cache import SeriesCache
from app.viewer.pool import ViewerPool
from app.viewer.session import viser_client_dir
from app.worker.ray_runner import RayRunner
from app.worker.recovery import end_orphaned_runs
from app.worker.rollouts import RolloutRunner
from app.worker.runner import LocalProcessRunner, Runner

logger = logging.getLogger(__name__)


@functools.cache
def freeze_long_lived_objects() -> None:
    """Move what the process holds at its first start-up out of the garbage collector's view, once.

    Everything imported by then (torch, gymnasium: some 200k objects) lives as long as the process. A full
    collection walks them all, 100-500 ms here, and lands on whichever request is running; frozen, they are
    never walked again. Once per process: a second app in the same process (the tests start hundreds) would
    pay the full collection again and gain nothing, so the objects stay frozen until the process exits.
    """
    gc.collect()
    gc.freeze()


FRONTEND_DIRS = (
    Path(__file__).resolve().parent / "frontend_static",
    Path(__file__).resolve().parents[1] / "frontend_static",
)
"""Where the dashboard (static files, no build step; served at / after the API routes) may be, in order: in
the installed package, where a wheel puts the top-level frontend_static/ folder (pyproject.toml maps it to
``app.frontend_static``), then that folder itself, next to app/ in a source checkout or an editable install."""


def find_frontend_dir() -> Path:
    """The first of :data:`FRONTEND_DIRS` that holds ``index.html``.

    Raises:
        RuntimeError: none does (an install without the dashboard would answer 404 at /).
    """
    for folder in FRONTEND_DIRS:
        if (folder / "index.html").is_file():
            return folder
    looked_at = ", ".join(str(folder) for folder in FRONTEND_DIRS)
    raise RuntimeError(
        f"the dashboard is missing: no index.html in {looked_at} (a wheel of rewardlab carries it "
        "as app/frontend_static/, a checkout as frontend_static/): reinstall rewardlab"
    )


async def apply_event_retention(engine: Engine, settings: Settings) -> None:
    """Prune the event log every ``event_prune_interval_s`` (:func:`app.db.crud.events.prune_events`)."""

    def prune() -> None:
        with Session(engine) as session, session.begin():
            pruned = prune_events(session=session, retain_s=settings.event_retention_s)
        if pruned:
            logger.debug("pruned %d events past their retention", pruned)

    while True:
        try:
            await run_in_threadpool(prune)
        except Exception:
            # Broad on purpose: a locked or briefly unreachable store is expected, and nothing awaits
            # this task, so anything escaping it would end the pruning for good, unseen. Logged; the next
            # round tries again.
            logger.exception("pruning the event log failed")
        await asyncio.sleep(settings.event_prune_interval_s)


def make_runner(settings: Settings) -> Runner:
    """The job launcher of ``settings.backend``: local worker processes, or Ray tasks (imports ray)."""
    if settings.backend == "ray":
        return RayRunner.from_settings(settings)
    return LocalProcessRunner.from_settings(settings)


def create_app(settings: Settings | None = None, *, runner: Runner | None = None) -> FastAPI:
    """The service.

    Args:
        settings: defaults to the ``REWARDLAB_*`` environment (:func:`app.config.get_settings`).
        runner: the job launcher; defaults to :func:`make_runner`'s, built at start-up from the settings
            (tests pass a fake one that trains nothing).
    """
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        settings.check_exposure()  # also when served by a plain `uvicorn` rather than `rewardlab serve`
        engine = make_engine(settings.database_url)
        upgrade_schema(engine)
        # After a crash of a previous service, its runs are still marked running: end those with no worker.
        with Session(engine) as session, session.begin():
            for ended in end_orphaned_runs(
                session=session, stale_after_s=settings.stale_heartbeat_s
            ):
                logger.warning(
                    "run %d marked %s at start-up: %s", ended.run_id, ended.status, ended.reason
                )
            resumed = (
                resume_interrupted_runs(
                    session=session, checkpoint_usable=core.checkpoint_resumable
                )
                if settings.resume_interrupted
                else []
            )
            for resumption in resumed:
                logger.warning(
                    "run %d resumed at start-up from env step %d",
                    resumption.run.id,
                    resumption.from_step,
                )
            failed = fail_unfinished_rollouts(
                session=session, reason="the service stopped before the rollout was ready"
            )
            if failed:
                logger.warning("%d unfinished rollouts marked failed at start-up", failed)
        Path(settings.artifact_root).mkdir(parents=True, exist_ok=True)
        app.state.engine = engine
        app.state.runner = runner or make_runner(settings)
        app.state.rollout_runner = RolloutRunner(database_url=settings.database_url)
        # The 3D viewers, one per opened rollout: always on loopback (viser has no token check).
        app.state.viewer = (
            ViewerPool(host="127.0.0.1", port=settings.viewer_port, max_viewers=settings.viewer_max)
            if settings.viewer
            else None
        )
        freeze_long_lived_objects()
        retention = asyncio.create_task(apply_event_retention(engine, settings))
        try:
            yield
        finally:
            retention.cancel()
            app.state.rollout_runner.shutdown()
            if app.state.viewer is not None:
                app.state.viewer.close()
            app.state.runner.shutdown()
            engine.dispose()

    app = FastAPI(
        title="RewardLab",
        summary="Train PPO with helper rewards whose weights are learned by implicit gradients.",
        description="Runs train in worker processes and are stored in a database.",
        version="0.1.0",
        lifespan=lifespan,
        generate_unique_id_function=operation_id,
    )

    install_error_handlers(app, documented_methods())
    app.state.settings = settings
    app.state.run_list_cache = RunListCache()
    app.state.series_cache = SeriesCache(settings.series_cache_mib * 2**20)
    app.include_router(api_router)
    install_openapi(app, token_required=settings.token is not None)
    # viser's own prebuilt client (one self-contained page): replays a rollout's .viser recording with
    # /viser-client/?playbackPath=/api/runs/<id>/rollouts/<rid>/recording.viser, no live viewer needed.
    client_dir = viser_client_dir()
    if client_dir is not None:
        app.mount(
            "/viser-client", StaticFiles(directory=client_dir, html=True), name="viser-client"
        )
    app.mount("/", DashboardFiles(find_frontend_dir()), name="frontend")
    return app
