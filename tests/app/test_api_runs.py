"""The runs resource with a fake runner: create, validation (nothing stored on failure), list, read, patch,
cancel, delete, metrics, CSV and helper weights."""

import csv
import io
import json

import pytest
from sqlalchemy import func, select

import core
from app.config import MAX_TOTAL_STEPS
from app.db.crud.queue import claim_run
from app.db.crud.recording import record_metrics
from app.db.crud.runs import transition_run
from app.db.models import MetricPoint, Run, RunEvent

pytestmark = pytest.mark.all_stores

TINY = {"num_steps": 64, "num_minibatches": 2, "num_epochs": 2}


def run_body(**overrides):
    body = {
        "env": "CartPole-v1",
        "method": "naive",
        "helpers": [{"name": "upright", "expression": "-0.1 * (abs(theta) < 0.05)"}],
        "total_steps": 256,
        "seed": 3,
        "delay": 0,
        "config": dict(TINY),
        "tags": ["smoke", "cartpole"],
        "notes": "first try",
    }
    body.update(overrides)
    return body


def count_rows(session_factory, model):
    with session_factory() as session:
        return session.scalar(select(func.count()).select_from(model))


def store_metrics(session_factory, run_id, points):
    """``points``: [(env_steps, {key: value}, episodes)] recorded as core's Metrics events."""
    with session_factory() as session, session.begin():
        for iteration, (env_steps, values, episodes) in enumerate(points, start=1):
            record_metrics(
                session=session,
                run_id=run_id,
                event=core.Metrics(
                    iteration=iteration, env_steps=env_steps, values=values, episodes=episodes
                ),
            )


def test_create_run_returns_201_with_the_queued_run_and_asks_the_runner_to_start_it(
    client, fake_runner
):
    response = client.post("/api/runs", json=run_body())
    assert response.status_code == 201, response.json()
    run = response.json()
    assert run["status"] == "queued" and run["source"] == "api"
    assert (run["env"], run["method"], run["total_steps"], run["seed"], run["delay"]) == (
        "CartPole-v1",
        "naive",
        256,
        3,
        0,
    )
    assert run["helpers"] == [{"name": "upright", "expression": "-0.1 * (abs(theta) < 0.05)"}]
    assert run["config"] == TINY
    assert run["tags"] == ["smoke", "cartpole"] and run["notes"] == "first try"
    assert run["env_steps"] == 0 and run["worker_pid"] is None and run["error"] is None
    assert run["created_at"].endswith("Z") and run["started_at"] is None
    assert fake_runner.started == [run["id"]]
    assert client.get(f"/api/runs/{run['id']}").json() == run


def test_config_values_are_type_checked_and_stored_as_json(client):
    run = client.post("/api/runs", json=run_body(config={**TINY, "hidden_sizes": [32, 32]})).json()
    assert run["config"]["hidden_sizes"] == [32, 32]


