"""Checking and trying helper-reward expressions before a run uses them."""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi import APIRouter, HTTPException, status

import core
from app.run_config import ErrorItem, describe_env_or_error, helper_reward_error_item
from app.schemas import (
    HelperFunctionPublic,
    HelperFunctionsPublic,
    HelperRewardEvaluate,
    HelperRewardValidate,
    HelperRewardValidation,
    HelperRewardValues,
    TransitionSample,
    ValidationErrorBody,
)

router = APIRouter(prefix="/helper-rewards", tags=["helper rewards"])

_HELPER_ERROR_RESPONSE: dict[int | str, dict[str, Any]] = {
    status.HTTP_422_UNPROCESSABLE_CONTENT: {
        "model": ValidationErrorBody,
        "description": "The expression is refused: ``detail`` is a list of errors, each with ``msg``, "
        "``position`` and ``end_position`` (0-based character offsets into the expression) and ``type``.",
    }
}


def _unprocessable(errors: list[ErrorItem]) -> HTTPException:
    return HTTPException(status_code=status.HTTP_422_UNPROCESSABLE_CONTENT, detail=errors)


def _env_or_422(env_id: str) -> core.EnvDescription:
    description = describe_env_or_error(env_id)
    if isinstance(description, str):
        raise _unprocessable([{"loc": ["body", "env"], "msg": description, "type": "unknown_env"}])
    return description


@router.get("/functions")
def read_helper_functions() -> HelperFunctionsPublic:
    """The functions of the expression language, with their signatures, for editors and documentation."""
    functions = [
        HelperFunctionPublic(name=f.name, signature=f.signature, description=f.description)
        for f in core.HELPER_FUNCTIONS.values()
    ]
    return HelperFunctionsPublic(data=functions, count=len(functions))


@router.post("/validate", responses=_HELPER_ERROR_RESPONSE)
def validate_helper_reward(body: HelperRewardValidate) -> HelperRewardValidation:
    """Compile the expression for the environment and dry-run it on a batch of its real transitions."""
    _env_or_422(body.env)
    try:
        core.validate_helper_reward(body.env, body.expression)
    except core.HelperRewardError as error:
        raise _unprocessable([helper_reward_error_item(error, loc=["expression"])]) from None
    return HelperRewardValidation(env=body.env, expression=body.expression)


def _sample_arrays(samples: list[TransitionSample], env: core.EnvDescription) -> core.HelperInputs:
    errors: list[ErrorItem] = []
    expected = {"obs": env.obs_dim, "action": env.action_dim, "next_obs": env.obs_dim}
    rows: dict[str, list[list[float]]] = {name: [] for name in expected}
    for index, sample in enumerate(samples):
        for field, size in expected.items():
            value = getattr(sample, field)
            vector = [value] if isinstance(value, float) else list(value)
            if len(vector) != size:
                errors.append(
                    {
                        "loc": ["body", "samples", index, field],
                        "msg": f"samples[{index}].{field} must hold {size} number(s) for {env.env_id}, "
                        f"got {len(vector)}",
                        "type": "sample_shape",
                        "sample_index": index,
                    }
                )
            rows[field].append(vector)
    if errors:
        raise _unprocessable(errors)
    return core.HelperInputs(
        obs=np.asarray(rows["obs"], dtype=np.float64),
        action=np.asarray(rows["action"], dtype=np.float64),
        next_obs=np.asarray(rows["next_obs"], dtype=np.float64),
        t=np.asarray([s.t for s in samples], dtype=np.float64),
        done=np.asarray([float(s.done) for s in samples], dtype=np.float64),
    )


@router.post("/evaluate", responses=_HELPER_ERROR_RESPONSE)
def evaluate_helper_reward(body: HelperRewardEvaluate) -> HelperRewardValues:
    """The expression's value on each given transition, as training would see it.

    ``obs`` and ``next_obs`` hold ``obs_dim`` numbers; ``action`` holds ``action_dim`` numbers (a plain number
    for a discrete action, its index). Non-finite values come back as 0 and are counted, as in training.
    """
    env = _env_or_422(body.env)
    try:
        helper = core.compile_helper_reward(body.expression, env)
    except core.HelperRewardError as error:
        raise _unprocessable([helper_reward_error_item(error, loc=["expression"])]) from None
    inputs = _sample_arrays(body.samples, env)
    try:
        output = helper(inputs, rng=np.random.default_rng(body.seed))
    except ValueError as error:
        raise _unprocessable(
            [{"loc": ["body", "samples"], "msg": str(error), "type": "sample_shape"}]
        ) from None
    return HelperRewardValues(
        values=[float(v) for v in np.asarray(output.values)],
        num_nonfinite=int(output.num_nonfinite),
        num_clipped=int(output.num_clipped),
        broken=int(output.num_nonfinite) > core.HELPER_WARNING_FRACTION * len(body.samples),
    )
