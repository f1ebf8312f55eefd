"""Named variables beyond the five listed environments, checked against each env's own state."""

import gymnasium as gym
import numpy as np
import pytest

import core


def test_pendulum_variables_are_the_cosine_sine_and_velocity_of_its_angle():
    description = core.describe_env("Pendulum-v1")
    assert [s.name for s in description.scalars] == ["cos_theta", "sin_theta", "theta_dot"]
    env = gym.make("Pendulum-v1")
    obs, _ = env.reset(seed=3)
    theta, theta_dot = env.unwrapped.state
    np.testing.assert_allclose(obs, [np.cos(theta), np.sin(theta), theta_dot], rtol=1e-6)
    env.close()


def test_acrobot_variables_follow_its_two_link_state():
    description = core.describe_env("Acrobot-v1")
    env = gym.make("Acrobot-v1")
    obs, _ = env.reset(seed=1)
    theta1, theta2, dtheta1, dtheta2 = env.unwrapped.state
    expected = {
        "cos_theta1": np.cos(theta1),
        "sin_theta1": np.sin(theta1),
        "cos_theta2": np.cos(theta2),
        "sin_theta2": np.sin(theta2),
        "theta1_dot": dtheta1,
        "theta2_dot": dtheta2,
    }
    for scalar in description.scalars:
        assert obs[scalar.index] == pytest.approx(expected[scalar.name], rel=1e-5), scalar.name
    env.close()


@pytest.mark.parametrize("env_id", ["MountainCarContinuous-v0", "MountainCar-v0"])
def test_mountain_car_variables_are_position_and_velocity(env_id):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    names = [s.name for s in core.describe_env(env_id).scalars]
    assert dict(zip(names, obs, strict=True)) == pytest.approx(
        dict(zip(["position", "velocity"], env.unwrapped.state, strict=True))
    )
    env.close()


def test_inverted_pendulum_variables_are_its_qpos_and_qvel():
    env = gym.make("InvertedPendulum-v5")
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
    data = env.unwrapped.data
    values = {s.name: obs[s.index] for s in core.describe_env("InvertedPendulum-v5").scalars}
    assert values["cart_x"] == pytest.approx(data.qpos[0]) and values[
        "pole_angle"
    ] == pytest.approx(data.qpos[1])
    assert values["cart_x_vel"] == pytest.approx(data.qvel[0])
    assert values["pole_angle_vel"] == pytest.approx(data.qvel[1])
    env.close()


def test_an_env_without_documented_names_gets_obs_i():
    description = core.describe_env("Ant-v5")
    assert [s.name for s in description.scalars[:3]] == ["obs_0", "obs_1", "obs_2"]
    assert len(description.scalars) == description.obs_dim


def test_an_unknown_name_lists_the_envs_variables_and_says_where_a_foreign_name_lives():
    with pytest.raises(core.HelperRewardError) as error:
        core.validate_helper_reward("CartPole-v1", "-abs(torso_z)")
    message = error.value.message
    assert "'torso_z' is a variable of Hopper-v5, Walker2d-v5, not of CartPole-v1" in message
    assert "CartPole-v1's variables: x, x_dot, theta, theta_dot" in message
    with pytest.raises(core.HelperRewardError) as error:
        core.validate_helper_reward("Ant-v5", "-abs(x)")
    assert "Ant-v5's variables: obs_0, obs_1, ..., obs_104" in error.value.message
    assert (error.value.offset, error.value.end_offset) == (5, 6)
    assert (
        core.validate_helper_reward("Pendulum-v1", "-abs(theta_dot) + cos_theta").env_id
        == "Pendulum-v1"
    )
