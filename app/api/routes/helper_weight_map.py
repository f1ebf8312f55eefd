"""A state-space map of a helper's learned weight z at one of the run's checkpoints (``core.helper_weight_map``).

The route is a plain ``def``: FastAPI runs it in the thread pool, so loading the checkpoint, playing the
episode and evaluating the grid (tens to hundreds of milliseconds) never block the event loop.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, status

import core
from app.api.deps import (
    MAX_ROW_NUMBER,
    RUN_NOT_FOUND,
    ReadSessionDep,
    RunId,
    SettingsDep,
    run_or_404,
)
from app.api.routes.rollouts import resolve_checkpoint
from app.checkpoints import available_checkpoints
from app.config import MAX_SEED
from app.schemas import ErrorMessage, HelperWeightMapPublic, ValidationErrorBody

router = APIRouter(prefix="/runs/{run_id}/helper-weights", tags=["runs"])

NAME_PATTERN = r"^[A-Za-z_][A-Za-z0-9_.\-]{0,63}$"
"""Helper and variable names: identifiers (helper names may also hold ``.`` and ``-``)."""

BOUND_DEFAULT = "Default: the visited range, widened 20% each side."


def _name(description: str) -> Any:
    return Query(max_length=64, pattern=NAME_PATTERN, description=description)


def _bound() -> Any:
    return Query(allow_inf_nan=False, description=BOUND_DEFAULT)


_RESPONSES: dict[int | str, dict[str, Any]] = {
    status.HTTP_404_NOT_FOUND: {"model": ErrorMessage, "description": RUN_NOT_FOUND},
    status.HTTP_409_CONFLICT: {
        "model": ErrorMessage,
        "description": "The run's method learns no helper weights (only implicit and bipars do), the run "
        "has no helpers, or it has no checkpoint yet.",
    },
    status.HTTP_422_UNPROCESSABLE_CONTENT: {
        "model": ValidationErrorBody,
        "description": "An unknown helper or variable (``valid`` lists the names there are), the same "
        "variable twice, an empty range, or no checkpoint at that step (``detail`` lists the steps).",
    },
}


def _unknown(field: str, message: str, valid: list[str]) -> HTTPException:
    return HTTPException(
        status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
        detail=[{"loc": ["query", field], "msg": message, "type": "value_error", "valid": valid}],
    )


def _conflict(message: str) -> HTTPException:
    return HTTPException(status_code=status.HTTP_409_CONFLICT, detail=message)


def _check_range(name: str, low: float | None, high: float | None) -> None:
    if low is not None and high is not None and not low < high:
        raise HTTPException(
            status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
            detail=f"the range of {name} must have min < max, got [{low}, {high}]",
        )


@router.get("/map", responses=_RESPONSES)
def read_run_helper_weight_map(
    run_id: RunId,
    session: ReadSessionDep,
    settings: SettingsDep,
    helper: Annotated[str | None, _name("The helper's name; default the run's first.")] = None,
    x: Annotated[
        str | None, _name("Variable along the columns; default theta (CartPole), else the first.")
    ] = None,
    y: Annotated[
        str | None, _name("Variable along the rows; default theta_dot (CartPole), else the second.")
    ] = None,
    checkpoint: Annotated[
        int | None,
        Query(
            ge=0,
            le=MAX_ROW_NUMBER,
            description="Env steps of one of the run's checkpoints; default the latest.",
        ),
    ] = None,
    size: Annotated[
        int,
        Query(
            ge=core.HELPER_WEIGHT_MAP_MIN_SIZE,
            le=core.HELPER_WEIGHT_MAP_MAX_SIZE,
            description="Grid points per axis.",
        ),
    ] = core.HELPER_WEIGHT_MAP_DEFAULT_SIZE,
    x_min: Annotated[float | None, _bound()] = None,
    x_max: Annotated[float | None, _bound()] = None,
    y_min: Annotated[float | None, _bound()] = None,
    y_max: Annotated[float | None, _bound()] = None,
    seed: Annotated[int, Query(ge=0, le=MAX_SEED, description="Seed of the episode's reset.")] = 0,
) -> HelperWeightMapPublic:
    """z_φ of one helper over an n×n grid of two observation variables at a checkpoint, with the states a
    deterministic episode of the checkpoint's policy (seeded) visited drawn over it.

    **How the action enters:** at each grid state s the action is the policy's own deterministic action π(s)
    (the argmax for discrete actions, the Gaussian mean clipped to the action box for continuous ones), so the
    map shows z_φ(s, π(s)), the weight the helper gets where the agent would act there. Every other variable
    is held at its median over the visited states (``held``). Observations are normalised with the
    checkpoint's frozen statistics, as the policy and the reward model saw them.
    """
    with session.begin():
        run = run_or_404(session, run_id)
        method = core.METHODS.get(run.method)
        if method is None or not method.learns_helper_weights:
            learners = ", ".join(m.id for m in core.METHODS.values() if m.learns_helper_weights)
            raise _conflict(
                f"Run {run_id}'s method {run.method} learns no helper weights: a map of z exists for "
                f"runs of {learners}"
            )
        helpers = [h["name"] for h in run.helpers]
        if not helpers:
            raise _conflict(f"Run {run_id} has no helpers, so no helper weight to map")
        helper = helpers[0] if helper is None else helper
        if helper not in helpers:
            raise _unknown(
                "helper",
                f"Run {run_id} has no helper {helper!r}; it has {', '.join(helpers)}",
                helpers,
            )
        try:
            description = core.describe_env(run.env)
        except ValueError as error:
            raise _conflict(f"Run {run_id}'s env cannot be made here: {error}") from None
        variables = [s.name for s in description.scalars]
        default_x, default_y = core.default_variables(description)
        x = default_x if x is None else x
        y = default_y if y is None else y
        for field, name in (("x", x), ("y", y)):
            if name not in variables:
                raise _unknown(
                    field,
                    f"{run.env} has no variable {name!r}; it has {', '.join(variables)}",
                    variables,
                )
        if x == y:
            raise HTTPException(
                status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
                detail=f"x and y must be two different variables, both are {x!r}",
            )
        _check_range("x", x_min, x_max)
        _check_range("y", y_min, y_max)
        runs_dir = Path(settings.artifact_root)
        step, path = resolve_checkpoint(
            session, run, runs_dir, "latest" if checkpoint is None else checkpoint
        )
        steps = sorted(available_checkpoints(session, run, runs_dir))
    try:
        found = core.helper_weight_map(
            path,
            helper=helper,
            x=x,
            y=y,
            size=size,
            x_range=(x_min, x_max),
            y_range=(y_min, y_max),
            seed=seed,
        )
    except core.HelperWeightMapError as error:
        if error.kind == "no_helper_weights":
            raise _conflict(f"Run {run_id}: {error}") from None
        raise HTTPException(
            status_code=status.HTTP_422_UNPROCESSABLE_CONTENT, detail=str(error)
        ) from None
    return HelperWeightMapPublic(
        run_id=run_id,
        helper=helper,
        helpers=helpers,
        x=x,
        y=y,
        variables=variables,
        checkpoint=step,
        checkpoints=steps,
        x_values=found.x_values.tolist(),
        y_values=found.y_values.tolist(),
        z=found.z.tolist(),
        visited=[(float(a), float(b)) for a, b in found.visited],
        held=found.held,
        colour_bound=found.colour_bound,
        base_weight=found.base_weight,
        state_dependent=found.state_dependent,
        seed=seed,
        episode_return=found.episode_return,
    )
