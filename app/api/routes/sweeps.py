"""Sweeps: submit a grid of runs at once, list and read them, cancel every run of one."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Response, status
from sqlalchemy.orm import Session

from app.api.deps import Offset, ReadSessionDep, RunnerDep, SessionDep, SettingsDep, SweepId
from app.api.openapi import created_response
from app.db.crud import runs as run_store
from app.db.crud import sweeps as sweep_store
from app.db.crud.runs import NewRun
from app.db.models import Sweep
from app.schemas import SweepAxisPublic, SweepCreate, SweepPublic, SweepsPublic, ValidationErrorBody
from app.sweeps import plan_sweep, run_tags, sweep_status

router = APIRouter(prefix="/sweeps", tags=["sweeps"])

SWEEP_NOT_FOUND = "Sweep not found"
_NOT_FOUND_RESPONSE: dict[int | str, dict[str, Any]] = {
    status.HTTP_404_NOT_FOUND: {"description": SWEEP_NOT_FOUND}
}


def sweep_public(sweep: Sweep, runs: list[tuple[int, str]]) -> SweepPublic:
    counts: dict[str, int] = {}
    for _, run_status in runs:
        counts[run_status] = counts.get(run_status, 0) + 1
    return SweepPublic(
        id=sweep.id,
        name=sweep.name,
        created_at=sweep.created_at,
        cancelled_at=sweep.cancelled_at,
        status=sweep_status(counts=counts, cancelled=sweep.cancelled_at is not None),
        axes=[SweepAxisPublic(**axis) for axis in sweep.axes],
        num_runs=len(runs),
        status_counts=counts,
        run_ids=[run_id for run_id, _ in runs],
        spec=sweep.spec,
    )


def _sweep_or_404(session: Session, sweep_id: int) -> Sweep:
    sweep = sweep_store.read_sweep(session=session, sweep_id=sweep_id)
    if sweep is None:
        raise HTTPException(status_code=status.HTTP_404_NOT_FOUND, detail=SWEEP_NOT_FOUND)
    return sweep


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    responses={
        **created_response("sweep"),
        status.HTTP_422_UNPROCESSABLE_CONTENT: {
            "model": ValidationErrorBody,
            "description": "Nothing was stored. ``detail`` lists every problem of every run the grid "
            "expands to, once each, located in the sweep (``['body', 'grid', 'helpers', 'harmful', 0, "
            "'expression']``, with ``position``/``end_position`` for an expression).",
        },
    },
)
def create_sweep(
    sweep_in: SweepCreate,
    session: SessionDep,
    runner: RunnerDep,
    settings: SettingsDep,
    response: Response,
) -> SweepPublic:
    """Queue every run of the grid (validated completely first), tagged ``sweep:<id>`` and ``<axis>=<value>``.

    The runs are ordinary runs: the launcher starts them as slots free up (``--max-workers`` at a time
    locally; as the cluster has room on Ray), and each can be read, cancelled or deleted on its own.
    """
    plan = plan_sweep(sweep_in, check_device=settings.backend == "local")
    with session.begin():
        sweep = sweep_store.create_sweep(
            session=session,
            name=sweep_in.name,
            spec=sweep_in.model_dump(mode="json"),
            axes=[{"name": axis.name, "values": axis.labels} for axis in plan.axes],
        )
        runs = []
        for planned in plan.runs:
            run = run_store.create_run(
                session=session,
                run=NewRun(
                    env=planned.env,
                    method=planned.method,
                    helpers=planned.helpers,
                    total_steps=planned.total_steps,
                    seed=planned.seed,
                    delay=planned.delay,
                    config=planned.config,
                    resolved_config=planned.resolved_config,
                    tags=run_tags(sweep_id=sweep.id, base_tags=sweep_in.tags, point=planned.point),
                    notes=sweep_in.notes,
                    sweep_id=sweep.id,
                    sweep_point=planned.point,
                ),
            )
            runs.append((run.id, run.status))
        public = sweep_public(sweep, runs)
    for run_id in public.run_ids:
        runner.start(run_id)
    response.headers["Location"] = f"/api/sweeps/{public.id}"
    return public


@router.get("")
def read_sweeps(
    session: ReadSessionDep,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Offset = 0,
) -> SweepsPublic:
    """Sweeps, newest first, each with its runs' ids and status counts."""
    with session.begin():
        sweeps, count = sweep_store.read_sweeps(session=session, limit=limit, offset=offset)
        runs = sweep_store.read_sweep_runs(session=session, sweep_ids=[s.id for s in sweeps])
        return SweepsPublic(data=[sweep_public(s, runs[s.id]) for s in sweeps], count=count)


@router.get("/{sweep_id}", responses=_NOT_FOUND_RESPONSE)
def read_sweep(sweep_id: SweepId, session: ReadSessionDep) -> SweepPublic:
    """One sweep; its runs in full are ``GET /api/runs?sweep=<id>``."""
    with session.begin():
        sweep = _sweep_or_404(session, sweep_id)
        runs = sweep_store.read_sweep_runs(session=session, sweep_ids=[sweep_id])[sweep_id]
        return sweep_public(sweep, runs)


@router.post("/{sweep_id}/cancel", responses=_NOT_FOUND_RESPONSE)
def cancel_sweep(sweep_id: SweepId, session: SessionDep, runner: RunnerDep) -> SweepPublic:
    """Cancel every queued or running run of the sweep (ended runs keep their results)."""
    with session.begin():
        sweep = _sweep_or_404(session, sweep_id)
        flagged = sweep_store.mark_sweep_cancelled(session=session, sweep=sweep)
    for run_id in flagged:
        runner.cancel(run_id)
    with session.begin():
        sweep = _sweep_or_404(session, sweep_id)
        runs = sweep_store.read_sweep_runs(session=session, sweep_ids=[sweep_id])[sweep_id]
        return sweep_public(sweep, runs)