BAD_BODIES = [
    pytest.param({"env": "NoSuchEnv-v0"}, ["body", "env"], "NoSuchEnv-v0", id="unknown-env"),
    pytest.param({"method": "magic"}, ["body", "method"], "available: ppo", id="unknown-method"),
    pytest.param(
        {"helpers": [{"name": "has space", "expression": "1"}]},
        ["body", "helpers", 0, "name"],
        "helper 0",
        id="bad-helper-name",
    ),
    pytest.param(
        {"helpers": [{"name": "a", "expression": "theta"}, {"name": "a", "expression": "x"}]},
        ["body", "helpers", 1, "name"],
        "already used by helper 0",
        id="duplicate-helper",
    ),
    pytest.param(
        {
            "helpers": [
                {"name": "a", "expression": "theta"},
                {"name": "b", "expression": "theta + thetaa"},
            ]
        },
        ["body", "helpers", 1, "expression"],
        "unknown name 'thetaa'",
        id="bad-helper-expression",
    ),
    pytest.param(
        {"helpers": [{"name": "a", "expression": "1/(x-x)"}]},
        ["body", "helpers", 0, "expression"],
        "no finite value",
        id="always-nan-helper",
    ),
    pytest.param(
        {"config": {"learning_rat": 0.1}},
        ["body", "config", "learning_rat"],
        "valid: ",
        id="unknown-config",
    ),
    pytest.param(
        {"config": {"learning_rate": "fast"}},
        ["body", "config", "learning_rate"],
        "number",
        id="config-type",
    ),
    pytest.param(
        {"config": {"num_steps": 64, "num_minibatches": 5}},
        ["body", "config"],
        "not divisible",
        id="config-cross-field",
    ),
    pytest.param(
        {"config": {"activation": "sigmoid"}},
        ["body", "config", "activation"],
        "tanh",
        id="config-literal",
    ),
    pytest.param(
        {"total_steps": 0}, ["body", "total_steps"], "greater than or equal to 1", id="no-steps"
    ),
    pytest.param(
        {"total_steps": MAX_TOTAL_STEPS + 1},
        ["body", "total_steps"],
        "less than or equal to",
        id="too-many-steps",
    ),
    pytest.param({"seed": -1}, ["body", "seed"], "greater than or equal to 0", id="negative-seed"),
    pytest.param(
        {"delay": -1}, ["body", "delay"], "greater than or equal to 0", id="negative-delay"
    ),
    pytest.param({"delay": 10_001}, ["body", "delay"], "less than or equal to", id="huge-delay"),
    pytest.param({"steps": 100}, ["body", "steps"], "Extra inputs", id="unknown-field"),
    pytest.param({"tags": ["  "]}, ["body", "tags"], "must not be empty", id="empty-tag"),
    pytest.param({"helpers": "upright"}, ["body", "helpers"], "list", id="helpers-not-a-list"),
    # PostgreSQL's text cannot hold NUL: refused on every store, rather than a 500 on one of them.
    pytest.param({"notes": "a\x00b"}, ["body", "notes"], "NUL", id="nul-in-notes"),
    pytest.param({"tags": ["a\x00"]}, ["body", "tags"], "NUL", id="nul-in-tag"),
]


@pytest.mark.parametrize(("overrides", "loc", "fragment"), BAD_BODIES)
def test_an_invalid_run_gets_422_naming_the_field_and_nothing_is_stored(
    client, fake_runner, session_factory, overrides, loc, fragment
):
    response = client.post("/api/runs", json=run_body(**overrides))
    assert response.status_code == 422, response.json()
    errors = response.json()["detail"]
    matching = [e for e in errors if e["loc"] == loc]
    assert matching, errors
    assert fragment in matching[0]["msg"], matching[0]
    assert fake_runner.started == []
    assert count_rows(session_factory, Run) == 0
    assert count_rows(session_factory, RunEvent) == 0
    assert client.get("/api/runs").json() == {"data": [], "count": 0}


@pytest.mark.parametrize("number", ["NaN", "Infinity", "-Infinity"])
def test_a_non_finite_hyperparameter_gets_422_and_nothing_is_stored(client, fake_runner, number):
    # Python's JSON parser accepts these tokens; JSON proper (and PostgreSQL's json) has no such numbers.
    body = json.dumps(run_body()).replace('"config": {', f'"config": {{"learning_rate": {number}, ')
    response = client.post("/api/runs", content=body, headers={"Content-Type": "application/json"})
    assert response.status_code == 422, response.json()
    (error,) = response.json()["detail"]
    assert error["loc"] == ["body", "config", "learning_rate"] and "finite" in error["msg"]
    assert fake_runner.started == []
    assert client.get("/api/runs").json()["count"] == 0


def test_every_problem_of_a_run_is_reported_at_once(client):
    body = run_body(
        env="NoSuchEnv-v0",
        method="magic",
        helpers=[{"name": "a", "expression": "1"}, {"name": "a", "expression": "2"}],
    )
    locs = [e["loc"] for e in client.post("/api/runs", json=body).json()["detail"]]
    assert (
        ["body", "env"] in locs
        and ["body", "method"] in locs
        and ["body", "helpers", 1, "name"] in locs
    )


def test_a_helper_expression_error_carries_index_name_and_position(client):
    body = run_body(
        helpers=[
            {"name": "ok", "expression": "theta"},
            {"name": "bad", "expression": "theta + thetaa"},
        ]
    )
    (error,) = client.post("/api/runs", json=body).json()["detail"]
    assert error["helper_index"] == 1 and error["helper_name"] == "bad"
    assert (error["position"], error["end_position"]) == (8, 14)


def test_an_unknown_config_key_lists_the_valid_ones(client):
    (error,) = client.post("/api/runs", json=run_body(config={"lr": 1})).json()["detail"]
    assert "learning_rate" in error["valid"] and "num_steps" in error["valid"]


