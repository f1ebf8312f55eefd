"""The job launcher: a small interface, and the local implementation that runs each job in its own process.

Routes talk to a :class:`Runner` only (``start``, ``cancel``, ``status``, ``shutdown``), so a cluster backend can
replace local processes without touching them. The database is the source of truth: a run is queued by
inserting its row; ``start`` only tells the runner to look at the queue now rather than at its next tick.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
import time
from dataclasses import dataclass
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Literal, Protocol

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.config import Settings
from app.db import crud
from app.db.engine import checkpoint_wal, make_engine
from app.db.models import Run
from app.worker.job import run_job
from app.worker.recovery import end_orphaned_runs, this_host

logger = logging.getLogger(__name__)

KILL_AFTER_TERMINATE_S = 2.0
"""A worker that ignores SIGTERM this long gets SIGKILL."""
ORPHAN_SWEEP_INTERVAL_S = 2.0
WAL_CHECKPOINT_INTERVAL_S = 10.0


@dataclass(frozen=True)
class WorkerStatus:
    """What the launcher knows about a run's worker (the run's status itself is in the database)."""

    run_id: int
    state: Literal["not_started", "running", "exited"]
    pid: int | None = None
    exitcode: int | None = None
    host: str | None = None
    """The worker's host where the launcher knows it (Ray: as the worker reported it; local: None)."""


class Runner(Protocol):
    """Launches, stops and watches training jobs for runs stored in the database."""

    def start(self, run_id: int) -> None:
        """The run was queued: start it when a worker slot is free (queued runs start in FIFO order)."""

    def cancel(self, run_id: int, *, force: bool = False) -> None:
        """A cancel was requested in the database: make sure the worker stops (at once with ``force``)."""

    def status(self, run_id: int) -> WorkerStatus:
        """The worker of ``run_id``, as far as this launcher knows."""

    def shutdown(self) -> None:
        """Stop launching; end running workers, marking their runs ``interrupted``."""


def describe_exit(pid: int | None, exitcode: int | None) -> str:
    """``worker process 123 exited with signal SIGKILL``, or ``... with code 1``."""
    who = f"worker process {pid}" if pid is not None else "worker process"
    if exitcode is None:
        return f"{who} was lost"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"{who} exited with signal {name}"
    if exitcode == 0:
        return f"{who} exited without recording a result"
    return f"{who} exited with code {exitcode}"


@dataclass
class _Worker:
    run_id: int
    process: BaseProcess
    cancel_deadline: float | None = None
    kill_deadline: float | None = None


