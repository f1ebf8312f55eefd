"""A state-space map of one helper's learned weight z_phi_i(s, a) at a checkpoint.

Two named observation variables span an n x n grid; every other variable is held at its median over the states
a deterministic episode of the checkpoint's policy visited. At each grid state s the action is the policy's own
deterministic action a = pi(s) (the argmax for discrete actions, the Gaussian mean clipped to the action box for
continuous ones): z_phi(s, pi(s)) is the weight the helper gets where the agent would act there. Observations
are normalised with the checkpoint's frozen normaliser, as the policy and the reward model saw them, and the
state-dependent part of z is centred by the mean the run stored last (``centre="stored"``), as the run's
rollouts and the viewer report z.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from core.envs.registry import make_env
from core.envs.variables import EnvDescription
from core.rl.checkpoint import Policy
from core.rollouts import play_episode
from core.shaped_reward import LearnedReward
from core.shaping.learner import ImplicitShaping
from core.shaping.reward_model import RewardModel

MIN_GRID_SIZE = 8
MAX_GRID_SIZE = 64
DEFAULT_GRID_SIZE = 32
RANGE_MARGIN = 0.2
"""A default range is the visited values' range widened by this fraction of its span on each side."""
MIN_COLOUR_BOUND = 1.0
"""The colour scale's bound is at least 1, the weight every helper starts at (fully trusted)."""


