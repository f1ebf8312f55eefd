"""Variable names for any MuJoCo environment, read from its model rather than from a hand list.

A Gymnasium MuJoCo observation is built from the simulator's state: joint positions (``qpos``, often without
the root's x and y), joint velocities (``qvel``), sometimes cosines and sines of hinge angles (Reacher) and
per-body quantities (contact forces ``cfrc_ext`` in Ant and Humanoid, ``cinert``, ``cvel``, actuator forces
``qfrc_actuator``). Which of them, and in what order, is each env's own code, so the names are found by
observation: step the env with random actions and match every observation component to the one candidate
quantity of ``MjData`` that it equals on every sampled step. A component that matches nothing (a clipped force,
a target offset computed in Python) keeps its generic name ``obs_i``.

The candidates are named from the model's own joint and body names (``hip_1``, ``hip_1_vel``,
``torso_cfrc_ext_3``), so a user's own MuJoCo env gets names the same way as Ant does.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

SAMPLED_STEPS = 64
"""Steps compared per env; zeros that never move (a foot off the ground) are told apart by their order."""

_FREE_POSITION = ("x", "y", "z", "qw", "qx", "qy", "qz")
_FREE_VELOCITY = ("x_vel", "y_vel", "z_vel", "ang_x_vel", "ang_y_vel", "ang_z_vel")
_BALL_POSITION = ("qw", "qx", "qy", "qz")
_BALL_VELOCITY = ("ang_x_vel", "ang_y_vel", "ang_z_vel")
_SPATIAL = ("rot_x", "rot_y", "rot_z", "lin_x", "lin_y", "lin_z")
"""MuJoCo's 6D spatial vectors (``cfrc_ext``, ``cvel``) put the rotational part first."""
_INERTIA = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz", "mx", "my", "mz", "m")


@dataclass(frozen=True)
class _Candidate:
    name: str
    description: str


def _identifier(text: str) -> str:
    """``text`` as an expression identifier: lower case, ``[a-z0-9_]``, not starting with a digit."""
    name = re.sub(r"[^0-9a-zA-Z_]+", "_", text).strip("_").lower() or "unnamed"
    return f"j_{name}" if name[0].isdigit() else name


def _joint_candidates(model: mujoco.MjModel) -> tuple[list[_Candidate], list[_Candidate]]:
    """One candidate per qpos and per qvel entry, named after the joint that owns it."""
    positions: list[_Candidate] = []
    velocities: list[_Candidate] = []
    for joint in range(model.njnt):
        raw = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, joint) or f"joint_{joint}"
        name = _identifier(raw)
        kind = int(model.jnt_type[joint])  # a plain int: numpy ints do not equal mjtJoint members
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            positions += [
                _Candidate(f"{name}_{p}", f"free joint {raw}: {p}") for p in _FREE_POSITION
            ]
            velocities += [
                _Candidate(f"{name}_{v}", f"free joint {raw}: {v.replace('_', ' ')}")
                for v in _FREE_VELOCITY
            ]
        elif kind == mujoco.mjtJoint.mjJNT_BALL:
            positions += [
                _Candidate(f"{name}_{p}", f"ball joint {raw}: quaternion {p}")
                for p in _BALL_POSITION
            ]
            velocities += [
                _Candidate(f"{name}_{v}", f"ball joint {raw}: {v.replace('_', ' ')}")
                for v in _BALL_VELOCITY
            ]
        else:
            slide = kind == mujoco.mjtJoint.mjJNT_SLIDE
            what, unit = ("position", "m") if slide else ("angle", "rad")
            kind_name = "slide" if slide else "hinge"
            positions.append(_Candidate(name, f"{what} of {kind_name} joint {raw} ({unit})"))
            velocities.append(
                _Candidate(f"{name}_vel", f"velocity of {kind_name} joint {raw} ({unit}/s)")
            )
    return positions, velocities


def _candidates(
    model: mujoco.MjModel,
) -> tuple[list[_Candidate], Callable[[mujoco.MjData], np.ndarray]]:
    """The named candidates and a function ``MjData -> values`` that gives them in the same order."""
    positions, velocities = _joint_candidates(model)
    # Joints own consecutive qpos/qvel entries in joint order, so list position = qpos/qvel address.
    assert len(positions) == model.nq
    assert len(velocities) == model.nv
    scalar_joints = np.asarray(
        [
            model.jnt_qposadr[j]
            for j in range(model.njnt)
            if int(model.jnt_type[j]) in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
        ],
        dtype=np.intp,
    )
    trig = [
        _Candidate(f"{fn}_{positions[a].name}", f"{fn} of the {positions[a].description}")
        for fn in ("cos", "sin")
        for a in scalar_joints
    ]
    bodies = [
        _identifier(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}")
        for b in range(model.nbody)
    ]
    per_body = [
        _Candidate(f"{body}_{field}_{part}", f"{what} of body {body}, {part}{unit}")
        for field, parts, what, unit in (
            ("pos", ("x", "y", "z"), "world position", " (m, xpos)"),
            ("cfrc_ext", _SPATIAL, "external contact force", " (cfrc_ext)"),
            ("cvel", _SPATIAL, "centre-of-mass velocity", " (cvel)"),
            ("cinert", _INERTIA, "centre-of-mass inertia", " (cinert)"),
        )
        for body in bodies
        for part in parts
    ]
    actuator_forces = [
        _Candidate(
            f"{v.name.removesuffix('_vel')}_actuator_force", f"actuator force on dof {v.name}"
        )
        for v in velocities
    ]

    def values(data: mujoco.MjData) -> np.ndarray:
        angles = data.qpos[scalar_joints]
        return np.concatenate(
            [
                data.qpos,
                data.qvel,
                np.cos(angles),
                np.sin(angles),
                data.xpos.ravel(),
                data.cfrc_ext.ravel(),
                data.cvel.ravel(),
                data.cinert.ravel(),
                data.qfrc_actuator,
            ]
        )

    return positions + velocities + trig + per_body + actuator_forces, values


