"""``rewardlab export``: a recorded run's learned reward as a bundle that loads and gives the same reward."""

from __future__ import annotations

import json
from importlib import metadata

import numpy as np
import pytest
import torch

import core
from app.cli import main

SMALL = ["--num-envs", "2", "--num-steps", "64", "--num-minibatches", "2", "--num-epochs", "2"]


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("export")
    db = folder / "runs.db"
    argv = [
        "train",
        "--env",
        "CartPole-v1",
        "--method",
        "implicit",
        "--steps",
        "1024",
        "--seed",
        "2",
    ]
    argv += ["--helper", "upright=-0.1 * (abs(theta) < 0.05)", "--out", str(folder / "run")]
    assert main([*argv, *SMALL, "--db", str(db)]) == 0
    return folder, db


def test_export_writes_a_bundle_that_loads_and_gives_the_checkpoints_reward(recorded_run, capsys):
    folder, db = recorded_run
    out = folder / "bundle"
    assert main(["export", "1", "--out", str(out), "--db", str(db)]) == 0
    assert "checkpoint at 1,024 env steps" in capsys.readouterr().out
    assert {p.name for p in out.iterdir()} >= {
        "shaped_reward.pt",
        "config.json",
        "normalizer.json",
        "versions.json",
        "README.md",
    }
    config = json.loads((out / "config.json").read_text())
    assert config["method"] == "implicit" and config["ppo"]["num_steps"] == 64  # the full config
    assert config["helpers"] == [{"name": "upright", "expression": "-0.1 * (abs(theta) < 0.05)"}]
    versions = json.loads((out / "versions.json").read_text())
    assert versions["torch"] == metadata.version("torch") and "gymnasium" in versions
    payload = torch.load(out / "shaped_reward.pt", weights_only=True)  # no code unpickled
    assert "training_state" not in payload
    assert 'core.load_shaped_reward("bundle")' in (out / "README.md").read_text()

    checkpoint = sorted((folder / "run" / "checkpoints").glob("step_*.pt"))[-1]
    rewards = []
    for source in (out, checkpoint):
        env = core.load_shaped_reward(source)
        env.reset(seed=4)
        rewards.append([env.step(step % 2)[1] for step in range(20)])
    np.testing.assert_array_equal(rewards[0], rewards[1])


def test_export_names_what_is_missing(recorded_run, capsys):
    folder, db = recorded_run
    with pytest.raises(SystemExit):
        main(["export", "7", "--out", str(folder / "x"), "--db", str(db)])
    assert "no run 7 in the store" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export", "1", "--checkpoint", "5", "--out", str(folder / "x"), "--db", str(db)])
    assert "no checkpoint at 5 env steps; it has: " in capsys.readouterr().err


def test_evaluate_prints_the_policys_primary_return(recorded_run, capsys):
    folder, db = recorded_run
    argv = ["evaluate", "1", "--episodes", "3", "--checkpoint", "best", "--db", str(db)]
    assert main(argv) == 0
    line = capsys.readouterr().out
    checkpoint = sorted((folder / "run" / "checkpoints").glob("step_*.pt"))[-1]
    expected = core.evaluate_policy(checkpoint, episodes=3)
    assert f"primary return {expected.mean:.1f} +- {expected.standard_error:.1f}" in line
    assert "3 episodes, deterministic" in line
    # CartPole's return is the episode's length: every episode lasted at least a few steps.
    assert all(r >= 8 for r in expected.returns) and len(expected.returns) == 3
