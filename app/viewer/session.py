"""``ViewerSession``: one viser server playing one rollout (``app.viewer.pool`` keeps one per opened rollout).

The server binds ``127.0.0.1`` (never viser's default ``0.0.0.0``) on the configured port; viser moves to the
next port when that one is taken, so :attr:`ViewerSession.port` always reads the real one back. It shows one
rollout at a time: :meth:`ViewerSession.load` replaces the scene and the GUI, and every browser connected to
this server sees the new rollout.

The GUI has the playback controls (play/pause, speed, a step slider to scrub, loop) and, per step, uPlot panels
of r_p, the shaped total and f_phi, and of each helper's r_h and z * r_h, with the current step marked by a
thin spike on a hidden 0..1 scale (its zeros fall just below the plot) (uPlot draws no NaN gaps from numpy data, so a marker series is the one
shape that needs nothing but numbers). A playback thread advances the frames in real time: frame
``anchor + elapsed * speed / frame_dt``, posed at most ``frame_hz`` times a second; the plots' marker follows
at most ``plot_hz`` times a second while playing, at once when paused or scrubbed. For a MuJoCo scene a
"Follow body" checkbox (on where the root body moves freely) moves every client's camera with that body.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import viser
import viser.uplot

from app.viewer.scene import RolloutScene, SceneFrames, stage
from core import PolicyRollout

logger = logging.getLogger(__name__)

SPEEDS = ("0.1x", "0.25x", "0.5x", "1x", "2x", "4x")
COLORS = {
    "primary": "#2563eb",
    "shaped": "#111827",
    "bonus": "#d97706",
    "helper": "#059669",
    "weighted": "#dc2626",
    "marker": "rgba(100, 100, 100, 0.85)",
}
PLOT_HEIGHT = 170


def viser_client_dir() -> Path | None:
    """The prebuilt client the viser wheel ships (``viser/client/build/``), or None if it is missing."""
    folder = Path(viser.__file__).resolve().parent / "client" / "build"
    return folder if (folder / "index.html").is_file() else None


def scene_frames(data: PolicyRollout) -> SceneFrames:
    return SceneFrames(
        env_id=data.env_id,
        scene=data.scene,
        body_names=data.body_names,
        body_positions=data.body_positions,
        body_quaternions_wxyz=data.body_quaternions_wxyz,
        state=data.state,
        images=data.frames,
    )


@dataclass
class _Plot:
    handle: Any
    x: np.ndarray
    series: tuple[np.ndarray, ...]


@dataclass
class _Loaded:
    """The rollout on show and the state of its playback (guarded by the session's lock)."""

    key: Any
    data: PolicyRollout
    scene: RolloutScene
    slider: Any
    play_button: Any
    speed: Any
    loop: Any
    readout: Any
    follow: Any = None
    """The "Follow body" checkbox (MuJoCo scenes only)."""
    camera_z: float = 0.0
    """Height of the look-at point while following (the stage's): the camera tracks the root in x and y."""
    camera_target: np.ndarray | None = None
    """The look-at point the camera was last moved to while following."""
    plots: list[_Plot] = field(default_factory=list)
    frame: int = 0
    playing: bool = False
    anchor_frame: int = 0
    anchor_time: float = 0.0
    plotted_step: int = -1
    plotted_at: float = 0.0


class ViewerSession:
    """One viser server on ``host:port`` that plays one rollout at a time.

    Args:
        host: interface to bind; loopback unless you mean to expose the viewer.
        port: requested port (0 picks a free one); the real one is :attr:`port`.
        frame_hz: most pose updates per second while playing.
        plot_hz: most plot-marker updates per second while playing.
    """

    def __init__(
        self,
        *,
        host: str = "127.0.0.1",
        port: int = 8081,
        frame_hz: float = 30.0,
        plot_hz: float = 4.0,
    ) -> None:
        self.host = host
        self.frame_hz = frame_hz
        self.plot_hz = plot_hz
        self.server = viser.ViserServer(host=host, port=port, label="RewardLab", verbose=False)
        # A small panel leaves the body in view when two viewers share a screen (the dashboard's Watch page);
        # no share button: viser's sharing goes through its own relay on the internet.
        self.server.gui.configure_theme(control_width="small", show_share_button=False)
        self._lock = threading.RLock()
        self._loaded: _Loaded | None = None
        self._closed = threading.Event()
        self._wake = threading.Event()
        self._show_placeholder()
        self._thread = threading.Thread(target=self._loop, name="rewardlab-viewer", daemon=True)
        self._thread.start()

    # --- what the service uses ----------------------------------------------------------------------------

    @property
    def port(self) -> int:
        """The port the server really listens on (viser moves on when the requested one is taken)."""
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    @property
    def loaded_key(self) -> Any:
        with self._lock:
            return None if self._loaded is None else self._loaded.key

    def load(
        self, data: PolicyRollout, *, title: str = "", key: Any = None, autoplay: bool = True
    ) -> None:
        """Show ``data`` (replacing whatever was shown) from frame 0; a no-op if ``key`` is already on show."""
        with self._lock:
            if key is not None and self._loaded is not None and self._loaded.key == key:
                return
            self._loaded = None
            self.server.scene.reset()
            self.server.gui.reset()
            frames = scene_frames(data)
            stage(self.server, frames)
            scene = RolloutScene(self.server, frames)
            self._loaded = self._build_gui(data, scene, title=title, key=key)
            self._render(0, force_plots=True)
            if autoplay:
                self.play()
        self._wake.set()

    def show_frame(self, frame: int) -> int:
        """Pose the scene for ``frame`` (clipped to the rollout) and move the slider there; returns the frame."""
        with self._lock:
            loaded = self._require()
            frame = int(np.clip(frame, 0, loaded.data.num_frames - 1))
            loaded.anchor_frame, loaded.anchor_time = frame, time.monotonic()
            if loaded.slider.value == frame:
                self._render(frame, force_plots=True)
            else:
                loaded.slider.value = frame  # its callback renders
            return frame

    def advance(self, frames: int = 1) -> int:
        """Step the playback by ``frames`` (wrapping when looping); returns the new frame."""
        with self._lock:
            loaded = self._require()
            target = loaded.frame + frames
            if loaded.loop.value:
                target %= loaded.data.num_frames
            return self.show_frame(target)

    def play(self) -> None:
        with self._lock:
            loaded = self._require()
            if loaded.frame >= loaded.data.num_frames - 1:
                self.show_frame(0)
            loaded.playing = True
            loaded.anchor_frame, loaded.anchor_time = loaded.frame, time.monotonic()
            self._label_play_button(loaded)
        self._wake.set()

    def pause(self) -> None:
        with self._lock:
            loaded = self._require()
            loaded.playing = False
            self._label_play_button(loaded)
            self._render(loaded.frame, force_plots=True)

    @property
    def frame(self) -> int:
        with self._lock:
            return self._require().frame

    @property
    def playing(self) -> bool:
        with self._lock:
            return self._loaded is not None and self._loaded.playing

    @property
    def camera_target(self) -> np.ndarray | None:
        """Where following last pointed the cameras (``server.initial_camera.look_at`` too); None if never."""
        with self._lock:
            target = self._require().camera_target
            return None if target is None else target.copy()

    def set_follow(self, follow: bool) -> None:
        """Turn "Follow body" on or off (as the checkbox does); on, the cameras move to the root at once."""
        with self._lock:
            loaded = self._require()
            if loaded.follow is None:
                raise RuntimeError("only a MuJoCo scene has a body to follow")
            loaded.follow.value = follow  # its callback follows

    @property
    def scene(self) -> RolloutScene:
        """The scene on show (its ``body_handles`` are the nodes under ``/bodies/``)."""
        with self._lock:
            return self._require().scene

    def close(self) -> None:
        """Stop the playback thread and the server (its port is free afterwards)."""
        if self._closed.is_set():
            return
        self._closed.set()
        self._wake.set()
        self._thread.join(timeout=5)
        self.server.stop()

    # --- building -----------------------------------------------------------------------------------------

    def _require(self) -> _Loaded:
        if self._loaded is None:
            raise RuntimeError("no rollout is loaded")
        return self._loaded

    def _show_placeholder(self) -> None:
        self.server.gui.add_markdown(
            "**RewardLab 3D view.** No rollout yet: open one from a run page (*Open 3D view*)."
        )

    def _build_gui(
        self, data: PolicyRollout, scene: RolloutScene, *, title: str, key: Any
    ) -> _Loaded:
        gui = self.server.gui
        headline = title or f"{data.env_id} · {data.method}"
        gui.add_markdown(
            f"**{headline}**  \n"
            f"checkpoint {data.checkpoint_env_steps:,} steps · seed {data.seed} · "
            f"{data.num_steps} steps · return {data.episode_return:.2f}"
        )
        with gui.add_folder("Playback"):
            play_button = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            slider = gui.add_slider(
                "Step", min=0, max=max(data.num_frames - 1, 1), step=1, initial_value=0
            )
            speed = gui.add_dropdown("Speed", options=SPEEDS, initial_value="1x")
            loop = gui.add_checkbox("Loop", initial_value=True)
            follow = (
                gui.add_checkbox(
                    "Follow body",
                    initial_value=scene.root_moves,
                    hint=f"Move the camera with {scene.root_body} (keeping its offset) as it plays",
                )
                if scene.root_body is not None
                else None
            )
            readout = gui.add_markdown("")
        loaded = _Loaded(
            key=key,
            data=data,
            scene=scene,
            slider=slider,
            play_button=play_button,
            speed=speed,
            loop=loop,
            readout=readout,
            follow=follow,
            camera_z=float(self.server.initial_camera.look_at[2]),
        )
        with gui.add_folder("Rewards per step"):
            loaded.plots = self._add_plots(data)

        @play_button.on_click
        def _(_event: Any) -> None:
            with self._lock:
                if self._loaded is not loaded:
                    return
                if loaded.playing:
                    self.pause()
                else:
                    self.play()

        @slider.on_update
        def _(event: Any) -> None:
            with self._lock:
                if self._loaded is not loaded:
                    return
                if event.client is not None:  # scrubbed in a browser: playback continues from there
                    loaded.anchor_frame, loaded.anchor_time = int(slider.value), time.monotonic()
                self._render(int(slider.value), force_plots=not loaded.playing)

        @speed.on_update
        def _(_event: Any) -> None:
            with self._lock:
                loaded.anchor_frame, loaded.anchor_time = loaded.frame, time.monotonic()

        if follow is not None:

            @follow.on_update
            def _(_event: Any) -> None:
                with self._lock:
                    if self._loaded is loaded:
                        self._follow(loaded, loaded.frame)

        return loaded

    def _add_plots(self, data: PolicyRollout) -> list[_Plot]:
        steps = np.arange(data.num_steps, dtype=np.float64)
        panels: list[tuple[str, list[tuple[str, str, np.ndarray]]]] = []
        main = [
            ("r_p", COLORS["primary"], data.primary_reward),
            ("shaped total", COLORS["shaped"], data.shaped_reward),
        ]
        if data.bonus is not None:
            main.append(("f", COLORS["bonus"], data.bonus))
        panels.append(("Primary r_p, f and shaped total", main))
        weighted = data.weighted_helper_rewards()
        z_label = "z*r_h" if data.helper_weights is not None else "z*r_h (z=1)"
        for k, name in enumerate(data.helper_names):
            panels.append(
                (
                    f"Helper {name}",
                    [
                        ("r_h", COLORS["helper"], data.helper_rewards[:, k]),
                        (z_label, COLORS["weighted"], weighted[:, k]),
                    ],
                )
            )
        plots = []
        for title, lines in panels:
            series: list[viser.uplot.Series] = [{"label": "step"}]
            series += [
                {"label": label, "stroke": color, "width": 1.5, "points": {"show": False}}
                for label, color, _ in lines
            ]
            series.append(
                {
                    "label": "now",
                    "stroke": COLORS["marker"],
                    "width": 1.5,
                    "scale": "marker",
                    "points": {"show": False},
                }
            )
            values = tuple(np.nan_to_num(np.asarray(v, dtype=np.float64)) for _, _, v in lines)
            handle = self.server.gui.add_uplot(
                data=(steps, *values, np.zeros_like(steps)),
                series=tuple(series),
                title=title,
                # The marker's zeros sit just below the plot area (clipped): only its spike shows.
                scales={"x": {"time": False}, "marker": {"auto": False, "range": (0.05, 1.0)}},
                legend={"show": True, "live": False},
                height=PLOT_HEIGHT,
                padding=(12, 20, 0, 0),
            )
            plots.append(_Plot(handle=handle, x=steps, series=values))
        return plots

    # --- playing ------------------------------------------------------------------------------------------

    def _label_play_button(self, loaded: _Loaded) -> None:
        loaded.play_button.label = "Pause" if loaded.playing else "Play"
        loaded.play_button.icon = (
            viser.Icon.PLAYER_PAUSE if loaded.playing else viser.Icon.PLAYER_PLAY
        )

    def _render(self, frame: int, *, force_plots: bool) -> None:
        """Pose the bodies for ``frame``; move the plots' marker if due (caller holds the lock)."""
        loaded = self._loaded
        if loaded is None:
            return
        loaded.frame = frame
        loaded.scene.show_frame(frame)
        self._follow(loaded, frame)
        data = loaded.data
        step = min(frame, data.num_steps - 1)
        now = time.monotonic()
        due = force_plots or now - loaded.plotted_at >= 1.0 / self.plot_hz
        if not due or step == loaded.plotted_step:
            return
        loaded.plotted_step, loaded.plotted_at = step, now
        with self.server.atomic():
            for plot in loaded.plots:
                marker = np.zeros_like(plot.x)
                marker[step] = 1.0
                plot.handle.data = (plot.x, *plot.series, marker)
            loaded.readout.content = self._readout(data, frame, step)

    def _follow(self, loaded: _Loaded, frame: int) -> None:
        """With "Follow body" on, put every camera's look-at point on the root body, keeping its offset.

        The look-at point goes to the root's x and y at ``frame`` (at the stage's height: following a hopping
        torso's z shakes the picture); each client's camera position moves with it, so the view direction and
        distance a user orbited to are kept. New clients start from ``initial_camera``, moved the same way.
        """
        if loaded.follow is None or not loaded.follow.value:
            return
        root = loaded.scene.root_position(frame)
        if root is None:
            return
        target = np.array([root[0], root[1], loaded.camera_z], dtype=np.float64)
        initial = self.server.initial_camera
        previous = np.asarray(initial.look_at, dtype=np.float64)
        if loaded.camera_target is not None and np.array_equal(target, loaded.camera_target):
            return
        delta = target - previous
        initial.position = tuple(np.asarray(initial.position, dtype=np.float64) + delta)
        initial.look_at = tuple(target)
        loaded.camera_target = target
        for client in self.server.get_clients().values():
            camera = client.camera
            try:
                look_at, position = np.array(camera.look_at), np.array(camera.position)
            except AssertionError:  # viser asserts until the client has reported its camera once
                continue
            with client.atomic():
                # Position first: viser moves the look-at point with it (by the same offset), so the
                # look-at that follows is already there and the view direction is kept exactly.
                camera.position = target + (position - look_at)
                camera.look_at = target

    @staticmethod
    def _readout(data: PolicyRollout, frame: int, step: int) -> str:
        parts = [f"r_p {data.primary_reward[step]:+.3f}"]
        weighted = data.weighted_helper_rewards()
        for k, name in enumerate(data.helper_names):
            z = (
                f" (z {data.helper_weights[step, k]:+.2f})"
                if data.helper_weights is not None
                else ""
            )
            parts.append(
                f"{name} {data.helper_rewards[step, k]:+.3f}{z} → {weighted[step, k]:+.3f}"
            )
        if data.bonus is not None:
            parts.append(f"f {data.bonus[step]:+.3f}")
        parts.append(f"total {data.shaped_reward[step]:+.3f}")
        return (
            f"frame {frame} / {data.num_frames - 1} · t = {frame * data.frame_dt:.2f} s  \n"
            f"step {step}: " + " · ".join(parts)
        )

    def _loop(self) -> None:
        interval = 1.0 / self.frame_hz
        while not self._closed.is_set():
            try:
                self._tick()
            except Exception:
                # Broad on purpose: this thread plays for every client until the service stops, and what a
                # frame's update can raise (viser and its websockets, a client vanishing mid-update) has no
                # common class. Logged; the next tick plays on.
                logger.exception("viewer playback tick failed")
            self._wake.wait(interval if self.playing else 0.5)
            self._wake.clear()

    def _tick(self) -> None:
        with self._lock:
            loaded = self._loaded
            if loaded is None or not loaded.playing:
                return
            data = loaded.data
            now = time.monotonic()
            speed = float(str(loaded.speed.value).rstrip("x"))
            frame = loaded.anchor_frame + int((now - loaded.anchor_time) * speed / data.frame_dt)
            last = data.num_frames - 1
            if frame > last:
                if loaded.loop.value:
                    frame %= data.num_frames
                    loaded.anchor_frame, loaded.anchor_time = frame, now
                else:
                    frame = last
                    loaded.playing = False
                    self._label_play_button(loaded)
            if frame != loaded.frame:
                loaded.slider.value = frame  # its callback renders
            if not loaded.playing:
                self._render(frame, force_plots=True)
