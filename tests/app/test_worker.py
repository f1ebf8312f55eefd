"""The real runner: runs train in spawned worker processes, and faults stay contained.

Each spawned worker imports torch (about 1.5 s), so these tests keep runs tiny and overlap them.
"""

import dataclasses
import os
import signal
import time

import pytest
import torch
from sqlalchemy import func, select
from sqlalchemy.orm import Session

import core
from app.config import Settings
from app.db.engine import make_engine
from app.db.models import MetricPoint
from app.main import create_app
from app.run_config import build_train_config
from app.worker.recovery import pid_alive
from tests.service_fixtures import fresh_store_url, run_body, submit

# Waits on real worker processes, generous enough for the suite beside a training run on every core: a
# condition is polled, so an idle machine never waits this long.
STARTS_WITHIN_S = 120
EXITS_WITHIN_S = 120
CANCELLED_WITHIN_S = 60

pytestmark = pytest.mark.all_stores


def in_process_metrics(body, tmp_path):
    """What core.train yields for the same run, in this process: {key: (steps, values)} and the episodes."""
    config = build_train_config(
        env=body["env"],
        method=body["method"],
        helpers=[(h["name"], h["expression"]) for h in body.get("helpers", [])],
        total_steps=body["total_steps"],
        seed=body["seed"],
        delay=body.get("delay", 0),
        config=body["config"],
        run_dir=str(tmp_path / "in-process"),
    )
    series: dict[str, tuple[list, list]] = {}
    episodes: list[tuple[int, float]] = []
    for event in core.train(config):
        if isinstance(event, core.Metrics):
            for key, value in event.values.items():
                steps, values = series.setdefault(key, ([], []))
                steps.append(event.env_steps)
                values.append(value)
            episodes += [(e.env_steps, e.episode_return) for e in event.episodes]
    return series, episodes


def without_time(series):
    return {key: points for key, points in series.items() if not key.startswith("time/")}


def stored_series(client, run_id):
    body = client.get(f"/api/runs/{run_id}/metrics").json()["series"]
    episodes = body.pop("episode/return")
    body.pop("episode/length")
    return {k: (v["steps"], v["values"]) for k, v in body.items()}, list(
        zip(episodes["steps"], episodes["values"], strict=True)
    )


@pytest.fixture
def real_client(make_settings, make_client):
    def make(**overrides):
        return make_client(make_settings(**overrides))

    return make


def wait_for(client, run_id, statuses, timeout=60):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        run = client.get(f"/api/runs/{run_id}").json()
        if run["status"] in statuses:
            return run
        time.sleep(0.05)
    raise AssertionError(f"run {run_id} did not reach {statuses}: {run}")


BATCH_BODIES = {
    "harmful": run_body(helpers=[{"name": "upright", "expression": "-0.1 * (abs(theta) < 0.05)"}]),
    # log of a negative angle is NaN on about half the steps: accepted (some steps are finite); core replaces
    # the NaNs by 0 and counts them.
    "nan": run_body(seed=2, helpers=[{"name": "risky", "expression": "log(theta)"}]),
    "queued": run_body(seed=3, method="ppo", total_steps=128),
    "cancelled": run_body(seed=4),
}


@pytest.fixture(scope="module")
def batch(tmp_path_factory, store, request):
    """One service with two worker slots (the default, for two cores) and four runs submitted at once: two
    train together, the third waits for a slot, the fourth is cancelled while queued. Several tests read the
    outcome, because every worker process costs a torch import."""
    from fastapi.testclient import TestClient  # imported (warning silenced) by conftest already

    root = tmp_path_factory.mktemp("batch")
    settings = Settings(
        host="127.0.0.1",
        database_url=fresh_store_url(request, store, root),
        artifact_root=root / "runs",
        token=None,
        max_workers=2,
        heartbeat_interval_s=0.5,
        scheduler_tick_s=0.1,
        worker_niceness=0,
    )
    with TestClient(create_app(settings)) as client:
        ids = {name: submit(client, **body) for name, body in BATCH_BODIES.items()}
        cancelled_while_queued = client.post(f"/api/runs/{ids['cancelled']}/cancel").json()
        queued_while_full = client.get(f"/api/runs/{ids['queued']}").json()
        runs = {
            name: wait_for(client, run_id, {"finished", "failed", "cancelled"})
            for name, run_id in ids.items()
        }
        metrics = {
            name: stored_series(client, run_id)
            for name, run_id in ids.items()
            if name != "cancelled"
        }
        raw_counts = {}
        engine = make_engine(settings.database_url)
        with Session(engine) as session:
            for name, run_id in ids.items():
                raw_counts[name] = session.scalar(
                    select(func.count()).where(MetricPoint.run_id == run_id)
                )
        engine.dispose()
        health = client.get("/api/health").json()
    return {
        "root": root,
        "runs": runs,
        "metrics": metrics,
        "raw_counts": raw_counts,
        "cancelled_while_queued": cancelled_while_queued,
        "queued_while_full": queued_while_full,
        "health": health,
    }