def is_mujoco_env(env: gym.Env[Any, Any]) -> bool:
    """Whether ``env`` simulates with MuJoCo (its unwrapped env holds an ``MjModel`` and ``MjData``)."""
    unwrapped = env.unwrapped
    return isinstance(getattr(unwrapped, "model", None), mujoco.MjModel) and isinstance(
        getattr(unwrapped, "data", None), mujoco.MjData
    )


def mujoco_observation_names(
    env: gym.Env[Any, Any], *, steps: int = SAMPLED_STEPS, seed: int = 0
) -> list[tuple[str, str] | None]:
    """For each observation component of a MuJoCo ``env``, ``(name, description)`` of the ``MjData`` quantity
    it equals on every sampled step, or None where none does.

    The env is reset and stepped with random actions (it is left in whatever state that reaches). Where several
    candidates fit (quantities that stayed zero), the one right after the previous component's match wins,
    since observations concatenate blocks of the state in order; otherwise the first in candidate order.
    """
    model, data = env.unwrapped.model, env.unwrapped.data  # type: ignore[attr-defined]  # a MujocoEnv
    candidates, values = _candidates(model)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    observed, state = [np.asarray(obs, dtype=np.float64)], [values(data)]
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()
        observed.append(np.asarray(obs, dtype=np.float64))
        state.append(values(data))
    obs_matrix, state_matrix = np.stack(observed), np.stack(state)
    exact, clipped = _fits(obs_matrix, state_matrix)
    moving = np.ptp(state_matrix, axis=0) > 1e-6 * np.maximum(np.abs(state_matrix).max(axis=0), 1.0)
    names: list[tuple[str, str] | None] = []
    chosen_by_component: dict[int, int] = {}
    used: set[int] = set()
    previous = -2
    for i in range(obs_matrix.shape[1]):
        bound = np.abs(obs_matrix[:, i]).max()
        chosen, note = _choose(exact[i], moving, used, previous), ""
        if chosen is None:
            chosen, note = (
                _choose(clipped[i], moving, used, previous),
                f", clipped to +-{bound:.3g}",
            )
        if chosen is None:
            names.append(None)
            previous = -2
            continue
        used.add(chosen)
        previous = chosen
        names.append((candidates[chosen].name, candidates[chosen].description + note))
        chosen_by_component[i] = chosen
    # Backwards through the same order: constant components just before a matched block (Reacher's target,
    # a contact force that stayed zero) take the candidates just before the block's first match.
    for i in range(obs_matrix.shape[1] - 2, -1, -1):
        after = chosen_by_component.get(i + 1)
        if names[i] is None and after is not None and after > 0:
            candidate = after - 1
            if exact[i][candidate] and candidate not in used:
                used.add(candidate)
                chosen_by_component[i] = candidate
                names[i] = (candidates[candidate].name, candidates[candidate].description)
    return names


def _choose(fits: np.ndarray, moving: np.ndarray, used: set[int], previous: int) -> int | None:
    """The candidate after ``previous`` when it fits; else the first fitting candidate that moved. A quantity
    that never moved fits any constant component, so it is trusted only in its block's order."""
    following = previous + 1
    if 0 <= following < len(fits) and fits[following] and following not in used:
        return following
    return next((int(c) for c in np.flatnonzero(fits & moving) if int(c) not in used), None)


def _fits(obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[obs_dim, candidates]`` masks: component i equals candidate c on every step, and equals it clipped
    to the component's own largest magnitude (Walker2d clips velocities to +-10, Ant contact forces to +-1)."""
    tolerance = 1e-6 * np.maximum(np.abs(obs), 1.0)[:, :, None]  # float32 observations allowed
    exact = np.all(np.abs(obs[:, :, None] - state[:, None, :]) <= tolerance, axis=0)
    bound = np.abs(obs).max(axis=0)[None, :, None]
    clipped = np.all(
        np.abs(obs[:, :, None] - np.clip(state[:, None, :], -bound, bound)) <= tolerance, axis=0
    )
    # Clipping must have happened for the clipped fit to say anything beyond the exact one, and a component
    # that never moved (bound 0 clips everything to it) says nothing.
    clipped &= np.any(np.abs(state[:, None, :]) > bound * (1 + 1e-6), axis=0)
    clipped &= (np.ptp(obs, axis=0) > 0)[:, None]
    return exact, clipped
