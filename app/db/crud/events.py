"""The event log: what live streams (``GET /api/events``) replay, appended to by every other aggregate."""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping
from typing import Any

from sqlalchemy import CursorResult, func, select
from sqlalchemy.orm import Session

from app.db.crud.driver import RUN_EVENTS, RUNS
from app.db.models import RunEvent, utc_now


def append_event(*, session: Session, run_id: int, kind: str, payload: Mapping[str, Any]) -> None:
    """Append to the event log; the caller commits. ``session`` must be a writer's (not ``read_only``).

    Streams follow the log by id, so ids must become visible in id order: the writers' lock that
    :func:`app.db.engine.make_engine` gives every writing transaction (BEGIN IMMEDIATE on SQLite, an
    advisory lock on PostgreSQL, where ids come from a sequence) makes commits happen one at a time.
    """
    session.execute(
        RUN_EVENTS.insert().values(
            run_id=run_id, kind=kind, payload=dict(payload), created_at=utc_now()
        )
    )


def append_status_event(
    *, session: Session, run_id: int, status: str, error: str | None, env_steps: int
) -> None:
    append_event(
        session=session,
        run_id=run_id,
        kind="status",
        payload={"run_id": run_id, "status": status, "error": error, "env_steps": env_steps},
    )


def prune_events(*, session: Session, retain_s: float, now: dt.datetime | None = None) -> int:
    """Delete the events a stream no longer needs to replay; returns how many. The caller commits.

    The retention policy: ``metrics`` events older than ``retain_s`` go (their points stay in
    ``metric_points`` and ``episode_points``, which ``GET /api/runs/{id}/metrics?after=`` serves and the
    dashboard refetches on every reconnect), and so does every event of a deleted run older than that. Status,
    checkpoint, worker and label events of existing runs stay: a handful per run. So the log holds about
    ``retain_s`` of metrics, whatever the runs' lengths.
    """
    cutoff = (now or utc_now()) - dt.timedelta(seconds=retain_s)
    old = RUN_EVENTS.c.created_at < cutoff
    run_gone = ~select(RUNS.c.id).where(RUNS.c.id == RUN_EVENTS.c.run_id).exists()
    result: CursorResult[Any] = session.execute(  # type: ignore[assignment]  # a DELETE: rowcount
        RUN_EVENTS.delete().where(old, (RUN_EVENTS.c.kind == "metrics") | run_gone)
    )
    return int(result.rowcount or 0)


def read_events_after(
    *, session: Session, after_id: int, run_id: int | None = None, limit: int = 500
) -> list[RunEvent]:
    """Stored events with ``id > after_id`` in id order (all runs, or one)."""
    query = select(RunEvent).where(RunEvent.id > after_id)
    if run_id is not None:
        query = query.where(RunEvent.run_id == run_id)
    return list(session.scalars(query.order_by(RunEvent.id.asc()).limit(limit)).all())


def latest_event_id(*, session: Session) -> int:
    return session.scalar(select(func.max(RunEvent.id))) or 0
