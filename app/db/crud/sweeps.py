"""Sweeps: a grid of runs submitted at once; the runs themselves are ordinary runs with a ``sweep_id``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.crud.queue import request_cancel
from app.db.crud.runs import possible_id
from app.db.models import ACTIVE_STATUSES, Run, Sweep, utc_now


def create_sweep(
    *, session: Session, name: str, spec: Mapping[str, Any], axes: Sequence[Mapping[str, Any]]
) -> Sweep:
    """Insert a sweep (its runs are created next, with its id); the caller commits."""
    sweep = Sweep(name=name, spec=dict(spec), axes=[dict(a) for a in axes], created_at=utc_now())
    session.add(sweep)
    session.flush()
    return sweep


def read_sweep(*, session: Session, sweep_id: int) -> Sweep | None:
    return session.get(Sweep, sweep_id) if possible_id(sweep_id) else None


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
        assert sweep_id is not None  # the query asked for these sweeps' runs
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
