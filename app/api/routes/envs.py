from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, HTTPException, Query, status

import core
from app.run_config import describe_env_or_error
from app.schemas import (
    EnvIdsPublic,
    EnvPublic,
    EnvSamplesPublic,
    EnvsPublic,
    ErrorMessage,
    TransitionSample,
    ValidationErrorBody,
)

router = APIRouter(prefix="/envs", tags=["envs"])

MAX_SAMPLES = 2048


@router.get("")
def read_envs() -> EnvsPublic:
    """The listed environments: action kind, dimensions and the named variables helper rewards can use."""
    envs = [env_public(core.describe_env(env_id)) for env_id in core.list_env_ids()]
    return EnvsPublic(data=envs, count=len(envs))


_ENV_ERRORS: dict[int | str, dict[str, Any]] = {
    status.HTTP_404_NOT_FOUND: {
        "model": ErrorMessage,
        "description": "No environment has this id (``detail`` suggests close ones).",
    },
    status.HTTP_422_UNPROCESSABLE_CONTENT: {
        "model": ValidationErrorBody,
        "description": "The id is registered but cannot be used here (``detail``, a message, says why: "
        "a missing optional dependency, or observation or action spaces RewardLab does not support), or "
        "a query parameter is out of range (``detail`` lists the items).",
    },
}


def env_public(description: core.EnvDescription) -> EnvPublic:
    support = core.viewer_support(description.env_id)
    viewer = {"scene": support.scene, "reason": support.reason}
    return EnvPublic.model_validate(description.to_dict() | {"viewer": viewer})


def description_or_error(env_id: str) -> core.EnvDescription:
    """The env's description; 404 for an unknown id, 422 for one that cannot be used, each saying why."""
    if env_id not in core.registered_env_ids():
        raise HTTPException(
            status_code=status.HTTP_404_NOT_FOUND, detail=core.unknown_env_message(env_id)
        )
    description = describe_env_or_error(env_id)
    if isinstance(description, str):
        raise HTTPException(status_code=status.HTTP_422_UNPROCESSABLE_CONTENT, detail=description)
    return description


@router.get("/registered")
def read_registered_env_ids() -> EnvIdsPublic:
    """Every environment id registered with Gymnasium: any of them can train, by name."""
    ids = list(core.registered_env_ids())
    return EnvIdsPublic(data=ids, listed=list(core.list_env_ids()), count=len(ids))


# Ids may hold a namespace ("myorg/MyEnv-v0"): both routes take the id as a path, the longer one first.
@router.get("/{env_id:path}/samples", responses=_ENV_ERRORS)
def read_env_samples(
    env_id: str,
    count: Annotated[int, Query(ge=1, le=MAX_SAMPLES, description="Transitions to return.")] = 256,
    seed: Annotated[
        int, Query(ge=0, le=2**31 - 1, description="Seed of the env and its actions.")
    ] = 0,
) -> EnvSamplesPublic:
    """Real transitions of the environment under uniformly random actions, episodes reset as they end.

    The same batch the service dry-runs helper rewards on: post it to ``/api/helper-rewards/evaluate`` to
    preview an expression's values.
    """
    description_or_error(env_id)
    batch = core.sample_helper_inputs(env_id, num_steps=count, seed=seed)
    samples = [
        TransitionSample(obs=obs, action=action, next_obs=next_obs, t=t, done=bool(done))
        for obs, action, next_obs, t, done in zip(
            np.asarray(batch.obs).tolist(),
            np.asarray(batch.action).tolist(),
            np.asarray(batch.next_obs).tolist(),
            np.asarray(batch.t).tolist(),
            np.asarray(batch.done).tolist(),
            strict=True,
        )
    ]
    return EnvSamplesPublic(env=env_id, seed=seed, samples=samples, count=len(samples))


@router.get("/{env_id:path}", responses=_ENV_ERRORS)
def read_env(env_id: str) -> EnvPublic:
    """One environment, listed or not: action kind, dimensions, limits and the variables helpers can use."""
    return env_public(description_or_error(env_id))