def test_a_run_trains_in_a_worker_to_finished_with_the_metrics_core_yields(batch, tmp_path):
    run = batch["runs"]["harmful"]
    assert run["status"] == "finished", run
    assert run["env_steps"] == 256 and run["iteration"] == 4
    assert run["worker_pid"] is None and run["error"] is None
    assert run["started_at"] and run["finished_at"] and run["finished_at"] >= run["started_at"]
    assert run["summary"]["final_return"] is not None and run["summary"]["episodes"] > 0
    stored, stored_episodes = batch["metrics"]["harmful"]
    expected, expected_episodes = in_process_metrics(BATCH_BODIES["harmful"], tmp_path)
    assert without_time(stored) == without_time(expected)
    assert set(stored) == set(expected)
    assert [tuple(e) for e in stored_episodes] == expected_episodes
    assert (batch["root"] / "runs" / str(run["id"]) / "checkpoints").is_dir()


def test_a_finished_run_says_what_trained_it_and_its_folder_holds_the_config_to_train_it_again(
    batch,
):
    run = batch["runs"]["harmful"]
    provenance = run["provenance"]
    assert provenance["versions"]["torch"] == torch.__version__
    assert provenance["versions"]["rewardlab"] and provenance["versions"]["gymnasium"]
    assert provenance["git_commit"] == core.git_commit()
    assert provenance["device"] == core.describe_device(core.resolve_device("auto"))
    data, file_provenance = core.read_run_config(
        batch["root"] / "runs" / str(run["id"]) / core.RUN_CONFIG_FILE
    )
    assert file_provenance == provenance
    # The folder's config is the stored one, with the folder and cadence the worker trained it with.
    stored = core.config_from_dict(run["resolved_config"])
    trained = core.config_from_dict(data)
    assert trained == dataclasses.replace(
        stored, run_dir=trained.run_dir, checkpoint_every_steps=trained.checkpoint_every_steps
    )
    assert trained.run_dir == str(batch["root"] / "runs" / str(run["id"]))


def test_several_workers_write_at_once_and_every_metric_is_stored(batch, tmp_path):
    together = [batch["runs"][name] for name in ("harmful", "nan")]
    assert [r["status"] for r in together] == ["finished"] * 2, together
    assert max(r["started_at"] for r in together) < min(r["finished_at"] for r in together), (
        "no overlap"
    )
    for name in ("harmful", "nan", "queued"):
        stored, _ = batch["metrics"][name]
        expected, _ = in_process_metrics(BATCH_BODIES[name], tmp_path)
        assert without_time(stored) == without_time(expected), name
        assert batch["raw_counts"][name] == sum(len(steps) for steps, _ in expected.values()), name


def test_runs_beyond_max_workers_wait_in_the_queue_in_order(batch):
    assert batch["queued_while_full"]["status"] == "queued"
    queued = batch["runs"]["queued"]
    assert queued["status"] == "finished"
    first_two = [batch["runs"][name] for name in ("harmful", "nan")]
    assert queued["started_at"] >= min(r["finished_at"] for r in first_two)
    assert queued["started_at"] >= max(r["started_at"] for r in first_two)
    cancelled = batch["runs"]["cancelled"]
    assert batch["cancelled_while_queued"]["status"] == "cancelled"
    assert cancelled["status"] == "cancelled" and cancelled["started_at"] is None
    assert batch["raw_counts"]["cancelled"] == 0


