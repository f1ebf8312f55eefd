"""What every job launcher shares: the :class:`Runner` interface and :class:`SchedulingRunner`, its scheduler.

Routes talk to a :class:`Runner` only (``start``, ``cancel``, ``status``, ``shutdown``). The database is the
source of truth: a run is queued by inserting its row; ``start`` only tells the runner to look at the queue
now rather than at its next tick.

:class:`SchedulingRunner` is the loop both backends run in a thread of the API process; each tick it

1. ends the runs whose job ended (``failed`` with the reason, or ``cancelled`` if that was asked for),
2. stops jobs that did not honour a cancel within ``cancel_grace_s``,
3. ends the runs of other processes that have no live worker (:func:`end_orphaned_runs`), and
4. claims the oldest queued runs it has room for and launches them.

A backend (local processes, Ray tasks) supplies only how to launch, watch and stop one job, how much room
there is, and how to wait for something to happen.
"""

from __future__ import annotations

import abc
import logging
import os
import signal
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Generic, Literal, Protocol, TypeVar

from sqlalchemy import select
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session

from app.db.crud.queue import claim_run, read_queued_run_ids
from app.db.crud.runs import transition_run
from app.db.engine import checkpoint_wal, make_engine
from app.db.models import Run
from app.worker.recovery import end_orphaned_runs, this_host

logger = logging.getLogger(__name__)

ORPHAN_SWEEP_INTERVAL_S = 2.0
WAL_CHECKPOINT_INTERVAL_S = 10.0
SHUTDOWN_REASON = "the service shut down while the run was training"


@dataclass(frozen=True)
class WorkerStatus:
    """What the launcher knows about a run's worker (the run's status itself is in the database)."""

    run_id: int
    state: Literal["not_started", "running", "exited"]
    pid: int | None = None
    exitcode: int | None = None
    host: str | None = None
    """The worker's host: this machine for local processes, the node Ray placed it on for Ray tasks."""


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


@dataclass(kw_only=True)
class Job:
    """One launched run, as the scheduler tracks it; a backend adds its handle (process, task ref)."""

    run_id: int
    cancel_deadline: float | None = None
    """When the job must have stopped by itself (after a cancel request), else it is stopped."""


JobT = TypeVar("JobT", bound=Job)


