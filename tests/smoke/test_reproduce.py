"""The reproduction on a tiny budget: configs, a resumable run, and the CSV, PNG and table it writes."""

import csv
import subprocess
import sys

import pytest

from core import EXPERIMENTS, reproduction_configs, run_reproduction, write_report
from core.reproduce.experiments import reproduction_runs
from core.reproduce.report import final_return
from core.reproduce.runner import finished_run_csv, read_episodes, run_csv_path

TINY_PPO = {"num_envs": 1, "num_steps": 64, "num_minibatches": 2, "num_epochs": 1}


def test_every_experiment_defines_valid_configs():
    for name, experiment in EXPERIMENTS.items():
        configs = reproduction_configs(name, seeds=2, steps=1000)
        assert len(configs) == 2 * len(experiment.env_ids) * len(experiment.methods)
        labels = [label for label, _ in configs]
        assert len(set(labels)) == len(labels)
        for label, config in configs:
            assert config.total_steps == 1000 and config.delay == experiment.delay
            assert bool(config.helpers) == bool(experiment.helper_presets), label


def test_delayed_experiment_runs_both_variants_of_lirpg_and_ours():
    configs = dict(reproduction_configs("mujoco-delayed", seeds=1, steps=1000))
    lirpg_in = configs["mujoco-delayed/Hopper-v5/lirpg_in/seed1"]
    ours_in = configs["mujoco-delayed/Hopper-v5/implicit_in/seed1"]
    assert lirpg_in.method_config.lirpg_variant == "intrinsic_only"
    assert ours_in.method_config.mode == "intrinsic_only"


def test_tiny_reproduction_writes_csv_png_and_table_and_resumes(tmp_path):
    experiment = EXPERIMENTS["cartpole-harmful"]
    progress = list(
        run_reproduction(experiment, out_dir=tmp_path, seeds=1, steps=128, ppo_overrides=TINY_PPO)
    )
    finished = [p for p in progress if p.status == "finished"]
    assert len(finished) == len(experiment.env_ids) * len(experiment.methods)
    files = write_report(experiment, out_dir=tmp_path, seeds=1, steps=128)
    assert files.missing_runs == 0
    with files.curves_csv.open() as handle:
        rows = list(csv.DictReader(handle))
    assert {r["method"] for r in rows} == {m.label for m in experiment.methods}
    assert {r["env_id"] for r in rows} == set(experiment.env_ids)
    for figure in files.figures:
        assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = files.table.read_text()
    for variant in experiment.methods:
        assert f"| {variant.label} |" in table
    # Each run's own final return, method by seed, as computed from its episodes file.
    for env_id in experiment.env_ids:
        section = table.split(f"## {env_id}")[1].split("## ")[0]
        per_seed = section.split("Final return of each run:")[1]
        assert "| method | seed 1 |" in per_seed
        for run in reproduction_runs(experiment, seeds=1, steps=128, env_ids=[env_id]):
            episodes = read_episodes(finished_run_csv(tmp_path, experiment, run))
            assert f"| {run.method_label} | {final_return(episodes, 128):.1f} |" in per_seed
    # Resume: a second pass trains nothing; a deleted run CSV is retrained alone.
    assert {
        p.status for p in run_reproduction(experiment, out_dir=tmp_path, seeds=1, steps=128)
    } == {"skipped"}
    run = reproduction_runs(experiment, seeds=1, steps=128)[3]
    run_csv_path(tmp_path, experiment, run).unlink()
    again = list(
        run_reproduction(experiment, out_dir=tmp_path, seeds=1, steps=128, ppo_overrides=TINY_PPO)
    )
    assert [p.run.label for p in again if p.status == "finished"] == [run.label]