class LocalProcessRunner:
    """Each run in its own ``spawn``-ed process, at most ``max_workers`` at once, the rest queued.

    A scheduler thread in the API process wakes on a worker's exit (its process sentinel), on ``start``/
    ``cancel``, or every ``tick_s``, and then: ends the runs of workers that died (even by SIGKILL) as
    ``failed`` with the reason; terminates workers that did not honour a cancel within ``cancel_grace_s``;
    ends runs of other processes that have no live worker; and starts the oldest queued runs in free slots.
    """

    def __init__(
        self,
        *,
        database_url: str,
        runs_dir: Path,
        max_workers: int,
        heartbeat_interval_s: float = 2.0,
        stale_heartbeat_s: float = 30.0,
        cancel_grace_s: float = 5.0,
        tick_s: float = 0.2,
        niceness: int = 10,
    ) -> None:
        self.database_url = database_url
        self.runs_dir = Path(runs_dir)
        self.max_workers = max_workers
        self.heartbeat_interval_s = heartbeat_interval_s
        self.stale_heartbeat_s = stale_heartbeat_s
        self.cancel_grace_s = cancel_grace_s
        self.tick_s = tick_s
        self.niceness = niceness
        self._context = multiprocessing.get_context("spawn")
        self._engine = make_engine(database_url, pool_size=2)
        self._host = this_host()
        self._pid = os.getpid()
        self._lock = threading.Lock()
        self._workers: dict[int, _Worker] = {}
        self._exited: dict[int, WorkerStatus] = {}
        self._stopping = threading.Event()
        # A pipe rather than a threading.Event: the scheduler waits on it and on the workers' sentinels at once.
        self._wake_reader, self._wake_writer = self._context.Pipe(duplex=False)
        self._wake_lock = threading.Lock()
        self._last_sweep = 0.0
        self._last_checkpoint = time.monotonic()
        self._thread = threading.Thread(target=self._loop, name="rewardlab-scheduler", daemon=True)
        self._thread.start()

    @classmethod
    def from_settings(cls, settings: Settings) -> LocalProcessRunner:
        return cls(
            database_url=settings.database_url,
            runs_dir=settings.artifact_root,
            max_workers=settings.max_workers,
            heartbeat_interval_s=settings.heartbeat_interval_s,
            stale_heartbeat_s=settings.stale_heartbeat_s,
            cancel_grace_s=settings.cancel_grace_s,
            tick_s=settings.scheduler_tick_s,
            niceness=settings.worker_niceness,
        )

    # --- the interface ----------------------------------------------------------------------------------

    def start(self, run_id: int) -> None:
        logger.debug("run %d queued", run_id)
        self._wake()

    def cancel(self, run_id: int, *, force: bool = False) -> None:
        # Only the scheduler thread touches processes; this sets the deadline and, with force, waits for it.
        with self._lock:
            worker = self._workers.get(run_id)
            if worker is not None:
                now = time.monotonic()
                deadline = now if force else now + self.cancel_grace_s
                worker.cancel_deadline = min(worker.cancel_deadline or deadline, deadline)
        self._wake()
        if force and worker is not None:
            give_up = time.monotonic() + KILL_AFTER_TERMINATE_S + 5.0
            while time.monotonic() < give_up:
                with self._lock:
                    if run_id not in self._workers:
                        return
                time.sleep(0.02)
            logger.error("run %d: worker did not stop after a forced cancel", run_id)

    def status(self, run_id: int) -> WorkerStatus:
        with self._lock:
            worker = self._workers.get(run_id)
            if worker is not None:
                return WorkerStatus(run_id, "running", worker.process.pid)
            return self._exited.get(run_id, WorkerStatus(run_id, "not_started"))

    def shutdown(self) -> None:
        if self._stopping.is_set():
            return
        self._stopping.set()
        self._wake()
        self._thread.join(timeout=10)
        with self._lock:
            workers = list(self._workers.values())
        for worker in workers:
            with Session(self._engine) as session, session.begin():
                crud.transition_run(
                    session=session,
                    run_id=worker.run_id,
                    to="interrupted",
                    from_statuses=("running",),
                    error="the service shut down while the run was training",
                )
        for worker in workers:
            self._stop_process(worker, wait=False)
        for worker in workers:
            self._stop_process(worker, wait=True)
        self._reap()
        try:
            checkpoint_wal(self._engine)
        except Exception:
            logger.exception("WAL checkpoint at shutdown failed")
        self._engine.dispose()
        self._wake_reader.close()
        self._wake_writer.close()

    @property
    def worker_pids(self) -> dict[int, int | None]:
        """Run id -> pid of each live worker (for tests and diagnostics)."""
        with self._lock:
            return {run_id: w.process.pid for run_id, w in self._workers.items()}

    # --- the scheduler thread ---------------------------------------------------------------------------

    def _wake(self) -> None:
        with self._wake_lock, contextlib.suppress(OSError):  # OSError: closed during shutdown
            self._wake_writer.send_bytes(b"!")

    def _loop(self) -> None:
        while not self._stopping.is_set():
            try:
                self._tick()
            except Exception:  # e.g. the disk is full: keep watching, try again next tick
                logger.exception("scheduler tick failed")
            with self._lock:
                sentinels = [w.process.sentinel for w in self._workers.values()]
            ready = multiprocessing.connection.wait(
                [self._wake_reader, *sentinels], timeout=self.tick_s
            )
            if self._wake_reader in ready:
                while self._wake_reader.poll():
                    self._wake_reader.recv_bytes()

    def _tick(self) -> None:
        self._reap()
        self._enforce_cancellations()
        now = time.monotonic()
        if now - self._last_sweep >= ORPHAN_SWEEP_INTERVAL_S:
            self._last_sweep = now
            with self._lock:
                own = set(self._workers)
            with Session(self._engine) as session, session.begin():
                end_orphaned_runs(
                    session=session,
                    own_run_ids=own,
                    stale_after_s=self.stale_heartbeat_s,
                    host=self._host,
                    own_pid=self._pid,
                )
        self._start_queued()
        if now - self._last_checkpoint >= WAL_CHECKPOINT_INTERVAL_S:
            self._last_checkpoint = now
            checkpoint_wal(self._engine)

    def _reap(self) -> None:
        """End the runs of workers that exited; a run still ``running`` then failed (or was cancelled)."""
        with self._lock:
            exited = [w for w in self._workers.values() if w.process.exitcode is not None]
            for worker in exited:
                del self._workers[worker.run_id]
        for worker in exited:
            process = worker.process
            process.join()
            exitcode, pid = process.exitcode, process.pid
            with Session(self._engine) as session, session.begin():
                cancelled = bool(
                    session.scalar(select(Run.cancel_requested).where(Run.id == worker.run_id))
                )
                if cancelled:
                    crud.transition_run(
                        session=session,
                        run_id=worker.run_id,
                        to="cancelled",
                        from_statuses=("running",),
                    )
                elif crud.transition_run(
                    session=session,
                    run_id=worker.run_id,
                    to="failed",
                    from_statuses=("running",),
                    error=describe_exit(pid, exitcode),
                ):
                    logger.warning("run %d failed: %s", worker.run_id, describe_exit(pid, exitcode))
            with self._lock:
                self._exited[worker.run_id] = WorkerStatus(worker.run_id, "exited", pid, exitcode)
            process.close()

    def _enforce_cancellations(self) -> None:
        with self._lock:
            workers = list(self._workers.values())
        if not workers:
            return
        with Session(self._engine) as session:
            flagged = set(
                session.scalars(
                    select(Run.id).where(
                        Run.id.in_([w.run_id for w in workers]), Run.cancel_requested.is_(True)
                    )
                ).all()
            )
        now = time.monotonic()
        for worker in workers:
            with self._lock:
                if worker.run_id in flagged and worker.cancel_deadline is None:
                    worker.cancel_deadline = now + self.cancel_grace_s
                due = worker.cancel_deadline is not None and now >= worker.cancel_deadline
            if due:
                self._stop_process(worker, wait=False)

    def _stop_process(self, worker: _Worker, *, wait: bool) -> None:
        """SIGTERM, then SIGKILL if it is still alive ``KILL_AFTER_TERMINATE_S`` later."""
        process = worker.process
        if process.exitcode is not None:
            return
        now = time.monotonic()
        if worker.kill_deadline is None:
            worker.kill_deadline = now + KILL_AFTER_TERMINATE_S
            process.terminate()
        elif now >= worker.kill_deadline:
            process.kill()
        if wait:
            process.join(timeout=max(0.0, worker.kill_deadline - time.monotonic()))
            if process.exitcode is None:
                process.kill()
                process.join(timeout=5)

    def _start_queued(self) -> None:
        if self._stopping.is_set():
            return
        with self._lock:
            free = self.max_workers - len(self._workers)
        if free <= 0:
            return
        with Session(self._engine) as session:
            queued = crud.read_queued_run_ids(session=session, limit=free)
        for run_id in queued:
            run_dir = self.runs_dir / str(run_id)
            with Session(self._engine) as session, session.begin():
                claimed = crud.claim_run(
                    session=session,
                    run_id=run_id,
                    runner_pid=self._pid,
                    host=self._host,
                    run_dir=str(run_dir),
                )
            if not claimed:  # cancelled meanwhile, or taken by another service on the same store
                continue
            self._launch(run_id)

    def _launch(self, run_id: int) -> None:
        process = self._context.Process(
            target=run_job,
            kwargs={
                "run_id": run_id,
                "database_url": self.database_url,
                "runs_dir": str(self.runs_dir),
                "heartbeat_interval_s": self.heartbeat_interval_s,
                "niceness": self.niceness,
            },
            name=f"rewardlab-run-{run_id}",
            daemon=True,
        )
        try:
            process.start()
        except Exception as error:
            with Session(self._engine) as session, session.begin():
                crud.transition_run(
                    session=session,
                    run_id=run_id,
                    to="failed",
                    from_statuses=("running",),
                    error=f"could not start a worker process: {error}",
                )
            return
        with self._lock:
            self._workers[run_id] = _Worker(run_id=run_id, process=process)
        assert process.pid is not None  # started
        with Session(self._engine) as session, session.begin():
            crud.set_worker_pid(session=session, run_id=run_id, pid=process.pid)
        logger.info("run %d: worker process %d started", run_id, process.pid)