def test_helper_nan_is_contained_and_reported(batch):
    run = batch["runs"]["nan"]
    assert run["status"] == "finished", run
    nonfinite = run["summary"]["helper_nonfinite"]["risky"]
    assert nonfinite > 0
    stored, _ = batch["metrics"]["nan"]
    _, values = stored["shaping/helper_nonfinite/risky"]
    assert len(values) == 4 and sum(values) == nonfinite
    # Announced: the fraction of the run's steps, and a warning in words (log of a negative angle: about half).
    fraction = run["summary"]["helper_nonfinite_fraction"]["risky"]
    assert fraction == pytest.approx(nonfinite / run["env_steps"]) and 0.2 < fraction < 0.8
    assert run["broken_helpers"] == ["risky"]
    assert batch["runs"]["harmful"]["broken_helpers"] == []
    (warning,) = run["warnings"]
    assert f"helper 'risky' was NaN or infinite on {fraction:.0%} of the steps" in warning
    assert batch["runs"]["harmful"]["warnings"] == []
    assert batch["health"] == {"status": "ok"}


def test_cancel_stops_a_running_run_within_seconds(real_client, wait_for_status, poll):
    # One run honours the cancel at its next event; the other is inside a long rollout and is terminated
    # after the grace period.
    client = real_client(max_workers=2, cancel_grace_s=1.0)
    quick = submit(client, total_steps=1_000_000)
    stuck = submit(
        client, total_steps=1_000_000, config={"num_steps": 1_000_000, "num_minibatches": 1}
    )
    poll(lambda: client.get(f"/api/runs/{quick}").json()["env_steps"] > 0, timeout=STARTS_WITHIN_S)
    poll(lambda: client.get(f"/api/runs/{stuck}").json()["worker_pid"], timeout=STARTS_WITHIN_S)
    pids = {
        run_id: client.get(f"/api/runs/{run_id}").json()["worker_pid"] for run_id in (quick, stuck)
    }
    start = time.monotonic()
    for run_id in (quick, stuck):
        assert client.post(f"/api/runs/{run_id}/cancel").json()["cancel_requested"] is True
    for run_id in (quick, stuck):
        run = wait_for_status(
            client, run_id, {"cancelled", "failed", "finished"}, timeout=CANCELLED_WITHIN_S
        )
        assert run["status"] == "cancelled", run
        assert run["worker_pid"] is None
    print(f"both runs cancelled {time.monotonic() - start:.1f} s after the request")
    poll(lambda: not any(pid_alive(pid) for pid in pids.values()), timeout=EXITS_WITHIN_S)


def test_a_sigkilled_worker_fails_its_run_with_the_reason_and_its_neighbour_finishes(
    real_client, wait_for_status, poll
):
    client = real_client(max_workers=2)
    victim = submit(client, total_steps=1_000_000)
    neighbour = submit(client, total_steps=2048, seed=2)
    pid = poll(
        lambda: client.get(f"/api/runs/{victim}").json()["worker_pid"], timeout=STARTS_WITHIN_S
    )
    poll(lambda: client.get(f"/api/runs/{victim}").json()["env_steps"] > 0, timeout=STARTS_WITHIN_S)
    os.kill(pid, signal.SIGKILL)
    killed_at = time.monotonic()
    run = wait_for_status(
        client, victim, {"failed", "finished", "cancelled"}, timeout=CANCELLED_WITHIN_S
    )
    print(f"the runner saw the killed worker {time.monotonic() - killed_at:.1f} s after the kill")
    assert run["status"] == "failed"
    assert "SIGKILL" in run["error"] and str(pid) in run["error"]
    assert (
        wait_for_status(client, neighbour, {"finished", "failed"}, timeout=60)["status"]
        == "finished"
    )


def test_deleting_a_running_run_stops_its_worker_first(real_client, poll):
    client = real_client()
    run_id = submit(client, total_steps=1_000_000)
    pid = poll(
        lambda: client.get(f"/api/runs/{run_id}").json()["worker_pid"], timeout=STARTS_WITHIN_S
    )
    assert client.delete(f"/api/runs/{run_id}").status_code == 204
    assert client.get(f"/api/runs/{run_id}").status_code == 404
    poll(lambda: not pid_alive(pid), timeout=EXITS_WITHIN_S)
