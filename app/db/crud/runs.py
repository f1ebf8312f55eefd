"""Runs: insert, read, list, label, move between statuses, delete.

Every status change goes through :func:`transition_run`, a conditional UPDATE (``WHERE status IN ...``) that
also appends a ``status`` event, so two parties racing to finish a run (a worker writing ``finished``, the
runner noticing the process exit) cannot overwrite each other: the first one wins, the second changes nothing.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any, Literal

from sqlalchemy import ColumnElement, CursorResult, delete, func, select, update
from sqlalchemy.orm import Session

import core
from app.db.crud.events import append_event, append_status_event
from app.db.models import (
    Checkpoint,
    EpisodePoint,
    MetricPoint,
    Rollout,
    Run,
    RunEvent,
    RunTag,
    utc_now,
)

RunSort = Literal[
    "created_at", "-created_at", "id", "-id", "status", "-status", "env_steps", "-env_steps"
]

MAX_ROW_ID = 2**31 - 1
"""Ids are 32-bit on PostgreSQL: a larger one names no row (and must not reach the driver, which refuses it)."""


def possible_id(row_id: int) -> bool:
    """Whether ``row_id`` can name a row at all (ids start at 1 and are 32-bit)."""
    return 1 <= row_id <= MAX_ROW_ID


@dataclasses.dataclass(frozen=True, kw_only=True)
class NewRun:
    """A run to insert with :func:`create_run`: what was asked for and, for a run that starts training at
    once (``rewardlab train``), who trains it."""

    env: str
    method: str
    total_steps: int
    seed: int
    helpers: Sequence[Mapping[str, str]] = ()
    """Each ``{"name": ..., "expression": ...}``."""
    delay: int = 0
    config: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """The flat hyperparameters as submitted (only those that differ from the defaults)."""
    resolved_config: Mapping[str, Any] | None = None
    """Every setting it trains with (``core.config_to_dict``); None leaves the worker to rebuild it."""
    tags: Sequence[str] = ()
    notes: str = ""
    provenance: Mapping[str, Any] | None = None
    """What trains it (``core.run_provenance``), when that is known already."""
    status: Literal["queued", "running"] = "queued"
    """``queued`` for the service's scheduler; ``running`` for a run trained by its creator."""
    source: Literal["api", "cli"] = "api"
    worker_pid: int | None = None
    worker_host: str | None = None
    run_dir: str | None = None
    owns_run_dir: bool = False
    """Whether deleting the run deletes ``run_dir``."""
    sweep_id: int | None = None
    sweep_point: Mapping[str, Any] | None = None
    """Its point of the sweep's grid: axis -> value label."""


def create_run(*, session: Session, run: NewRun) -> Run:
    """Insert ``run`` (and its ``status`` event); the caller commits."""
    now = utc_now()
    running = run.status == "running"
    stored = Run(
        status=run.status,
        source=run.source,
        env=run.env,
        method=run.method,
        helpers=[{"name": h["name"], "expression": h["expression"]} for h in run.helpers],
        total_steps=run.total_steps,
        seed=run.seed,
        delay=run.delay,
        config=dict(run.config),
        resolved_config=None if run.resolved_config is None else dict(run.resolved_config),
        provenance=None if run.provenance is None else dict(run.provenance),
        notes=run.notes,
        created_at=now,
        started_at=now if running else None,
        heartbeat_at=now if running else None,
        worker_pid=run.worker_pid,
        worker_host=run.worker_host,
        run_dir=run.run_dir,
        owns_run_dir=run.owns_run_dir,
        sweep_id=run.sweep_id,
        sweep_point=None if run.sweep_point is None else dict(run.sweep_point),
        summary={},
        tags=[RunTag(tag=tag, position=i) for i, tag in enumerate(run.tags)],
    )
    session.add(stored)
    session.flush()
    append_status_event(
        session=session, run_id=stored.id, status=run.status, error=None, env_steps=0
    )
    return stored


def read_run(*, session: Session, run_id: int) -> Run | None:
    return session.get(Run, run_id) if possible_id(run_id) else None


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
    result: CursorResult[Any] = session.execute(  # type: ignore[assignment]  # an UPDATE: rowcount
        update(Run)
        .where(Run.id == run_id, Run.status.in_(from_statuses))
        .values(**changes)
        .execution_options(synchronize_session=False)
    )
    if result.rowcount != 1:
        return False
    env_steps = session.scalar(select(Run.env_steps).where(Run.id == run_id)) or 0
    append_status_event(session=session, run_id=run_id, status=to, error=error, env_steps=env_steps)
    return True


def delete_run(*, session: Session, run_id: int) -> None:
    """Delete a run with its metrics, episodes, checkpoint and rollout rows, tags and events; the caller commits."""
    for model in (MetricPoint, EpisodePoint, Checkpoint, Rollout, RunTag, RunEvent):
        session.execute(delete(model).where(model.run_id == run_id))
    session.execute(delete(Run).where(Run.id == run_id))
    session.expunge_all()
    append_event(session=session, run_id=run_id, kind="deleted", payload={"run_id": run_id})


def read_checkpoints(*, session: Session, run_id: int) -> list[tuple[int, str]]:
    """``(env_steps, path)`` of the run's recorded checkpoints, oldest first (one per step: the newest row)."""
    rows = session.execute(
        select(Checkpoint.env_steps, Checkpoint.path)
        .where(Checkpoint.run_id == run_id)
        .order_by(Checkpoint.env_steps.asc(), Checkpoint.id.asc())
    ).all()
    return sorted({int(steps): str(path) for steps, path in rows}.items())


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
