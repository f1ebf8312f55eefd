"""A reproduction's run files: gzipped CSV, reproducible to the byte, and plain CSVs of older runs still count."""

import csv
import gzip

from core import EXPERIMENTS
from core.events import Episode
from core.reproduce.experiments import reproduction_runs
from core.reproduce.runner import (
    finished_run_csv,
    metrics_csv_path,
    read_episodes,
    read_metrics,
    run_csv_path,
    run_reproduction,
    write_episodes,
    write_metrics,
)

EPISODES = [
    Episode(env_steps=128, episode_return=-3.25, length=17),
    Episode(env_steps=256, episode_return=0.1 + 0.2, length=200),
]
METRICS = [(128, "shaping/z/h", 0.5), (256, "shaping/z/h", -1.0 / 3.0)]


def test_episodes_and_metrics_round_trip_through_gzip_exactly(tmp_path):
    path = tmp_path / "runs" / "task__m__seed1__256steps.csv.gz"
    write_episodes(path, EPISODES)
    write_metrics(metrics_csv_path(path), METRICS)
    assert metrics_csv_path(path).name == "task__m__seed1__256steps.metrics.csv.gz"
    assert read_episodes(path) == EPISODES  # repr() of a float reads back as the same float
    assert read_metrics(metrics_csv_path(path)) == METRICS
    for written in (path, metrics_csv_path(path)):
        assert written.read_bytes()[:2] == b"\x1f\x8b"  # gzip's magic number
    with gzip.open(path, "rt", newline="") as handle:
        assert next(csv.reader(handle)) == ["env_steps", "episode_return", "episode_length"]
    assert sorted(p.name for p in path.parent.iterdir()) == [
        "task__m__seed1__256steps.csv.gz",
        "task__m__seed1__256steps.metrics.csv.gz",
    ]  # no temporary file left behind


def test_the_same_rows_give_the_same_bytes(tmp_path):
    first, second = tmp_path / "a" / "run.csv.gz", tmp_path / "b" / "run.csv.gz"
    write_episodes(first, EPISODES)
    write_episodes(second, EPISODES)
    assert first.read_bytes() == second.read_bytes()  # no time stamp, no file name in the header


def test_plain_csv_of_an_older_run_is_read_and_counts_as_finished(tmp_path):
    experiment = EXPERIMENTS["cartpole-harmful"]
    run = reproduction_runs(experiment, seeds=1, steps=128)[0]
    assert finished_run_csv(tmp_path, experiment, run) is None
    plain = run_csv_path(tmp_path, experiment, run).with_suffix("")
    assert plain.name.endswith("steps.csv")
    write_episodes(plain, EPISODES)
    write_metrics(metrics_csv_path(plain), METRICS)
    assert plain.read_bytes().startswith(b"env_steps,episode_return,episode_length")
    assert metrics_csv_path(plain).name.endswith("steps.metrics.csv")
    assert finished_run_csv(tmp_path, experiment, run) == plain
    assert read_episodes(plain) == EPISODES
    assert read_metrics(metrics_csv_path(plain)) == METRICS
    progress = run_reproduction(experiment, out_dir=tmp_path, seeds=1, steps=128)
    first = next(progress)
    progress.close()
    assert first.run == run and first.status == "skipped"
