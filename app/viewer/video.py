"""A rollout as an mp4 video, rendered offscreen: ``video.mp4`` next to the rollout's data, written once.

Per scene kind (:data:`core.SceneKind`):

- ``frames``: the RGB frames the env's own renderer drew during the rollout (:attr:`core.PolicyRollout.frames`).
- ``mujoco``: the env's own ``rgb_array`` renderer (its camera, e.g. tracking Hopper's torso) at each saved
  qpos (velocities zero: they do not change the picture). MuJoCo needs an offscreen OpenGL context:
  ``MUJOCO_GL=egl`` (Mesa's software EGL works without a GPU), which must be set before ``mujoco`` is
  imported in the process; :func:`offscreen_gl` does that for the rollout worker.
- ``cartpole``: gymnasium's own CartPole renderer (pygame, no display) drawing each saved state.

Encoded with imageio-ffmpeg's bundled ffmpeg (H.264, yuv420p, so frames need even sides: an odd side is
padded by one edge pixel). Rendering MuJoCo in software is slow (about 80 ms a 320 x 240 frame on 2 busy
cores), so it is never done in the API process: the rollout worker renders on first request.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from core import PolicyRollout

VIDEO_FILE = "video.mp4"
MUJOCO_SIZE = (320, 240)
"""(width, height) of a MuJoCo rollout's video."""
MAX_FPS = 60.0
"""Frames are dropped to play at about this rate at most (Hopper's 125 a second: every other, 62.5 fps)."""


def offscreen_gl() -> None:
    """Ask MuJoCo for an EGL context unless the environment chose one (call before importing mujoco)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame (CartPole) with no display
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")


def frame_stride(frame_dt: float) -> int:
    """Every how many frames the video keeps, so that it plays in real time at about :data:`MAX_FPS` at most."""
    return max(1, round(1.0 / (frame_dt * MAX_FPS)))


def video_fps(frame_dt: float) -> float:
    return 1.0 / (frame_dt * frame_stride(frame_dt))


def rendered_frames(rollout: PolicyRollout) -> Iterator[np.ndarray]:
    """The rollout's frames as ``[H, W, 3]`` uint8 images, every :func:`frame_stride`-th one."""
    indices = range(0, rollout.num_frames, frame_stride(rollout.frame_dt))
    if rollout.scene == "frames":
        if rollout.frames is None:
            raise ValueError(f"the frames rollout of {rollout.env_id} has no frames")
        for i in indices:
            yield np.asarray(rollout.frames[i, :, :, :3], dtype=np.uint8)
        return
    import gymnasium as gym

    width, height = MUJOCO_SIZE
    size: dict[str, Any] = {"width": width, "height": height} if rollout.scene == "mujoco" else {}
    env = gym.make(rollout.env_id, render_mode="rgb_array", **size)
    try:
        env.reset(seed=rollout.seed)
        unwrapped: Any = env.unwrapped
        for i in indices:
            state = rollout.state[i]
            if rollout.scene == "mujoco":
                unwrapped.set_state(state, np.zeros(unwrapped.model.nv))
            else:
                unwrapped.state = np.asarray(state, dtype=np.float64)
            yield np.ascontiguousarray(np.asarray(env.render())[:, :, :3], dtype=np.uint8)
    finally:
        env.close()


def _even(frame: np.ndarray) -> np.ndarray:
    """``frame`` padded by one edge pixel on an odd side (yuv420p needs even sides)."""
    pad_h, pad_w = frame.shape[0] % 2, frame.shape[1] % 2
    if not (pad_h or pad_w):
        return frame
    return np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)), mode="edge")


def write_video(rollout: PolicyRollout, path: Path) -> Path:
    """Render and encode ``rollout`` into ``path`` (written to a temporary name, then renamed)."""
    import imageio_ffmpeg  # type: ignore[import-untyped]  # no stubs, no py.typed

    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.{os.getpid()}.part.mp4")
    writer = None
    try:
        for frame in rendered_frames(rollout):
            frame = _even(frame)
            if writer is None:
                writer = imageio_ffmpeg.write_frames(
                    str(partial),
                    (frame.shape[1], frame.shape[0]),
                    fps=video_fps(rollout.frame_dt),
                    macro_block_size=1,
                    quality=7,
                    ffmpeg_log_level="error",
                    output_params=["-movflags", "+faststart"],
                )
                writer.send(None)  # start the generator
            writer.send(np.ascontiguousarray(frame))
        if writer is None:
            raise ValueError("the rollout has no frames")
        writer.close()
        writer = None
        partial.replace(path)
    finally:
        if writer is not None:
            writer.close()
        partial.unlink(missing_ok=True)
    return path


def video_job(data_dir: str) -> str:
    """The rollout worker's body: ``data_dir/video.mp4`` from the saved rollout, unless it is there already."""
    from app.viewer.data import load_rollout

    folder = Path(data_dir)
    path = folder / VIDEO_FILE
    if not path.is_file():
        write_video(load_rollout(folder), path)
    return str(path)
