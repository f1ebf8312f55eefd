import os
import sqlite3
import subprocess
import sys

import pytest

from app.cli import build_parser, config_from_args, main
from core import METHODS


def test_train_help_lists_every_hyperparameter_with_its_docstring(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for spec in METHODS.values():
        for param in spec.hyperparameters():
            assert "--" + param.name.replace("_", "-") in out, param.name
            assert " ".join(param.doc.split()[:4]) in out, param.name


def test_flags_become_the_config():
    args = build_parser().parse_args(
        [
            "train",
            "--env",
            "Hopper-v5",
            "--steps",
            "5000",
            "--seed",
            "3",
            "--delay",
            "20",
            "--learning-rate",
            "1e-3",
            "--no-anneal-lr",
            "--hidden-sizes",
            "32,32",
            "--target-kl",
            "0.02",
            "--helper",
            "torque=0.25 - mean(abs(action))",
        ]
    )
    config = config_from_args(args)
    assert (config.env_id, config.total_steps, config.seed, config.delay) == (
        "Hopper-v5",
        5000,
        3,
        20,
    )
    assert config.ppo.learning_rate == 1e-3 and config.ppo.anneal_lr is False
    assert config.ppo.hidden_sizes == (32, 32) and config.ppo.target_kl == 0.02
    assert (
        config.helpers[0].name == "torque"
        and config.helpers[0].expression == "0.25 - mean(abs(action))"
    )


def test_bad_helper_flag_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--helper", "no-equals-sign"])
    assert exit_info.value.code == 2
    assert "NAME=EXPR" in capsys.readouterr().err


def test_console_script_trains_and_prints_a_summary(tmp_path):
    # Recorded into a database of the test's own: by default the CLI records into ./experiments.db, which in a
    # checkout is the designer's real one (the suite had been leaving this run in it).
    database = tmp_path / "experiments.db"
    env = {**os.environ, "REWARDLAB_DATABASE_URL": f"sqlite:///{database}"}
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "app",
            "train",
            "--env",
            "CartPole-v1",
            "--steps",
            "256",
            "--num-steps",
            "128",
            "--num-minibatches",
            "2",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
        env=env,
        cwd=tmp_path,
    )
    assert "finished ppo on CartPole-v1: 256 env steps" in result.stdout
    assert "steps/s" in result.stderr  # the live progress bar
    assert list((tmp_path / "checkpoints").glob("*.pt"))
    with sqlite3.connect(database) as connection:
        rows = connection.execute("SELECT source, status, env_steps FROM runs").fetchall()
    assert rows == [("cli", "finished", 256)]


def test_another_methods_hyperparameter_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--method", "ppo", "--solver", "cg", "--no-record"])
    assert exit_info.value.code == 2
    assert "unknown hyperparameter(s) for method 'ppo': solver" in capsys.readouterr().err


def test_the_summary_gives_each_helpers_verdict(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # --no-record keeps the metrics in a CSV here
    code = main(
        [
            "train",
            "--env",
            "CartPole-v1",
            "--method",
            "implicit",
            "--steps",
            "1024",
            "--num-steps",
            "128",
            "--num-minibatches",
            "2",
            "--helper",
            "constant=0.5",
            "--no-record",
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    # A helper that only rescales CartPole's reward keeps its weight exactly.
    assert "helper constant: keep (z +1.00, 95% interval [+1.00, +1.00], 100% confident)" in out


def _metric_rows(path):
    """metrics.csv without the wall-clock columns' values (they differ between two runs)."""
    import csv

    with open(path, newline="") as handle:
        return [row for row in csv.DictReader(handle) if not row["key"].startswith("time/")]


def test_a_runs_config_yaml_trains_the_same_run_again(tmp_path, capsys):
    first, second = tmp_path / "first", tmp_path / "second"
    common = ["--no-record", "--device", "cpu"]
    code = main(
        [
            "train",
            "--env",
            "CartPole-v1",
            "--method",
            "implicit",
            "--steps",
            "256",
            "--seed",
            "5",
            "--num-steps",
            "64",
            "--num-minibatches",
            "2",
            "--outer-learning-rate",
            "0.01",
            "--helper",
            "upright=-0.1 * (abs(theta) < 0.05)",
            "--out",
            str(first),
            *common,
        ]
    )
    assert code == 0
    code = main(["train", "--config", str(first / "config.yaml"), "--out", str(second), *common])
    assert code == 0
    rows = _metric_rows(first / "metrics.csv")
    assert len(rows) > 40
    assert _metric_rows(second / "metrics.csv") == rows
    again = config_from_args(
        build_parser().parse_args(["train", "--config", str(second / "config.yaml")])
    )
    assert again.ppo.num_steps == 64 and again.method_config.outer_learning_rate == 0.01
    assert again.helpers[0].name == "upright" and again.seed == 5


def test_config_refuses_run_settings_beside_it(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--config", str(tmp_path / "config.yaml"), "--seed", "2", "--gamma", "0.9"])
    assert exit_info.value.code == 2
    assert "sets the whole run; drop --seed, --gamma" in capsys.readouterr().err


def test_a_missing_gpu_is_a_usage_error_before_anything_trains(tmp_path, capsys, monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--device", "cuda", "--no-record", "--out", str(tmp_path / "run")])
    assert exit_info.value.code == 2
    assert "sees no CUDA GPU" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
