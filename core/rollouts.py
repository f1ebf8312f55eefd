"""Deterministic rollouts of a checkpoint as data: states and body poses per frame, reward terms per step.

The 3D viewer plays these; core only computes them (no viser here). Each step t carries r_p, every helper r_h,
its learned weight z_phi (where the method learns one), f_phi, and the total the method trained on.
"""

from __future__ import annotations

import functools
import itertools
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

from core.envs.mujoco_variables import is_mujoco_env
from core.envs.registry import make_env
from core.rl.checkpoint import Policy, load_policy
from core.shaped_reward import LearnedReward, config_from_checkpoint

logger = logging.getLogger(__name__)

SceneKind = Literal["mujoco", "cartpole", "frames"]
"""How a rollout is drawn: ``mujoco``, the env's own MjModel posed per frame; ``cartpole``, a cart and pole
drawn from CartPole's state; ``frames``, images from the env's own ``render_mode="rgb_array"`` renderer."""

MAX_FRAME_SIDE = 256
"""Rendered frames are subsampled (every k-th pixel) until their longer side is at most this many pixels."""


@dataclass(frozen=True)
class ViewerSupport:
    """Whether and how the 3D viewer can show ``env_id``: ``scene`` is None when it cannot, ``reason`` says why."""

    env_id: str
    scene: SceneKind | None
    reason: str

    def require(self) -> SceneKind:
        """The scene kind, or ValueError with ``reason``."""
        if self.scene is None:
            raise ValueError(self.reason)
        return self.scene


@functools.cache
def viewer_support(env_id: str) -> ViewerSupport:
    """How the viewer draws ``env_id``, decided before any rollout: a MuJoCo scene from the env's model, the
    CartPole scene, the env's own rendered frames (tried once here), or no scene with the reason."""
    try:
        env = make_env(env_id)
    except ValueError as error:  # an unknown id, or a registered one whose dependency is missing
        return ViewerSupport(env_id, None, f"no 3D scene for {env_id}: {error}")
    try:
        if is_mujoco_env(env):
            return ViewerSupport(env_id, "mujoco", "a 3D scene built from the env's MuJoCo model")
        if isinstance(env.unwrapped, CartPoleEnv):
            return ViewerSupport(
                env_id, "cartpole", "a 3D cart and pole drawn from CartPole's state"
            )
        modes = list(env.metadata.get("render_modes", []))
    finally:
        env.close()
    reason = _render_problem(env_id, modes)
    if reason is None:
        return ViewerSupport(env_id, "frames", "frames drawn by the env's own renderer (rgb_array)")
    return ViewerSupport(
        env_id, None, f"no 3D scene for {env_id}: it is not a MuJoCo env, and {reason}"
    )


def _render_problem(env_id: str, modes: list[str]) -> str | None:
    """None when ``env_id`` renders an RGB frame after reset; otherwise what stops it, in words."""
    if "rgb_array" not in modes:
        return (
            f"its renderer offers {', '.join(map(str, modes)) or 'no render mode'}, not rgb_array"
        )
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame renders off-screen, with no display
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    try:
        env = make_env(env_id, render_mode="rgb_array")
    except ValueError as error:
        return f"it cannot be made to render rgb_array ({error})"
    try:
        env.reset(seed=0)
        frame = env.render()
    except Exception as error:
        # A probe of the env's own renderer, third-party code that may raise anything (pygame.error, a
        # DependencyNotInstalled, ...): every failure is a reason to refuse the view, logged with its traceback.
        logger.warning("the renderer of %s failed", env_id, exc_info=True)
        return f"its renderer failed ({type(error).__name__}: {error})"
    finally:
        env.close()
    if not isinstance(frame, np.ndarray) or frame.ndim != 3 or frame.shape[2] not in (3, 4):
        return "its renderer does not return an RGB image"
    return None


