"""Finding runs left ``running`` without a live worker, and ending them with a reason.

Used by the service at start (after a crash of the API process, its workers' runs must not stay running) and
by the runners' periodic sweeps (a ``rewardlab train`` process killed mid-run). A runner watches its own
workers directly; this module judges the rest from what the store knows: the host and pid of the
worker and of the service that launched it, and the age of the last heartbeat.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
import math
import os
import signal
import socket
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy.orm import Session

from app.db.crud.queue import read_running_runs
from app.db.crud.runs import transition_run
from app.db.models import Run, utc_now

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class EndedRun:
    run_id: int
    status: str
    reason: str


def this_host() -> str:
    return socket.gethostname()


def seconds_since(moment: dt.datetime | None, now: dt.datetime | None = None) -> float:
    """Seconds since ``moment`` (infinite for None: a run that never heartbeated is as stale as can be)."""
    if moment is None:
        return math.inf
    return ((now or utc_now()) - moment).total_seconds()


def pid_alive(pid: int | None) -> bool:
    """Whether a process with this pid exists on this host (a zombie counts as dead)."""
    if pid is None or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    stat = Path(f"/proc/{pid}/stat")
    try:
        # Field 3 is the state; the command name before it is in parentheses and may hold spaces.
        return stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _judge(run: Run, *, host: str, own_pid: int, stale_after_s: float) -> EndedRun | None:
    """Why ``run`` has no live worker, or None if it may still have one."""
    heartbeat_age = seconds_since(run.heartbeat_at)
    stale = heartbeat_age > stale_after_s
    silence = f"last heartbeat {heartbeat_age:.0f} s ago" if run.heartbeat_at else "no heartbeat"
    same_host = run.worker_host == host
    if run.source == "cli":
        if same_host and run.worker_pid is not None and not pid_alive(run.worker_pid):
            return EndedRun(
                run.id,
                "failed",
                f"the rewardlab train process (pid {run.worker_pid}) exited without finishing",
            )
        if stale:
            return EndedRun(
                run.id, "failed", f"the rewardlab train process stopped reporting ({silence})"
            )
        return None
    if (
        same_host
        and run.runner_pid is not None
        and run.runner_pid != own_pid
        and pid_alive(run.runner_pid)
    ):
        # Another service on this host launched it and is still up: it watches its own workers.
        if stale:
            return EndedRun(run.id, "interrupted", f"its worker stopped reporting ({silence})")
        return None
    if same_host:
        # The service that launched this worker is gone (we are its successor, or it crashed).
        return EndedRun(
            run.id,
            "interrupted",
            "the service stopped while this run was training; its worker "
            + ("is being stopped" if pid_alive(run.worker_pid) else "is gone")
            + f" ({silence})",
        )
    if stale:
        return EndedRun(
            run.id, "interrupted", f"its worker on {run.worker_host} stopped reporting ({silence})"
        )
    return None


def end_orphaned_runs(
    *,
    session: Session,
    own_run_ids: Collection[int] = (),
    stale_after_s: float,
    host: str | None = None,
    own_pid: int | None = None,
) -> list[EndedRun]:
    """End every ``running`` run (other than ``own_run_ids``) that has no live worker; the caller commits.

    A surviving orphan worker on this host (its service died) is sent SIGTERM; it would also stop by itself
    within a heartbeat, when it notices its parent is gone.
    """
    host = host or this_host()
    own_pid = os.getpid() if own_pid is None else own_pid
    ended = []
    for run in read_running_runs(session=session):
        if run.id in own_run_ids:
            continue
        verdict = _judge(run, host=host, own_pid=own_pid, stale_after_s=stale_after_s)
        if verdict is None:
            continue
        worker_pid, worker_host = run.worker_pid, run.worker_host
        # Signal only a pid that heartbeated recently: an old pid may belong to another process by now.
        recently_alive = seconds_since(run.heartbeat_at) <= stale_after_s
        if transition_run(
            session=session,
            run_id=run.id,
            to=verdict.status,
            from_statuses=("running",),
            error=verdict.reason,
        ):
            logger.warning("run %d is %s: %s", run.id, verdict.status, verdict.reason)
            ended.append(verdict)
            if (
                run.source == "api"
                and worker_host == host
                and recently_alive
                and pid_alive(worker_pid)
            ):
                _terminate(worker_pid)
    return ended


def _terminate(pid: int | None) -> None:
    if pid is None:
        return
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.kill(pid, signal.SIGTERM)
