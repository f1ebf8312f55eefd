"""``rewardlab sweep FILE``: against a real service on a loopback socket."""

from __future__ import annotations

import json
import socket

import pytest

from app.cli import main
from tests.service_fixtures import TINY_CONFIG

SWEEP_YAML = """\
# two methods x two seeds of a tiny CartPole run
name: cli-sweep
env: CartPole-v1
total_steps: 256
config: {num_steps: 64, num_minibatches: 2, num_epochs: 2}
grid:
  method: [ppo, naive]
  helpers:
    harmful: [{name: harmful, expression: "-0.1*(abs(theta)<0.05)"}]
  seed: [1, 2]
"""


def test_dry_run_lists_the_runs_without_a_service(tmp_path, capsys):
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP_YAML)
    assert main(["sweep", str(path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "4 runs over method x helpers x seed" in out
    assert "CartPole-v1 naive seed 2: method=naive, helpers=harmful, seed=2" in out


def test_dry_run_reports_a_bad_expression_with_its_place(tmp_path, capsys):
    path = tmp_path / "sweep.json"
    body = {
        "name": "bad",
        "env": "CartPole-v1",
        "method": "naive",
        "grid": {"helpers": {"typo": [{"name": "h", "expression": "abs(thetx)"}]}},
    }
    path.write_text(json.dumps(body))
    assert main(["sweep", str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "grid.helpers.typo.0.expression: unknown name 'thetx'" in err
    assert "(characters 4-9)" in err


def test_a_file_that_is_not_a_mapping_is_a_usage_error(tmp_path, capsys):
    path = tmp_path / "sweep.yaml"
    path.write_text("- just\n- a list\n")
    with pytest.raises(SystemExit) as exited:
        main(["sweep", str(path)])
    assert exited.value.code == 2
    assert "must be a mapping" in capsys.readouterr().err


def test_submit_prints_the_sweep_and_its_compare_page(tmp_path, capsys, live_server, fake_runner):
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP_YAML)
    assert main(["sweep", str(path), "--url", live_server.url]) == 0
    out = capsys.readouterr().out
    assert "sweep 1 (cli-sweep): 4 runs queued, runs 1-4" in out
    assert f"compare: {live_server.url}/#/compare?sweep=1" in out
    assert fake_runner.started == [1, 2, 3, 4]


def test_a_refused_sweep_prints_the_services_errors(tmp_path, capsys, live_server):
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP_YAML.replace("theta)", "thetaa)"))
    assert main(["sweep", str(path), "--url", live_server.url]) == 2
    err = capsys.readouterr().err
    assert "HTTP 422" in err and "grid.helpers.harmful.0.expression" in err


def test_an_unreachable_service_says_how_to_start_one(tmp_path, capsys):
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP_YAML)
    assert main(["sweep", str(path), "--url", f"http://127.0.0.1:{port}"]) == 2
    assert "rewardlab serve" in capsys.readouterr().err


def test_a_sweep_trains_on_the_local_backend_max_workers_at_a_time(
    tmp_path, capsys, make_settings, make_live_server
):
    """Four real runs through the local launcher with two slots: all finish with metrics, never more than
    two train at once, and --wait prints the summary grouped by method with seeds collapsed."""
    path = tmp_path / "sweep.yaml"
    path.write_text(
        SWEEP_YAML.replace(
            "{num_steps: 64, num_minibatches: 2, num_epochs: 2}", json.dumps(TINY_CONFIG)
        )
    )
    settings = make_settings(max_workers=2)
    with make_live_server(settings, None) as server:
        code = main(["sweep", str(path), "--url", server.url, "--wait", "--poll-interval", "0.2"])
        out = capsys.readouterr().out
        import httpx

        runs = httpx.get(f"{server.url}/api/runs", params={"sweep": 1, "sort": "id"}).json()["data"]
        series = [
            httpx.get(
                f"{server.url}/api/runs/{r['id']}/metrics", params={"keys": "train/value_loss"}
            ).json()["series"]["train/value_loss"]["steps"]
            for r in runs
        ]
    assert code == 0, out
    assert [r["status"] for r in runs] == ["finished"] * 4
    assert all(len(steps) == 4 for steps in series)  # 256 steps / 64 per iteration
    intervals = [(r["started_at"], r["finished_at"]) for r in runs]
    for start, _ in intervals:
        overlapping = sum(1 for s, f in intervals if s <= start < f)
        assert overlapping <= 2
    assert "method=ppo, helpers=harmful:" in out and "method=naive, helpers=harmful:" in out
    assert "n=2" in out
