"""The learned reward outside RewardLab: Gymnasium wrappers that train any agent on r_phi.

    env = core.load_shaped_reward("runs/hopper/checkpoints/step_000300000.pt")   # or an export bundle
    env = core.HelperRewardWrapper(gym.make("CartPole-v1"), [("upright", "-0.1 * (abs(theta) < 0.05)")])

``load_shaped_reward`` replaces the env's reward with the one the run trained on, computed by the run's own
code from its checkpoint: r_phi(s,a) = r_p + sum_i z_phi_i(s,a) r_h_i(s,a) + f_phi(s,a) for the implicit
learner (each method's own reward for the others), with r_p, every r_h_i, z_phi_i, f_phi and gamma_phi in
``info["reward_terms"]``. The observation normaliser is the checkpoint's, frozen, as in a experience.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import torch

from core.config import HelperSpec, TrainConfig
from core.envs.registry import describe_env, make_env
from core.envs.variables import EnvDescription
from core.methods import config_from_dict, get_method
from core.provenance import package_versions
from core.rewards.expression import HelperInputs, HelperReward, compile_helper_reward
from core.rl.checkpoint import Policy, load_policy
from core.rl.experience import ExperienceBatch
from core.rl.trainer import shaping_batch, transform_context
from core.rl.transform import RewardTransform

BUNDLE_CHECKPOINT = "shaped_reward.pt"
"""The checkpoint file inside an export bundle (``rewardlab export``)."""


def config_from_checkpoint(payload: dict[str, Any]) -> TrainConfig:
    """The TrainConfig stored in a checkpoint, to score and act on the CPU (no run folder, no checkpoints)."""
    return dataclasses.replace(
        config_from_dict(payload["config"]),
        run_dir=None,
        checkpoint_every_steps=0,
        device="cpu",
    )


@dataclass(frozen=True)
class RewardTerms:
    """The reward of a batch of transitions, term by term; shapes ``[T, N]`` (``[T, N, K]`` per helper)."""

    shaped: np.ndarray
    """The reward the method trains on (r_phi for the implicit learner), before PPO's scaling."""
    primary: np.ndarray
    """r_p, as the env gave it."""
    helper_rewards: np.ndarray
    """r_h_i."""
    helper_weights: np.ndarray | None
    """z_phi_i, or None where the method learns no helper weight."""
    bonus: np.ndarray | None
    """f_phi, or None where the method learns none."""


class LearnedReward:
    """A run's reward from its checkpoint: the policy (whose critic some methods' rewards read), the
    observation normaliser, the method's reward transform and the compiled helper expressions."""

    def __init__(self, checkpoint: str | Path) -> None:
        path = Path(checkpoint)
        if path.is_dir():  # an export bundle
            path = path / BUNDLE_CHECKPOINT
        self.path = path
        self.policy: Policy = load_policy(path)
        self.config: TrainConfig = config_from_checkpoint(self.policy.payload)
        self.description: EnvDescription = describe_env(self.config.env_id)
        self.device = torch.device("cpu")
        method = get_method(self.config.method)
        self.transform: RewardTransform = method.make_transform(
            transform_context(self.config, self.description, self.device), self.config.method_config
        )
        self.transform.load_state_dict(self.policy.payload["transform"])
        self.helper_names = tuple(h.name for h in self.config.helpers)
        self.helpers: list[HelperReward] = [
            compile_helper_reward(h.expression, self.description) for h in self.config.helpers
        ]

    def transitions(
        self,
        *,
        obs: np.ndarray,
        env_actions: np.ndarray,
        policy_actions: np.ndarray,
        next_obs: np.ndarray,
        rewards: np.ndarray,
        terminated: np.ndarray,
        ended: np.ndarray,
        episode_step: np.ndarray,
    ) -> ExperienceBatch:
        """``[T, N, ...]`` transitions as an ExperienceBatch, observations normalised with the checkpoint's
        (frozen) statistics, as the policy saw them."""
        obs_raw = np.asarray(obs, dtype=np.float64)
        next_obs_raw = np.asarray(next_obs, dtype=np.float64)
        normalize = self.policy.normalizer.normalize
        dim = obs_raw.shape[-1]
        return ExperienceBatch(
            obs_raw=obs_raw,
            next_obs_raw=next_obs_raw,
            obs=normalize(obs_raw.reshape(-1, dim)).reshape(obs_raw.shape),
            next_obs=normalize(next_obs_raw.reshape(-1, dim)).reshape(next_obs_raw.shape),
            actions=np.asarray(policy_actions),
            env_actions=np.asarray(env_actions, dtype=np.float64),
            rewards=np.asarray(rewards, dtype=np.float64),
            true_rewards=np.asarray(rewards, dtype=np.float64),
            terminated=np.asarray(terminated, dtype=bool),
            episode_ended=np.asarray(ended, dtype=bool),
            episode_step=np.asarray(episode_step),
        )

    def gamma_phi(self) -> float:
        """The discount the run trained with: the learned gamma_phi, or PPO's gamma where none is learned."""
        return float(self.transform.discount())

    def terms(self, experience: ExperienceBatch, rng: np.random.Generator) -> RewardTerms:
        """Every term of the reward on ``experience``'s transitions (built by :meth:`transitions`)."""
        batch, _ = shaping_batch(
            experience,
            self.policy.agent,
            self.helpers,
            self.helper_names,
            rng,
            self.description,
            self.device,
        )
        with torch.no_grad():
            shaped = self.transform.training_rewards(batch).double().numpy()
            terms = self.transform.reward_terms(batch)
        weights = terms.get("helper_weight")
        bonus = terms.get("bonus")
        return RewardTerms(
            shaped=shaped,
            primary=experience.rewards.astype(np.float64),
            helper_rewards=batch.helper_rewards.double().numpy(),
            helper_weights=weights.double().numpy()
            if weights is not None and weights.shape[-1]
            else None,
            bonus=bonus.double().numpy() if bonus is not None else None,
        )