@pytest.mark.parametrize("experiment", ["cartpole-random"])
def test_reproduce_command_writes_the_report(tmp_path, experiment):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "app",
            "reproduce",
            experiment,
            "--seeds",
            "1",
            "--steps",
            "256",
            "--out",
            str(tmp_path),
            "--task",
            "ContinuousCartPole-v0",
            "--db",
            str(tmp_path / "store.db"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    root = tmp_path / experiment
    assert (root / "curves.csv").exists() and (root / "results.md").exists()
    assert [p.name for p in root.glob("*.png")] == ["ContinuousCartPole-v0.png"]
    assert "table:" in result.stdout and "step" in result.stderr  # the progress bar
    # Every run is in the run store the dashboard reads, finished, tagged with the experiment and method.
    from sqlalchemy.orm import Session

    from app.db.crud.runs import read_runs
    from app.db.engine import make_engine

    engine = make_engine(f"sqlite:///{tmp_path / 'store.db'}")
    with Session(engine) as session:
        runs, count = read_runs(session=session, tag=experiment)
        assert count == 5
        assert {run.status for run in runs} == {"finished"}
        assert {run.method for run in runs} == {"ppo", "naive", "dpba", "bipars", "implicit"}
    engine.dispose()


def test_report_math_on_hand_computed_curves():
    import numpy as np

    from core import Episode
    from core.reproduce.report import (
        curve_mean_and_standard_error,
        curve_on_grid,
        final_return,
        moving_average,
    )

    np.testing.assert_allclose(
        moving_average(np.array([1.0, 3.0, 5.0, 7.0]), window=2), [1, 2, 4, 6]
    )
    episodes = [
        Episode(env_steps=10, episode_return=1.0, length=10),
        Episode(env_steps=30, episode_return=3.0, length=20),
    ]
    np.testing.assert_allclose(
        curve_on_grid(episodes, np.array([5.0, 10.0, 29.0, 40.0])), [np.nan, 1, 1, 2]
    )
    assert (
        final_return(episodes, budget=32) == 3.0
    )  # only the episode ending after 90 % of 32 steps
    mean, error = curve_mean_and_standard_error(
        np.array([[np.nan, 1.0, 2.0], [np.nan, np.nan, 4.0]])
    )
    np.testing.assert_allclose(mean, [np.nan, 1.0, 3.0])
    np.testing.assert_allclose(error, [0.0, 0.0, 1.0])  # std([2, 4]) / sqrt(2)


def test_the_z_table_gives_each_seeds_evidence_t_and_their_pooled_t():
    from core.reproduce.report import EVIDENCE_KEY, HELPER_WEIGHT_KEY, _evidence_cell

    # dJ/dz̄ = 1, 2, 4, 7, 11: t = 10.67 (tests/core/test_verdict.py); two such seeds pool to 2 · 10.67 / √2.
    # A seed too short to measure shows –, and a method without dJ/dz̄ shows – alone.
    run = [(2048 * (i + 1), EVIDENCE_KEY, float(g)) for i, g in enumerate([1, 2, 4, 7, 11])]
    short = [(2048, EVIDENCE_KEY, 1.0)]
    assert _evidence_cell([run, run, short]) == "+10.7 +10.7 – (+15.1)"
    assert _evidence_cell([[(2048, HELPER_WEIGHT_KEY, 1.0)]]) == "–"
    # Past ±100 (evidence against steps of none at all) in two significant figures.
    burst = [(2048 * (i + 1), EVIDENCE_KEY, g) for i, g in enumerate([-1.0, 0.0, 1e-9, 0.0, -1e-9])]
    cell = _evidence_cell([burst])
    assert cell.startswith("-") and "e+" in cell


def test_a_reproduction_can_be_restricted_to_some_tasks(tmp_path):
    experiment = EXPERIMENTS["mujoco-delayed"]
    runs = reproduction_runs(experiment, seeds=1, steps=64, env_ids=["Hopper-v5"])
    assert {r.env_id for r in runs} == {"Hopper-v5"} and len(runs) == len(experiment.methods)
    with pytest.raises(ValueError, match="no task"):
        reproduction_runs(experiment, seeds=1, steps=64, env_ids=["CartPole-v1"])


BLOCK_DATABASE_PACKAGES = """
import runpy, sys
BLOCKED = {"sqlalchemy", "alembic", "fastapi", "uvicorn", "pydantic", "httpx", "viser", "mjviser"}
class Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is not installed here")
sys.meta_path.insert(0, Blocker())
sys.argv = ["app", *sys.argv[1:]]
runpy.run_module("app", run_name="__main__")
"""


def test_reproduce_without_recording_needs_no_service_package(tmp_path):
    """benchmarks/device_grid.sh runs reproductions on a machine that has core's packages only."""
    command = [sys.executable, "-c", BLOCK_DATABASE_PACKAGES, "reproduce", "cartpole-random"]
    options = ["--seeds", "1", "--steps", "256", "--task", "ContinuousCartPole-v0"]
    result = subprocess.run(
        [*command, *options, "--out", str(tmp_path), "--no-record"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert (tmp_path / "cartpole-random" / "results.md").exists()
    # The blocker is real: recording, which needs the database, fails under it.
    recorded = subprocess.run(
        [*command, *options, "--out", str(tmp_path / "recorded"), "--db", str(tmp_path / "s.db")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert recorded.returncode != 0 and "is not installed here" in recorded.stderr
