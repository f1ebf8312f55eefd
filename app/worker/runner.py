"""The local backend: each run in a process of its own on this machine, ``max_workers`` at once.

The scheduler (:class:`~app.worker.scheduling.SchedulingRunner`) is shared with the Ray backend; this module
says how a local job is launched (a process running :func:`~app.worker.job.run_job`), noticed when it ends
(its process sentinel, so even a SIGKILL is seen at once), and stopped (SIGTERM, then SIGKILL).

With ``warm_workers`` (the default) each worker is forked from multiprocessing's fork server, which imported
torch, Gymnasium and the project once (:data:`~app.worker.preload.PRELOAD`), started with the runner: a run
starts training about 0.1 s after it is claimed instead of after a fresh interpreter's imports. The fork server
never trains, so every run still gets a clean process of its own, and a crash or a leak stays with its run.
Without it, each worker is a fresh ``spawn``-ed interpreter.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import multiprocessing.connection
import multiprocessing.context
import multiprocessing.forkserver
import os
import signal
import threading
import time
from dataclasses import dataclass
from multiprocessing.process import BaseProcess
from pathlib import Path

from sqlalchemy.orm import Session

from app.config import Settings
from app.db.crud.queue import set_worker_pid
from app.worker.job import run_job
from app.worker.preload import PRELOAD
from app.worker.recovery import pid_alive
from app.worker.scheduling import (
    Job,
    Runner,
    SchedulingRunner,
    WorkerStatus,
    describe_exit,
)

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
FORK_SERVER_LOST = 255
"""The exit code multiprocessing reports for a worker whose fork server died (its status pipe closed)."""


@dataclass(kw_only=True)
class _Worker(Job):
    process: BaseProcess
    pid: int | None = None
    exitcode: int | None = None
    kill_deadline: float | None = None


class LocalProcessRunner(SchedulingRunner[_Worker]):
    """Each run in its own process (forked from the preloaded fork server, or ``spawn``-ed), at most
    ``max_workers`` at once, the rest queued.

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
        self._context: (
            multiprocessing.context.ForkServerContext | multiprocessing.context.SpawnContext
        )
        if warm_workers:
            self._context = multiprocessing.get_context("forkserver")
            # One fork server per service process; it preloads while the service starts (no-op if running).
            self._context.set_forkserver_preload(list(PRELOAD))
            multiprocessing.forkserver.ensure_running()
        else:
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

    # --- the backend --------------------------------------------------------------------------------------

    def _free_slots(self) -> int:
        return self.max_workers - len(self._own_jobs())

    def _launch(self, run_id: int) -> _Worker | None:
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
        except OSError as error:  # no process to be had (EAGAIN, ENOMEM): the run fails, saying so
            self._fail_to_launch(run_id, f"could not start a worker process: {error}")
            return None
        assert process.pid is not None  # started
        with Session(self._engine) as session, session.begin():
            set_worker_pid(session=session, run_id=run_id, pid=process.pid)
        logger.info("run %d: worker process %d started", run_id, process.pid)
        return _Worker(run_id=run_id, process=process, pid=process.pid)

    def _collect_ended(self) -> list[tuple[_Worker, str]]:
        ended = []
        for worker in self._own_jobs():
            process = worker.process
            if process.exitcode is None:
                continue
            process.join()
            worker.exitcode = process.exitcode
            process.close()
            reason = describe_exit(worker.pid, worker.exitcode)
            if (
                self.warm_workers
                and worker.exitcode == FORK_SERVER_LOST
                and worker.pid is not None
                and pid_alive(worker.pid)
            ):
                # Its fork server died (the OOM killer, say): the worker lives on, but nothing would report its
                # exit any more. Stopped, so that no run is trained by a process the runner cannot watch.
                with contextlib.suppress(ProcessLookupError):
                    os.kill(worker.pid, signal.SIGKILL)
                reason = (
                    f"worker process {worker.pid} was stopped: the fork server that started it died, so its "
                    "end could no longer be seen (a new fork server starts the next runs)"
                )
            ended.append((worker, reason))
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
        self._wake_reader.close()
        self._wake_writer.close()