def test_list_runs_filters_pages_and_sorts(client):
    ids = []
    for env, method, tags in [
        ("CartPole-v1", "ppo", ["a"]),
        ("CartPole-v1", "naive", ["b"]),
        ("ContinuousCartPole-v0", "ppo", ["a", "b"]),
    ]:
        body = run_body(env=env, method=method, tags=tags, helpers=[])
        ids.append(client.post("/api/runs", json=body).json()["id"])
    client.post(f"/api/runs/{ids[1]}/cancel")

    def listed(**params):
        body = client.get("/api/runs", params=params).json()
        return [r["id"] for r in body["data"]], body["count"]

    assert listed() == (ids[::-1], 3)  # newest first
    assert listed(sort="created_at") == (ids, 3)
    assert listed(env="CartPole-v1") == ([ids[1], ids[0]], 2)
    assert listed(method="ppo") == ([ids[2], ids[0]], 2)
    assert listed(tag="b") == ([ids[2], ids[1]], 2)
    assert listed(status="cancelled") == ([ids[1]], 1)
    assert listed(status=["queued", "cancelled"], sort="id") == (ids, 3)
    assert listed(limit=1, offset=1, sort="id") == ([ids[1]], 3)
    assert client.get("/api/runs", params={"status": "bogus"}).status_code == 422
    assert client.get("/api/runs", params={"limit": 0}).status_code == 422
    assert client.get("/api/runs", params={"sort": "notes"}).status_code == 422


def test_read_run_returns_404_for_unknown_id(client):
    response = client.get("/api/runs/999")
    assert response.status_code == 404
    assert response.json() == {"detail": "Run not found"}
    for method, path in [
        ("get", "/api/runs/999/metrics"),
        ("get", "/api/runs/999/metrics.csv"),
        ("get", "/api/runs/999/helper-weights"),
        ("get", "/api/runs/999/events"),
        ("post", "/api/runs/999/cancel"),
        ("delete", "/api/runs/999"),
    ]:
        response = client.request(method, path)
        assert response.status_code == 404 and response.json() == {"detail": "Run not found"}, path
    assert client.patch("/api/runs/999", json={"notes": "x"}).status_code == 404


def test_patch_changes_tags_and_notes_only(client):
    run = client.post("/api/runs", json=run_body()).json()
    patched = client.patch(f"/api/runs/{run['id']}", json={"tags": ["kept", "kept", "new"]}).json()
    assert patched["tags"] == ["kept", "new"] and patched["notes"] == "first try"
    patched = client.patch(f"/api/runs/{run['id']}", json={"notes": "second thoughts"}).json()
    assert patched["tags"] == ["kept", "new"] and patched["notes"] == "second thoughts"
    assert client.patch(f"/api/runs/{run['id']}", json={"status": "finished"}).status_code == 422
    assert client.patch(f"/api/runs/{run['id']}", json={"notes": "\x00"}).status_code == 422
    assert client.get(f"/api/runs/{run['id']}").json()["status"] == "queued"


def test_cancelling_a_queued_run_cancels_it_at_once(client, fake_runner):
    run = client.post("/api/runs", json=run_body()).json()
    response = client.post(f"/api/runs/{run['id']}/cancel")
    assert response.status_code == 200
    assert response.json()["status"] == "cancelled"
    assert response.json()["finished_at"] is not None
    assert client.get(f"/api/runs/{run['id']}").json()["status"] == "cancelled"
    assert fake_runner.cancelled == [(run["id"], False)]
    assert client.post(f"/api/runs/{run['id']}/cancel").status_code == 200  # idempotent


def test_cancelling_a_running_run_flags_it_for_its_worker(client, session_factory):
    run = client.post("/api/runs", json=run_body()).json()
    with session_factory() as session, session.begin():
        assert claim_run(
            session=session, run_id=run["id"], runner_pid=1, host="h", run_dir="/tmp/x"
        )
    body = client.post(f"/api/runs/{run['id']}/cancel").json()
    assert body["status"] == "running" and body["cancel_requested"] is True


def test_cancelling_a_run_that_ended_is_a_conflict(client, session_factory):
    run = client.post("/api/runs", json=run_body()).json()
    with session_factory() as session, session.begin():
        transition_run(session=session, run_id=run["id"], to="finished", from_statuses=("queued",))
    response = client.post(f"/api/runs/{run['id']}/cancel")
    assert response.status_code == 409 and "finished" in response.json()["detail"]


