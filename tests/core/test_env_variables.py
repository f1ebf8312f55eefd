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


def _stepped(env_id, *, seed, steps):
    """A MuJoCo env after ``steps`` random steps from a seed the names were not derived with."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()
    return env, obs


# Oracles from MuJoCo's own named accessors: the joint or body by its model name, never by index.
MODEL_NAMED = {
    "InvertedPendulum-v5": {
        "slider": lambda d: d.joint("slider").qpos[0],
        "hinge": lambda d: d.joint("hinge").qpos[0],
        "slider_vel": lambda d: d.joint("slider").qvel[0],
        "hinge_vel": lambda d: d.joint("hinge").qvel[0],
    },
    "Ant-v5": {
        "root_z": lambda d: d.joint("root").qpos[2],
        "root_qw": lambda d: d.joint("root").qpos[3],
        "hip_1": lambda d: d.joint("hip_1").qpos[0],
        "ankle_4": lambda d: d.joint("ankle_4").qpos[0],
        "root_x_vel": lambda d: d.joint("root").qvel[0],
        "root_ang_z_vel": lambda d: d.joint("root").qvel[5],
        "ankle_4_vel": lambda d: d.joint("ankle_4").qvel[0],
        # Ant-v5 clips its contact forces to +-1 (contact_force_range).
        "torso_cfrc_ext_lin_z": lambda d: np.clip(d.body("torso").cfrc_ext[5], -1, 1),
    },
    "Reacher-v5": {
        "cos_joint0": lambda d: np.cos(d.joint("joint0").qpos[0]),
        "sin_joint1": lambda d: np.sin(d.joint("joint1").qpos[0]),
        "target_x": lambda d: d.joint("target_x").qpos[0],
        "joint1_vel": lambda d: d.joint("joint1").qvel[0],
    },
    "Walker2d-v5": {},  # documented names win for the showcase envs (checked below)
}


@pytest.mark.parametrize("env_id", ["InvertedPendulum-v5", "Ant-v5", "Reacher-v5"])
def test_mujoco_variables_are_named_from_the_model_and_equal_what_they_name(env_id):
    description = core.describe_env(env_id)
    by_name = {s.name: s for s in description.scalars}
    assert len(by_name) == description.obs_dim  # unique
    env, obs = _stepped(env_id, seed=11, steps=30)
    data = env.unwrapped.data
    for name, oracle in MODEL_NAMED[env_id].items():
        assert name in by_name, f"{env_id} has no variable {name}: {sorted(by_name)[:12]}"
        assert obs[by_name[name].index] == pytest.approx(oracle(data), abs=1e-6), name
    env.close()


def test_every_derived_name_is_usable_in_an_expression_and_some_components_stay_obs_i():
    for env_id in ("Ant-v5", "Reacher-v5", "InvertedPendulum-v5"):
        for scalar in core.describe_env(env_id).scalars:
            expression = f"abs({scalar.name} - next_{scalar.name})"
            assert core.validate_helper_reward(env_id, expression).env_id == env_id
    # Reacher's last two components are fingertip minus target, computed in Python: nothing in MjData.
    reacher = core.describe_env("Reacher-v5").scalars
    assert [s.name for s in reacher[-2:]] == ["obs_8", "obs_9"]
    assert sum(not s.name.startswith("obs_") for s in core.describe_env("Ant-v5").scalars) == 105


def test_the_showcase_envs_keep_their_documented_names_and_derivation_agrees_on_the_layout():
    from core.envs.mujoco_variables import mujoco_observation_names

    env = gym.make("Walker2d-v5")
    derived = [named[0] for named in mujoco_observation_names(env)]
    env.close()
    documented = [s.name for s in core.describe_env("Walker2d-v5").scalars]
    assert documented[:3] == ["torso_z", "torso_angle", "thigh_angle"]
    # The documented layout is the model's: root z/angle, then the six joints, then velocities.
    assert derived[:3] == ["rootz", "rooty", "thigh_joint"]
    assert derived[8:11] == ["rootx_vel", "rootz_vel", "rooty_vel"]
    assert all(name is not None for name in derived)  # velocities clipped to +-10 are still found


def test_reserved_names_are_the_expression_languages_own():
    from core.envs.variables import RESERVED_NAMES
    from core.rewards.expression import _RESERVED_VARIABLES, HELPER_FUNCTIONS

    assert set(RESERVED_NAMES) == set(_RESERVED_VARIABLES) | set(HELPER_FUNCTIONS)


def test_an_unknown_name_lists_the_envs_variables_and_says_where_a_foreign_name_lives():
    with pytest.raises(core.HelperRewardError) as error:
        core.validate_helper_reward("CartPole-v1", "-abs(torso_z)")
    message = error.value.message
    assert "'torso_z' is a variable of Hopper-v5, Walker2d-v5, not of CartPole-v1" in message
    assert "CartPole-v1's variables: x, x_dot, theta, theta_dot" in message
    with pytest.raises(core.HelperRewardError) as error:
        core.validate_helper_reward("Ant-v5", "-abs(x)")
    assert "Ant-v5's variables: root_z, root_qw, ..., body_13_cfrc_ext_lin_z" in error.value.message
    assert (error.value.offset, error.value.end_offset) == (5, 6)
    assert (
        core.validate_helper_reward("Pendulum-v1", "-abs(theta_dot) + cos_theta").env_id
        == "Pendulum-v1"
    )
