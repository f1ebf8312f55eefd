"""The queue and its workers: a run's way from ``queued`` to a worker (claim, pid, provenance, heartbeats),
cancel requests on the way, and back into the queue (resume)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

from sqlalchemy import CursorResult, delete, func, select, update
from sqlalchemy.orm import Session

from app.db.crud.events import append_event
from app.db.crud.metrics import read_metric_points
from app.db.crud.runs import read_checkpoints, transition_run
from app.db.models import Checkpoint, EpisodePoint, MetricPoint, Run, utc_now
from app.run_summary import summary_after_resume


def read_queued_run_ids(*, session: Session, limit: int) -> list[int]:
    """The oldest queued runs first (FIFO by id, which only grows)."""
    return list(
        session.scalars(
            select(Run.id).where(Run.status == "queued").order_by(Run.id.asc()).limit(limit)
        ).all()
    )


def claim_run(*, session: Session, run_id: int, runner_pid: int, host: str, run_dir: str) -> bool:
    """Mark a queued run running for a worker about to start; False if someone else got it or it was cancelled."""
    now = utc_now()
    return transition_run(
        session=session,
        run_id=run_id,
        to="running",
        from_statuses=("queued",),
        values={
            "started_at": now,
            "heartbeat_at": now,
            "runner_pid": runner_pid,
            "worker_host": host,
            "worker_pid": None,
            "run_dir": run_dir,
            "owns_run_dir": True,
            "error": None,
        },
    )


def set_provenance(*, session: Session, run_id: int, provenance: Mapping[str, Any]) -> None:
    """Record what trains the run (``core.run_provenance``): its worker sets it when training starts."""
    session.execute(
        update(Run)
        .where(Run.id == run_id)
        .values(provenance=dict(provenance))
        .execution_options(synchronize_session=False)
    )


def set_worker_pid(*, session: Session, run_id: int, pid: int, host: str | None = None) -> None:
    """Record the worker's pid (and its host, when the worker runs elsewhere than the service: Ray)."""
    values: dict[str, Any] = {"worker_pid": pid}
    if host is not None:
        values["worker_host"] = host
    result: CursorResult[Any] = session.execute(  # type: ignore[assignment]  # an UPDATE: rowcount
        update(Run)
        .where(Run.id == run_id, Run.status == "running")
        .values(**values)
        .execution_options(synchronize_session=False)
    )
    if result.rowcount == 1:
        append_event(
            session=session,
            run_id=run_id,
            kind="worker",
            payload={"run_id": run_id, "worker_pid": pid},
        )


def read_running_runs(*, session: Session) -> list[Run]:
    return list(session.scalars(select(Run).where(Run.status == "running").order_by(Run.id)).all())


def record_heartbeat(*, session: Session, run_id: int) -> bool:
    """Refresh the heartbeat; returns whether a cancel was requested."""
    session.execute(
        update(Run)
        .where(Run.id == run_id, Run.status == "running")
        .values(heartbeat_at=utc_now())
        .execution_options(synchronize_session=False)
    )
    return bool(session.scalar(select(Run.cancel_requested).where(Run.id == run_id)))


def request_cancel(*, session: Session, run_id: int) -> Run | None:
    """Cancel a queued run at once, or flag a running one for its worker; returns the run (None if missing)."""
    if transition_run(
        session=session,
        run_id=run_id,
        to="cancelled",
        from_statuses=("queued",),
        values={"cancel_requested": True},
    ):
        return session.get(Run, run_id, populate_existing=True)
    result: CursorResult[Any] = session.execute(  # type: ignore[assignment]  # an UPDATE: rowcount
        update(Run)
        .where(Run.id == run_id, Run.status == "running", Run.cancel_requested.is_(False))
        .values(cancel_requested=True)
        .execution_options(synchronize_session=False)
    )
    if result.rowcount == 1:
        append_event(
            session=session, run_id=run_id, kind="cancel_requested", payload={"run_id": run_id}
        )
    return session.get(Run, run_id, populate_existing=True)


def cancel_requested(*, session: Session, run_id: int) -> bool:
    """True if a cancel was requested, or if the run is gone or no longer running (nothing to train for)."""
    runs = Run.__table__.c
    row = session.execute(
        select(runs.cancel_requested, runs.status).where(runs.id == run_id)
    ).first()
    return row is None or bool(row.cancel_requested) or row.status != "running"


