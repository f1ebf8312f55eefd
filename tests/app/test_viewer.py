"""The 3D viewer: Hopper's scene has a node per body with geometry, posed exactly as MuJoCo poses it."""

from __future__ import annotations

import socket
import time

import mujoco
import numpy as np
import pytest

import core
from app.viewer.session import ViewerSession
from tests.service_fixtures import train_and_roll_out, wait_until


@pytest.fixture(scope="module")
def hopper(tmp_path_factory) -> core.PolicyRollout:
    helpers = (core.HelperSpec(name="upright", expression="-abs(torso_angle)"),)
    return train_and_roll_out(tmp_path_factory.mktemp("hopper"), "Hopper-v5", helpers)


@pytest.fixture
def session():
    viewer = ViewerSession(port=0)
    yield viewer
    viewer.close()


def _bodies_with_geometry(model: mujoco.MjModel) -> set[str]:
    counts = np.bincount(model.geom_bodyid, minlength=model.nbody)
    return {
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
        for b in range(1, model.nbody)
        if counts[b] > 0
    }


def test_hopper_scene_has_a_node_per_body_with_geometry(session, hopper):
    session.load(hopper, autoplay=False)
    env = core.make_env("Hopper-v5")
    model = env.unwrapped.model
    env.close()
    expected = _bodies_with_geometry(model)
    assert expected == {"torso", "thigh", "leg", "foot"}
    assert set(session.scene.body_handles) == expected
    for name, handle in session.scene.body_handles.items():
        assert handle.name == f"/bodies/{name}"


