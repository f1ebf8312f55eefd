"""The learned reward outside RewardLab: the wrappers give the reward the run trained on, and an external
trainer (Stable-Baselines3's PPO) trains on it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import core
from core.shaped_reward import LearnedReward

HELPERS = (
    core.HelperSpec(name="upright", expression="-0.1 * (abs(theta) < 0.05)"),
    core.HelperSpec(name="centre", expression="-0.05 * abs(x)"),
)


@pytest.fixture(scope="module")
def implicit_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short implicit-learner run on CartPole with two helpers (z and f both learned and moved)."""
    run_dir = tmp_path_factory.mktemp("implicit")
    config = core.make_train_config(
        env_id="CartPole-v1",
        method="implicit",
        total_steps=1024,
        seed=3,
        helpers=HELPERS,
        hyperparameters={"num_envs": 2, "num_steps": 64, "num_minibatches": 2, "num_epochs": 2},
    )
    for _ in core.train(dataclasses.replace(config, run_dir=str(run_dir))):
        pass
    return sorted((run_dir / "checkpoints").glob("step_*.pt"))[-1]


def assert_logged_rewards_are_the_learners(checkpoint, rows) -> None:
    """Each logged step ``(obs, action, next_obs, terminated, ended, episode_step, reward)`` got the reward
    the training code's batch path computes for it: r_phi with the checkpoint's z_phi, f_phi and normaliser."""
    reward = LearnedReward(checkpoint)

    def column(index: int) -> np.ndarray:
        return np.array([row[index] for row in rows])[:, None]

    batch = reward.transitions(
        obs=column(0),
        env_actions=np.array([[row[1]] for row in rows], dtype=np.float64)[:, None],
        policy_actions=column(1),
        next_obs=column(2),
        rewards=np.ones((len(rows), 1)),
        terminated=column(3),
        ended=column(4),
        episode_step=column(5),
    )
    expected = reward.terms(batch, np.random.default_rng(0)).shaped[:, 0]
    np.testing.assert_allclose([row[6] for row in rows], expected, rtol=1e-6, atol=1e-7)


