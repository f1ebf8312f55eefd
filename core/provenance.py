"""What produced a run: the package versions and, in a git checkout, the commit of RewardLab's source."""

from __future__ import annotations

import functools
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

import torch
import yaml

from core.config import TrainConfig, config_to_dict
from core.device import describe_device

PACKAGES = ("rewardlab", "torch", "gymnasium", "mujoco", "numpy")
"""The packages a run's numbers depend on."""


def package_versions() -> dict[str, str]:
    """The versions that produced a file: rewardlab, Python and the packages its numbers depend on."""
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


@functools.cache
def git_commit() -> str | None:
    """The commit of the git checkout RewardLab runs from, ``+dirty`` when it has uncommitted changes to
    tracked files; None for an installed wheel or without git."""
    source = Path(__file__).resolve().parent.parent
    if not (source / ".git").exists():
        return None
    try:
        commit = subprocess.run(
            ["git", "-C", str(source), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        changed = subprocess.run(
            ["git", "-C", str(source), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{commit}+dirty" if changed else commit


def run_provenance(device: torch.device) -> dict[str, Any]:
    """Versions, git commit and the device a run trained on, as ``config.yaml`` and the run store keep them."""
    return {
        "versions": package_versions(),
        "git_commit": git_commit(),
        "device": describe_device(device),
        "torch_cuda": torch.version.cuda,
    }


RUN_CONFIG_FILE = "config.yaml"
"""Beside a run's checkpoints: its whole config and provenance, enough to train it again."""


def write_run_config(run_dir: str | Path, config: TrainConfig, provenance: dict[str, Any]) -> Path:
    """Write ``run_dir/config.yaml``: every field of ``config`` (``core.config_to_dict``) and ``provenance``."""
    path = Path(run_dir) / RUN_CONFIG_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(
        {"config": config_to_dict(config), "provenance": provenance},
        sort_keys=False,
        default_flow_style=None,
    )
    temporary = path.with_suffix(".yaml.tmp")
    temporary.write_text(
        "# Written by RewardLab when the run started. Train it again: rewardlab train --config this-file\n"
        + text
    )
    temporary.replace(path)
    return path


def read_run_config(path: str | Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """The config (``core.config_to_dict``'s form) and the provenance of a ``config.yaml``.

    Raises:
        ValueError: the file cannot be read or is not a run's config.yaml.
    """
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as error:
        raise ValueError(f"cannot read {path}: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise ValueError(f"{path} is not valid YAML: {error}") from None
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
        raise ValueError(f"{path}: not a run's config.yaml (no 'config' mapping)")
    return data["config"], data.get("provenance") or {}
