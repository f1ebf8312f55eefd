"""``validate_helper_reward(env_id, source)``: compile for an environment and dry-run on a real sample batch.

This is the entry the service uses to answer HTTP 422: a helper that compiles but cannot be evaluated on the
environment's real data, or that gives no finite value on any sample step, is refused here, before a run
starts, rather than silently rewarding 0 for a whole training run.
"""

from __future__ import annotations

import functools

import numpy as np

from core.envs.registry import describe_env, make_env
from core.envs.variables import EnvDescription
from core.rewards.errors import HelperRewardError
from core.rewards.expression import HelperInputs, HelperReward, compile_helper_reward

SAMPLE_STEPS = 128
"""Transitions in the dry-run batch: several episodes of a random policy on every listed environment."""
SAMPLE_SEED = 0
"""Seeds the environment, its action space and the dry run's ``rand()``: validation is deterministic."""


def sample_helper_inputs(
    env_id: str, *, num_steps: int = SAMPLE_STEPS, seed: int = SAMPLE_SEED
) -> HelperInputs:
    """A batch of real transitions from ``env_id`` under uniformly random actions (numpy, read-only).

    Episodes are reset as they end, so the batch also holds terminal steps (``done == 1``) and ``t`` restarts
    at 0. Cached per ``(env_id, num_steps, seed)``: a MuJoCo model takes milliseconds to build, and the
    service validates on every edit.

    Raises:
        HelperRewardError: ``env_id`` is unknown or not supported (offsets 0, 0: not the source's fault).
    """
    return _sample_helper_inputs(env_id, num_steps, seed)


@functools.lru_cache(maxsize=32)
def _sample_helper_inputs(env_id: str, num_steps: int, seed: int) -> HelperInputs:
    env = make_env(env_id)
    try:
        env.action_space.seed(seed)
        observation, _ = env.reset(seed=seed)
        rows: dict[str, list[np.ndarray | np.float64]] = {name: [] for name in HelperInputs._fields}
        step_in_episode = 0
        for _ in range(num_steps):
            action = env.action_space.sample()
            next_observation, _, terminated, truncated, _ = env.step(action)
            ended = bool(terminated or truncated)
            rows["obs"].append(np.asarray(observation, dtype=np.float64))
            rows["action"].append(np.asarray(action, dtype=np.float64).reshape(-1))
            rows["next_obs"].append(np.asarray(next_observation, dtype=np.float64))
            rows["t"].append(np.float64(step_in_episode))
            rows["done"].append(np.float64(ended))
            step_in_episode += 1
            observation = next_observation
            if ended:
                observation, _ = env.reset()
                step_in_episode = 0
    finally:
        env.close()
    arrays = {name: np.stack(values) for name, values in rows.items()}
    for array in arrays.values():
        array.flags.writeable = False  # shared by every caller through the cache
    return HelperInputs(**arrays)


def _describe(env_id: str) -> EnvDescription:
    try:
        return describe_env(env_id)
    except ValueError as error:  # unknown id, an env that cannot be made, unsupported spaces
        raise HelperRewardError(str(error), 0, 0) from None


def validate_helper_reward(env_id: str, source: str) -> HelperReward:
    """Compile ``source`` for ``env_id`` and dry-run it on :func:`sample_helper_inputs` of that env.

    Args:
        env_id: any registered Gymnasium id with flat Box observations (the listed ones are tested).
        source: the expression as typed.

    Returns:
        The compiled helper, ready for training.

    Raises:
        HelperRewardError: the expression is refused (with its span), the environment is unknown or
            unsupported (offsets 0, 0), or the dry run failed or gave no finite value on any sample step
            (span: the whole source).
    """
    env = _describe(env_id)
    helper = compile_helper_reward(source, env)
    batch = sample_helper_inputs(env_id)
    try:
        output = helper(batch, rng=np.random.default_rng(SAMPLE_SEED))
    except (
        ArithmeticError
    ) as error:  # numpy's own warnings are silenced; what is left is the designer's
        raise HelperRewardError(
            f"the expression failed on a sample batch from {env_id}: {error}", 0, len(source)
        ) from error
    num_rows = int(batch.obs.shape[0])
    if output.num_nonfinite == num_rows:
        raise HelperRewardError(
            f"the expression gives no finite value on any of {num_rows} sample steps from {env_id} "
            "(e.g. log or sqrt of a negative number, or a division by zero); it would always be 0",
            0,
            len(source),
        )
    return helper