def test_delete_removes_the_run_its_metrics_and_files_then_404(client, session_factory, settings):
    run = client.post("/api/runs", json=run_body()).json()
    other = client.post("/api/runs", json=run_body()).json()
    run_dir = settings.artifact_root / str(run["id"])
    with session_factory() as session, session.begin():
        claim_run(session=session, run_id=run["id"], runner_pid=1, host="h", run_dir=str(run_dir))
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / "step_000000064.pt").write_bytes(b"x")
    store_metrics(session_factory, run["id"], [(64, {"train/value_loss": 1.0}, ())])
    store_metrics(session_factory, other["id"], [(64, {"train/value_loss": 2.0}, ())])

    response = client.delete(f"/api/runs/{run['id']}")
    assert response.status_code == 204 and response.content == b""
    assert client.get(f"/api/runs/{run['id']}").status_code == 404
    assert client.delete(f"/api/runs/{run['id']}").status_code == 404
    assert not run_dir.exists()
    with session_factory() as session:
        assert session.scalars(select(MetricPoint.run_id)).all() == [other["id"]]
    assert client.get("/api/runs").json()["count"] == 1


def test_metrics_are_series_by_key_with_keys_and_after_filters(client, session_factory):
    run = client.post("/api/runs", json=run_body()).json()
    episode = core.Episode
    store_metrics(
        session_factory,
        run["id"],
        [
            (
                64,
                {"train/value_loss": 1.5, "rollout/episode_return": 20.0},
                (episode(env_steps=30, episode_return=30.0, length=30),),
            ),
            (
                128,
                {"train/value_loss": 0.5, "rollout/episode_return": 25.0},
                (episode(env_steps=100, episode_return=70.0, length=70),),
            ),
            (192, {"train/value_loss": 0.25}, ()),
        ],
    )
    body = client.get(f"/api/runs/{run['id']}/metrics").json()
    full = None  # "points": the full resolution's size, only when max_points reduced the series
    # "final" and "area": the series' summary, only when final_points asks for it
    assert body["series"]["train/value_loss"] == {
        "steps": [64, 128, 192],
        "values": [1.5, 0.5, 0.25],
        "points": full,
        "final": None,
        "area": None,
    }
    assert body["series"]["rollout/episode_return"] == {
        "steps": [64, 128],
        "values": [20.0, 25.0],
        "points": full,
        "final": None,
        "area": None,
    }
    assert body["series"]["episode/return"] == {
        "steps": [30, 100],
        "values": [30.0, 70.0],
        "points": full,
        "final": None,
        "area": None,
    }
    assert body["series"]["episode/length"] == {
        "steps": [30, 100],
        "values": [30.0, 70.0],
        "points": full,
        "final": None,
        "area": None,
    }
    assert body["last_step"] == 192

    newer = client.get(f"/api/runs/{run['id']}/metrics", params={"after": 64}).json()
    assert newer["series"]["train/value_loss"]["steps"] == [128, 192]
    assert newer["series"]["episode/return"]["steps"] == [100]
    chosen = client.get(
        f"/api/runs/{run['id']}/metrics", params={"keys": "train/value_loss,episode/return"}
    ).json()
    assert set(chosen["series"]) == {"train/value_loss", "episode/return"}
    nothing_new = client.get(f"/api/runs/{run['id']}/metrics", params={"after": 192}).json()
    assert nothing_new == {"series": {}, "last_step": None}

    summary = client.get(f"/api/runs/{run['id']}").json()
    assert summary["env_steps"] == 192 and summary["iteration"] == 3
    assert summary["summary"]["latest_return"] == 25.0 and summary["summary"]["episodes"] == 2


