"""Drawing a rollout in viser: one scene node per MuJoCo body (or CartPole's cart and pole), posed per frame;
for any other env, the frames its own renderer drew, shown on an upright image plane.

Geometry comes from mjviser's MuJoCo-to-trimesh conversion (``mjviser.conversions.merge_geoms``: every geom
type, materials and mesh assets, in the body's frame). Its ``ViserMujocoScene`` is not used: it batches bodies
of identical shape into shared handles and shifts the whole scene to follow a tracked body, built for a live
simulation loop; replaying recorded frames wants one node per body whose pose is exactly MuJoCo's
``xpos``/``xquat`` (the tests check that equality), and a scene that serialises into a ``.viser`` recording.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import viser
from mjviser.conversions import merge_geoms

from core import SceneKind, make_env

CART_SIZE = (0.5, 0.3, 0.3)
"""Cart box extents (m): the classic renderer's 50 x 30 px cart at its 100 px/m scale, 0.3 m deep."""
POLE_LENGTH = 1.0
"""CartPole-v1's pole is 2 x 0.5 m (``length`` is half the pole)."""
TRACK_HALF_WIDTH = 2.4
"""The episode ends when the cart leaves +-2.4 m."""


@dataclass(frozen=True, kw_only=True)
class SceneFrames:
    """What the scene needs per frame: body poses (MuJoCo), the CartPole state, or rendered images."""

    env_id: str
    scene: SceneKind
    body_names: tuple[str, ...]
    body_positions: np.ndarray
    """``[F, B, 3]``."""
    body_quaternions_wxyz: np.ndarray
    """``[F, B, 4]``."""
    state: np.ndarray
    """``[F, S]``; CartPole: x, x_dot, theta, theta_dot."""
    images: np.ndarray | None = None
    """``[F, H, W, 3]`` uint8 for a ``frames`` scene."""

    @property
    def num_frames(self) -> int:
        return int(self.state.shape[0])


FRAME_HEIGHT = 2.0
"""Height (m) of the image plane a ``frames`` scene is shown on; its width keeps the frame's aspect."""
_UPRIGHT = (float(np.cos(np.pi / 4)), float(np.sin(np.pi / 4)), 0.0, 0.0)
"""+90 degrees about x: the image's plane (local x-y, facing +z) stands in world x-z, facing the -y camera."""