class SchedulingRunner(abc.ABC, Generic[JobT]):
    """The scheduler thread and the Runner interface on top of a backend's launch/watch/stop of one job."""

    thread_name = "rewardlab-scheduler"
    force_cancel_timeout_s = 7.0
    """How long ``cancel(force=True)`` waits for the job to be gone."""

    def __init__(
        self,
        *,
        database_url: str,
        runs_dir: Path,
        heartbeat_interval_s: float,
        stale_heartbeat_s: float,
        cancel_grace_s: float,
        tick_s: float,
        niceness: int,
    ) -> None:
        self.database_url = database_url
        self.runs_dir = Path(runs_dir)
        self.heartbeat_interval_s = heartbeat_interval_s
        self.stale_heartbeat_s = stale_heartbeat_s
        self.cancel_grace_s = cancel_grace_s
        self.tick_s = tick_s
        self.niceness = niceness
        self._engine = make_engine(database_url, pool_size=2)
        self._host = this_host()
        self._pid = os.getpid()
        self._lock = threading.Lock()
        self._jobs: dict[int, JobT] = {}
        self._exited: dict[int, WorkerStatus] = {}
        self._stopping = threading.Event()
        self._last_sweep = 0.0
        self._last_checkpoint = time.monotonic()
        self._thread = threading.Thread(target=self._loop, name=self.thread_name, daemon=True)

    def _start_thread(self) -> None:
        """Start scheduling; a subclass calls it at the end of its ``__init__``."""
        self._thread.start()

    # --- what a backend supplies ------------------------------------------------------------------------

    @abc.abstractmethod
    def _launch(self, run_id: int) -> JobT | None:
        """Start the job of a claimed run; None (after failing the run with the reason) if it cannot."""

    @abc.abstractmethod
    def _collect_ended(self) -> list[tuple[JobT, str]]:
        """The jobs that ended since the last call, each with what to say if its run is still running."""

    @abc.abstractmethod
    def _stop(self, job: JobT, *, wait: bool) -> None:
        """Stop the job's worker (called once its cancel deadline passed, and at shutdown)."""

    @abc.abstractmethod
    def _free_slots(self) -> int:
        """How many more jobs may start now."""

    @abc.abstractmethod
    def _wait(self) -> None:
        """Sleep until something may have happened (a wake-up, a job ending), at most ``tick_s``."""

    @abc.abstractmethod
    def _wake(self) -> None:
        """Make ``_wait`` return now."""

    @abc.abstractmethod
    def _worker_status(self, job: JobT) -> WorkerStatus:
        """What ``status`` says of a job (its pid and host, and its exit code once it exited)."""

    def _after_shutdown(self) -> None:
        """Release what the backend holds, once every job was stopped."""

    # --- the interface ----------------------------------------------------------------------------------

    def start(self, run_id: int) -> None:
        logger.debug("run %d queued", run_id)
        self._wake()

    def cancel(self, run_id: int, *, force: bool = False) -> None:
        # Only the scheduler thread stops jobs; this sets the deadline and, with force, waits for the end.
        with self._lock:
            job = self._jobs.get(run_id)
            if job is not None:
                now = time.monotonic()
                deadline = now if force else now + self.cancel_grace_s
                job.cancel_deadline = min(job.cancel_deadline or deadline, deadline)
        self._wake()
        if force and job is not None:
            give_up = time.monotonic() + self.force_cancel_timeout_s
            while time.monotonic() < give_up:
                with self._lock:
                    if run_id not in self._jobs:
                        return
                time.sleep(0.02)
            logger.error("run %d: its worker did not stop after a forced cancel", run_id)

    def status(self, run_id: int) -> WorkerStatus:
        with self._lock:
            job = self._jobs.get(run_id)
            if job is not None:
                return self._worker_status(job)
            return self._exited.get(run_id, WorkerStatus(run_id, "not_started"))

    def shutdown(self) -> None:
        if self._stopping.is_set():
            return
        self._stopping.set()
        self._wake()
        self._thread.join(timeout=10)
        with self._lock:
            jobs = list(self._jobs.values())
        # Marked first: a worker that records one more event sees its run is no longer running and stops.
        for job in jobs:
            with Session(self._engine) as session, session.begin():
                transition_run(
                    session=session,
                    run_id=job.run_id,
                    to="interrupted",
                    from_statuses=("running",),
                    error=SHUTDOWN_REASON,
                )
        for job in jobs:
            self._stop(job, wait=False)
        for job in jobs:
            self._stop(job, wait=True)
        self._collect_ended()
        with self._lock:
            self._jobs.clear()
        self._after_shutdown()
        try:
            checkpoint_wal(self._engine)
        except (SQLAlchemyError, sqlite3.Error):  # the store busy, say: SQLite does it later
            logger.exception("WAL checkpoint at shutdown failed")
        self._engine.dispose()

    # --- the scheduler thread ---------------------------------------------------------------------------

    def _loop(self) -> None:
        while not self._stopping.is_set():
            try:
                self._tick()
            except Exception:
                # Broad on purpose: this thread is the only one that starts runs and notices their ends, so
                # it must outlive a bad tick (a full disk, a store or cluster briefly unreachable, a bug).
                # Logged; the next tick tries again.
                logger.exception("scheduler tick failed")
            self._wait()

    def _tick(self) -> None:
        for job, reason in self._collect_ended():
            self._end_run(job, reason)
        self._enforce_cancellations()
        now = time.monotonic()
        if now - self._last_sweep >= ORPHAN_SWEEP_INTERVAL_S:
            self._last_sweep = now
            with self._lock:
                own = set(self._jobs)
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

    def _end_run(self, job: JobT, reason: str) -> None:
        """The job ended: a run still ``running`` was cancelled (if asked) or failed with ``reason``."""
        with Session(self._engine) as session, session.begin():
            cancelled = bool(
                session.scalar(select(Run.cancel_requested).where(Run.id == job.run_id))
            )
            if cancelled:
                transition_run(
                    session=session, run_id=job.run_id, to="cancelled", from_statuses=("running",)
                )
            elif transition_run(
                session=session,
                run_id=job.run_id,
                to="failed",
                from_statuses=("running",),
                error=reason,
            ):
                logger.warning("run %d failed: %s", job.run_id, reason)
        with self._lock:
            exited = self._worker_status(job)
            self._exited[job.run_id] = WorkerStatus(
                job.run_id, "exited", exited.pid, exited.exitcode, exited.host
            )
            self._jobs.pop(job.run_id, None)

    def _enforce_cancellations(self) -> None:
        with self._lock:
            jobs = list(self._jobs.values())
        if not jobs:
            return
        with Session(self._engine) as session:
            flagged = set(
                session.scalars(
                    select(Run.id).where(
                        Run.id.in_([j.run_id for j in jobs]), Run.cancel_requested.is_(True)
                    )
                ).all()
            )
        now = time.monotonic()
        for job in jobs:
            with self._lock:
                if job.run_id in flagged and job.cancel_deadline is None:
                    job.cancel_deadline = now + self.cancel_grace_s
                due = job.cancel_deadline is not None and now >= job.cancel_deadline
            if due:
                self._stop(job, wait=False)

    def _start_queued(self) -> None:
        if self._stopping.is_set():
            return
        with Session(self._engine) as session:
            if not read_queued_run_ids(session=session, limit=1):
                return
        free = self._free_slots()
        if free <= 0:
            return
        with Session(self._engine) as session:
            queued = read_queued_run_ids(session=session, limit=free)
        for run_id in queued:
            with Session(self._engine) as session, session.begin():
                claimed = claim_run(
                    session=session,
                    run_id=run_id,
                    runner_pid=self._pid,
                    host=self._host,  # a Ray worker replaces it with its own host once it starts
                    run_dir=str(self.runs_dir / str(run_id)),
                )
            if not claimed:  # cancelled meanwhile, or taken by another service on the same store
                continue
            job = self._launch(run_id)
            if job is not None:
                with self._lock:
                    self._jobs[run_id] = job

    def _fail_to_launch(self, run_id: int, reason: str) -> None:
        with Session(self._engine) as session, session.begin():
            transition_run(
                session=session,
                run_id=run_id,
                to="failed",
                from_statuses=("running",),
                error=reason,
            )

    def _own_jobs(self) -> list[JobT]:
        with self._lock:
            return list(self._jobs.values())