def test_max_points_reduces_long_series_for_drawing_and_keeps_the_last_point_exact(
    client, session_factory
):
    run = client.post("/api/runs", json=run_body()).json()
    values = [((i * 7919) % 1000) / 10 for i in range(1, 1001)]  # a jagged curve of 1,000 points
    values[500] = 1e3  # one spike: a reduction for drawing must not lose it
    store_metrics(
        session_factory,
        run["id"],
        [
            (64 * i, {"train/value_loss": v, "train/entropy": 0.5}, ())
            for i, v in enumerate(values, 1)
        ],
    )
    url = f"/api/runs/{run['id']}/metrics"
    reduced = client.get(url, params={"max_points": 100}).json()
    series = reduced["series"]["train/value_loss"]
    assert series["points"] == 1000 and len(series["steps"]) <= 100
    assert series["steps"][-1] == 64_000 and series["values"][-1] == values[-1]
    assert series["steps"][0] == 64 and series["values"][0] == values[0]
    assert max(series["values"]) == 1e3 and min(series["values"]) == min(values)
    assert reduced["last_step"] == 64_000
    # Short enough already: as stored, and said so.
    assert (
        client.get(url, params={"max_points": 1000}).json()["series"]["train/entropy"]["points"]
        is None
    )
    assert len(client.get(url).json()["series"]["train/value_loss"]["steps"]) == 1000
    refused = client.get(url, params={"max_points": 3})
    assert refused.status_code == 422 and refused.json()["detail"][0]["loc"] == [
        "query",
        "max_points",
    ]


def test_metrics_csv_has_every_point_at_full_resolution(client, session_factory):
    run = client.post("/api/runs", json=run_body()).json()
    store_metrics(
        session_factory,
        run["id"],
        [
            (64 * i, {"train/value_loss": 1.0 / 3.0 * i, "train/entropy": 0.1 * i}, ())
            for i in range(1, 51)
        ],
    )
    response = client.get(f"/api/runs/{run['id']}/metrics.csv")
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(response.text)))
    assert len(rows) == 100
    loss = [r for r in rows if r["key"] == "train/value_loss"]
    assert [int(r["step"]) for r in loss] == [64 * i for i in range(1, 51)]
    assert [float(r["value"]) for r in loss] == [
        1.0 / 3.0 * i for i in range(1, 51)
    ]  # exact round trip


def test_helper_weights_come_from_the_per_helper_keys(client, session_factory):
    body = run_body(
        helpers=[
            {"name": "upright", "expression": "theta"},
            {"name": "noise", "expression": "rand()"},
        ]
    )
    run = client.post("/api/runs", json=body).json()

    def weights(name, mean):
        return {
            f"shaping/helper_weight_mean/{name}": mean,
            f"shaping/helper_weight_std/{name}": 0.2,
            f"shaping/helper_weight_p10/{name}": mean - 0.1,
            f"shaping/helper_weight_p90/{name}": mean + 0.1,
            f"shaping/helper_weight_flipped_fraction/{name}": 0.0 if mean > 0 else 1.0,
        }

    store_metrics(
        session_factory,
        run["id"],
        [
            (64, {**weights("upright", 1.0), **weights("noise", 1.0)}, ()),
            (128, {**weights("upright", -0.5)}, ()),
        ],
    )
    response = client.get(f"/api/runs/{run['id']}/helper-weights").json()
    helpers = response["helpers"]
    assert [h["name"] for h in helpers] == ["upright", "noise"]
    upright, noise = helpers
    verdict = upright.pop("verdict")
    assert upright == {
        "name": "upright",
        "steps": [64, 128],
        "mean": [1.0, -0.5],
        "std": [0.2, 0.2],
        "p10": pytest.approx([0.9, -0.6]),
        "p90": pytest.approx([1.1, -0.4]),
        "flipped_fraction": [0.0, 1.0],
    }
    # Two outer steps: the verdict reads the last quarter, rounded up to the last one (z = -0.5).
    assert verdict["verdict"] == "flip"
    assert verdict["weight"] == pytest.approx(-0.5)
    assert verdict["iterations"] == 1
    assert verdict["window_start_step"] == 128
    assert 0.0 <= verdict["confidence"] <= 1.0
    assert noise["steps"] == [64] and noise["mean"] == [1.0]
    assert noise["verdict"] is None  # one outer step: nothing to judge yet
    assert response["bands"] == {
        "keep_at_least": 0.5,
        "flip_at_most": -0.25,
        "window_fraction": 0.25,
    }
    assert response["final"] is False  # the run is queued
    assert response["learns_helper_weights"] is (body["method"] in ("implicit", "bipars"))

    # series=false: the same verdicts, without the series (what the compare page tabulates).
    verdicts_only = client.get(
        f"/api/runs/{run['id']}/helper-weights", params={"series": "false"}
    ).json()
    assert [h["verdict"] for h in verdicts_only["helpers"]] == [verdict, None]
    for helper in verdicts_only["helpers"]:
        assert all(
            helper[k] == [] for k in ("steps", "mean", "std", "p10", "p90", "flipped_fraction")
        )
    assert {k: v for k, v in verdicts_only.items() if k != "helpers"} == {
        k: v for k, v in response.items() if k != "helpers"
    }


