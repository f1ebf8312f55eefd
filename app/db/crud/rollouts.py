"""Rollouts: episodes of a run's checkpoint computed for the 3D viewer, each a row that moves from
``pending`` through ``running`` to ``ready`` or ``failed``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal, cast

from sqlalchemy import CursorResult, select, update
from sqlalchemy.orm import Session

from app.db.crud.runs import possible_id
from app.db.models import Rollout, utc_now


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
    if not possible_id(rollout_id):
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