def _policy_action(space: gym.Space[Any], action: Any) -> np.ndarray:
    """The env action as the policy's action tensor reads it (an index, or the vector)."""
    if isinstance(space, gym.spaces.Discrete):
        return np.asarray(int(np.asarray(action).reshape(())))
    return np.asarray(action, dtype=np.float64).reshape(space.shape)


def _env_action_vector(action: Any) -> np.ndarray:
    return np.atleast_1d(np.asarray(action, dtype=np.float64)).reshape(-1)


class _TransitionRewardWrapper(gym.Wrapper[Any, Any, Any, Any]):
    """Keeps what a reward of a transition reads besides the step's own values: s_t and its index t within
    the episode. Subclasses give ``_reward`` (the new reward and its terms for ``info["reward_terms"]``)."""

    def __init__(self, env: gym.Env[Any, Any], *, seed: int) -> None:
        super().__init__(env)
        self._rng = np.random.default_rng(seed)
        self._obs: np.ndarray | None = None
        self._episode_step = 0

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._obs = np.asarray(obs, dtype=np.float64)
        self._episode_step = 0
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        next_array = np.asarray(next_obs, dtype=np.float64)
        shaped, terms = self._reward(
            self._obs, action, next_array, float(reward), bool(terminated), bool(truncated)
        )
        info = dict(info)
        info["reward_terms"] = terms
        self._obs = next_array
        self._episode_step += 1
        return next_obs, shaped, terminated, truncated, info

    def _reward(
        self,
        obs: np.ndarray,
        action: Any,
        next_obs: np.ndarray,
        reward: float,
        terminated: bool,
        truncated: bool,
    ) -> tuple[float, dict[str, Any]]:
        raise NotImplementedError


class ShapedRewardWrapper(_TransitionRewardWrapper):
    """Replaces the env's reward with the run's learned reward (see the module docstring)."""

    def __init__(self, env: gym.Env[Any, Any], reward: LearnedReward, *, seed: int = 0) -> None:
        super().__init__(env, seed=seed)
        _check_spaces(env, reward.description)
        self.reward = reward

    def _reward(
        self,
        obs: np.ndarray,
        action: Any,
        next_obs: np.ndarray,
        reward: float,
        terminated: bool,
        truncated: bool,
    ) -> tuple[float, dict[str, Any]]:
        experience = self.reward.transitions(
            obs=obs[None, None],
            env_actions=_env_action_vector(action)[None, None],
            policy_actions=_policy_action(self.env.action_space, action)[None, None],
            next_obs=next_obs[None, None],
            rewards=np.array([[reward]]),
            terminated=np.array([[terminated]]),
            ended=np.array([[terminated or truncated]]),
            episode_step=np.array([[self._episode_step]]),
        )
        terms = self.reward.terms(experience, self._rng)
        return float(terms.shaped[0, 0]), _info_terms(terms, 0, self.reward)