def test_after_stepping_the_playback_nodes_have_mujocos_body_poses(session, hopper):
    session.load(hopper, autoplay=False)
    env = core.make_env("Hopper-v5")
    model = env.unwrapped.model
    env.close()
    data = mujoco.MjData(model)
    last = hopper.num_frames - 1
    frames = [session.advance(1), session.advance(4), session.show_frame(last // 2)]
    frames.append(session.show_frame(last))
    assert frames[:2] == [1, 5]
    for frame in frames:
        session.show_frame(frame)
        assert session.frame == frame
        data.qpos[:] = hopper.state[frame]
        mujoco.mj_kinematics(model, data)
        for name, handle in session.scene.body_handles.items():
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            np.testing.assert_allclose(handle.position, data.xpos[body], atol=1e-6)
            np.testing.assert_allclose(handle.wxyz, data.xquat[body], atol=1e-6)
    # The rollout moved: the torso is not where it started.
    start = session.scene.body_pose(0, "torso")[0]
    assert not np.allclose(session.scene.body_handles["torso"].position, start)


def test_playback_advances_in_real_time_and_pauses(session, hopper):
    session.load(hopper, autoplay=True)
    assert session.playing
    wait_until(lambda: session.frame >= 10, timeout=5)
    session.pause()
    paused_at = session.frame
    time.sleep(0.2)
    assert session.frame == paused_at and not session.playing


def test_reward_panels_one_per_helper_plus_the_totals(session, hopper):
    session.load(hopper, autoplay=False)
    loaded = session._loaded
    assert loaded is not None
    assert [p.handle.title for p in loaded.plots] == [
        "Primary r_p, f and shaped total",
        "Helper upright",
    ]
    session.show_frame(7)
    marker = loaded.plots[0].handle.data[-1]
    assert marker[7] == 1.0 and marker.sum() == 1.0
    np.testing.assert_allclose(loaded.plots[1].handle.data[1], hopper.helper_rewards[:, 0])


def test_follow_body_moves_the_camera_with_the_torso_and_off_it_stays(session, hopper):
    session.load(hopper, autoplay=False)
    assert session.scene.root_body == "torso" and session.scene.root_moves
    loaded = session._loaded
    assert loaded is not None and loaded.follow.label == "Follow body"
    assert loaded.follow.value  # on by default: Hopper's torso slides in x and z
    initial = session.server.initial_camera
    offset = np.asarray(initial.position) - np.asarray(initial.look_at)
    height = loaded.camera_z
    last = hopper.num_frames - 1
    torso = hopper.body_names.index("torso")
    for frame in (3, last):
        session.show_frame(frame)
        x, y, _ = hopper.body_positions[frame, torso]
        np.testing.assert_allclose(session.camera_target, [x, y, height])
        np.testing.assert_allclose(initial.look_at, [x, y, height])
        # The camera moved with it: same offset from the look-at point (direction and distance kept).
        np.testing.assert_allclose(np.asarray(initial.position) - initial.look_at, offset)
    assert not np.allclose(
        hopper.body_positions[3, torso, :2], hopper.body_positions[last, torso, :2]
    )
    followed = session.camera_target
    session.set_follow(False)
    session.show_frame(3)
    np.testing.assert_allclose(session.camera_target, followed)
    np.testing.assert_allclose(initial.look_at, followed)
    session.set_follow(True)  # back on: the camera jumps to the torso at the current frame
    x, y, _ = hopper.body_positions[3, torso]
    np.testing.assert_allclose(session.camera_target, [x, y, height])


def test_cartpole_is_drawn_from_its_state(session, tmp_path):
    cartpole = train_and_roll_out(tmp_path, "CartPole-v1", ())
    session.load(cartpole, autoplay=False)
    assert set(session.scene.body_handles) == {"cart", "pole"}
    assert session._loaded.follow is None  # no MuJoCo body to follow
    frame = session.show_frame(cartpole.num_frames - 1)
    x, theta = cartpole.state[frame, 0], cartpole.state[frame, 2]
    np.testing.assert_allclose(session.scene.body_handles["cart"].position, [x, 0, 0], atol=1e-6)
    wxyz = session.scene.body_handles["pole"].wxyz
    np.testing.assert_allclose(wxyz, [np.cos(theta / 2), 0, np.sin(theta / 2), 0], atol=1e-6)


def test_the_viewer_binds_loopback_and_frees_its_port_after_shutdown():
    viewer = ViewerSession(port=0)
    port = viewer.port
    assert viewer.url == f"http://127.0.0.1:{port}/"
    assert viewer.server.get_host() == "127.0.0.1"
    viewer.close()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", port))  # raises if the port were still taken


def test_a_taken_port_moves_the_viewer_to_the_next_one_and_it_reports_it():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        taken = blocker.getsockname()[1]
        viewer = ViewerSession(port=taken)
        try:
            assert viewer.port != taken
            assert viewer.url == f"http://127.0.0.1:{viewer.port}/"
        finally:
            viewer.close()


def test_each_opened_rollout_plays_in_a_viewer_of_its_own_up_to_the_pool_size(hopper):
    from dataclasses import replace

    from app.viewer.pool import ViewerPool

    pool = ViewerPool(port=0, max_viewers=2)
    ours, ppo, third = hopper, replace(hopper, method="ppo"), replace(hopper, method="naive")
    try:
        first = pool.open((1, 1), ours)
        second = pool.open((2, 1), ppo)
        assert first is not second and first.port != second.port
        assert first.loaded_key == (1, 1) and second.loaded_key == (2, 1)
        # Each opens playing; paused, a frame stays put however slow this machine is.
        first.pause()
        second.pause()
        first.show_frame(5)
        second.show_frame(9)  # independent playback: one does not move the other
        assert (first.frame, second.frame) == (5, 9)
        assert pool.open((1, 1), ours) is first and first.frame == 5  # reopening keeps its place
        # Full: the third rollout reuses the viewer opened least recently (now the PPO one).
        reused = pool.open((3, 1), third)
        assert reused is second and reused.loaded_key == (3, 1)
        assert pool.get((2, 1)) is None and pool.get((1, 1)) is first
        assert pool.viewers == [first, reused]
        ports = [first.port, reused.port]
    finally:
        pool.close()
    for port in ports:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            probe.bind(("127.0.0.1", port))
    with pytest.raises(RuntimeError, match="closed"):
        pool.open((1, 1), ours)
