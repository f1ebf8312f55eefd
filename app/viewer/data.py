"""A rollout as files: ``rollout.npz`` (per-frame and per-step arrays), ``rollout.json`` (the rest), and
``recording.viser`` (written next to them by the rollout job).

The worker process computes a :class:`core.PolicyRollout` and saves it here; the API process loads it into
the viewer. Nothing in this module needs viser.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from core import PolicyRollout

DATA_FILE = "rollout.npz"
META_FILE = "rollout.json"
RECORDING_FILE = "recording.viser"

_ARRAYS = (
    "state",
    "body_positions",
    "body_quaternions_wxyz",
    "primary_reward",
    "true_reward",
    "helper_rewards",
    "shaped_reward",
)
_OPTIONAL_ARRAYS = ("helper_weights", "bonus", "frames")


_META = (
    "env_id",
    "method",
    "seed",
    "checkpoint_env_steps",
    "frame_dt",
    "helper_names",
    "scene",
    "body_names",
)


def save_rollout(rollout: PolicyRollout, folder: Path) -> None:
    """Write ``rollout.npz`` (arrays) and ``rollout.json`` (the rest, plus num_steps and episode_return)."""
    folder.mkdir(parents=True, exist_ok=True)
    arrays = {name: getattr(rollout, name) for name in _ARRAYS}
    arrays |= {n: getattr(rollout, n) for n in _OPTIONAL_ARRAYS if getattr(rollout, n) is not None}
    np.savez_compressed(folder / DATA_FILE, **arrays)
    meta: dict[str, Any] = {name: getattr(rollout, name) for name in _META}
    meta |= {
        "helper_names": list(rollout.helper_names),
        "body_names": list(rollout.body_names),
        "num_steps": rollout.num_steps,
        "episode_return": rollout.episode_return,
    }
    (folder / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")


def load_rollout(folder: Path) -> PolicyRollout:
    """Read back what :func:`save_rollout` wrote."""
    meta = json.loads((folder / META_FILE).read_text())
    with np.load(folder / DATA_FILE) as npz:
        arrays: dict[str, Any] = {name: npz[name] for name in _ARRAYS}
        optional: dict[str, Any] = {
            n: (npz[n] if n in npz.files else None) for n in _OPTIONAL_ARRAYS
        }
    return PolicyRollout(
        env_id=meta["env_id"],
        method=meta["method"],
        seed=int(meta["seed"]),
        checkpoint_env_steps=int(meta["checkpoint_env_steps"]),
        frame_dt=float(meta["frame_dt"]),
        helper_names=tuple(meta["helper_names"]),
        # Rollouts saved before frames existed were MuJoCo (bodies) or CartPole.
        scene=meta.get("scene", "mujoco" if meta["body_names"] else "cartpole"),
        body_names=tuple(meta["body_names"]),
        **arrays,
        **optional,
    )