class ShapedRewardVectorWrapper(gym.vector.VectorWrapper):
    """The vector-env version of :class:`ShapedRewardWrapper`: one batched reward computation per step.

    Gymnasium's default next-step autoreset is followed: a sub-env's step after its episode ended is the
    reset, not a transition, and keeps the env's reward (0) with no terms.
    """

    def __init__(self, env: gym.vector.VectorEnv, reward: LearnedReward, *, seed: int = 0) -> None:
        super().__init__(env)
        _check_spaces(env, reward.description, vector=True)
        self.reward = reward
        self._rng = np.random.default_rng(seed)
        self._obs: np.ndarray | None = None
        self._episode_step = np.zeros(env.num_envs, dtype=np.int64)
        self._resetting = np.zeros(env.num_envs, dtype=bool)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._obs = np.asarray(obs, dtype=np.float64)
        self._episode_step[:] = 0
        self._resetting[:] = False
        return obs, info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        next_obs, rewards, terminated, truncated, info = self.env.step(actions)
        real = ~self._resetting  # sub-envs that made a transition (not an autoreset step)
        n = self.num_envs
        space = self.env.single_action_space
        actions_array = np.asarray(actions)
        experience = self.reward.transitions(
            obs=self._obs[None],
            env_actions=np.stack([_env_action_vector(actions_array[i]) for i in range(n)])[None],
            policy_actions=np.stack([_policy_action(space, actions_array[i]) for i in range(n)])[
                None
            ],
            next_obs=np.asarray(next_obs, dtype=np.float64)[None],
            rewards=np.asarray(rewards, dtype=np.float64)[None],
            terminated=np.asarray(terminated)[None],
            ended=(np.asarray(terminated) | np.asarray(truncated))[None],
            episode_step=self._episode_step[None],
        )
        terms = self.reward.terms(experience, self._rng)
        shaped = np.where(real, terms.shaped[0], np.asarray(rewards, dtype=np.float64))
        info = dict(info)
        info["reward_terms"] = [
            _info_terms(terms, i, self.reward) if real[i] else None for i in range(n)
        ]
        ended = np.asarray(terminated) | np.asarray(truncated)
        self._episode_step = np.where(self._resetting, 0, self._episode_step + 1)
        self._resetting = ended
        self._obs = np.asarray(next_obs, dtype=np.float64)
        return next_obs, shaped, terminated, truncated, info


def _info_terms(terms: RewardTerms, env_index: int, reward: LearnedReward) -> dict[str, Any]:
    names = reward.helper_names
    out: dict[str, Any] = {
        "r_p": float(terms.primary[0, env_index]),
        "r_h": {n: float(terms.helper_rewards[0, env_index, k]) for k, n in enumerate(names)},
        "gamma_phi": reward.gamma_phi(),
        "reward": float(terms.shaped[0, env_index]),
    }
    if terms.helper_weights is not None:
        out["z_phi"] = {
            n: float(terms.helper_weights[0, env_index, k]) for k, n in enumerate(names)
        }
    if terms.bonus is not None:
        out["f_phi"] = float(terms.bonus[0, env_index])
    return out


def _check_spaces(env: Any, description: EnvDescription, *, vector: bool = False) -> None:
    observation_space = env.single_observation_space if vector else env.observation_space
    shape = tuple(observation_space.shape or ())
    if shape != (description.obs_dim,):
        raise ValueError(
            f"the env's observations have shape {shape}, the reward was learned on "
            f"{description.env_id} with ({description.obs_dim},)"
        )


def load_shaped_reward(
    path: str | Path,
    env: gym.Env[Any, Any] | gym.vector.VectorEnv | None = None,
    *,
    seed: int = 0,
) -> ShapedRewardWrapper | ShapedRewardVectorWrapper:
    """``env`` (by default the run's own env, delayed as the run was) with the run's learned reward.

    Args:
        path: a checkpoint (``run_dir/checkpoints/step_*.pt``) or an export bundle's folder.
        env: a Gymnasium env or vector env with the run's observation space.
        seed: seeds the helper expressions' noise (``noise()``), if any.
    """
    reward = LearnedReward(path)
    if env is None:
        env = make_env(reward.config.env_id, delay=reward.config.delay)
    if isinstance(env, gym.vector.VectorEnv):
        return ShapedRewardVectorWrapper(env, reward, seed=seed)
    return ShapedRewardWrapper(env, reward, seed=seed)


