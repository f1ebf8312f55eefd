"""A rollout as an mp4: rendered offscreen in the rollout worker (EGL for MuJoCo), one frame per saved frame,
the size of the env's own frames, decodable by ffmpeg; the first frame is the env's own render."""

from __future__ import annotations

import time
from pathlib import Path

import gymnasium as gym
import imageio_ffmpeg
import numpy as np
import pytest

import core
from app.viewer.data import save_rollout
from app.viewer.video import MUJOCO_SIZE, VIDEO_FILE, frame_stride, video_fps
from app.worker.rollouts import RolloutRunner
from core.rollouts import _subsampled
from tests.service_fixtures import train_and_roll_out

ROLLOUT_STEPS = 40
MAX_MEAN_ABS_DIFF = 6.0
"""Mean absolute difference (0-255) a decoded frame may have from the original: H.264's loss, not a wrong
picture (a different frame of a moving pendulum differs by far more in its region)."""


@pytest.fixture(scope="module")
def runner():
    rollout_runner = RolloutRunner(database_url="sqlite://")
    yield rollout_runner
    rollout_runner.shutdown()


def decoded(path: Path) -> tuple[dict, list[np.ndarray]]:
    """(ffmpeg's metadata, the frames as ``[H, W, 3]`` uint8) of the mp4 at ``path``."""
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = reader.__next__()
    width, height = meta["size"]
    frames = [np.frombuffer(raw, dtype=np.uint8).reshape(height, width, 3).copy() for raw in reader]
    return meta, frames


def render(runner: RolloutRunner, rollout: core.PolicyRollout, folder: Path) -> Path:
    save_rollout(rollout, folder)
    path = Path(runner.render_video(data_dir=folder).result(timeout=300))
    assert path == folder / VIDEO_FILE and path.read_bytes()[4:8] == b"ftyp"
    return path


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "Acrobot-v1"])
def test_a_frames_rollout_becomes_an_mp4_of_its_own_frames(env_id, runner, tmp_path):
    rollout = train_and_roll_out(tmp_path / "run", env_id, max_steps=ROLLOUT_STEPS)
    assert rollout.frames is not None and frame_stride(rollout.frame_dt) == 1
    path = render(runner, rollout, tmp_path / "rollout")
    assert imageio_ffmpeg.count_frames_and_secs(str(path))[0] == rollout.num_frames
    meta, frames = decoded(path)
    height, width = rollout.frames.shape[1:3]
    assert tuple(meta["size"]) == (width, height)  # 250 x 250: even sides, no padding
    assert meta["fps"] == pytest.approx(video_fps(rollout.frame_dt), rel=1e-3)
    assert len(frames) == rollout.num_frames
    # The first frame is what the env itself draws after the rollout's reset (seed 0), as decoded.
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    own = _subsampled(env.render()).astype(np.float64)
    env.close()
    assert np.abs(frames[0] - own).mean() < MAX_MEAN_ABS_DIFF
    last = rollout.frames[-1].astype(np.float64)
    assert np.abs(frames[-1] - last).mean() < MAX_MEAN_ABS_DIFF
    # ... and the video moves with the rollout: its last frame is not its first.
    assert np.abs(frames[-1] - own).mean() > np.abs(frames[0] - own).mean()


def test_a_mujoco_rollout_is_rendered_offscreen_at_its_saved_poses(runner, tmp_path):
    rollout = train_and_roll_out(tmp_path / "run", "InvertedPendulum-v5", max_steps=ROLLOUT_STEPS)
    assert rollout.scene == "mujoco" and frame_stride(rollout.frame_dt) == 1
    started = time.monotonic()
    path = render(runner, rollout, tmp_path / "rollout")
    elapsed = time.monotonic() - started
    meta, frames = decoded(path)
    assert tuple(meta["size"]) == MUJOCO_SIZE
    assert len(frames) == rollout.num_frames
    assert imageio_ffmpeg.count_frames_and_secs(str(path))[0] == rollout.num_frames
    # A drawn scene (floor, cart, pole), not a blank or black frame.
    assert frames[0].std() > 10 and len(np.unique(frames[0].reshape(-1, 3), axis=0)) > 64
    # Kept: a second request does not render again.
    mtime = path.stat().st_mtime_ns
    assert runner.render_video(data_dir=tmp_path / "rollout").result(timeout=60) == str(path)
    assert path.stat().st_mtime_ns == mtime
    print(f"InvertedPendulum: {rollout.num_frames} frames rendered and encoded in {elapsed:.1f} s")


def test_a_cartpole_rollout_is_drawn_by_cartpoles_own_renderer(runner, tmp_path):
    rollout = train_and_roll_out(tmp_path / "run", "CartPole-v1", max_steps=ROLLOUT_STEPS)
    assert rollout.scene == "cartpole"
    path = render(runner, rollout, tmp_path / "rollout")
    meta, frames = decoded(path)
    assert tuple(meta["size"]) == (600, 400)  # gymnasium's CartPole screen
    stride = frame_stride(rollout.frame_dt)
    assert len(frames) == len(range(0, rollout.num_frames, stride))
    assert frames[0].std() > 10
