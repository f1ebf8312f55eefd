"""Machine-readable descriptions of each environment's variables, for helper-reward expressions and the UI."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np


@dataclass(frozen=True, kw_only=True)
class ScalarVariable:
    """One named scalar of the observation vector."""

    name: str
    """Identifier usable in expressions (``theta``); ``next_<name>`` is the same scalar of the next observation."""
    index: int
    """Position in ``obs``."""
    description: str
    """What it measures, with its unit, from the environment's documentation."""


@dataclass(frozen=True, kw_only=True)
class BuiltinVariable:
    """One of the expression language's own variables (``obs``, ``action``, ...) as one environment has it."""

    name: str
    width: int | None
    """None: one number per step; n: a vector of n numbers per step."""
    description: str
    """What it is on this environment, in words, saying whether it is one number or a vector."""


@dataclass(frozen=True, kw_only=True)
class EnvDescription:
    """The variables of one environment as the expression language and the dashboard see them."""

    env_id: str
    action_kind: Literal["discrete", "continuous"]
    obs_dim: int
    action_dim: int
    """Length of the action array a batch holds (1 for a discrete action, which is its integer index); in
    helper expressions a discrete action is one number, see :attr:`action_width`."""
    num_actions: int | None
    """Number of discrete actions; None for continuous actions."""
    action_low: tuple[float, ...] | None
    action_high: tuple[float, ...] | None
    scalars: tuple[ScalarVariable, ...]
    max_episode_steps: int | None

    @property
    def action_width(self) -> int | None:
        """What ``action`` is in a helper expression: None (one number per step, the index) for a discrete
        action, so that ``action == 1`` is a reward; ``action_dim`` (a vector) for a continuous one, even of
        one entry, where ``action[0]`` is the number: the type follows the kind of space, not its size."""
        return None if self.action_kind == "discrete" else self.action_dim

    def builtin_variables(self) -> tuple[BuiltinVariable, ...]:
        """``obs``, ``next_obs``, ``action``, ``t`` and ``done`` as this environment has them (the API and the
        dashboard's variables panel show them)."""

        def observation(name: str) -> str:
            last = self.obs_dim - 1
            return f"a vector of {_numbers(self.obs_dim)} per step ({name}[0] to {name}[{last}])"

        one = "one number per step"
        return (
            BuiltinVariable(
                name="obs",
                width=self.obs_dim,
                description=f"the observation the action was taken in, {observation('obs')}",
            ),
            BuiltinVariable(
                name="next_obs",
                width=self.obs_dim,
                description=f"the observation the action led to, {observation('next_obs')}",
            ),
            BuiltinVariable(
                name="action", width=self.action_width, description=self._action_words()
            ),
            BuiltinVariable(
                name="t",
                width=None,
                description=f"the step index within the episode, from 0, {one}",
            ),
            BuiltinVariable(
                name="done",
                width=None,
                description=f"1 on the step that ended the episode, else 0, {one}",
            ),
        )

    def _action_words(self) -> str:
        """What ``action`` is, in the words of the variables panel."""
        if self.action_kind == "discrete":
            assert self.num_actions is not None
            last = self.num_actions - 1
            if last == 0:
                choices = "always 0"
            elif last <= 2:
                choices = ", ".join(str(i) for i in range(last)) + f" or {last}"
            else:
                choices = f"0 to {last}"
            return (
                f"the index of the action taken ({choices}), one number per step; "
                "action[0] is the same number"
            )
        bounds = ""
        if self.action_low is not None and self.action_high is not None:
            lows, highs = set(self.action_low), set(self.action_high)
            if len(lows) == len(highs) == 1 and np.all(np.isfinite([*lows, *highs])):
                bounds = f"in [{min(lows):g}, {max(highs):g}]"
        if self.action_dim == 1:
            within = f" ({bounds})" if bounds else ""
            return (
                f"the action taken, a vector of 1 number per step: action[0] is that number{within}"
            )
        within = f", each {bounds}" if bounds else ""
        return (
            f"the action taken, a vector of {self.action_dim} numbers per step "
            f"(action[0] to action[{self.action_dim - 1}]{within}); reduce it to one number with "
            "sum, mean, norm, max or min"
        )

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form (lists and plain numbers only)."""
        return {
            "id": self.env_id,
            "action_kind": self.action_kind,
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "num_actions": self.num_actions,
            "action_low": list(self.action_low) if self.action_low is not None else None,
            "action_high": list(self.action_high) if self.action_high is not None else None,
            "max_episode_steps": self.max_episode_steps,
            "variables": [
                {"name": s.name, "index": s.index, "description": s.description}
                for s in self.scalars
            ],
            "builtin_variables": [
                {"name": b.name, "width": b.width, "description": b.description}
                for b in self.builtin_variables()
            ],
        }


def _numbers(count: int) -> str:
    return f"{count} number{'' if count == 1 else 's'}"


RESERVED_NAMES = (
    *("obs", "action", "next_obs", "t", "done"),
    *(
        "abs",
        "clip",
        "cos",
        "exp",
        "log",
        "max",
        "mean",
        "min",
        "norm",
        "rand",
        "sign",
        "sin",
        "sqrt",
    ),
    *("sum", "tan", "tanh", "where"),
)
"""Names a derived variable may not take: the expression language's variables and functions (a test checks
this list against ``core.rewards.expression``, which imports this module and so cannot be imported here)."""

_CARTPOLE = (
    ("x", "cart position (m), episode ends beyond +-2.4"),
    ("x_dot", "cart velocity (m/s)"),
    ("theta", "pole angle from upright (rad), episode ends beyond +-0.2095 (12 degrees)"),
    ("theta_dot", "pole angular velocity (rad/s)"),
)
_HOPPER = (
    ("torso_z", "height of the torso (m)"),
    ("torso_angle", "angle of the torso (rad)"),
    ("thigh_angle", "angle of the thigh joint (rad)"),
    ("leg_angle", "angle of the leg joint (rad)"),
    ("foot_angle", "angle of the foot joint (rad)"),
    ("torso_x_vel", "forward velocity of the torso (m/s)"),
    ("torso_z_vel", "vertical velocity of the torso (m/s)"),
    ("torso_angle_vel", "angular velocity of the torso (rad/s)"),
    ("thigh_angle_vel", "angular velocity of the thigh joint (rad/s)"),
    ("leg_angle_vel", "angular velocity of the leg joint (rad/s)"),
    ("foot_angle_vel", "angular velocity of the foot joint (rad/s)"),
)
_HALF_CHEETAH = (
    ("tip_z", "height of the front tip (m)"),
    ("tip_angle", "angle of the front tip (rad)"),
    ("bthigh_angle", "angle of the back thigh (rad)"),
    ("bshin_angle", "angle of the back shin (rad)"),
    ("bfoot_angle", "angle of the back foot (rad)"),
    ("fthigh_angle", "angle of the front thigh (rad)"),
    ("fshin_angle", "angle of the front shin (rad)"),
    ("ffoot_angle", "angle of the front foot (rad)"),
    ("tip_x_vel", "forward velocity of the front tip (m/s)"),
    ("tip_z_vel", "vertical velocity of the front tip (m/s)"),
    ("tip_angle_vel", "angular velocity of the front tip (rad/s)"),
    ("bthigh_angle_vel", "angular velocity of the back thigh (rad/s)"),
    ("bshin_angle_vel", "angular velocity of the back shin (rad/s)"),
    ("bfoot_angle_vel", "angular velocity of the back foot (rad/s)"),
    ("fthigh_angle_vel", "angular velocity of the front thigh (rad/s)"),
    ("fshin_angle_vel", "angular velocity of the front shin (rad/s)"),
    ("ffoot_angle_vel", "angular velocity of the front foot (rad/s)"),
)
_WALKER2D = (
    ("torso_z", "height of the torso (m)"),
    ("torso_angle", "angle of the torso (rad)"),
    ("thigh_angle", "angle of the right thigh joint (rad)"),
    ("leg_angle", "angle of the right leg joint (rad)"),
    ("foot_angle", "angle of the right foot joint (rad)"),
    ("thigh_left_angle", "angle of the left thigh joint (rad)"),
    ("leg_left_angle", "angle of the left leg joint (rad)"),
    ("foot_left_angle", "angle of the left foot joint (rad)"),
    ("torso_x_vel", "forward velocity of the torso (m/s)"),
    ("torso_z_vel", "vertical velocity of the torso (m/s)"),
    ("torso_angle_vel", "angular velocity of the torso (rad/s)"),
    ("thigh_angle_vel", "angular velocity of the right thigh joint (rad/s)"),
    ("leg_angle_vel", "angular velocity of the right leg joint (rad/s)"),
    ("foot_angle_vel", "angular velocity of the right foot joint (rad/s)"),
    ("thigh_left_angle_vel", "angular velocity of the left thigh joint (rad/s)"),
    ("leg_left_angle_vel", "angular velocity of the left leg joint (rad/s)"),
    ("foot_left_angle_vel", "angular velocity of the left foot joint (rad/s)"),
)

_PENDULUM = (
    ("cos_theta", "cosine of the pendulum angle (1 upright)"),
    ("sin_theta", "sine of the pendulum angle"),
    ("theta_dot", "angular velocity of the pendulum (rad/s)"),
)

_ACROBOT = (
    ("cos_theta1", "cosine of the first link's angle (1 hanging down)"),
    ("sin_theta1", "sine of the first link's angle"),
    ("cos_theta2", "cosine of the second link's angle, relative to the first (1 in line)"),
    ("sin_theta2", "sine of the second link's angle, relative to the first"),
    ("theta1_dot", "angular velocity of the first link (rad/s)"),
    ("theta2_dot", "angular velocity of the second link (rad/s)"),
)

_MOUNTAIN_CAR = (
    ("position", "car position along the track (m), goal at 0.5 (0.45 for the discrete car)"),
    ("velocity", "car velocity (m/s)"),
)

# Names from each env's documented observation layout (gymnasium's docs, default keyword arguments). The
# MuJoCo showcase envs keep these readable names (stored runs and presets use them); every other MuJoCo env is
# named from its model (core.envs.mujoco_variables).
DOCUMENTED_SCALARS: dict[str, tuple[tuple[str, str], ...]] = {
    "CartPole-v1": _CARTPOLE,
    "ContinuousCartPole-v0": _CARTPOLE,
    "Hopper-v5": _HOPPER,
    "HalfCheetah-v5": _HALF_CHEETAH,
    "Walker2d-v5": _WALKER2D,
    "Pendulum-v1": _PENDULUM,
    "Acrobot-v1": _ACROBOT,
    "MountainCar-v0": _MOUNTAIN_CAR,
    "MountainCarContinuous-v0": _MOUNTAIN_CAR,
}


def envs_with_variable(name: str) -> list[str]:
    """The environments whose documented variables include ``name`` (``next_<name>`` counts as ``name``)."""
    base = name.removeprefix("next_")
    return [
        env_id
        for env_id, scalars in DOCUMENTED_SCALARS.items()
        if any(scalar_name == base for scalar_name, _ in scalars)
    ]


def _scalars_with_fallback(
    obs_dim: int, derived_names: Sequence[tuple[str, str] | None] | None
) -> tuple[ScalarVariable, ...]:
    """``derived_names`` where given, unique and free, ``obs_<i>`` elsewhere."""
    derived = list(derived_names or [])
    if len(derived) != obs_dim:
        derived = [None] * obs_dim
    taken = {f"obs_{i}" for i in range(obs_dim)} | set(RESERVED_NAMES)
    scalars = []
    for i, named in enumerate(derived):
        if named is not None and named[0] not in taken and f"next_{named[0]}" not in taken:
            taken.add(named[0])
            scalars.append(ScalarVariable(name=named[0], index=i, description=named[1]))
        else:
            scalars.append(
                ScalarVariable(name=f"obs_{i}", index=i, description=f"observation component {i}")
            )
    return tuple(scalars)


def describe_spaces(
    env_id: str,
    observation_space: gym.Space[np.ndarray],
    action_space: gym.Space[np.ndarray],
    max_episode_steps: int | None,
    derived_names: Sequence[tuple[str, str] | None] | None = None,
) -> EnvDescription:
    """Describe an environment from its spaces.

    Scalars are named from ``DOCUMENTED_SCALARS`` when the env is there, else from ``derived_names`` (one
    ``(name, description)`` or None per observation component, e.g. read from a MuJoCo model), and
    ``obs_<i>`` wherever neither names a component.
    """
    if not isinstance(observation_space, gym.spaces.Box) or len(observation_space.shape) != 1:
        raise ValueError(
            f"{env_id}: only flat Box observation spaces are supported, got {observation_space}"
        )
    obs_dim = int(observation_space.shape[0])
    documented = DOCUMENTED_SCALARS.get(env_id)
    if documented is not None and len(documented) == obs_dim:
        scalars = tuple(
            ScalarVariable(name=name, index=i, description=doc)
            for i, (name, doc) in enumerate(documented)
        )
    else:
        scalars = _scalars_with_fallback(obs_dim, derived_names)
    if isinstance(action_space, gym.spaces.Discrete):
        return EnvDescription(
            env_id=env_id,
            action_kind="discrete",
            obs_dim=obs_dim,
            action_dim=1,
            num_actions=int(action_space.n),
            action_low=None,
            action_high=None,
            scalars=scalars,
            max_episode_steps=max_episode_steps,
        )
    if isinstance(action_space, gym.spaces.Box) and len(action_space.shape) == 1:
        return EnvDescription(
            env_id=env_id,
            action_kind="continuous",
            obs_dim=obs_dim,
            action_dim=int(action_space.shape[0]),
            num_actions=None,
            action_low=tuple(float(v) for v in action_space.low),
            action_high=tuple(float(v) for v in action_space.high),
            scalars=scalars,
            max_episode_steps=max_episode_steps,
        )
    raise ValueError(
        f"{env_id}: only Discrete or flat Box action spaces are supported, got {action_space}"
    )
