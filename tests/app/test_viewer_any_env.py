"""The 3D view beyond the listed envs: any MuJoCo env is its own model posed as MuJoCo poses it, any other env
plays the frames its own renderer drew, and an env with neither is refused before a rollout starts."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import core
from app.viewer.data import load_rollout, save_rollout
from app.viewer.scene import record_rollout
from app.viewer.session import ViewerSession, scene_frames
from core.rollouts import MAX_FRAME_SIDE, _subsampled
from tests.service_fixtures import registered_env, train_and_roll_out

ROLLOUT_STEPS = 40


@pytest.fixture
def session():
    viewer = ViewerSession(port=0)
    yield viewer
    viewer.close()


@pytest.mark.parametrize("env_id", ["InvertedPendulum-v5", "Ant-v5"])
def test_a_mujoco_env_is_drawn_from_its_own_model_with_mujocos_body_poses(
    env_id, session, tmp_path
):
    assert core.viewer_support(env_id).scene == "mujoco"
    rollout = train_and_roll_out(tmp_path, env_id, max_steps=ROLLOUT_STEPS)
    assert rollout.scene == "mujoco" and rollout.frames is None
    session.load(rollout, autoplay=False)
    env = core.make_env(env_id)
    model = env.unwrapped.model
    env.close()
    # Ant's lower legs have no name in its XML; the scene calls them body_<id>.
    body_ids = {
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}": b
        for b in range(1, model.nbody)
        if np.any(model.geom_bodyid == b)
    }
    assert set(session.scene.body_handles) == set(body_ids)
    # Follow body: on for Ant (a free torso), off for InvertedPendulum (a cart on its rail).
    assert session._loaded.follow.value == (env_id == "Ant-v5")
    data = mujoco.MjData(model)
    for frame in (0, rollout.num_frames // 2, rollout.num_frames - 1):
        session.show_frame(frame)
        data.qpos[:] = rollout.state[frame]
        mujoco.mj_kinematics(model, data)
        for name, handle in session.scene.body_handles.items():
            body = body_ids[name]
            np.testing.assert_allclose(handle.position, data.xpos[body], atol=1e-6)
            np.testing.assert_allclose(handle.wxyz, data.xquat[body], atol=1e-6)
    start = session.scene.body_pose(0, next(iter(body_ids)))[0]
    assert not np.allclose(session.scene.body_handles[next(iter(body_ids))].position, start)


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "MountainCarContinuous-v0", "Acrobot-v1"])
def test_a_non_mujoco_env_plays_the_frames_its_own_renderer_drew(env_id, session, tmp_path):
    support = core.viewer_support(env_id)
    assert support.scene == "frames", support.reason
    rollout = train_and_roll_out(tmp_path, env_id, max_steps=ROLLOUT_STEPS)
    assert rollout.scene == "frames" and rollout.body_names == ()
    frames = rollout.frames
    assert frames is not None and frames.dtype == np.uint8
    assert frames.shape[0] == rollout.num_frames == rollout.num_steps + 1
    assert max(frames.shape[1:3]) <= MAX_FRAME_SIDE and frames.shape[3] == 3
    # Frame 0 is what the env itself draws after the rollout's reset (seed 0).
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    np.testing.assert_array_equal(frames[0], _subsampled(env.render()))
    env.close()
    assert not np.array_equal(frames[0], frames[-1])  # it moved

    # Saved and loaded as the rollout job and the API do, then shown: the image plane shows each frame.
    save_rollout(rollout, tmp_path / "saved")
    loaded = load_rollout(tmp_path / "saved")
    assert loaded.scene == "frames"
    np.testing.assert_array_equal(loaded.frames, frames)
    session.load(loaded, autoplay=False)
    assert session.scene.body_handles == {} and session.scene.image_handle is not None
    for frame in (0, rollout.num_frames - 1):
        session.show_frame(frame)
        np.testing.assert_array_equal(session.scene.image_handle.image, frames[frame])
    assert len(record_rollout(scene_frames(loaded), frame_dt=rollout.frame_dt)) > 10_000


def test_an_env_with_no_model_and_no_renderer_is_refused_with_the_reason():
    with registered_env("NoRenderer-v0"):
        support = core.viewer_support("NoRenderer-v0")
        assert support.scene is None
        assert support.reason.startswith("no 3D scene for NoRenderer-v0: it is not a MuJoCo env")
        assert "rgb_array" in support.reason
        with pytest.raises(ValueError, match="no 3D scene for NoRenderer-v0"):
            support.require()


def test_the_cartpole_scene_is_kept_for_cartpole_and_its_continuous_twin():
    assert core.viewer_support("CartPole-v1").scene == "cartpole"
    assert core.viewer_support("ContinuousCartPole-v0").scene == "cartpole"
    assert core.viewer_support("Hopper-v5").scene == "mujoco"
