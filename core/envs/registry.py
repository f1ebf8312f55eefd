"""Making environments by id: any registered Gymnasium id, plus RewardLab's continuous CartPole."""

from __future__ import annotations

import difflib
import functools
from typing import Any

import gymnasium as gym
import numpy as np

from core.envs.catalog import CONTINUOUS_CARTPOLE_ID, LISTED_ENV_IDS
from core.envs.mujoco_variables import is_mujoco_env, mujoco_observation_names
from core.envs.variables import DOCUMENTED_SCALARS, EnvDescription, describe_spaces
from core.envs.wrappers import DelayedReward


def register_envs() -> None:
    """Register RewardLab's own env ids with Gymnasium (idempotent)."""
    if CONTINUOUS_CARTPOLE_ID not in gym.registry:
        gym.register(
            id=CONTINUOUS_CARTPOLE_ID,
            entry_point="core.envs.cartpole:ContinuousCartPoleEnv",
            max_episode_steps=500,
            reward_threshold=475.0,
        )


register_envs()


def registered_env_ids() -> tuple[str, ...]:
    """Every id registered with Gymnasium, the listed ones first (the rest sorted case-insensitively)."""
    others = sorted((i for i in gym.registry if i not in LISTED_ENV_IDS), key=str.lower)
    return (*LISTED_ENV_IDS, *others)


def suggest_env_ids(env_id: str, limit: int = 3) -> list[str]:
    """Registered ids close to ``env_id``: a case-insensitive match first, then difflib's closest."""
    ids = registered_env_ids()
    lowered = {i.lower(): i for i in ids}
    if env_id.lower() in lowered:
        return [lowered[env_id.lower()]]
    if len(env_id) > 100:  # difflib is quadratic; nobody mistypes 100 characters
        return []
    close = difflib.get_close_matches(env_id, ids, n=limit, cutoff=0.6)
    return close or difflib.get_close_matches(env_id.lower(), list(lowered), n=limit, cutoff=0.6)


def unknown_env_message(env_id: str) -> str:
    """``unknown environment 'cartpole-v1'; did you mean 'CartPole-v1'? ...``: the suggestion, and the ids
    listed in the UI once."""
    suggestions = suggest_env_ids(env_id)
    quoted = [repr(s) for s in suggestions]
    if not quoted:
        hint = "."
    elif len(quoted) == 1:
        hint = f"; did you mean {quoted[0]}?"
    else:
        hint = f"; did you mean {', '.join(quoted[:-1])} or {quoted[-1]}?"
    return (
        f"unknown environment {env_id!r}{hint} Any id registered with Gymnasium works; "
        f"RewardLab lists {', '.join(LISTED_ENV_IDS)}"
    )


ENV_CONSTRUCTION_ERRORS: tuple[type[Exception], ...] = (
    gym.error.Error,
    ImportError,
    OSError,
    TypeError,
)
"""What making a registered env can raise for reasons of its own: gymnasium's errors (a dependency not
installed, a render mode it does not offer), a missing module (``phys2d`` needs jax), a missing asset file, a
keyword its constructor does not take."""


def make_env(env_id: str, *, delay: int = 0, **kwargs: Any) -> gym.Env[np.ndarray, Any]:
    """Make one environment: ``gym.make(env_id)``, then the delay wrapper when ``delay > 1``.

    Raises:
        ValueError: the id is not registered with Gymnasium, or the env cannot be made
            (:data:`ENV_CONSTRUCTION_ERRORS`, with the original error's type and message).
    """
    if env_id not in gym.registry:
        raise ValueError(unknown_env_message(env_id))
    try:
        env = gym.make(env_id, **kwargs)
    except ENV_CONSTRUCTION_ERRORS as error:
        raise ValueError(f"{env_id!r} cannot be made ({type(error).__name__}: {error})") from error
    if delay > 1:
        env = DelayedReward(env, delay)
    return env


@functools.cache
def describe_env(env_id: str) -> EnvDescription:
    """The variables of ``env_id``, made once and cached (a MuJoCo env named from its model is stepped
    ``mujoco_variables.SAMPLED_STEPS`` times: 20 ms for Hopper, 0.3 s for Humanoid)."""
    env = make_env(env_id)
    try:
        max_steps = env.spec.max_episode_steps if env.spec is not None else None
        derived = (
            mujoco_observation_names(env)
            if env_id not in DOCUMENTED_SCALARS and is_mujoco_env(env)
            else None
        )
        return describe_spaces(env_id, env.observation_space, env.action_space, max_steps, derived)
    finally:
        env.close()
