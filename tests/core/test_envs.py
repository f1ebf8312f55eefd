import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from core import describe_env, list_env_ids, make_env
from core.envs.cartpole import FORCE_SCALE_NEWTONS
from core.envs.wrappers import DelayedReward


@pytest.mark.parametrize("env_id", list_env_ids())
def test_every_listed_env_passes_gymnasiums_checker(env_id):
    env = make_env(env_id)
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", list_env_ids())
def test_same_seed_gives_the_same_first_observation(env_id):
    first, second = make_env(env_id), make_env(env_id)
    try:
        np.testing.assert_array_equal(first.reset(seed=3)[0], second.reset(seed=3)[0])
    finally:
        first.close()
        second.close()


@pytest.mark.parametrize("env_id", list_env_ids())
def test_description_names_every_observation_index(env_id):
    description = describe_env(env_id)
    assert [s.index for s in description.scalars] == list(range(description.obs_dim))
    names = [s.name for s in description.scalars]
    assert len(set(names)) == len(names)
    assert all(name.isidentifier() and not name.startswith("obs_") for name in names)
    data = description.to_dict()
    assert data["id"] == env_id and len(data["variables"]) == description.obs_dim


def test_cartpole_variables_are_the_documented_ones():
    assert [s.name for s in describe_env("CartPole-v1").scalars] == [
        "x",
        "x_dot",
        "theta",
        "theta_dot",
    ]
    assert describe_env("CartPole-v1").action_kind == "discrete"
    assert describe_env("Hopper-v5").action_dim == 3


def test_components_nothing_names_stay_generic_and_unregistered_ids_are_refused():
    # Reacher's last two components (fingertip minus target) are computed in Python: nothing in its
    # model names them (tests/core/test_env_variables.py checks the named ones).
    description = describe_env("Reacher-v5")
    assert [s.name for s in description.scalars][-2:] == ["obs_8", "obs_9"]
    with pytest.raises(ValueError, match="unknown environment 'NoSuchEnv-v0'"):
        make_env("NoSuchEnv-v0")


@pytest.mark.parametrize("action", [-1.0, 1.0])
def test_continuous_cartpole_at_full_force_matches_the_discrete_cartpole(action):
    discrete, continuous = gym.make("CartPole-v1"), make_env("ContinuousCartPole-v0")
    discrete.reset(seed=5)
    continuous.reset(seed=5)
    for _ in range(20):
        d = discrete.step(1 if action > 0 else 0)
        c = continuous.step(np.array([action], dtype=np.float32))
        np.testing.assert_allclose(c[0], d[0], rtol=1e-6)
        assert c[1:3] == d[1:3]
        if d[2]:
            break
    assert discrete.unwrapped.force_mag == FORCE_SCALE_NEWTONS


def test_continuous_cartpole_scales_the_force_linearly():
    env = make_env("ContinuousCartPole-v0")
    env.reset(seed=0)
    env.unwrapped.state = np.zeros(4)
    obs, *_ = env.step(np.array([0.5], dtype=np.float32))
    # From rest, x_dot after one Euler step is tau * x_acc with x_acc proportional to the force.
    env.unwrapped.state = np.zeros(4)
    obs_full, *_ = env.step(np.array([1.0], dtype=np.float32))
    assert obs[1] == pytest.approx(0.5 * obs_full[1], rel=1e-6)


class _CountingEnv(gym.Env):
    """Reward t+1 at step t, episode of 7 steps (terminates)."""

    observation_space = gym.spaces.Box(-1, 1, (1,))
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(1, dtype=np.float32), float(self.t), self.t == 7, False, {}


def test_delay_wrapper_releases_the_sum_every_n_steps_and_at_episode_end():
    env = DelayedReward(_CountingEnv(), delay=3)
    env.reset()
    released, true = [], []
    done = False
    while not done:
        _, reward, terminated, truncated, info = env.step(0)
        released.append(reward)
        true.append(info["true_reward"])
        done = terminated or truncated
    assert true == [1, 2, 3, 4, 5, 6, 7]
    assert released == [0, 0, 6, 0, 0, 15, 7]
    assert sum(released) == sum(true)


def test_delay_wrapper_forgets_pending_reward_on_reset():
    env = DelayedReward(_CountingEnv(), delay=5)
    env.reset()
    env.step(0)
    env.reset()
    rewards = [env.step(0)[1] for _ in range(5)]
    assert rewards == [0, 0, 0, 0, 15]


def test_make_env_applies_the_delay():
    env = make_env("CartPole-v1", delay=20)
    assert isinstance(env, DelayedReward) and env.delay == 20
    assert not isinstance(make_env("CartPole-v1", delay=0), DelayedReward)
