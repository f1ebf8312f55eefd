"""The local backend: each run in its own ``spawn``-ed process on this machine, ``max_workers`` at once.

The scheduler (:class:`~app.worker.scheduling.SchedulingRunner`) is shared with the Ray backend; this module
says how a local job is launched (a process running :func:`~app.worker.standby.standby_main`, which imports
torch and then trains the one run it is sent), noticed when it ends (its process sentinel, so even a SIGKILL is
seen at once), and stopped (SIGTERM, then SIGKILL). With ``warm_workers`` a process per free slot is started
ahead, so a run posted to an idle service skips the interpreter's start and torch's import.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import multiprocessing.connection
import threading
import time
from dataclasses import dataclass
from multiprocessing.process import BaseProcess
from pathlib import Path

from sqlalchemy.orm import Session

from app.config import Settings
from app.db.crud.queue import set_worker_pid
from app.worker.scheduling import (
    Job,
    Runner,
    SchedulingRunner,
    WorkerStatus,
    describe_exit,
)
from app.worker.standby import standby_main

__all__ = [
    "KILL_AFTER_TERMINATE_S",
    "LocalProcessRunner",
    "Runner",
    "WorkerStatus",
    "describe_exit",
]

logger = logging.getLogger(__name__)

KILL_AFTER_TERMINATE_S = 2.0
"""A worker that ignores SIGTERM this long gets SIGKILL."""


@dataclass(kw_only=True)
class _Standby:
    """A started worker process that has no run yet; it trains the first job sent on ``jobs``."""

    process: BaseProcess
    jobs: multiprocessing.connection.Connection
    started_at: float


@dataclass(kw_only=True)
class _Worker(Job):
    process: BaseProcess
    pid: int | None = None
    exitcode: int | None = None
    kill_deadline: float | None = None


class LocalProcessRunner(SchedulingRunner[_Worker]):
    """Each run in its own ``spawn``-ed process, at most ``max_workers`` at once, the rest queued.

    The scheduler thread wakes on a worker's exit (its process sentinel), on ``start``/``cancel``, or every
    ``tick_s``; a worker that died (even by SIGKILL) fails its run with the exit's description
    (``worker process 123 exited with signal SIGKILL``).
    """

    force_cancel_timeout_s = KILL_AFTER_TERMINATE_S + 5.0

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
        warm_workers: bool = True,
    ) -> None:
        super().__init__(
            database_url=database_url,
            runs_dir=runs_dir,
            heartbeat_interval_s=heartbeat_interval_s,
            stale_heartbeat_s=stale_heartbeat_s,
            cancel_grace_s=cancel_grace_s,
            tick_s=tick_s,
            niceness=niceness,
        )
        self.max_workers = max_workers
        self.warm_workers = warm_workers
        self._standbys: list[
            _Standby
        ] = []  # only the scheduler thread touches it (and shutdown, after it)
        self._context = multiprocessing.get_context("spawn")
        # A pipe rather than a threading.Event: the scheduler waits on it and on the workers' sentinels at once.
        self._wake_reader, self._wake_writer = self._context.Pipe(duplex=False)
        self._wake_lock = threading.Lock()
        self._start_thread()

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
            warm_workers=settings.warm_workers,
        )

    @property
    def worker_pids(self) -> dict[int, int | None]:
        """Run id -> pid of each live worker (for tests and diagnostics)."""
        return {job.run_id: job.pid for job in self._own_jobs()}

    @property
    def standby_pids(self) -> list[int]:
        """Pids of the processes started ahead that have no run yet (for tests and diagnostics)."""
        return [s.process.pid for s in list(self._standbys) if s.process.pid is not None]

    # --- the backend --------------------------------------------------------------------------------------

    def _free_slots(self) -> int:
        return self.max_workers - len(self._own_jobs())

    def _launch(self, run_id: int) -> _Worker | None:
        job = {
            "run_id": run_id,
            "database_url": self.database_url,
            "runs_dir": str(self.runs_dir),
            "heartbeat_interval_s": self.heartbeat_interval_s,
        }
        # A process started ahead, else a new one (it gets the job at once and trains after its imports).
        while True:
            standby = self._take_standby()
            fresh = standby is None
            try:
                if standby is None:
                    standby = self._start_standby(name=f"rewardlab-run-{run_id}", ahead=False)
                standby.jobs.send(job)
            except OSError as error:
                if standby is not None:
                    self._discard(standby)
                if not fresh:  # one started ahead died since it was checked: try the next one
                    continue
                # No process to be had (EAGAIN, ENOMEM): the run fails, saying so.
                self._fail_to_launch(run_id, f"could not start a worker process: {error}")
                return None
            standby.jobs.close()
            break
        process = standby.process
        assert process.pid is not None  # started
        with Session(self._engine) as session, session.begin():
            set_worker_pid(session=session, run_id=run_id, pid=process.pid)
        logger.info(
            "run %d: worker process %d, started %.1f s before",
            run_id,
            process.pid,
            time.monotonic() - standby.started_at,
        )
        return _Worker(run_id=run_id, process=process, pid=process.pid)

    # --- processes started ahead ------------------------------------------------------------------------------

    def _start_standby(self, *, name: str = "rewardlab-worker", ahead: bool = True) -> _Standby:
        """Start a worker process; it imports torch and the project, then waits for its one run.

        Raises:
            OSError: the system gave no process.
        """
        reader, writer = self._context.Pipe(duplex=False)
        process = self._context.Process(
            target=standby_main,
            kwargs={"jobs": reader, "niceness": self.niceness, "ahead": ahead},
            name=name,
            daemon=True,
        )
        try:
            process.start()
        except OSError:
            reader.close()
            writer.close()
            raise
        reader.close()  # the child holds its own copy
        return _Standby(process=process, jobs=writer, started_at=time.monotonic())

    def _take_standby(self) -> _Standby | None:
        """The oldest live process started ahead (taken out of the pool), or None."""
        while self._standbys:
            standby = self._standbys.pop(0)
            if standby.process.exitcode is None:
                return standby
            self._discard(standby)
        return None

    def _discard(self, standby: _Standby) -> None:
        standby.jobs.close()
        if standby.process.exitcode is None:
            standby.process.kill()
        standby.process.join(timeout=5)
        with contextlib.suppress(ValueError):  # still running after a SIGKILL and 5 s: leave it be
            standby.process.close()

    def _replenish(self) -> None:
        """Keep one process started ahead per free slot; replace any that died."""
        for standby in [s for s in self._standbys if s.process.exitcode is not None]:
            logger.warning(
                "worker process %s started ahead exited with code %s; starting another",
                standby.process.pid,
                standby.process.exitcode,
            )
            self._standbys.remove(standby)
            self._discard(standby)
        if not self.warm_workers or self._stopping.is_set():
            return
        while len(self._standbys) < self._free_slots():
            try:
                self._standbys.append(self._start_standby())
            except OSError as error:
                logger.warning("could not start a worker process ahead: %s", error)
                return

    def _tick(self) -> None:
        super()._tick()
        self._replenish()

    def _collect_ended(self) -> list[tuple[_Worker, str]]:
        ended = []
        for worker in self._own_jobs():
            process = worker.process
            if process.exitcode is None:
                continue
            process.join()
            worker.exitcode = process.exitcode
            process.close()
            ended.append((worker, describe_exit(worker.pid, worker.exitcode)))
        return ended

    def _stop(self, worker: _Worker, *, wait: bool) -> None:
        """SIGTERM, then SIGKILL if it is still alive ``KILL_AFTER_TERMINATE_S`` later."""
        process = worker.process
        if worker.exitcode is not None or process.exitcode is not None:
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

    def _worker_status(self, worker: _Worker) -> WorkerStatus:
        if worker.exitcode is not None:
            return WorkerStatus(worker.run_id, "exited", worker.pid, worker.exitcode, self._host)
        return WorkerStatus(worker.run_id, "running", worker.pid, host=self._host)

    def _wait(self) -> None:
        sentinels = [w.process.sentinel for w in self._own_jobs() if w.exitcode is None]
        ready = multiprocessing.connection.wait(
            [self._wake_reader, *sentinels], timeout=self.tick_s
        )
        if self._wake_reader in ready:
            while self._wake_reader.poll():
                self._wake_reader.recv_bytes()

    def _wake(self) -> None:
        with self._wake_lock, contextlib.suppress(OSError):  # OSError: closed during shutdown
            self._wake_writer.send_bytes(b"!")

    def _after_shutdown(self) -> None:
        for standby in self._standbys:
            standby.jobs.close()
            standby.process.terminate()
        for standby in self._standbys:
            standby.process.join(timeout=KILL_AFTER_TERMINATE_S)
            self._discard(standby)
        self._standbys.clear()
        self._wake_reader.close()
        self._wake_writer.close()