class HelperRewardWrapper(_TransitionRewardWrapper):
    """r_p + sum_i w_i r_h_i with the helper expressions alone (w_i = 1 unless given): naive shaping, the
    expressions exactly as RewardLab compiles them (no eval). Each r_h_i is in ``info["reward_terms"]``."""

    def __init__(
        self,
        env: gym.Env[Any, Any],
        helpers: Sequence[HelperSpec | tuple[str, str]],
        *,
        weights: Sequence[float] | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(env, seed=seed)
        if env.spec is None:
            raise ValueError("the env has no spec: make it with gymnasium.make(env_id)")
        specs = [
            h if isinstance(h, HelperSpec) else HelperSpec(name=h[0], expression=h[1])
            for h in helpers
        ]
        self.description = describe_env(env.spec.id)
        self.names = tuple(h.name for h in specs)
        self.helpers = [compile_helper_reward(h.expression, self.description) for h in specs]
        self.weights = (
            np.ones(len(specs)) if weights is None else np.asarray(weights, dtype=np.float64)
        )
        if self.weights.shape != (len(specs),):
            raise ValueError(f"{len(specs)} helpers but {self.weights.size} weights")

    def _reward(
        self,
        obs: np.ndarray,
        action: Any,
        next_obs: np.ndarray,
        reward: float,
        terminated: bool,
        truncated: bool,
    ) -> tuple[float, dict[str, Any]]:
        inputs = HelperInputs(
            obs=obs[None],
            action=_env_action_vector(action)[None],
            next_obs=next_obs[None],
            t=np.array([float(self._episode_step)]),
            done=np.array([float(terminated or truncated)]),
        )
        values = np.array([float(h(inputs, rng=self._rng).values[0]) for h in self.helpers])
        shaped = reward + float(self.weights @ values) if values.size else reward
        terms = {"r_p": reward, "r_h": dict(zip(self.names, values.tolist(), strict=True))}
        return shaped, {**terms, "reward": shaped}


def export_bundle(checkpoint: str | Path, out_dir: str | Path) -> Path:
    """Write a self-contained bundle of a run's learned reward to ``out_dir`` and return the folder.

    It holds ``shaped_reward.pt`` (the reward model's weights, the policy and the observation normaliser's
    statistics: tensors and plain values, loadable with ``weights_only=True``; resuming's training state is
    left out), ``config.json`` (the full resolved config, helper expressions included), ``normalizer.json``
    (the observation statistics, readable), ``versions.json`` and a ``README.md`` that shows how to load it.
    ``load_shaped_reward(out_dir)`` reads it back.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    payload = torch.load(Path(checkpoint), map_location="cpu", weights_only=True)
    reward = LearnedReward(checkpoint)  # refuses anything that is not a loadable checkpoint
    payload.pop("training_state", None)
    torch.save(payload, out / BUNDLE_CHECKPOINT)
    config = payload["config"]
    (out / "config.json").write_text(json.dumps(config, indent=2, default=str) + "\n")
    stats = reward.policy.normalizer.stats
    (out / "normalizer.json").write_text(
        json.dumps(
            {
                "enabled": reward.policy.normalizer.enabled,
                "clip": reward.policy.normalizer.clip,
                "mean": np.asarray(stats.mean).tolist(),
                "var": np.asarray(stats.var).tolist(),
                "count": float(stats.count),
            },
            indent=2,
        )
        + "\n"
    )
    (out / "versions.json").write_text(json.dumps(package_versions(), indent=2) + "\n")
    helpers = "\n".join(f"- `{h['name']}`: `{h['expression']}`" for h in config["helpers"])
    (out / "README.md").write_text(
        f"# Learned reward: {config['method']} on {config['env_id']}, seed {config['seed']}, "
        f"{payload['env_steps']:,} env steps\n\n"
        f"Helpers:\n{helpers or '- (none)'}\n\n"
        f"gamma_phi: {reward.gamma_phi():.4f}\n\n"
        "```python\n"
        "import core  # pip install rewardlab\n\n"
        f'env = core.load_shaped_reward("{out.name}")  # {config["env_id"]} with the learned reward\n'
        "obs, info = env.reset(seed=0)\nobs, reward, terminated, truncated, info = env.step(env.action_space.sample())\n"
        'print(reward, info["reward_terms"])  # r_p, r_h, z_phi, f_phi, gamma_phi\n'
        "```\n"
    )
    return out