def test_the_wrapper_replays_the_rollouts_reward_term_by_term(implicit_checkpoint: Path) -> None:
    # rollout_policy computes the reward the run trained on, in one batch; the wrapper computes it step by
    # step from whatever actions it is given. Same episode, same numbers.
    episode = core.rollout_policy(implicit_checkpoint, seed=5, max_steps=200)
    policy = core.load_policy(implicit_checkpoint)
    env = core.load_shaped_reward(implicit_checkpoint)
    obs, _ = env.reset(seed=5)
    rewards, weights, bonuses, helper_rewards = [], [], [], []
    for _ in range(episode.length):
        action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        terms = info["reward_terms"]
        rewards.append(reward)
        weights.append([terms["z_phi"][h.name] for h in HELPERS])
        helper_rewards.append([terms["r_h"][h.name] for h in HELPERS])
        bonuses.append(terms["f_phi"])
        assert terms["reward"] == pytest.approx(reward)
        if terminated or truncated:
            break
    assert len(rewards) == episode.length
    np.testing.assert_allclose(rewards, episode.shaped_reward, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(weights, episode.helper_weights, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(helper_rewards, episode.helper_rewards, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(bonuses, episode.bonus, rtol=1e-6, atol=1e-7)
    # r_phi = r_p + sum_i z_i r_h_i + f (Eq. 4), and the learned z moved off its start of 1.
    np.testing.assert_allclose(
        rewards,
        1.0 + (np.array(weights) * np.array(helper_rewards)).sum(1) + np.array(bonuses),
        rtol=1e-5,
        atol=1e-6,
    )
    assert not np.allclose(weights, 1.0)
    assert 0.0 < info["reward_terms"]["gamma_phi"] <= 1.0


def test_the_vector_wrapper_matches_a_batch_computation_and_skips_autoreset_steps(
    implicit_checkpoint: Path,
) -> None:
    vector = gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1") for _ in range(3)])
    env = core.load_shaped_reward(implicit_checkpoint, vector)
    assert isinstance(env, core.ShapedRewardVectorWrapper)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=11)
    steps = np.zeros(3, dtype=np.int64)
    resetting = np.zeros(3, dtype=bool)
    seen: list[tuple[np.ndarray, int, np.ndarray, bool, bool, int, float]] = []
    autoreset_rewards = []
    for _ in range(120):
        actions = rng.integers(0, 2, size=3)
        next_obs, rewards, terminated, truncated, info = env.step(actions)
        for i in range(3):
            if resetting[i]:
                assert info["reward_terms"][i] is None
                autoreset_rewards.append(rewards[i])
            else:
                seen.append(
                    (
                        obs[i],
                        int(actions[i]),
                        next_obs[i],
                        bool(terminated[i]),
                        bool(terminated[i] or truncated[i]),
                        int(steps[i]),
                        float(rewards[i]),
                    )
                )
        ended = terminated | truncated
        steps = np.where(resetting, 0, steps + 1)
        resetting = ended
        obs = next_obs
    assert autoreset_rewards and all(r == 0.0 for r in autoreset_rewards)
    assert_logged_rewards_are_the_learners(implicit_checkpoint, seen)


def test_stable_baselines3_trains_on_the_learned_reward_and_gets_the_logged_reward(
    implicit_checkpoint: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import stable_baselines3 as sb3  # a test dependency (the [test] extra)

    # SB3 makes a log folder even when it logs nothing: here, not a new /tmp/SB3-<time> for every run.
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3"))
    from stable_baselines3.common.env_checker import check_env

    class Log(gym.Wrapper):
        """What SB3 saw: every transition and the reward it was given."""

        def __init__(self, env: gym.Env) -> None:
            super().__init__(env)
            self.rows: list[tuple[np.ndarray, int, np.ndarray, bool, bool, int, float]] = []
            self._obs: np.ndarray | None = None
            self._t = 0

        def reset(self, **kwargs):
            self._obs, info = self.env.reset(**kwargs)
            self._t = 0
            return self._obs, info

        def step(self, action):
            next_obs, reward, terminated, truncated, info = self.env.step(action)
            self.rows.append(
                (
                    self._obs,
                    int(action),
                    next_obs,
                    terminated,
                    terminated or truncated,
                    self._t,
                    reward,
                )
            )
            self._obs, self._t = next_obs, self._t + 1
            return next_obs, reward, terminated, truncated, info

    check_env(core.load_shaped_reward(implicit_checkpoint))
    log = Log(core.load_shaped_reward(implicit_checkpoint))
    model = sb3.PPO("MlpPolicy", log, n_steps=256, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=1024)
    assert len(log.rows) >= 1024
    # The same transitions through the training code's batch path: the reward SB3 was given is the one
    # the run's learner computes (r_phi with the checkpoint's z_phi, f_phi and normaliser).
    assert_logged_rewards_are_the_learners(implicit_checkpoint, log.rows)


def test_the_helper_wrapper_adds_the_weighted_expressions_to_the_env_reward() -> None:
    env = core.HelperRewardWrapper(gym.make("CartPole-v1"), HELPERS, weights=[2.0, -1.0])
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        next_obs, reward, terminated, truncated, info = env.step(1)
        x, theta = obs[0], obs[2]  # bare names are s_t's variables (next_x would be s_{t+1}'s)
        obs = next_obs
        upright = -0.1 * float(abs(theta) < 0.05)
        centre = -0.05 * abs(float(x))
        assert info["reward_terms"]["r_h"] == pytest.approx({"upright": upright, "centre": centre})
        assert reward == pytest.approx(1.0 + 2.0 * upright - centre)
        if terminated or truncated:
            break


def test_a_learned_reward_refuses_an_env_of_another_shape(implicit_checkpoint: Path) -> None:
    with pytest.raises(ValueError, match=r"shape \(3,\).*CartPole-v1 with \(4,\)"):
        core.load_shaped_reward(implicit_checkpoint, gym.make("Pendulum-v1"))