class HelperWeightMapError(ValueError):
    """A map that cannot be drawn: ``kind`` says why (``no_helper_weights``, ``helper``, ``variable``, ``range``)."""

    def __init__(self, kind: str, message: str, *, valid: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.kind = kind
        self.valid = tuple(valid)


@dataclass(frozen=True, kw_only=True)
class HelperWeightMap:
    """z_phi of one helper over a grid of two observation variables, at one checkpoint."""

    env_id: str
    method: str
    checkpoint_env_steps: int
    helper: str
    x: str
    """The variable along the grid's columns."""
    y: str
    """The variable along the grid's rows."""
    x_values: np.ndarray
    """``[n]`` ascending grid values of ``x`` (cell centres)."""
    y_values: np.ndarray
    """``[n]`` ascending grid values of ``y``."""
    z: np.ndarray
    """``[n, n]``: ``z[j, i]`` is z_phi(s, pi(s)) at ``x = x_values[i]``, ``y = y_values[j]``."""
    visited: np.ndarray
    """``[T, 2]`` (x, y) of the T states the policy acted in during the episode."""
    held: dict[str, float]
    """Every other variable, held at its median over those T states."""
    base_weight: float
    """z-bar, the helper's weight (the mean of z over a batch; what the verdict reads)."""
    state_dependent: bool
    """False when the run learns one weight per helper: then z is z-bar everywhere and the map is flat."""
    seed: int
    episode_return: float
    """The episode's primary return (as the agent received it)."""

    @property
    def colour_bound(self) -> float:
        """The diverging scale's symmetric bound: max |z| over the grid, at least :data:`MIN_COLOUR_BOUND`."""
        return max(MIN_COLOUR_BOUND, float(np.max(np.abs(self.z))))


def default_variables(description: EnvDescription) -> tuple[str, str]:
    """CartPole's ``theta`` and ``theta_dot``; for any other env its first two observation variables."""
    names = [s.name for s in description.scalars]
    if "theta" in names and "theta_dot" in names:
        return "theta", "theta_dot"
    if len(names) < 2:
        raise HelperWeightMapError(
            "variable", f"{description.env_id} has fewer than two observation variables"
        )
    return names[0], names[1]


def default_range(values: np.ndarray, margin: float = RANGE_MARGIN) -> tuple[float, float]:
    """``[min, max]`` of ``values`` widened by ``margin`` of its span each side (±0.1 (or 10%) if they are equal)."""
    low, high = float(np.min(values)), float(np.max(values))
    span = high - low
    pad = margin * span if span > 0 else max(0.1, 0.1 * abs(low))
    return low - pad, high + pad


def grid_observations(
    held: np.ndarray, *, x_index: int, y_index: int, x_values: np.ndarray, y_values: np.ndarray
) -> np.ndarray:
    """``[n_y, n_x, D]`` raw observations: ``held`` everywhere, ``x_values[i]`` at ``x_index`` and
    ``y_values[j]`` at ``y_index`` of entry ``[j, i]``."""
    obs = np.broadcast_to(held, (len(y_values), len(x_values), held.shape[0])).copy()
    obs[:, :, x_index] = x_values[None, :]
    obs[:, :, y_index] = y_values[:, None]
    return obs


def policy_actions(policy: Policy, obs: np.ndarray) -> np.ndarray:
    """The policy's deterministic actions for raw ``[B, D]`` observations, as the reward model takes them:
    indices ``[B]`` (discrete) or the Gaussian mean clipped to the action box ``[B, A]`` (continuous)."""
    actions = policy.act(obs, deterministic=True)
    if policy.agent.discrete:
        return np.asarray(actions).reshape(-1).astype(np.int64)
    low, high = policy.action_bounds
    return np.clip(np.asarray(actions, dtype=np.float64), low, high)


def helper_weights_at(
    reward_model: RewardModel, policy: Policy, obs: np.ndarray, helper_index: int
) -> np.ndarray:
    """z_phi,i(s, pi(s)) for raw ``[B, D]`` observations: normalised with the policy's frozen statistics,
    δ centred by the stored mean (``centre="stored"``). Returns ``[B]`` float64."""
    obs_norm = torch.as_tensor(policy.normalizer.normalize(obs)).to(torch.float32)
    actions = policy_actions(policy, obs)
    action = torch.as_tensor(actions).to(torch.int64 if policy.agent.discrete else torch.float32)
    with torch.no_grad():
        weights = reward_model.helper_weights(obs_norm, action, centre="stored")
    # detach: without a state-dependent part the weights are the learned parameter itself, broadcast
    return weights.detach()[:, helper_index].double().cpu().numpy()


def _reward_model(learned: LearnedReward) -> RewardModel:
    transform = learned.transform
    if (
        not isinstance(transform, ImplicitShaping)
        or not transform.reward_model.learns_helper_weights
    ):
        raise HelperWeightMapError(
            "no_helper_weights",
            f"the checkpoint's method {learned.config.method!r} learns no helper weight z here "
            "(it has no helpers, learn_helper_weights is off, or the method weights none)",
        )
    return transform.reward_model


def _index(description: EnvDescription, name: str) -> int:
    names = [s.name for s in description.scalars]
    if name not in names:
        raise HelperWeightMapError(
            "variable",
            f"{description.env_id} has no observation variable {name!r}; it has {', '.join(names)}",
            valid=names,
        )
    return names.index(name)


def _checked_range(name: str, bounds: tuple[float, float]) -> tuple[float, float]:
    low, high = float(bounds[0]), float(bounds[1])
    if not (np.isfinite(low) and np.isfinite(high) and low < high):
        raise HelperWeightMapError(
            "range", f"the range of {name} must be finite with min < max, got [{low}, {high}]"
        )
    return low, high


def helper_weight_map(
    checkpoint: str | Path,
    *,
    helper: str,
    x: str,
    y: str,
    size: int = DEFAULT_GRID_SIZE,
    x_range: tuple[float | None, float | None] = (None, None),
    y_range: tuple[float | None, float | None] = (None, None),
    seed: int = 0,
    max_steps: int = 1000,
) -> HelperWeightMap:
    """The map of helper ``helper``'s z_phi over ``x`` and ``y`` at ``checkpoint`` (see the module docstring).

    Args:
        checkpoint: a checkpoint file of a method that learns helper weights (implicit, bipars).
        helper: the helper's name, as the run named it.
        x, y: two different observation variables (``describe_env(env_id).scalars``).
        size: n, grid points per axis, in [MIN_GRID_SIZE, MAX_GRID_SIZE].
        x_range, y_range: ``(min, max)``; an end given as None is the visited range's, widened by
            :data:`RANGE_MARGIN`.
        seed: the seed of the deterministic episode whose states are drawn and give the held values.
        max_steps: the episode is cut after this many steps.

    Raises:
        HelperWeightMapError: the method learns no helper weight, or an unknown helper or variable name
            (``valid`` lists the names there are), the same variable twice, or an empty range.
    """
    if not MIN_GRID_SIZE <= size <= MAX_GRID_SIZE:
        raise HelperWeightMapError(
            "range", f"size must be in [{MIN_GRID_SIZE}, {MAX_GRID_SIZE}], got {size}"
        )
    learned = LearnedReward(checkpoint)
    reward_model = _reward_model(learned)
    if helper not in learned.helper_names:
        raise HelperWeightMapError(
            "helper",
            f"the run has no helper {helper!r}; its helpers are {', '.join(learned.helper_names)}",
            valid=learned.helper_names,
        )
    description = learned.description
    x_index, y_index = _index(description, x), _index(description, y)
    if x_index == y_index:
        raise HelperWeightMapError("variable", f"x and y must be two variables, both are {x!r}")

    policy, config = learned.policy, learned.config
    env = make_env(config.env_id, delay=config.delay)
    try:
        obs, _ = env.reset(seed=seed)
        steps = list(
            play_episode(
                env,
                policy,
                np.asarray(obs),
                rng=np.random.default_rng(seed),
                deterministic=True,
                max_steps=max_steps,
            )
        )
    finally:
        env.close()
    states = np.asarray([step.obs for step in steps], dtype=np.float64).reshape(
        len(steps), description.obs_dim
    )
    held_values = np.median(states, axis=0)

    ranges = []
    for name, index, given in ((x, x_index, x_range), (y, y_index, y_range)):
        default = default_range(states[:, index])
        low = default[0] if given[0] is None else given[0]
        high = default[1] if given[1] is None else given[1]
        ranges.append(_checked_range(name, (low, high)))
    x_values = np.linspace(*ranges[0], size)
    y_values = np.linspace(*ranges[1], size)
    grid = grid_observations(
        held_values, x_index=x_index, y_index=y_index, x_values=x_values, y_values=y_values
    )
    helper_index = learned.helper_names.index(helper)
    z = helper_weights_at(
        reward_model, policy, grid.reshape(-1, description.obs_dim), helper_index
    ).reshape(size, size)
    base = reward_model.helper_weight_base
    assert base is not None  # _reward_model checked it learns helper weights
    return HelperWeightMap(
        env_id=config.env_id,
        method=config.method,
        checkpoint_env_steps=policy.env_steps,
        helper=helper,
        x=x,
        y=y,
        x_values=x_values,
        y_values=y_values,
        z=z,
        visited=states[:, [x_index, y_index]],
        held={
            s.name: float(held_values[s.index])
            for s in description.scalars
            if s.index not in (x_index, y_index)
        },
        base_weight=float(base[helper_index].detach()),
        state_dependent=reward_model.helper_weight_net is not None,
        seed=seed,
        episode_return=float(sum(step.reward for step in steps)),
    )


__all__ = [
    "DEFAULT_GRID_SIZE",
    "MAX_GRID_SIZE",
    "MIN_GRID_SIZE",
    "HelperWeightMap",
    "HelperWeightMapError",
    "default_range",
    "default_variables",
    "grid_observations",
    "helper_weight_map",
    "helper_weights_at",
    "policy_actions",
]
