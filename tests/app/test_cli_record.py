"""``rewardlab train`` records its run in the store the service reads; ``rewardlab serve`` settings."""

import os
import signal
import subprocess
import sys
import threading

from app.cli import _settings, main

TINY_FLAGS = [
    "--env",
    "CartPole-v1",
    "--num-steps",
    "64",
    "--num-minibatches",
    "2",
    "--num-epochs",
    "2",
]


def test_a_cli_run_is_recorded_and_shows_in_the_api(
    tmp_path, settings, make_client, fake_runner, capsys
):
    db = tmp_path / "app.db"  # the database of the `settings` fixture
    assert main(["train", *TINY_FLAGS, "--steps", "128", "--db", str(db)]) == 0
    assert "(run 1 in sqlite:///" in capsys.readouterr().out
    client = make_client(settings, runner=fake_runner)
    (run,) = client.get("/api/runs").json()["data"]
    assert run["source"] == "cli" and run["status"] == "finished"
    assert run["env_steps"] == 128 and run["iteration"] == 2 and run["worker_pid"] is None
    assert run["config"] == {"num_steps": 64, "num_epochs": 2, "num_minibatches": 2}
    assert run["tags"] == ["cli"]
    series = client.get(f"/api/runs/{run['id']}/metrics").json()["series"]
    assert series["train/value_loss"]["steps"] == [64, 128]


def test_no_record_leaves_no_store(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["train", *TINY_FLAGS, "--steps", "64", "--no-record"]) == 0
    assert not (tmp_path / "experiments.db").exists()
    # ... but the metrics are kept: a long CSV in the working folder.
    (metrics,) = tmp_path.glob("rewardlab-metrics-*.csv")
    rows = metrics.read_text().splitlines()
    assert rows[0] == "env_steps,key,value"
    assert any(row.startswith("64,train/value_loss,") for row in rows)


def test_the_store_defaults_to_rewardlab_db(tmp_path, monkeypatch):
    monkeypatch.setenv("REWARDLAB_DB", str(tmp_path / "from-env.db"))
    monkeypatch.delenv("REWARDLAB_DATABASE_URL", raising=False)
    assert main(["train", *TINY_FLAGS, "--steps", "64"]) == 0
    assert (tmp_path / "from-env.db").exists()


def test_a_db_flag_beats_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("REWARDLAB_DATABASE_URL", "sqlite:///elsewhere.db")
    monkeypatch.setenv("REWARDLAB_PORT", "9000")
    settings = _settings(db=str(tmp_path / "flag.db"), port=None)
    assert settings.database_url == f"sqlite:///{tmp_path / 'flag.db'}"
    assert settings.port == 9000
    assert _settings(db=None).database_url == "sqlite:///elsewhere.db"


def test_a_cli_run_stops_when_cancelled_from_the_service(
    tmp_path, settings, make_client, fake_runner, poll, capsys
):
    client = make_client(settings, runner=fake_runner)
    outcome = {}
    trainer = threading.Thread(
        target=lambda: outcome.setdefault(
            "code",
            main(["train", *TINY_FLAGS, "--steps", "10000000", "--db", str(tmp_path / "app.db")]),
        )
    )
    trainer.start()
    run_id = poll(lambda: _running_cli_run(client), timeout=120)
    client.post(f"/api/runs/{run_id}/cancel")
    trainer.join(timeout=15)
    assert not trainer.is_alive()
    assert outcome["code"] == 1
    run = client.get(f"/api/runs/{run_id}").json()
    assert run["status"] == "cancelled" and "cancelled from the service" in run["error"]


def test_a_killed_cli_run_is_marked_failed_by_the_running_service(
    tmp_path, make_settings, make_client, poll
):
    settings = make_settings()
    client = make_client(settings)  # the real runner sweeps for runs without a live worker
    cli = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "app",
            "train",
            *TINY_FLAGS,
            "--steps",
            "10000000",
            "--db",
            str(tmp_path / "app.db"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "REWARDLAB_HEARTBEAT_INTERVAL_S": "0.5"},
    )
    try:
        run_id = poll(lambda: _running_cli_run(client), timeout=120)
        cli.send_signal(signal.SIGKILL)
        cli.wait(timeout=5)
    finally:
        if cli.poll() is None:
            cli.kill()
            cli.wait()
    run = poll(lambda: _ended(client, run_id), timeout=10)
    assert run["status"] == "failed"
    assert f"pid {cli.pid}" in run["error"]


def _running_cli_run(client):
    runs = client.get("/api/runs", params={"status": "running"}).json()["data"]
    return runs[0]["id"] if runs and runs[0]["env_steps"] > 0 else None


def _ended(client, run_id):
    run = client.get(f"/api/runs/{run_id}").json()
    return run if run["status"] != "running" else None
