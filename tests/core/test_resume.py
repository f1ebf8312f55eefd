"""Resuming a run from a checkpoint: every learner state comes back, and the run ends where it was asked to."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
import torch

import core
from core.envs.registry import describe_env
from core.rl.checkpoint import load_training_state
from core.rl.trainer import transform_context

# One discrete and one continuous task, each method that keeps a learned state of its own.
CASES = [
    ("CartPole-v1", "ppo", ()),
    ("CartPole-v1", "implicit", (core.HelperSpec(name="lean", expression="-abs(obs[2])"),)),
    ("CartPole-v1", "dpba", (core.HelperSpec(name="lean", expression="-abs(obs[2])"),)),
    ("Pendulum-v1", "lirpg", ()),
    ("Pendulum-v1", "pbrs", (core.HelperSpec(name="torque", expression="-sum(action**2)"),)),
    ("Pendulum-v1", "bipars", (core.HelperSpec(name="torque", expression="-sum(action**2)"),)),
]
SMALL_PPO = {"num_envs": 2, "num_steps": 64, "num_minibatches": 2, "num_epochs": 2}
ITERATIONS = 4


def small_config(
    env_id: str, method: str, helpers: tuple[core.HelperSpec, ...], run_dir: Path
) -> core.TrainConfig:
    return core.make_train_config(
        env_id=env_id,
        method=method,
        total_steps=ITERATIONS * 128,
        seed=3,
        helpers=helpers,
        hyperparameters=SMALL_PPO,
        run_dir=str(run_dir),
        checkpoint_every_steps=128,
    )


def metric_steps(events: list[core.Event]) -> list[int]:
    return [e.env_steps for e in events if isinstance(e, core.Metrics)]


def assert_same(saved: Any, restored: Any, where: str = "state") -> None:
    """Nested dicts, lists and tensors equal value for value (the Adam moments included)."""
    if isinstance(saved, dict):
        assert set(saved) == set(restored), where
        for key in saved:
            assert_same(saved[key], restored[key], f"{where}.{key}")
    elif isinstance(saved, list | tuple):
        assert len(saved) == len(restored), where
        for i, (a, b) in enumerate(zip(saved, restored, strict=True)):
            assert_same(a, b, f"{where}[{i}]")
    elif isinstance(saved, torch.Tensor):
        assert torch.equal(saved, torch.as_tensor(restored)), where
    else:
        assert saved == restored, where


@pytest.mark.parametrize(("env_id", "method", "helpers"), CASES)
def test_a_resumed_run_continues_after_the_checkpoint_and_ends_at_the_requested_steps(
    tmp_path: Path, env_id: str, method: str, helpers: tuple[core.HelperSpec, ...]
) -> None:
    config = small_config(env_id, method, helpers, tmp_path / "first")
    first = list(core.train(config))
    checkpoints = [e for e in first if isinstance(e, core.CheckpointSaved)]
    assert [c.env_steps for c in checkpoints] == [128, 256, 384, 512]

    resumed_config = dataclasses.replace(config, run_dir=str(tmp_path / "resumed"))
    resumed = list(core.train(resumed_config, resume_from=checkpoints[1].path))
    # Iterations 3 and 4 only: no step before the checkpoint again, none missing, the same total.
    assert metric_steps(resumed) == [384, 512]
    assert [e.iteration for e in resumed if isinstance(e, core.Metrics)] == [3, 4]
    finished = resumed[-1]
    assert isinstance(finished, core.RunFinished) and finished.env_steps == config.total_steps

    # Resuming is reproducible: the same checkpoint gives the same run twice.
    again = list(
        core.train(
            dataclasses.replace(config, run_dir=str(tmp_path / "again")),
            resume_from=checkpoints[1].path,
        )
    )
    assert learning_values(again) == learning_values(resumed)


def learning_values(events: list[core.Event]) -> list[dict[str, float]]:
    """The Metrics events' values without the clock's."""
    return [
        {k: v for k, v in e.values.items() if not k.startswith("time/")}
        for e in events
        if isinstance(e, core.Metrics)
    ]


@pytest.mark.parametrize(("env_id", "method", "helpers"), CASES)
def test_the_transform_state_a_checkpoint_keeps_is_restored_whole(
    tmp_path: Path, env_id: str, method: str, helpers: tuple[core.HelperSpec, ...]
) -> None:
    config = small_config(env_id, method, helpers, tmp_path)
    events = list(core.train(dataclasses.replace(config, total_steps=256)))
    path = next(e.path for e in events if isinstance(e, core.CheckpointSaved))
    state = load_training_state(path, dataclasses.replace(config, total_steps=256))

    spec = core.get_method(method)
    method_config = config.method_config or spec.default_config()
    fresh = spec.make_transform(
        transform_context(config, describe_env(env_id), torch.device("cpu")), method_config
    )
    fresh.load_training_state(state["transform"])
    assert_same(state["transform"], fresh.training_state())


def test_a_checkpoint_of_another_run_is_refused_with_the_fields_that_differ(
    tmp_path: Path,
) -> None:
    config = small_config("CartPole-v1", "ppo", (), tmp_path)
    events = list(core.train(dataclasses.replace(config, total_steps=128)))
    path = next(e.path for e in events if isinstance(e, core.CheckpointSaved))
    other = dataclasses.replace(config, seed=4, total_steps=128)
    with pytest.raises(ValueError, match="different seed"):
        list(core.train(other, resume_from=path))


def test_a_checkpoint_loads_without_unpickling_code(tmp_path: Path) -> None:
    config = small_config("CartPole-v1", "implicit", CASES[1][2], tmp_path)
    events = list(core.train(dataclasses.replace(config, total_steps=128)))
    path = next(e.path for e in events if isinstance(e, core.CheckpointSaved))
    payload = torch.load(path, weights_only=True)
    assert payload["training_state"]["iteration"] == 1
