"""Recording core's events for a run: its metric points, episodes, checkpoints and end, and the run row's
progress. The worker's hot path (see :func:`record_metrics_many`); the summary's arithmetic is
:mod:`app.run_summary`'s."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

import core
from app.db.crud.driver import (
    EPISODE_POINTS,
    METRIC_POINTS,
    RUN_EVENTS,
    RUNS,
    insert_many,
    insert_unnest,
)
from app.db.crud.events import append_event
from app.db.crud.metrics import metric_key_ids
from app.db.crud.queue import cancel_requested
from app.db.crud.runs import transition_run
from app.db.models import Checkpoint, Run, utc_now
from app.run_summary import finite_values, summary_after_finish, summary_after_metrics


def record_metrics(
    *,
    session: Session,
    run_id: int,
    event: core.Metrics,
    key_ids: dict[str, int] | None = None,
    summary: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Store one Metrics event (see :func:`record_metrics_many`); returns the new summary."""
    new_summary, _ = record_metrics_many(
        session=session, run_id=run_id, events=[event], key_ids=key_ids, summary=summary
    )
    return new_summary


def record_metrics_many(
    *,
    session: Session,
    run_id: int,
    events: Sequence[core.Metrics | core.EpisodesEnded],
    key_ids: dict[str, int] | None = None,
    summary: Mapping[str, Any] | None = None,
) -> tuple[dict[str, Any], bool]:
    """Store Metrics and EpisodesEnded events, in order: their points, episodes and stream events, and the run
    row's progress. An EpisodesEnded event streams as a ``metrics`` event with no values, whose iteration is
    the last one finished (pages draw its episodes as they draw those of a Metrics event).

    This runs on the training path, so it is lean: Core statements, one insert of the points, one of the
    episodes and one of the stream events however many events there are (a worker groups the events of half
    a second: on PostgreSQL every statement is a round trip), one update of the run row that also reads
    whether training should stop (``RETURNING``, the same answer as :func:`cancel_requested` without its
    round trip), and two caches a worker keeps for its run, ``key_ids`` (metric key ids) and ``summary`` (the
    run's summary so far, which only its recorder writes; read from the row when None). Returns the new
    summary and whether training should stop.
    """
    if summary is None:
        summary = session.scalar(select(Run.summary).where(Run.id == run_id))
    if summary is None:
        raise LookupError(f"run {run_id} no longer exists")
    if not events:
        return dict(summary), cancel_requested(session=session, run_id=run_id)
    point_rows: list[dict[str, Any]] = []
    episode_rows: list[dict[str, Any]] = []
    event_rows: list[dict[str, Any]] = []
    now = utc_now()
    next_episode = (
        int(summary.get("episodes", 0)) + 1
    )  # episode_points numbers a run's episodes from 1
    iteration = None
    for event in events:
        if isinstance(event, core.Metrics):
            values, iteration = finite_values(event.values), event.iteration
        else:
            values, iteration = {}, event.iteration - 1
        if values:
            ids = metric_key_ids(session=session, names=list(values), cache=key_ids)
            point_rows += [
                {"run_id": run_id, "key_id": ids[k], "step": event.env_steps, "value": v}
                for k, v in values.items()
            ]
        episode_rows += [
            {
                "run_id": run_id,
                "number": next_episode + i,
                "env_steps": episode.env_steps,
                "episode_return": float(episode.episode_return),
                "length": int(episode.length),
            }
            for i, episode in enumerate(event.episodes)
        ]
        next_episode += len(event.episodes)
        event_rows.append(
            {
                "run_id": run_id,
                "kind": "metrics",
                "created_at": now,
                "payload": {
                    "run_id": run_id,
                    "iteration": iteration,
                    "env_steps": event.env_steps,
                    "values": values,
                    "episodes": [
                        {"env_steps": e.env_steps, "return": e.episode_return, "length": e.length}
                        for e in event.episodes
                    ],
                },
            }
        )
    new_summary = summary_after_metrics(summary, events)
    updated = session.execute(
        RUNS.update()
        .where(RUNS.c.id == run_id)
        .values(
            env_steps=events[-1].env_steps,
            iteration=iteration,
            summary=new_summary,
            heartbeat_at=now,
        )
        .returning(RUNS.c.cancel_requested, RUNS.c.status)
    ).first()
    if updated is None:  # deleted since the summary was cached (the points' foreign key would fail)
        raise LookupError(f"run {run_id} no longer exists")
    stop = bool(updated.cancel_requested) or updated.status != "running"
    if point_rows:
        insert_many(session, METRIC_POINTS, point_rows)
    if episode_rows:
        insert_many(session, EPISODE_POINTS, episode_rows)
    _insert_run_events(session, event_rows)
    return new_summary, stop


def _insert_run_events(session: Session, rows: list[dict[str, Any]]) -> None:
    """One statement for all the rows: ``unnest`` on PostgreSQL (payloads serialised here), SQLAlchemy's
    multi-row insert elsewhere (it serialises the payloads and the timestamps as SQLite stores them)."""
    connection = session.connection()
    if connection.dialect.name == "postgresql":
        serialised = [{**row, "payload": json.dumps(row["payload"])} for row in rows]
        insert_unnest(connection, RUN_EVENTS, serialised)
    else:
        session.execute(RUN_EVENTS.insert(), rows)


def record_checkpoint(*, session: Session, run_id: int, event: core.CheckpointSaved) -> None:
    session.add(Checkpoint(run_id=run_id, env_steps=event.env_steps, path=str(event.path)))
    append_event(
        session=session,
        run_id=run_id,
        kind="checkpoint",
        payload={"run_id": run_id, "env_steps": event.env_steps, "path": str(event.path)},
    )


def record_finished(*, session: Session, run_id: int, event: core.RunFinished) -> bool:
    """Mark the run finished with core's summary; False if it was no longer running."""
    run = session.get(Run, run_id)
    if run is None:
        return False
    return transition_run(
        session=session,
        run_id=run_id,
        to="finished",
        from_statuses=("running",),
        values={
            "env_steps": event.env_steps,
            "summary": summary_after_finish(run.summary or {}, event.summary),
        },
    )