RESUMABLE_STATUSES = ("interrupted", "failed")
"""A run whose worker was lost may continue: ``interrupted`` by a service restart, or ``failed`` because its
worker died (killed by a signal, out of memory) or training raised (a resume may fail the same way again). A
cancelled or finished run ended as asked."""


@dataclasses.dataclass(frozen=True)
class Resumption:
    run: Run
    from_step: int
    """Env steps of the checkpoint the run continues from (0: it had none, and trains from the start)."""


class NotResumableError(Exception):
    """The run is not in a status a resume applies to."""


def resume_run(
    *, session: Session, run_id: int, checkpoint_usable: Callable[[str], bool]
) -> Resumption | None:
    """Queue an interrupted run again, to continue from its newest usable checkpoint; the caller commits.

    What was recorded after that checkpoint (metric points, episodes, later checkpoint rows) is deleted, so
    the resumed worker writes each step once; a ``resumed`` event tells live readers to drop their points
    after ``from_step``. ``checkpoint_usable(path)`` says whether a checkpoint file can be resumed from.

    Returns None if the run does not exist. Raises NotResumableError for a run in another status.
    """
    run = session.get(Run, run_id, populate_existing=True)
    if run is None:
        return None
    if run.status not in RESUMABLE_STATUSES:
        raise NotResumableError(
            f"run {run_id} is {run.status}; only an {' or '.join(RESUMABLE_STATUSES)} run can be resumed"
        )
    # Newest first, stopping at the first usable one: checking a checkpoint loads the whole file.
    from_step, checkpoint = next(
        (
            (steps, path)
            for steps, path in reversed(read_checkpoints(session=session, run_id=run_id))
            if checkpoint_usable(path)
        ),
        (0, None),
    )
    session.execute(
        delete(MetricPoint).where(MetricPoint.run_id == run_id, MetricPoint.step > from_step)
    )
    session.execute(
        delete(EpisodePoint).where(
            EpisodePoint.run_id == run_id, EpisodePoint.env_steps > from_step
        )
    )
    session.execute(
        delete(Checkpoint).where(Checkpoint.run_id == run_id, Checkpoint.env_steps > from_step)
    )
    episodes = session.scalar(
        select(func.count()).select_from(EpisodePoint).where(EpisodePoint.run_id == run_id)
    )
    iterations = session.scalar(
        select(func.count(func.distinct(MetricPoint.step))).where(MetricPoint.run_id == run_id)
    )
    returns = read_metric_points(session=session, run_id=run_id, key="rollout/episode_return")
    summary = summary_after_resume(
        run.summary or {},
        episodes=int(episodes or 0),
        latest_return=returns[-1][1] if returns else None,
    )
    if not transition_run(
        session=session,
        run_id=run_id,
        to="queued",
        from_statuses=RESUMABLE_STATUSES,
        values={
            "resume_checkpoint": checkpoint,
            "resumes": run.resumes + 1,
            "env_steps": from_step,
            "iteration": int(iterations or 0),
            "summary": summary,
            "finished_at": None,
            "heartbeat_at": None,
            "worker_pid": None,
            "cancel_requested": False,
            "error": None,
        },
    ):
        raise NotResumableError(f"run {run_id} changed status while it was being resumed")
    append_event(
        session=session,
        run_id=run_id,
        kind="resumed",
        payload={"run_id": run_id, "from_step": from_step, "resumes": run.resumes + 1},
    )
    session.expire(run)
    return Resumption(run=run, from_step=from_step)


def resume_interrupted_runs(
    *, session: Session, checkpoint_usable: Callable[[str], bool]
) -> list[Resumption]:
    """Resume every interrupted service run (``serve --resume-interrupted``); the caller commits."""
    run_ids = session.scalars(
        select(Run.id).where(Run.status == "interrupted", Run.source == "api").order_by(Run.id)
    ).all()
    resumed = [
        resume_run(session=session, run_id=run_id, checkpoint_usable=checkpoint_usable)
        for run_id in run_ids
    ]
    return [r for r in resumed if r is not None]
