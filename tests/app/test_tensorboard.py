"""TensorBoard files of a run, live from ``rewardlab train`` and exported from the store, read back with
TensorBoard's own reader."""

from __future__ import annotations

import pytest
from sqlalchemy.orm import Session
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from app.cli import main
from app.db.crud.metrics import read_metric_series
from app.db.engine import make_engine

FLAGS = ["--env", "CartPole-v1", "--method", "naive", "--steps", "512", "--seed", "1"]
FLAGS += ["--num-envs", "2", "--num-steps", "64", "--num-minibatches", "2", "--num-epochs", "2"]
FLAGS += ["--helper", "upright=-0.1 * (abs(theta) < 0.05)"]


def scalars(logdir) -> dict[str, list[tuple[int, float]]]:
    reader = EventAccumulator(str(logdir), size_guidance={"scalars": 0})
    reader.Reload()
    return {
        tag: [(e.step, e.value) for e in reader.Scalars(tag)] for tag in reader.Tags()["scalars"]
    }


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tb")
    db = folder / "runs.db"
    assert main(["train", *FLAGS, "--db", str(db), "--tensorboard", str(folder / "live")]) == 0
    engine = make_engine(f"sqlite:///{db}", pool_size=1)
    with Session(engine) as session:
        series = read_metric_series(session=session, run_id=1)
    engine.dispose()
    return folder, db, series


def test_train_writes_tensorboard_files_live_with_sb3s_key_names(trained):
    folder, _, series = trained
    live = scalars(folder / "live")
    for sb3_key in ("rollout/ep_rew_mean", "rollout/ep_len_mean", "time/fps", "train/value_loss"):
        assert sb3_key in live, sorted(live)
    assert "train/entropy_loss" in live and "train/policy_gradient_loss" in live
    # Values are the run's own: the stored series, step for step (float32 in the event file).
    steps, returns = series["rollout/episode_return"]
    assert [s for s, _ in live["rollout/ep_rew_mean"]] == steps
    assert [v for _, v in live["rollout/ep_rew_mean"]] == pytest.approx(returns, rel=1e-6)
    entropy = series["train/entropy"][1]
    assert [v for _, v in live["train/entropy_loss"]] == pytest.approx(
        [-e for e in entropy], rel=1e-6
    )
    assert len(live["episode/return"]) == len(series["episode/return"][0]) > 0


def test_export_writes_a_stored_runs_metrics_as_the_live_files_do(trained, capsys):
    folder, db, _ = trained
    out = folder / "exported"
    assert main(["export", "1", "--tensorboard", str(out), "--db", str(db)]) == 0
    assert "view them: tensorboard --logdir" in capsys.readouterr().out
    exported, live = scalars(out), scalars(folder / "live")
    assert set(exported) == set(live)
    for tag, points in live.items():
        assert [s for s, _ in exported[tag]] == [s for s, _ in points], tag
        assert [v for _, v in exported[tag]] == pytest.approx([v for _, v in points], rel=1e-6), tag


def test_export_asks_what_to_export(trained, capsys):
    _, db, _ = trained
    with pytest.raises(SystemExit):
        main(["export", "1", "--db", str(db)])
    assert "--out DIR (the reward bundle), --tensorboard DIR, or both" in capsys.readouterr().err


def test_episodes_reported_early_are_written_like_those_of_their_iteration(
    tmp_path, make_tiny_config
):
    """core.train with early episode reports, into core's writer, read back by TensorBoard's own reader:
    every episode once, as a run without early reports writes them."""
    import core

    config = make_tiny_config(total_steps=256)
    for name, interval in (("plain", None), ("early", 0.0)):
        writer = core.TensorBoardWriter(tmp_path / name)
        for event in core.train(config, episode_report_interval_s=interval):
            writer.write(event)
        writer.close()
    plain, early = scalars(tmp_path / "plain"), scalars(tmp_path / "early")
    assert plain["episode/return"] and early["episode/return"] == plain["episode/return"]
    assert early["episode/length"] == plain["episode/length"]
