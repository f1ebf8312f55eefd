"""Keyword-only reads and writes of the run store, shared by the API, the workers and the CLI.

Every status change goes through :func:`transition_run`, a conditional UPDATE (``WHERE status IN ...``) that
also appends a ``status`` event, so two parties racing to finish a run (a worker writing ``finished``, the
runner noticing the process exit) cannot overwrite each other: the first one wins, the second changes nothing.
The statements are plain SQLAlchemy Core/ORM and run unchanged on PostgreSQL.
"""

from __future__ import annotations

import bisect
import dataclasses
import datetime as dt
import json
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from operator import itemgetter
from typing import Any, Literal, cast

from sqlalchemy import (
    ColumnElement,
    CursorResult,
    Table,
    bindparam,
    delete,
    func,
    insert,
    select,
    update,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session
from sqlalchemy.sql import ClauseElement
from sqlalchemy.sql.compiler import SQLCompiler

import core
from app.db.models import (
    ACTIVE_STATUSES,
    Checkpoint,
    EpisodePoint,
    MetricKey,
    MetricPoint,
    Rollout,
    Run,
    RunEvent,
    RunTag,
    Sweep,
    utc_now,
)

EPISODE_RETURN_SERIES = "episode/return"
EPISODE_LENGTH_SERIES = "episode/length"
EPISODE_SERIES = (EPISODE_RETURN_SERIES, EPISODE_LENGTH_SERIES)
"""Series served from ``episode_points`` (one point per finished episode) next to the metric keys."""

HELPER_WEIGHT_KEYS = {
    "mean": "shaping/helper_weight_mean",
    "std": "shaping/helper_weight_std",
    "p10": "shaping/helper_weight_p10",
    "p90": "shaping/helper_weight_p90",
    "flipped_fraction": "shaping/helper_weight_flipped_fraction",
}
HELPER_NONFINITE_KEY = core.HELPER_NONFINITE_KEY

# Core tables of the models, for the statements on the recording path (see record_metrics).
RUNS = cast(Table, Run.__table__)
METRIC_POINTS = cast(Table, MetricPoint.__table__)
EPISODE_POINTS = cast(Table, EpisodePoint.__table__)
RUN_EVENTS = cast(Table, RunEvent.__table__)

RunSort = Literal[
    "created_at", "-created_at", "id", "-id", "status", "-status", "env_steps", "-env_steps"
]


# --- runs -------------------------------------------------------------------------------------------------


def create_run(
    *,
    session: Session,
    env: str,
    method: str,
    helpers: Sequence[Mapping[str, str]],
    total_steps: int,
    seed: int,
    delay: int,
    config: Mapping[str, Any],
    tags: Sequence[str],
    notes: str,
    resolved_config: Mapping[str, Any] | None = None,
    provenance: Mapping[str, Any] | None = None,
    status: Literal["queued", "running"] = "queued",
    source: Literal["api", "cli"] = "api",
    worker_pid: int | None = None,
    worker_host: str | None = None,
    run_dir: str | None = None,
    owns_run_dir: bool = False,
    sweep_id: int | None = None,
    sweep_point: Mapping[str, Any] | None = None,
) -> Run:
    """Insert a run (and its ``status`` event); the caller commits."""
    now = utc_now()
    run = Run(
        status=status,
        source=source,
        env=env,
        method=method,
        helpers=[{"name": h["name"], "expression": h["expression"]} for h in helpers],
        total_steps=total_steps,
        seed=seed,
        delay=delay,
        config=dict(config),
        resolved_config=None if resolved_config is None else dict(resolved_config),
        provenance=None if provenance is None else dict(provenance),
        notes=notes,
        created_at=now,
        started_at=now if status == "running" else None,
        heartbeat_at=now if status == "running" else None,
        worker_pid=worker_pid,
        worker_host=worker_host,
        run_dir=run_dir,
        owns_run_dir=owns_run_dir,
        sweep_id=sweep_id,
        sweep_point=None if sweep_point is None else dict(sweep_point),
        summary={},
        tags=[RunTag(tag=tag, position=i) for i, tag in enumerate(tags)],
    )
    session.add(run)
    session.flush()
    _append_status_event(session=session, run_id=run.id, status=status, error=None, env_steps=0)
    return run


_RUNS_VERSION = select(
    select(func.max(RunEvent.id)).scalar_subquery(),
    select(func.max(Run.heartbeat_at)).where(Run.status == "running").scalar_subquery(),
)


_RUNS_VERSION_SQL: dict[str, tuple[str, Any]] = {}


def runs_version(*, dbapi_connection: Any, dialect: Dialect) -> tuple[Any, ...]:
    """Changes whenever anything a run listing shows changes.

    Every such write appends an event, except heartbeats, which move the newest heartbeat of the running
    runs; so a listing's ``heartbeat_at`` of one run may lag by up to one heartbeat interval of another
    (``GET /api/runs/{id}`` is always exact).

    It is read on every poll of the list, so it runs as one statement on the driver's connection: no
    SQLAlchemy Row, and on SQLite no BEGIN and ROLLBACK around it. Pass the connection of an open session
    to read it in that session's snapshot.
    """
    compiled = _RUNS_VERSION_SQL.get(dialect.name)
    if compiled is None:  # its parameters are constants, so text and arguments are compiled once
        compiled = _RUNS_VERSION_SQL[dialect.name] = _compiled(_RUNS_VERSION, dialect)
    sql, args = compiled
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute(sql, args)
        return tuple(cursor.fetchone())
    finally:
        cursor.close()


def _compiled(statement: ClauseElement, dialect: Dialect) -> tuple[str, Any]:
    """SQL text and driver parameters of ``statement`` for ``dialect``."""
    compiled = cast(
        SQLCompiler,
        statement.compile(dialect=dialect, compile_kwargs={"render_postcompile": True}),
    )
    params = compiled.construct_params() or {}
    if compiled.positional:
        return str(compiled), tuple(params[name] for name in compiled.positiontup or ())
    return str(compiled), params


MAX_ROW_ID = 2**31 - 1
"""Ids are 32-bit on PostgreSQL: a larger one names no row (and must not reach the driver, which refuses it)."""


def _possible_id(row_id: int) -> bool:
    return 1 <= row_id <= MAX_ROW_ID


def read_run(*, session: Session, run_id: int) -> Run | None:
    return session.get(Run, run_id) if _possible_id(run_id) else None


def recent_speeds(
    *, session: Session, env: str, method: str | None, limit: int = 20
) -> list[float]:
    """Steps per second of the latest finished runs of ``env`` (and ``method``, when given), newest first."""
    conditions = [Run.status == "finished", Run.env == env]
    if method is not None:
        conditions.append(Run.method == method)
    summaries = session.scalars(
        select(Run.summary).where(*conditions).order_by(Run.id.desc()).limit(limit)
    )
    return [
        float(summary["steps_per_second"])
        for summary in summaries
        if summary and summary.get("steps_per_second")
    ]


def read_runs(
    *,
    session: Session,
    status: Sequence[str] = (),
    env: str | None = None,
    method: str | None = None,
    tag: str | None = None,
    sweep_id: int | None = None,
    limit: int = 100,
    offset: int = 0,
    sort: RunSort = "-created_at",
) -> tuple[list[Run], int]:
    """Runs matching every given filter, sorted and paged, and how many match in all."""
    conditions: list[ColumnElement[bool]] = []
    if sweep_id is not None:
        conditions.append(Run.sweep_id == sweep_id)
    if status:
        conditions.append(Run.status.in_(status))
    if env is not None:
        conditions.append(Run.env == env)
    if method is not None:
        conditions.append(Run.method == method)
    if tag is not None:
        conditions.append(Run.id.in_(select(RunTag.run_id).where(RunTag.tag == tag)))
    count = session.scalar(select(func.count()).select_from(Run).where(*conditions)) or 0
    column = getattr(Run, sort.lstrip("-"))
    descending = sort.startswith("-")
    # Ties broken by id, so that paging through equal values is stable.
    order = [column.desc(), Run.id.desc()] if descending else [column.asc(), Run.id.asc()]
    runs = session.scalars(
        select(Run).where(*conditions).order_by(*order).limit(limit).offset(offset)
    ).all()
    return list(runs), count


def update_run_labels(
    *, session: Session, run: Run, tags: Sequence[str] | None, notes: str | None
) -> Run:
    """Replace the tags and/or the notes; the caller commits."""
    if tags is not None:
        run.tags = [RunTag(tag=tag, position=i) for i, tag in enumerate(tags)]
    if notes is not None:
        run.notes = notes
    session.flush()
    append_event(
        session=session,
        run_id=run.id,
        kind="updated",
        payload={"run_id": run.id, "tags": run.tag_names, "notes": run.notes},
    )
    return run


def transition_run(
    *,
    session: Session,
    run_id: int,
    to: str,
    from_statuses: Sequence[str],
    error: str | None = None,
    values: Mapping[str, Any] | None = None,
) -> bool:
    """Move a run to ``to`` if its status is one of ``from_statuses``; appends a status event if it moved.

    Terminal statuses set ``finished_at`` and clear ``worker_pid``. Returns whether the run moved.
    """
    changes: dict[str, Any] = {"status": to, **(values or {})}
    if error is not None:
        changes["error"] = error
    if to in ("finished", "failed", "cancelled", "interrupted"):
        changes.setdefault("finished_at", utc_now())
        changes["worker_pid"] = None
    result: CursorResult[Any] = session.execute(  # type: ignore[assignment]
        update(Run)
        .where(Run.id == run_id, Run.status.in_(from_statuses))
        .values(**changes)
        .execution_options(synchronize_session=False)
    )
    if result.rowcount != 1:
        return False
    env_steps = session.scalar(select(Run.env_steps).where(Run.id == run_id)) or 0
    _append_status_event(
        session=session, run_id=run_id, status=to, error=error, env_steps=env_steps
    )
    return True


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
    result: CursorResult[Any] = session.execute(  # type: ignore[assignment]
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
    summary = {
        k: v
        for k, v in (run.summary or {}).items()
        if k not in ("final_return", "latest_return", "episodes")
    }
    summary["episodes"] = int(episodes or 0)
    latest = read_metric_points(session=session, run_id=run_id, key="rollout/episode_return")
    if latest:
        summary["latest_return"] = latest[-1][1]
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


def delete_run(*, session: Session, run_id: int) -> None:
    """Delete a run with its metrics, episodes, checkpoint and rollout rows, tags and events; the caller commits."""
    for model in (MetricPoint, EpisodePoint, Checkpoint, Rollout, RunTag, RunEvent):
        session.execute(delete(model).where(model.run_id == run_id))
    session.execute(delete(Run).where(Run.id == run_id))
    session.expunge_all()
    append_event(session=session, run_id=run_id, kind="deleted", payload={"run_id": run_id})


# --- the queue and the workers ----------------------------------------------------------------------------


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
    result: CursorResult[Any] = session.execute(  # type: ignore[assignment]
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


def cancel_requested(*, session: Session, run_id: int) -> bool:
    """True if a cancel was requested, or if the run is gone or no longer running (nothing to train for)."""
    runs = Run.__table__.c
    row = session.execute(
        select(runs.cancel_requested, runs.status).where(runs.id == run_id)
    ).first()
    return row is None or bool(row.cancel_requested) or row.status != "running"


# --- recording core's events ------------------------------------------------------------------------------


def metric_key_ids(
    *, session: Session, names: Sequence[str], cache: dict[str, int] | None = None
) -> dict[str, int]:
    """The ids of metric key names, adding the new ones; ``cache`` (name -> id) saves the lookups."""
    cache = {} if cache is None else cache
    missing = [name for name in names if name not in cache]
    if missing:
        cache.update(
            session.execute(
                select(MetricKey.name, MetricKey.id).where(MetricKey.name.in_(missing))
            ).all()
        )
        new = [name for name in missing if name not in cache]
        if new:
            try:
                with session.begin_nested():
                    session.execute(insert(MetricKey), [{"name": name} for name in new])
            except IntegrityError:
                pass  # a concurrent writer added some (only where writers bypass make_engine's lock)
            cache.update(
                session.execute(
                    select(MetricKey.name, MetricKey.id).where(MetricKey.name.in_(new))
                ).all()
            )
    return {name: cache[name] for name in names}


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
    events: Sequence[core.Metrics],
    key_ids: dict[str, int] | None = None,
    summary: Mapping[str, Any] | None = None,
) -> tuple[dict[str, Any], bool]:
    """Store Metrics events, in order: their points, episodes and stream events, and the run row's progress.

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
    summary = dict(summary)
    nonfinite = dict(summary.get("helper_nonfinite", {}))
    prefix = HELPER_NONFINITE_KEY + "/"
    point_rows: list[dict[str, Any]] = []
    episode_rows: list[dict[str, Any]] = []
    event_rows: list[dict[str, Any]] = []
    now = utc_now()
    for event in events:
        values = {k: float(v) for k, v in event.values.items() if math.isfinite(v)}
        if values:
            ids = metric_key_ids(session=session, names=list(values), cache=key_ids)
            point_rows += [
                {"run_id": run_id, "key_id": ids[k], "step": event.env_steps, "value": v}
                for k, v in values.items()
            ]
        first_episode = int(summary.get("episodes", 0)) + 1
        episode_rows += [
            {
                "run_id": run_id,
                "number": first_episode + i,
                "env_steps": episode.env_steps,
                "episode_return": float(episode.episode_return),
                "length": int(episode.length),
            }
            for i, episode in enumerate(event.episodes)
        ]
        summary["episodes"] = first_episode - 1 + len(event.episodes)
        if "rollout/episode_return" in values:
            summary["latest_return"] = values["rollout/episode_return"]
        for key, name in (
            ("time/steps_per_second", "steps_per_second"),
            ("time/elapsed_seconds", "elapsed_seconds"),
        ):
            if key in values:
                summary[name] = values[key]
        for key, value in values.items():
            if key.startswith(prefix):
                helper = key[len(prefix) :]
                nonfinite[helper] = int(nonfinite.get(helper, 0) + value)
        event_rows.append(
            {
                "run_id": run_id,
                "kind": "metrics",
                "created_at": now,
                "payload": {
                    "run_id": run_id,
                    "iteration": event.iteration,
                    "env_steps": event.env_steps,
                    "values": values,
                    "episodes": [
                        {"env_steps": e.env_steps, "return": e.episode_return, "length": e.length}
                        for e in event.episodes
                    ],
                },
            }
        )
    if not events:
        return summary, cancel_requested(session=session, run_id=run_id)
    if nonfinite:
        summary["helper_nonfinite"] = nonfinite
    updated = session.execute(
        RUNS.update()
        .where(RUNS.c.id == run_id)
        .values(
            env_steps=events[-1].env_steps,
            iteration=events[-1].iteration,
            summary=summary,
            heartbeat_at=now,
        )
        .returning(RUNS.c.cancel_requested, RUNS.c.status)
    ).first()
    if updated is None:  # deleted since the summary was cached (the points' foreign key would fail)
        raise LookupError(f"run {run_id} no longer exists")
    stop = bool(updated.cancel_requested) or updated.status != "running"
    if point_rows:
        _insert_many(session, METRIC_POINTS, point_rows)
    if episode_rows:
        _insert_many(session, EPISODE_POINTS, episode_rows)
    _insert_run_events(session, event_rows)
    return summary, stop


def _insert_run_events(session: Session, rows: list[dict[str, Any]]) -> None:
    """One statement for all the rows: ``unnest`` on PostgreSQL (payloads serialised here), SQLAlchemy's
    multi-row insert elsewhere (it serialises the payloads and the timestamps as SQLite stores them)."""
    connection = session.connection()
    if connection.dialect.name == "postgresql":
        serialised = [{**row, "payload": json.dumps(row["payload"])} for row in rows]
        _insert_unnest(connection, RUN_EVENTS, serialised)
    else:
        session.execute(RUN_EVENTS.insert(), rows)


_INSERT_SQL: dict[tuple[str, str], tuple[str, tuple[str, ...] | None]] = {}


def _insert_many(session: Session, table: Table, rows: list[dict[str, Any]]) -> None:
    """``INSERT`` rows through the driver's ``executemany``: SQLAlchemy's own executemany spends more time
    preparing each row's parameters than the driver spends inserting it. The SQL is SQLAlchemy's, compiled
    once per table and dialect."""
    connection = session.connection()
    dialect = connection.dialect
    if dialect.name == "postgresql":
        _insert_unnest(connection, table, rows)
        return
    compiled = _INSERT_SQL.get((table.name, dialect.name))
    if compiled is None:
        statement = table.insert().values({name: bindparam(name) for name in rows[0]})
        sql_compiler = cast(SQLCompiler, statement.compile(dialect=dialect))
        order = tuple(sql_compiler.positiontup or ()) if sql_compiler.positional else None
        compiled = _INSERT_SQL[(table.name, dialect.name)] = (str(sql_compiler), order)
    sql, order = compiled
    parameters = [tuple(row[name] for name in order) for row in rows] if order is not None else rows
    cursor = connection.connection.dbapi_connection.cursor()  # type: ignore[union-attr]
    try:
        cursor.executemany(sql, parameters)
    finally:
        cursor.close()


def _insert_unnest(connection: Any, table: Table, rows: list[dict[str, Any]]) -> None:
    """PostgreSQL: ``INSERT ... SELECT * FROM unnest(array, array, ...)``, one statement with one array per
    column. psycopg's executemany sends one INSERT per row (pipelined, but the server still runs each): at a
    few hundred rows per flush that is most of the recording's cost. Numeric columns go as array literals
    (``{1,2,3}``) built with ``str.join``: psycopg's list dumper adapts each element in Python, which cost
    more than the server's insert."""
    names = list(rows[0])
    key = (table.name, "postgresql-unnest", tuple(names))
    compiled = _INSERT_SQL.get(key)
    if compiled is None:
        dialect = connection.dialect
        types = [table.c[name].type.compile(dialect=dialect) for name in names]
        sql = (
            f"INSERT INTO {table.name} ({', '.join(names)}) SELECT * FROM unnest("
            + ", ".join(f"%s::{type_}[]" for type_ in types)
            + ")"
        )
        compiled = _INSERT_SQL[key] = (sql, tuple(names))
    sql, order = compiled
    assert order is not None
    columns = [_array_literal(table.c[name], [row[name] for row in rows]) for name in order]
    cursor = connection.connection.dbapi_connection.cursor()
    try:
        cursor.execute(sql, columns)
    finally:
        cursor.close()


def _array_literal(column: Any, values: list[Any]) -> Any:
    """A PostgreSQL array literal for a numeric column's values (``repr`` keeps every float's exact value);
    other columns' values are left to psycopg. NULLs are spelled out as the literal requires."""
    python_type = _python_type(column)
    if python_type is float:
        return "{" + ",".join("NULL" if v is None else repr(float(v)) for v in values) + "}"
    if python_type is int:
        return "{" + ",".join("NULL" if v is None else str(int(v)) for v in values) + "}"
    return values


def _python_type(column: Any) -> type | None:
    try:
        return cast(type, column.type.python_type)
    except NotImplementedError:
        return None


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
    summary = dict(run.summary or {})
    final = event.summary.get("rollout/episode_return")
    if final is not None and math.isfinite(final):
        summary["final_return"] = float(final)
    summary["steps_per_second"] = float(event.summary.get("time/steps_per_second", 0.0))
    summary["elapsed_seconds"] = float(event.summary.get("time/elapsed_seconds", 0.0))
    return transition_run(
        session=session,
        run_id=run_id,
        to="finished",
        from_statuses=("running",),
        values={"env_steps": event.env_steps, "summary": summary},
    )


# --- events -----------------------------------------------------------------------------------------------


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


def _append_status_event(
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
    result: CursorResult[Any] = session.execute(  # type: ignore[assignment]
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


# --- metrics ----------------------------------------------------------------------------------------------


def read_metric_keys(*, session: Session, run_id: int) -> list[str]:
    """The metric keys a run has points for, sorted."""
    ids = select(MetricPoint.key_id).where(MetricPoint.run_id == run_id).distinct()
    return list(
        session.scalars(
            select(MetricKey.name).where(MetricKey.id.in_(ids)).order_by(MetricKey.name)
        ).all()
    )


def _fetch_tuples(session: Session, statement: ClauseElement) -> list[tuple[Any, ...]]:
    """All rows of ``statement`` as plain DBAPI tuples.

    For the 100k-point reads of metric series, building SQLAlchemy Row objects costs twice the fetch itself.
    The statement is still compiled by SQLAlchemy for the session's dialect, so nothing here is SQLite's.
    """
    connection = session.connection()
    sql, args = _compiled(statement, connection.dialect)
    cursor = connection.connection.dbapi_connection.cursor()  # type: ignore[union-attr]
    try:
        cursor.execute(sql, args)
        return list(cursor.fetchall())
    finally:
        cursor.close()


def _metric_columns(
    *, session: Session, run_id: int, keys: Sequence[str] | None, after: int | None
) -> dict[str, tuple[list[int], list[float]]]:
    """Series of the wanted metric keys (all when None), read in one query and split by key."""
    names_query = select(MetricKey.id, MetricKey.name)
    if keys is not None:
        names_query = names_query.where(MetricKey.name.in_(keys))
    names = dict(session.execute(names_query).all())
    if not names:
        return {}
    query = select(MetricPoint.key_id, MetricPoint.step, MetricPoint.value).where(
        MetricPoint.run_id == run_id
    )
    if keys is not None:
        query = query.where(MetricPoint.key_id.in_(list(names)))
    if after is not None:
        query = query.where(MetricPoint.step > after)
    rows = _fetch_tuples(session, query.order_by(MetricPoint.key_id, MetricPoint.step))
    if not rows:
        return {}
    # Columns by C-level maps (zip(*rows) is four times slower); rows are sorted by key id.
    key_ids = list(map(itemgetter(0), rows))
    steps = list(map(itemgetter(1), rows))
    values = list(map(itemgetter(2), rows))
    series = {}
    for key_id in sorted(set(key_ids)):
        start, end = bisect.bisect_left(key_ids, key_id), bisect.bisect_right(key_ids, key_id)
        series[names[key_id]] = (list(steps[start:end]), list(values[start:end]))
    return dict(sorted(series.items()))


def read_metric_series(
    *,
    session: Session,
    run_id: int,
    keys: Sequence[str] | None = None,
    after: int | None = None,
) -> dict[str, tuple[list[int], list[float]]]:
    """``key -> (steps, values)`` in step order, keys sorted; ``keys=None``: every key and episode series."""
    series: dict[str, tuple[list[int], list[float]]] = {}
    wanted_metric_keys = None if keys is None else [k for k in keys if k not in EPISODE_SERIES]
    if wanted_metric_keys is None or wanted_metric_keys:
        series.update(
            _metric_columns(session=session, run_id=run_id, keys=wanted_metric_keys, after=after)
        )
    wanted_episode_series = (
        EPISODE_SERIES if keys is None else [k for k in keys if k in EPISODE_SERIES]
    )
    if wanted_episode_series:
        query = select(
            EpisodePoint.env_steps, EpisodePoint.episode_return, EpisodePoint.length
        ).where(EpisodePoint.run_id == run_id)
        if after is not None:
            query = query.where(EpisodePoint.env_steps > after)
        episodes = session.execute(query.order_by(EpisodePoint.number)).all()
        if episodes:
            episode_steps = [e[0] for e in episodes]
            if EPISODE_RETURN_SERIES in wanted_episode_series:
                series[EPISODE_RETURN_SERIES] = (episode_steps, [e[1] for e in episodes])
            if EPISODE_LENGTH_SERIES in wanted_episode_series:
                series[EPISODE_LENGTH_SERIES] = (
                    list(episode_steps),
                    [float(e[2]) for e in episodes],
                )
    return series


def iter_metric_rows(*, session: Session, run_id: int) -> Iterator[tuple[str, int, float]]:
    """Every stored point as ``(key, step, value)``: the metric keys in order, then the episode series."""
    for key, (steps, values) in read_metric_series(session=session, run_id=run_id).items():
        yield from ((key, step, value) for step, value in zip(steps, values, strict=True))


def read_helper_weights(*, session: Session, run: Run) -> list[dict[str, Any]]:
    """Per helper of the run: steps, the weight statistics at each (None where one was not reported) and the
    verdict so far (``core.helper_verdict``; None until two outer steps were logged)."""
    names = [h["name"] for h in run.helpers]
    keys = [f"{key}/{name}" for name in names for key in HELPER_WEIGHT_KEYS.values()]
    series = read_metric_series(session=session, run_id=run.id, keys=keys)
    result = []
    for name in names:
        by_stat = {
            stat: dict(zip(*series.get(f"{key}/{name}", ([], [])), strict=True))
            for stat, key in HELPER_WEIGHT_KEYS.items()
        }
        steps = sorted(set().union(*by_stat.values()))
        stats = {stat: [points.get(step) for step in steps] for stat, points in by_stat.items()}
        result.append(
            {"name": name, "steps": steps, **stats, "verdict": _verdict(steps, stats, run)}
        )
    return result


def _verdict(
    steps: Sequence[int], stats: Mapping[str, Sequence[float | None]], run: Run
) -> core.HelperVerdict | None:
    """The verdict on the iterations that logged a mean z (a std where it was logged, as old runs lack it)."""
    rows = [
        (step, mean, std)
        for step, mean, std in zip(steps, stats["mean"], stats["std"], strict=True)
        if mean is not None
    ]
    if not rows:
        return None
    stds = [std for _, _, std in rows]
    config = run.config or {}
    defaults = core.PPOConfig()
    batch_size = int(config.get("num_envs", defaults.num_envs)) * int(
        config.get("num_steps", defaults.num_steps)
    )
    return core.helper_verdict(
        [float(step) for step, _, _ in rows],
        [float(mean) for _, mean, _ in rows],
        None
        if any(std is None for std in stds)
        else [float(std) for std in stds if std is not None],
        batch_size=batch_size,
    )


def train_config_fields(run: Run) -> dict[str, Any]:
    """The stored request of a run, as :func:`app.run_config.build_train_config` keywords."""
    return {
        "env": run.env,
        "method": run.method,
        "helpers": [(h["name"], h["expression"]) for h in run.helpers],
        "total_steps": run.total_steps,
        "seed": run.seed,
        "delay": run.delay,
        "config": dict(run.config or {}),
    }


def config_as_json(config: core.TrainConfig) -> dict[str, Any]:
    """A TrainConfig's hyperparameters as flat JSON (for runs recorded from the CLI)."""
    flat: dict[str, Any] = {}
    defaults = core.PPOConfig()
    for field in dataclasses.fields(config.ppo):
        value = getattr(config.ppo, field.name)
        if value != getattr(defaults, field.name):
            flat[field.name] = list(value) if isinstance(value, tuple) else value
    if config.method_config is not None:
        method_defaults = type(config.method_config)()
        for field in dataclasses.fields(config.method_config):
            value = getattr(config.method_config, field.name)
            if value != getattr(method_defaults, field.name):
                flat[field.name] = list(value) if isinstance(value, tuple) else value
    return flat


def utc_age_seconds(moment: dt.datetime | None, now: dt.datetime | None = None) -> float:
    """Seconds since ``moment`` (infinite for None)."""
    if moment is None:
        return math.inf
    return ((now or utc_now()) - moment).total_seconds()


# --- checkpoints and rollouts -----------------------------------------------------------------------------


def read_checkpoints(*, session: Session, run_id: int) -> list[tuple[int, str]]:
    """``(env_steps, path)`` of the run's recorded checkpoints, oldest first (one per step: the newest row)."""
    rows = session.execute(
        select(Checkpoint.env_steps, Checkpoint.path)
        .where(Checkpoint.run_id == run_id)
        .order_by(Checkpoint.env_steps.asc(), Checkpoint.id.asc())
    ).all()
    return sorted({int(steps): str(path) for steps, path in rows}.items())


def read_metric_points(*, session: Session, run_id: int, key: str) -> list[tuple[int, float]]:
    """``(step, value)`` of one metric series of a run, in step order."""
    steps_values = read_metric_series(session=session, run_id=run_id, keys=[key]).get(key)
    if steps_values is None:
        return []
    steps, values = steps_values
    return list(zip(steps, values, strict=True))


def create_rollout(
    *,
    session: Session,
    run_id: int,
    checkpoint: str,
    checkpoint_step: int,
    checkpoint_path: str,
    seed: int,
    max_steps: int,
) -> Rollout:
    rollout = Rollout(
        run_id=run_id,
        checkpoint=checkpoint,
        checkpoint_step=checkpoint_step,
        checkpoint_path=checkpoint_path,
        seed=seed,
        max_steps=max_steps,
        status="pending",
        created_at=utc_now(),
    )
    session.add(rollout)
    session.flush()
    return rollout


def read_rollout(*, session: Session, run_id: int, rollout_id: int) -> Rollout | None:
    if not _possible_id(rollout_id):
        return None
    rollout = session.get(Rollout, rollout_id)
    return rollout if rollout is not None and rollout.run_id == run_id else None


def read_rollouts(*, session: Session, run_id: int) -> list[Rollout]:
    """A run's rollouts, newest first."""
    return list(
        session.scalars(
            select(Rollout).where(Rollout.run_id == run_id).order_by(Rollout.id.desc())
        ).all()
    )


def transition_rollout(
    *,
    session: Session,
    rollout_id: int,
    to: Literal["running", "ready", "failed"],
    from_statuses: Sequence[str],
    values: Mapping[str, Any] | None = None,
) -> bool:
    """Move a rollout to ``to`` if it is in one of ``from_statuses`` (a conditional UPDATE; first one wins)."""
    result = cast(
        CursorResult[Any],
        session.execute(
            update(Rollout)
            .where(Rollout.id == rollout_id, Rollout.status.in_(from_statuses))
            .values(status=to, **dict(values or {}))
        ),
    )
    return result.rowcount == 1


def fail_unfinished_rollouts(*, session: Session, reason: str) -> int:
    """Mark every ``pending``/``running`` rollout failed (at start-up: no worker computes them any more)."""
    result = cast(
        CursorResult[Any],
        session.execute(
            update(Rollout)
            .where(Rollout.status.in_(("pending", "running")))
            .values(status="failed", error=reason)
        ),
    )
    return result.rowcount


# --- sweeps -----------------------------------------------------------------------------------------------


def create_sweep(
    *, session: Session, name: str, spec: Mapping[str, Any], axes: Sequence[Mapping[str, Any]]
) -> Sweep:
    """Insert a sweep (its runs are created next, with its id); the caller commits."""
    sweep = Sweep(name=name, spec=dict(spec), axes=[dict(a) for a in axes], created_at=utc_now())
    session.add(sweep)
    session.flush()
    return sweep


def read_sweep(*, session: Session, sweep_id: int) -> Sweep | None:
    return session.get(Sweep, sweep_id) if _possible_id(sweep_id) else None


def read_sweeps(*, session: Session, limit: int = 100, offset: int = 0) -> tuple[list[Sweep], int]:
    """Sweeps, newest first, and how many there are."""
    count = session.scalar(select(func.count()).select_from(Sweep)) or 0
    sweeps = session.scalars(
        select(Sweep).order_by(Sweep.id.desc()).limit(limit).offset(offset)
    ).all()
    return list(sweeps), count


def read_sweep_runs(
    *, session: Session, sweep_ids: Sequence[int]
) -> dict[int, list[tuple[int, str]]]:
    """Sweep id -> ``(run id, status)`` of its runs, in id order."""
    result: dict[int, list[tuple[int, str]]] = {sweep_id: [] for sweep_id in sweep_ids}
    if not sweep_ids:
        return result
    rows = session.execute(
        select(Run.sweep_id, Run.id, Run.status).where(Run.sweep_id.in_(sweep_ids)).order_by(Run.id)
    ).all()
    for sweep_id, run_id, run_status in rows:
        result[sweep_id].append((run_id, run_status))
    return result


def mark_sweep_cancelled(*, session: Session, sweep: Sweep) -> list[int]:
    """Flag every queued or running run of the sweep for cancellation; returns their ids. Caller commits."""
    if sweep.cancelled_at is None:
        sweep.cancelled_at = utc_now()
    active = session.scalars(
        select(Run.id)
        .where(Run.sweep_id == sweep.id, Run.status.in_(ACTIVE_STATUSES))
        .order_by(Run.id)
    ).all()
    flagged = []
    for run_id in active:
        if request_cancel(session=session, run_id=run_id) is not None:
            flagged.append(run_id)
    return flagged