class RolloutScene:
    """The 3D part of a rollout view: builds the nodes once, then ``show_frame(i)`` poses them."""

    def __init__(self, server: viser.ViserServer, frames: SceneFrames) -> None:
        self.server = server
        self.frames = frames
        self.body_handles: dict[str, viser.SceneNodeHandle] = {}
        self.image_handle: viser.ImageHandle | None = None
        self.root_body: str | None = None
        """MuJoCo: the body the camera can follow (a moving root when there is one, else the first body)."""
        self.root_moves = False
        """MuJoCo: whether that root moves freely (a free joint, or two slide joints: Hopper's rootx and rootz,
        Ant's free joint); False where it is fixed or on a rail (Reacher, InvertedPendulum's cart)."""
        if frames.scene == "mujoco":
            self._build_mujoco()
        elif frames.scene == "cartpole":
            self._build_cartpole()
        else:
            self._build_frames()
        self.show_frame(0)

    def _build_frames(self) -> None:
        images = self.frames.images
        if images is None or len(images) != self.frames.num_frames:
            raise ValueError(f"a frames scene of {self.frames.env_id} needs one image per frame")
        height, width = images.shape[1:3]
        plane_width = FRAME_HEIGHT * width / height
        # A thin grey mat behind the image, so a white frame stands out from viser's white background.
        self.server.scene.add_box(
            "/frames_mat",
            color=(150, 150, 150),
            dimensions=(plane_width + 0.04, 0.005, FRAME_HEIGHT + 0.04),
            position=(0.0, 0.01, FRAME_HEIGHT / 2),
            cast_shadow=False,
            receive_shadow=False,
        )
        self.image_handle = self.server.scene.add_image(
            "/frames",
            images[0],
            render_width=plane_width,
            render_height=FRAME_HEIGHT,
            format="jpeg",
            jpeg_quality=90,
            wxyz=_UPRIGHT,
            position=(0.0, 0.0, FRAME_HEIGHT / 2),
            cast_shadow=False,
            receive_shadow=False,
        )

    def _build_mujoco(self) -> None:
        env = make_env(self.frames.env_id)
        try:
            model = env.unwrapped.model  # type: ignore[attr-defined]  # a MujocoEnv
            world_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == 0]
            if world_geoms:
                self.server.scene.add_mesh_trimesh(
                    "/world", merge_geoms(model, world_geoms), receive_shadow=True
                )
            names = [
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}"
                for b in range(model.nbody)
            ]
            moving = [b for b in range(1, model.nbody) if _moves_freely(model, b)]
            if model.nbody > 1:
                self.root_body, self.root_moves = names[moving[0] if moving else 1], bool(moving)
            for body_id in range(1, model.nbody):
                name = names[body_id]
                geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body_id]
                if not geoms:
                    continue
                self.body_handles[name] = self.server.scene.add_mesh_trimesh(
                    f"/bodies/{name}", merge_geoms(model, geoms)
                )
        finally:
            env.close()

    def _build_cartpole(self) -> None:
        scene = self.server.scene
        scene.add_box(
            "/world/track",
            color=(90, 90, 90),
            dimensions=(2 * TRACK_HALF_WIDTH + CART_SIZE[0], 0.05, 0.02),
            position=(0.0, 0.0, -CART_SIZE[2] / 2),
        )
        for side in (-1, 1):
            scene.add_box(
                f"/world/limit_{'left' if side < 0 else 'right'}",
                color=(200, 60, 60),
                dimensions=(0.03, 0.3, 0.4),
                position=(side * TRACK_HALF_WIDTH, 0.0, 0.0),
            )
        self.body_handles["cart"] = scene.add_box(
            "/bodies/cart", color=(40, 90, 160), dimensions=CART_SIZE
        )
        self.body_handles["pole"] = scene.add_box(
            "/bodies/pole", color=(205, 150, 90), dimensions=(0.06, 0.06, POLE_LENGTH)
        )

    def body_pose(self, frame: int, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(position, wxyz) the node of ``name`` takes at ``frame``."""
        if self.frames.scene == "mujoco":
            index = self.frames.body_names.index(name)
            return (
                self.frames.body_positions[frame, index],
                self.frames.body_quaternions_wxyz[frame, index],
            )
        x, theta = float(self.frames.state[frame, 0]), float(self.frames.state[frame, 2])
        if name == "cart":
            return np.array([x, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0])
        # Positive theta leans the pole toward +x: a rotation about +y by theta.
        half = POLE_LENGTH / 2
        centre = np.array([x + half * np.sin(theta), 0.0, CART_SIZE[2] / 2 + half * np.cos(theta)])
        return centre, np.array([np.cos(theta / 2), 0.0, np.sin(theta / 2), 0.0])

    def root_position(self, frame: int) -> np.ndarray | None:
        """World position of :attr:`root_body` at ``frame`` (None for a scene without one)."""
        if self.root_body is None:
            return None
        index = self.frames.body_names.index(self.root_body)
        position: np.ndarray = self.frames.body_positions[frame, index]
        return position

    def show_frame(self, frame: int) -> None:
        """Pose every body for ``frame`` in one atomic update."""
        frame = int(np.clip(frame, 0, self.frames.num_frames - 1))
        with self.server.atomic():
            if self.image_handle is not None and self.frames.images is not None:
                self.image_handle.image = self.frames.images[frame]
            for name, handle in self.body_handles.items():
                position, wxyz = self.body_pose(frame, name)
                handle.position = position
                handle.wxyz = wxyz


def _moves_freely(model: mujoco.MjModel, body: int) -> bool:
    """A child of the world with children of its own (a robot, not Reacher's target or Pusher's puck) and a
    free joint or at least two slide joints: a root that walks, runs or swims."""
    if model.body_parentid[body] != 0 or not np.any(model.body_parentid[1:] == body):
        return False
    start, count = model.body_jntadr[body], model.body_jntnum[body]
    types = [int(model.jnt_type[j]) for j in range(start, start + count)]
    return int(mujoco.mjtJoint.mjJNT_FREE) in types or (
        types.count(int(mujoco.mjtJoint.mjJNT_SLIDE)) >= 2
    )


def stage(server: viser.ViserServer, frames: SceneFrames) -> None:
    """A floor grid and an initial camera looking at the bodies' first frame from the side (-y)."""
    mujoco_scene = frames.scene == "mujoco"
    if frames.scene != "frames":  # a rendered image has its own ground
        server.scene.add_grid(
            "/grid",
            width=20.0,
            height=20.0,
            cell_size=0.5,
            section_size=2.0,
            position=(0.0, 0.0, 0.002 if mujoco_scene else -CART_SIZE[2] / 2 - 0.01),
        )
    if frames.scene == "frames":
        look_at = (0.0, 0.0, FRAME_HEIGHT / 2)
        position = (0.0, -1.5 * FRAME_HEIGHT, FRAME_HEIGHT / 2)
    elif mujoco_scene:
        centre = frames.body_positions[0].mean(axis=0)
        look_at = (float(centre[0]), float(centre[1]), float(max(centre[2], 0.5)))
        position = (look_at[0] + 0.9, look_at[1] - 2.8, look_at[2] + 0.5)
    else:
        look_at = (0.0, 0.0, POLE_LENGTH / 2)
        position = (0.0, -6.0, CART_SIZE[2] + 1.2)
    server.initial_camera.look_at = look_at
    server.initial_camera.position = position
    for client in server.get_clients().values():
        client.camera.look_at = look_at
        client.camera.position = position


def record_rollout(frames: SceneFrames, *, frame_dt: float) -> bytes:
    """A ``.viser`` recording of the rollout that viser's own client replays without a live server."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        stage(server, frames)
        serializer = server.get_scene_serializer()
        scene = RolloutScene(server, frames)
        for frame in range(frames.num_frames):
            scene.show_frame(frame)
            serializer.insert_sleep(frame_dt)
        return serializer.serialize()
    finally:
        server.stop()
