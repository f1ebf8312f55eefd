"""Rollouts for the 3D viewer, computed in a worker process: never in the API's event loop or its threads.

:class:`RolloutRunner` keeps one ``spawn``-ed process (a ``ProcessPoolExecutor`` of one, started at the first
request and kept warm, so only the first rollout pays for importing torch). :func:`rollout_job` is its body: it
marks the rollout ``running``, calls ``core.rollout_policy`` on the checkpoint, saves the data and a ``.viser``
recording under ``<run_dir>/rollouts/<id>/`` and marks it ``ready`` (or ``failed`` with the error). If the
process dies, the runner marks the rollout failed with the reason.

The same process renders a ready rollout's mp4 (:func:`app.viewer.video.video_job`) when it is first asked
for: MuJoCo renders offscreen there with ``MUJOCO_GL=egl``, which must be in the process's environment before
it imports mujoco, so the runner sets it (unless already set) before it spawns the process.
"""

from __future__ import annotations

import concurrent.futures
import logging
import multiprocessing
import os
import signal
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session

from app.db.crud.rollouts import transition_rollout
from app.db.engine import make_engine
from app.db.models import Rollout, utc_now
from app.errors import describe_exception

logger = logging.getLogger(__name__)


def _init_worker(niceness: int) -> None:
    # As run_job: Ctrl-C in the terminal reaches the whole group; the service decides when workers stop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if niceness:
        os.nice(niceness)
    import torch

    torch.set_num_threads(1)


def rollout_job(*, rollout_id: int, database_url: str, data_dir: str) -> str:
    """Compute rollout ``rollout_id`` (a pending row) into ``data_dir``; returns its final status."""
    import core
    from app.viewer.data import RECORDING_FILE, save_rollout
    from app.viewer.scene import record_rollout
    from app.viewer.session import scene_frames

    engine = make_engine(database_url, pool_size=1)
    try:
        with Session(engine) as session, session.begin():
            if not transition_rollout(
                session=session, rollout_id=rollout_id, to="running", from_statuses=("pending",)
            ):
                return "gone"
            rollout = session.get(Rollout, rollout_id)
            assert rollout is not None
            checkpoint, seed, max_steps = (
                rollout.checkpoint_path,
                rollout.seed,
                rollout.max_steps,
            )
        try:
            data = core.rollout_policy(
                checkpoint, seed=seed, max_steps=max_steps, deterministic=True
            )
            folder = Path(data_dir)
            save_rollout(data, folder)
            recording = record_rollout(scene_frames(data), frame_dt=data.frame_dt)
            (folder / RECORDING_FILE).write_bytes(recording)
        except Exception as error:
            # Broad on purpose: a rollout of a stored checkpoint can fail anywhere (loading it, its env,
            # recording the scene), and the row must say failed, with why, rather than stay running.
            logger.exception("rollout %d failed", rollout_id)
            with Session(engine) as session, session.begin():
                transition_rollout(
                    session=session,
                    rollout_id=rollout_id,
                    to="failed",
                    from_statuses=("running",),
                    values={"error": describe_exception(error)},
                )
            return "failed"
        with Session(engine) as session, session.begin():
            transition_rollout(
                session=session,
                rollout_id=rollout_id,
                to="ready",
                from_statuses=("running",),
                values={
                    "ready_at": utc_now(),
                    "num_steps": data.num_steps,
                    "episode_return": data.episode_return,
                },
            )
        return "ready"
    finally:
        engine.dispose()


class RolloutRunner:
    """Runs :func:`rollout_job` in one warm ``spawn``-ed worker process, in request order."""

    def __init__(self, *, database_url: str, niceness: int = 0) -> None:
        self.database_url = database_url
        self.niceness = niceness
        self._lock = threading.Lock()
        self._executor: ProcessPoolExecutor | None = None
        self._closed = False

    def _pool(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._closed:
                raise RuntimeError("the rollout runner is shut down")
            if self._executor is None:
                from app.viewer.video import offscreen_gl

                offscreen_gl()  # inherited by the spawned process, which imports mujoco at start
                self._executor = ProcessPoolExecutor(
                    max_workers=1,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=_init_worker,
                    initargs=(self.niceness,),
                )
            return self._executor

    def submit(self, *, rollout_id: int, data_dir: Path) -> Future[str]:
        """Queue rollout ``rollout_id`` (a pending row) for the worker."""
        try:
            future = self._pool().submit(
                rollout_job,
                rollout_id=rollout_id,
                database_url=self.database_url,
                data_dir=str(data_dir),
            )
        except (RuntimeError, OSError) as error:
            # A broken pool (its worker was killed: BrokenProcessPool is a RuntimeError), one shut down, or
            # no process to be had: start a fresh pool next time.
            with self._lock:
                self._executor = None
            self._mark_failed(rollout_id, f"could not start the rollout worker: {error}")
            raise
        future.add_done_callback(lambda done: self._done(rollout_id, done))
        return future

    def render_video(self, *, data_dir: Path) -> Future[str]:
        """Queue the rendering of the ready rollout in ``data_dir`` into its ``video.mp4`` (the future's path).

        Runs after the rollouts queued before it; a video already there is not rendered again.
        """
        from app.viewer.video import video_job

        try:
            return self._pool().submit(video_job, str(data_dir))
        except (RuntimeError, OSError):
            with self._lock:  # as submit: a broken pool is replaced next time
                self._executor = None
            raise

    def _done(self, rollout_id: int, future: Future[str]) -> None:
        if future.cancelled():
            self._mark_failed(rollout_id, "the service shut down before the rollout ran")
            return
        error = future.exception()
        if error is None:
            return
        if isinstance(error, concurrent.futures.process.BrokenProcessPool):
            with self._lock:
                self._executor = None
            reason = "the rollout worker process died"
        else:
            reason = describe_exception(error)
        logger.warning("rollout %d failed: %s", rollout_id, reason)
        self._mark_failed(rollout_id, reason)

    def _mark_failed(self, rollout_id: int, reason: str) -> None:
        engine = make_engine(self.database_url, pool_size=1)
        try:
            with Session(engine) as session, session.begin():
                transition_rollout(
                    session=session,
                    rollout_id=rollout_id,
                    to="failed",
                    from_statuses=("pending", "running"),
                    values={"error": reason},
                )
        except SQLAlchemyError:  # the store locked or unreachable: the row stays as it is, logged
            logger.exception("could not mark rollout %d failed", rollout_id)
        finally:
            engine.dispose()

    def shutdown(self) -> None:
        """Drop queued rollouts (marked failed), wait for the one computing (a second or two)."""
        with self._lock:
            self._closed = True
            executor, self._executor = self._executor, None
        if executor is not None:
            executor.shutdown(wait=True, cancel_futures=True)