def _subsampled(frame: np.ndarray) -> np.ndarray:
    """An RGB ``frame`` with every k-th pixel kept, k the smallest making its longer side <= MAX_FRAME_SIDE."""
    stride = -(-max(frame.shape[:2]) // MAX_FRAME_SIDE)
    return np.ascontiguousarray(frame[::stride, ::stride, :3], dtype=np.uint8)


@dataclass(frozen=True, kw_only=True)
class PolicyRollout:
    """One episode of a policy. Frames are the T + 1 states s_0 .. s_T; reward arrays are the T steps between them."""

    env_id: str
    method: str
    seed: int
    checkpoint_env_steps: int
    frame_dt: float
    """Seconds of simulated time between frames (the env's control step)."""
    helper_names: tuple[str, ...]
    scene: SceneKind
    """How the viewer draws it (:data:`SceneKind`)."""
    state: np.ndarray
    """``[T + 1, S]``: MuJoCo qpos for MuJoCo envs, the env's state vector otherwise (CartPole: x, x_dot,
    theta, theta_dot; ``S = 0`` for an env that keeps none)."""
    body_names: tuple[str, ...]
    """MuJoCo bodies (world excluded); empty for non-MuJoCo envs."""
    body_positions: np.ndarray
    """``[T + 1, B, 3]`` world positions of the bodies (MuJoCo ``xpos``)."""
    body_quaternions_wxyz: np.ndarray
    """``[T + 1, B, 4]`` world orientations, w first (MuJoCo ``xquat``)."""
    frames: np.ndarray | None
    """``[T + 1, H, W, 3]`` uint8 images from the env's renderer for a ``frames`` scene; None otherwise."""
    primary_reward: np.ndarray
    """``[T]`` r_p as the agent received it (delayed when the run was)."""
    true_reward: np.ndarray
    """``[T]`` the undelayed primary reward."""
    helper_rewards: np.ndarray
    """``[T, K]`` r_h."""
    helper_weights: np.ndarray | None
    """``[T, K]`` z_phi, or None where the method weights no helper."""
    bonus: np.ndarray | None
    """``[T]`` f_phi, or None where the method learns none."""
    shaped_reward: np.ndarray
    """``[T]`` the reward the method trains on (before PPO's scaling)."""

    @property
    def length(self) -> int:
        return int(self.primary_reward.shape[0])

    @property
    def num_steps(self) -> int:
        """T, the steps of the episode (same as ``length``)."""
        return self.length

    @property
    def num_frames(self) -> int:
        """T + 1, the states s_0 .. s_T."""
        return int(self.state.shape[0])

    def weighted_helper_rewards(self) -> np.ndarray:
        """``[T, K]`` z_phi * r_h (z = 1 where the method weights no helper)."""
        if self.helper_weights is None:
            return self.helper_rewards
        weighted: np.ndarray = self.helper_weights * self.helper_rewards
        return weighted

    @property
    def episode_return(self) -> float:
        return float(self.true_reward.sum())


def rollout_policy(
    checkpoint: str | Path, *, seed: int = 0, max_steps: int = 1000, deterministic: bool = True
) -> PolicyRollout:
    """Roll out a checkpoint for one episode (at most ``max_steps``), deterministically for a given seed.

    Raises:
        ValueError: the viewer cannot draw the checkpoint's env (:func:`viewer_support` says why).
    """
    learned = LearnedReward(checkpoint)
    policy, config = learned.policy, learned.config
    scene = viewer_support(config.env_id).require()
    render = scene == "frames"
    env = make_env(
        config.env_id, delay=config.delay, **({"render_mode": "rgb_array"} if render else {})
    )
    rng = np.random.default_rng(seed)
    try:
        unwrapped: Any = env.unwrapped  # a MujocoEnv's model and data are read where is_mujoco
        is_mujoco = scene == "mujoco"
        kinematics = mujoco.MjData(unwrapped.model) if is_mujoco else None
        obs, _ = env.reset(seed=seed)
        states, positions, quaternions = [_state(unwrapped, is_mujoco)], [], []
        frames = [_subsampled(np.asarray(env.render()))] if render else []
        if is_mujoco:
            position, quaternion = _body_poses(unwrapped.model, unwrapped.data.qpos, kinematics)
            positions.append(position)
            quaternions.append(quaternion)
        obs_list, next_obs_list, actions, env_actions = [], [], [], []
        rewards, true_rewards, terminated_list, ended_list = [], [], [], []
        for step in play_episode(
            env, policy, obs, rng=rng, deterministic=deterministic, max_steps=max_steps
        ):
            obs_list.append(step.obs)
            next_obs_list.append(step.next_obs)
            actions.append(step.action)
            env_actions.append(np.atleast_1d(np.asarray(step.env_action, dtype=np.float64)))
            rewards.append(step.reward)
            true_rewards.append(float(step.info.get("true_reward", step.reward)))
            terminated_list.append(step.terminated)
            ended_list.append(step.terminated or step.truncated)
            states.append(_state(unwrapped, is_mujoco))
            if render:
                frames.append(_subsampled(np.asarray(env.render())))
            if is_mujoco:
                position, quaternion = _body_poses(unwrapped.model, unwrapped.data.qpos, kinematics)
                positions.append(position)
                quaternions.append(quaternion)
        body_names = (
            tuple(
                mujoco.mj_id2name(unwrapped.model, mujoco.mjtObj.mjOBJ_BODY, i) or f"body_{i}"
                for i in range(1, unwrapped.model.nbody)
            )
            if is_mujoco
            else ()
        )
        frame_dt = float(getattr(unwrapped, "dt", getattr(unwrapped, "tau", 0.02)))
    finally:
        env.close()

    steps = len(rewards)
    rollout = learned.transitions(
        obs=np.asarray(obs_list, dtype=np.float64)[:, None],
        env_actions=np.asarray(env_actions)[:, None],
        policy_actions=np.asarray(actions)[:, None],
        next_obs=np.asarray(next_obs_list, dtype=np.float64)[:, None],
        rewards=np.asarray(rewards)[:, None],
        terminated=np.asarray(terminated_list)[:, None],
        ended=np.asarray(ended_list)[:, None],
        episode_step=np.arange(steps)[:, None],
    )
    terms = learned.terms(rollout, np.random.default_rng([seed, 1]))
    return PolicyRollout(
        env_id=config.env_id,
        method=config.method,
        seed=seed,
        checkpoint_env_steps=policy.env_steps,
        frame_dt=frame_dt,
        helper_names=tuple(h.name for h in config.helpers),
        scene=scene,
        state=_stacked_states(states),
        body_names=body_names,
        body_positions=np.asarray(positions) if is_mujoco else np.zeros((steps + 1, 0, 3)),
        body_quaternions_wxyz=np.asarray(quaternions) if is_mujoco else np.zeros((steps + 1, 0, 4)),
        frames=np.stack(frames) if render else None,
        primary_reward=rollout.rewards[:, 0],
        true_reward=np.asarray(true_rewards, dtype=np.float64),
        helper_rewards=terms.helper_rewards[:, 0],
        helper_weights=terms.helper_weights[:, 0] if terms.helper_weights is not None else None,
        bonus=terms.bonus[:, 0] if terms.bonus is not None else None,
        shaped_reward=terms.shaped[:, 0],
    )


@dataclass(frozen=True)
class EpisodeStep:
    """One step of :func:`play_episode`: the policy's action, the one the env took, and what it returned."""

    obs: np.ndarray
    action: np.ndarray
    env_action: Any
    next_obs: np.ndarray
    reward: float
    terminated: bool
    truncated: bool
    info: dict[str, Any]


def play_episode(
    env: gym.Env[Any, Any],
    policy: Policy,
    obs: np.ndarray,
    *,
    rng: np.random.Generator,
    deterministic: bool,
    max_steps: int | None = None,
) -> Iterator[EpisodeStep]:
    """Step ``env`` (just reset, at ``obs``) with ``policy`` until the episode ends or ``max_steps`` passed."""
    for _ in itertools.count() if max_steps is None else range(max_steps):
        action = policy.act(obs[None, :], deterministic=deterministic, rng=rng)[0]
        env_action = _env_action(env.action_space, action)
        next_obs, reward, terminated, truncated, info = env.step(env_action)
        yield EpisodeStep(
            obs=obs,
            action=action,
            env_action=env_action,
            next_obs=next_obs,
            reward=float(reward),
            terminated=bool(terminated),
            truncated=bool(truncated),
            info=dict(info),
        )
        obs = next_obs
        if terminated or truncated:
            return


def _body_poses(
    model: mujoco.MjModel, qpos: np.ndarray, scratch: mujoco.MjData | None
) -> tuple[np.ndarray, np.ndarray]:
    """``(xpos, xquat)`` of every body but the world for ``qpos``, by forward kinematics on ``scratch``.

    Not the env's own ``xpos``: after ``mj_step`` those are from the start of the last substep, a substep
    behind the ``qpos`` the step ended at.
    """
    assert scratch is not None
    scratch.qpos[:] = qpos
    mujoco.mj_kinematics(model, scratch)
    return scratch.xpos[1:].copy(), scratch.xquat[1:].copy()


def _state(unwrapped: Any, is_mujoco: bool) -> np.ndarray:
    if is_mujoco:
        qpos: np.ndarray = unwrapped.data.qpos.copy()
        return qpos
    state = getattr(unwrapped, "state", None)
    try:
        return np.asarray(state if state is not None else [], dtype=np.float64).ravel().copy()
    except (
        TypeError,
        ValueError,
    ):  # a state that is not numbers (an env's own object): not recorded
        return np.zeros(0)


def _stacked_states(states: list[np.ndarray]) -> np.ndarray:
    """``[T + 1, S]``; ``[T + 1, 0]`` when the env's state changes shape or is not kept."""
    if len({state.shape for state in states}) == 1:
        return np.stack(states)
    return np.zeros((len(states), 0))


def _env_action(space: gym.Space[Any], action: np.ndarray) -> Any:
    if isinstance(space, gym.spaces.Discrete):
        return int(action)
    assert isinstance(space, gym.spaces.Box)
    return np.clip(action, space.low, space.high).astype(np.float32)


@dataclass(frozen=True)
class Evaluation:
    """Primary (true, undelayed) returns of a policy over whole episodes."""

    returns: tuple[float, ...]

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def standard_error(self) -> float:
        """s.e. of the mean (sample std / sqrt(n)); 0 for one episode."""
        n = len(self.returns)
        return float(np.std(self.returns, ddof=1) / np.sqrt(n)) if n > 1 else 0.0


def evaluate_policy(
    checkpoint: str | Path, *, episodes: int = 10, seed: int = 0, deterministic: bool = True
) -> Evaluation:
    """Run a checkpoint's policy for ``episodes`` whole episodes (seeds ``seed``, ``seed + 1``, ...) on its
    task without the delay a delayed run trained with: the primary return is the one the task defines."""
    if episodes < 1:
        raise ValueError("episodes must be >= 1")
    policy = load_policy(checkpoint)
    env = make_env(policy.env_id)
    rng = np.random.default_rng(seed)
    returns = []
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            steps = play_episode(env, policy, obs, rng=rng, deterministic=deterministic)
            returns.append(sum(step.reward for step in steps))
    finally:
        env.close()
    return Evaluation(returns=tuple(returns))


__all__ = [
    "MAX_FRAME_SIDE",
    "Evaluation",
    "PolicyRollout",
    "SceneKind",
    "ViewerSupport",
    "config_from_checkpoint",
    "evaluate_policy",
    "rollout_policy",
    "viewer_support",
]