def test_the_verdict_reads_the_last_quarter_with_a_bootstrap_interval(client, session_factory):
    run = client.post("/api/runs", json=run_body()).json()
    points = []
    for i in range(1, 41):
        mean = 1.0 if i <= 30 else 0.1 * (-1) ** i  # kept, then faded to about 0
        points.append(
            (
                2048 * i,
                {
                    "shaping/helper_weight_mean/upright": mean,
                    "shaping/helper_weight_std/upright": 0.3,
                },
                (),
            )
        )
    store_metrics(session_factory, run["id"], points)
    (helper,) = client.get(f"/api/runs/{run['id']}/helper-weights").json()["helpers"]
    verdict = helper["verdict"]
    assert verdict["verdict"] == "fade"
    assert verdict["iterations"] == 10
    assert verdict["window_start_step"] == 2048 * 31
    assert verdict["weight"] == pytest.approx(0.0, abs=1e-12)
    low, high = verdict["interval"]
    assert -0.1 < low < 0.0 < high < 0.1
    assert verdict["confidence"] == 1.0


def test_helper_weights_of_a_run_without_learned_weights_are_empty(client):
    run = client.post("/api/runs", json=run_body()).json()
    helpers = client.get(f"/api/runs/{run['id']}/helper-weights").json()["helpers"]
    assert helpers == [
        {
            "name": "upright",
            "steps": [],
            "mean": [],
            "std": [],
            "p10": [],
            "p90": [],
            "flipped_fraction": [],
            "verdict": None,
        }
    ]


def test_naive_shaping_reports_its_fixed_helper_weight_and_other_methods_none(client):
    naive = client.post("/api/runs", json=run_body(method="naive")).json()
    weights = client.get(f"/api/runs/{naive['id']}/helper-weights").json()
    assert weights["fixed_helper_weight"] == 1.0 and weights["learns_helper_weights"] is False
    for method in ("ppo", "implicit", "pbrs"):
        run = client.post("/api/runs", json=run_body(method=method)).json()
        assert (
            client.get(f"/api/runs/{run['id']}/helper-weights").json()["fixed_helper_weight"]
            is None
        )


def test_ids_cursors_and_offsets_beyond_the_store_are_refused_by_the_schema_never_a_500(client):
    """The store's integer columns are 32-bit on PostgreSQL (and SQLite cannot bind past 64 bits): the
    schema bounds every id, cursor and offset, so what lies beyond is a 422 naming the parameter."""
    for huge in (2**31, 3_000_000_000, 2**70):
        for method, path in (
            ("GET", f"/api/runs/{huge}"),
            ("GET", f"/api/runs/{huge}/metrics"),
            ("GET", f"/api/runs/1/rollouts/{huge}"),
            ("GET", f"/api/sweeps/{huge}"),
            ("POST", f"/api/sweeps/{huge}/cancel"),
            ("GET", f"/api/runs?sweep={huge}"),
            ("GET", f"/api/runs?offset={huge}"),
            ("GET", f"/api/sweeps?offset={huge}"),
            ("GET", f"/api/runs/1/metrics?after={huge}"),
        ):
            answer = client.request(method, path)
            assert answer.status_code == 422, (method, path, answer.text)
            assert answer.json()["detail"][0]["loc"][0] in ("path", "query"), path
    assert (
        client.get(f"/api/runs/{2**31 - 1}").status_code == 404
    )  # the largest id is only not found


def test_a_run_stores_its_whole_resolved_config_built_once_from_the_request(client):
    import dataclasses

    run = client.post(
        "/api/runs", json=run_body(method="implicit", config={**TINY, "outer_learning_rate": 0.01})
    ).json()
    resolved = run["resolved_config"]
    assert resolved["method"] == "implicit" and resolved["env_id"] == "CartPole-v1"
    assert (resolved["total_steps"], resolved["seed"], resolved["delay"]) == (256, 3, 0)
    assert resolved["device"] == "auto"
    assert resolved["helpers"] == run["helpers"]
    # Every hyperparameter, the changed ones at their values and the others at their defaults.
    assert set(resolved["ppo"]) == {f.name for f in dataclasses.fields(core.PPOConfig)}
    assert resolved["ppo"]["num_steps"] == 64 and resolved["ppo"]["gamma"] == core.PPOConfig().gamma
    method_config = resolved["method_config"]
    assert set(method_config) == {
        f.name for f in dataclasses.fields(core.get_method("implicit").config_cls)
    }
    assert method_config["outer_learning_rate"] == 0.01
    # ``config`` still holds only what the request changed; the run has not started: no provenance yet.
    assert run["config"] == {**TINY, "outer_learning_rate": 0.01}
    assert run["provenance"] is None
    # It is exactly the TrainConfig that validation built.
    expected = core.make_train_config(
        env_id="CartPole-v1",
        method="implicit",
        total_steps=256,
        seed=3,
        helpers=(core.HelperSpec(name="upright", expression="-0.1 * (abs(theta) < 0.05)"),),
        hyperparameters={**TINY, "outer_learning_rate": 0.01},
    )
    assert core.config_from_dict(resolved) == expected


def test_the_resolved_config_is_typed_by_method_in_the_openapi(client):
    schema = client.get("/openapi.json").json()
    union = schema["components"]["schemas"]["RunPublic"]["properties"]["resolved_config"]
    variants = union["anyOf"][0]
    assert variants["discriminator"]["propertyName"] == "method"
    assert set(variants["discriminator"]["mapping"]) == set(core.METHODS)


@pytest.mark.parametrize("device", ["gpu", "cuda:x", "CUDA"])
def test_a_malformed_device_gets_422_on_the_device_field(client, fake_runner, device):
    response = client.post("/api/runs", json=run_body(device=device))
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "device"]
    assert fake_runner.started == []


def test_a_gpu_this_machine_lacks_gets_422_saying_so_and_nothing_is_stored(
    client, fake_runner, session_factory, monkeypatch
):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    response = client.post("/api/runs", json=run_body(device="cuda:0"))
    assert response.status_code == 422
    (item,) = response.json()["detail"]
    assert item["loc"] == ["body", "device"] and item["type"] == "unavailable_device"
    assert "sees no CUDA GPU" in item["msg"]
    assert count_rows(session_factory, Run) == 0 and fake_runner.started == []
    accepted = client.post("/api/runs", json=run_body(device="cpu"))
    assert accepted.status_code == 201 and accepted.json()["resolved_config"]["device"] == "cpu"


def test_a_run_says_what_it_trains_and_how_long_is_left_and_an_estimate_comes_before_it(
    client, session_factory
):
    body = run_body(total_steps=100, config=TINY)  # rollouts of 64 steps: 128 are trained
    nothing_yet = client.post("/api/runs/estimate", json=body).json()
    assert nothing_yet == {
        "planned_steps": 128,
        "steps_per_second": None,
        "seconds": None,
        "basis": "no finished run of CartPole-v1 on this service yet",
    }
    assert client.get("/api/runs").json()["count"] == 0  # an estimate stores nothing
    runs = [client.post("/api/runs", json=body).json() for _ in range(3)]
    assert runs[0]["planned_steps"] == 128 and runs[0]["eta_seconds"] is None
    with session_factory() as session, session.begin():
        for run, (status, speed) in zip(
            runs, [("finished", 100.0), ("finished", 300.0), ("running", 32.0)], strict=True
        ):
            stored = session.get(Run, run["id"])
            stored.status, stored.env_steps = status, 64
            stored.summary = {"steps_per_second": speed}
    running = client.get(f"/api/runs/{runs[2]['id']}").json()
    assert running["eta_seconds"] == pytest.approx((128 - 64) / 32.0)
    assert client.get(f"/api/runs/{runs[0]['id']}").json()["eta_seconds"] is None
    estimate = client.post("/api/runs/estimate", json={**body, "total_steps": 1000}).json()
    assert estimate["planned_steps"] == 1024 and estimate["steps_per_second"] == 200.0
    assert estimate["seconds"] == pytest.approx(1024 / 200.0)
    assert estimate["basis"] == "median of the 2 latest finished runs of CartPole-v1 with naive"
    other_method = client.post("/api/runs/estimate", json={**body, "method": "ppo"}).json()
    assert (
        other_method["basis"] == "median of the 2 latest finished runs of CartPole-v1 (any method)"
    )
    refused = client.post("/api/runs/estimate", json={**body, "env": "Nope-v0"})
    assert refused.status_code == 422 and refused.json()["detail"][0]["loc"] == ["body", "env"]
