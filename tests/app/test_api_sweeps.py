"""POST /api/sweeps and friends: expansion, tags, validation with positions, listing, cancelling."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from app.db.crud.runs import transition_run
from app.sweeps import sweep_status

HARMFUL = "-0.1*(abs(theta)<0.05)"
UPRIGHT = "1 - abs(theta)"


def sweep_body(**overrides: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "name": "harmful-helper",
        "env": "CartPole-v1",
        "total_steps": 2048,
        "config": {"num_steps": 128},
        "tags": ["study"],
        "grid": {
            "method": ["ppo", "implicit"],
            "helpers": {
                "harmful": [{"name": "harmful", "expression": HARMFUL}],
                "upright": [{"name": "upright", "expression": UPRIGHT}],
            },
            "solver": ["cg", "identity"],
            "seed": [1, 2],
        },
    }
    body.update(overrides)
    return body


def test_a_sweep_expands_its_grid_into_tagged_runs_in_grid_order(client, fake_runner):
    created = client.post("/api/sweeps", json=sweep_body())
    assert created.status_code == 201, created.text
    sweep = created.json()
    # PPO has no solver: its runs collapse over that axis (2 helper sets x 2 seeds); implicit gets all 8.
    assert sweep["num_runs"] == 4 + 8
    assert sweep["status"] == "queued" and sweep["status_counts"] == {"queued": 12}
    assert sweep["axes"] == [
        {"name": "method", "values": ["ppo", "implicit"]},
        {"name": "helpers", "values": ["harmful", "upright"]},
        {"name": "solver", "values": ["cg", "identity"]},
        {"name": "seed", "values": [1, 2]},
    ]
    assert fake_runner.started == sweep["run_ids"]

    runs = client.get("/api/runs", params={"sweep": sweep["id"], "sort": "id", "limit": 100}).json()
    assert runs["count"] == 12
    first, last = runs["data"][0], runs["data"][-1]
    assert first["method"] == "ppo" and first["seed"] == 1
    assert first["sweep_point"] == {
        "method": "ppo",
        "helpers": "harmful",
        "solver": None,
        "seed": 1,
    }
    assert first["config"] == {"num_steps": 128}
    assert first["helpers"] == [{"name": "harmful", "expression": HARMFUL}]
    assert first["tags"] == [
        "study",
        f"sweep:{sweep['id']}",
        "method=ppo",
        "helpers=harmful",
        "seed=1",
    ]
    assert last["sweep_point"] == {
        "method": "implicit",
        "helpers": "upright",
        "solver": "identity",
        "seed": 2,
    }
    assert last["config"] == {"num_steps": 128, "solver": "identity"}
    assert last["sweep_id"] == sweep["id"]
    by_tag = client.get("/api/runs", params={"tag": f"sweep:{sweep['id']}"}).json()
    assert by_tag["count"] == 12

    assert client.get(f"/api/sweeps/{sweep['id']}").json()["run_ids"] == sweep["run_ids"]
    listed = client.get("/api/sweeps").json()
    assert listed["count"] == 1 and listed["data"][0]["id"] == sweep["id"]
    assert listed["data"][0]["spec"]["grid"]["seed"] == [1, 2]


def test_helper_sets_may_be_a_list_labelled_by_their_helper_names(client):
    body = sweep_body(
        method="naive",
        grid={
            "helpers": [
                [],
                [{"name": "harmful", "expression": HARMFUL}],
                [
                    {"name": "harmful", "expression": HARMFUL},
                    {"name": "upright", "expression": UPRIGHT},
                ],
            ]
        },
    )
    sweep = client.post("/api/sweeps", json=body).json()
    assert sweep["axes"] == [{"name": "helpers", "values": ["none", "harmful", "harmful+upright"]}]
    runs = client.get("/api/runs", params={"sweep": sweep["id"], "sort": "id"}).json()["data"]
    assert [len(r["helpers"]) for r in runs] == [0, 1, 2]


def test_a_bad_expression_in_a_helper_set_is_a_422_at_its_place_and_nothing_is_stored(client):
    body = sweep_body()
    body["grid"]["helpers"]["harmful"][0]["expression"] = "-0.1*(abs(thetaa)<0.05)"
    body["grid"]["learning_rate"] = [0.001, "fast"]
    response = client.post("/api/sweeps", json=body)
    assert response.status_code == 422
    detail = response.json()["detail"]
    expression = next(d for d in detail if d["type"] == "helper_reward")
    assert expression["loc"] == ["body", "grid", "helpers", "harmful", 0, "expression"]
    assert expression["position"] == 10 and expression["end_position"] == 16
    assert "thetaa" in expression["msg"]
    rate = next(d for d in detail if d["loc"] == ["body", "grid", "learning_rate"])
    assert "number" in rate["msg"]
    # Reported once each, although every run of the grid has them.
    assert len(detail) == len({str(d["loc"]) + d["msg"] for d in detail})
    assert client.get("/api/sweeps").json()["count"] == 0
    assert client.get("/api/runs").json()["count"] == 0


@pytest.mark.parametrize(
    ("grid", "loc", "words"),
    [
        ({"seed": []}, ["body", "grid", "seed"], "no values"),
        ({"seed": [1, 1]}, ["body", "grid", "seed"], "repeats"),
        ({"seed": [1, "two"]}, ["body", "grid", "seed"], "integer"),
        ({"method": ["ppo", "nope"]}, ["body", "grid", "method"], "unknown method"),
        (
            {"seed": list(range(64)), "learning_rate": [0.1, 0.2, 0.3, 0.4, 0.5]},
            ["body", "grid"],
            "256",
        ),
        ({"bogus": [1, 2]}, ["body", "grid", "bogus"], "unknown hyperparameter"),
    ],
)
def test_bad_axes_are_422s_that_name_the_axis(client, grid, loc, words):
    response = client.post("/api/sweeps", json=sweep_body(method="ppo", grid=grid))
    assert response.status_code == 422, response.text
    detail = response.json()["detail"]
    assert any(d["loc"] == loc and words in d["msg"] for d in detail), detail


def test_a_sweep_needs_an_env_and_a_method_somewhere_and_a_valid_name(client):
    no_method = client.post("/api/sweeps", json=sweep_body(grid={"seed": [1, 2]}))
    assert no_method.status_code == 422
    assert no_method.json()["detail"][0]["loc"] == ["body", "method"]
    bad_name = client.post("/api/sweeps", json=sweep_body(method="ppo", name="has space"))
    assert bad_name.status_code == 422
    assert bad_name.json()["detail"][0]["loc"] == ["body", "name"]
    no_grid = copy.deepcopy(sweep_body(method="ppo"))
    del no_grid["grid"]
    assert client.post("/api/sweeps", json=no_grid).status_code == 422


def test_cancelling_a_sweep_cancels_its_active_runs_and_keeps_finished_ones(
    client, fake_runner, session_factory
):
    other = client.post("/api/runs", json={"env": "CartPole-v1", "method": "ppo"}).json()
    sweep = client.post(
        "/api/sweeps", json=sweep_body(method="ppo", grid={"seed": [1, 2, 3]})
    ).json()
    finished_id, running_id, queued_id = sweep["run_ids"]
    with session_factory() as session, session.begin():
        for run_id, to in (
            (finished_id, "running"),
            (finished_id, "finished"),
            (running_id, "running"),
        ):
            assert transition_run(
                session=session,
                run_id=run_id,
                to=to,
                from_statuses=("queued", "running"),
            )

    cancelled = client.post(f"/api/sweeps/{sweep['id']}/cancel")
    assert cancelled.status_code == 200
    body = cancelled.json()
    assert body["cancelled_at"] is not None
    assert body["status_counts"] == {"finished": 1, "running": 1, "cancelled": 1}
    assert body["status"] == "running"  # the running one stops when its worker sees the flag
    assert {run_id for run_id, _ in fake_runner.cancelled} == {running_id, queued_id}
    assert client.get(f"/api/runs/{running_id}").json()["cancel_requested"] is True
    assert client.get(f"/api/runs/{other['id']}").json()["status"] == "queued"  # not in the sweep

    with session_factory() as session, session.begin():
        transition_run(
            session=session, run_id=running_id, to="cancelled", from_statuses=("running",)
        )
    assert client.get(f"/api/sweeps/{sweep['id']}").json()["status"] == "cancelled"


def test_unknown_sweeps_are_404(client):
    assert client.get("/api/sweeps/99").status_code == 404
    assert client.post("/api/sweeps/99/cancel").status_code == 404


@pytest.mark.parametrize(
    ("counts", "cancelled", "expected"),
    [
        ({"queued": 3}, False, "queued"),
        ({"queued": 2, "running": 1}, False, "running"),
        ({"finished": 2, "queued": 1}, False, "running"),
        ({"finished": 3}, False, "finished"),
        ({"finished": 2, "cancelled": 1}, True, "cancelled"),
        ({"finished": 2, "failed": 1}, False, "ended"),
    ],
)
def test_sweep_status_summarises_its_runs(counts, cancelled, expected):
    assert sweep_status(counts=counts, cancelled=cancelled) == expected


def test_deleting_a_run_of_a_sweep_leaves_the_sweep(client):
    sweep = client.post("/api/sweeps", json=sweep_body(method="ppo", grid={"seed": [1, 2]})).json()
    assert client.delete(f"/api/runs/{sweep['run_ids'][0]}").status_code == 204
    after = client.get(f"/api/sweeps/{sweep['id']}").json()
    assert after["run_ids"] == sweep["run_ids"][1:]
    assert after["status_counts"] == {"queued": 1}


def test_every_run_of_a_sweep_stores_its_own_whole_config_and_the_sweeps_device(client):
    import core

    created = client.post("/api/sweeps", json=sweep_body(device="cpu")).json()
    runs = client.get("/api/runs", params={"sweep": created["id"], "sort": "id"}).json()["data"]
    for run in runs:
        resolved = run["resolved_config"]
        # The seed (an axis that validation shares across runs) and every other axis are the run's own.
        assert resolved["seed"] == run["seed"] and resolved["method"] == run["method"]
        assert resolved["helpers"] == run["helpers"] and resolved["device"] == "cpu"
        assert resolved["ppo"]["num_steps"] == 128
        if run["method"] == "implicit":
            assert resolved["method_config"]["solver"] == run["sweep_point"]["solver"]
        expected = core.make_train_config(
            env_id="CartPole-v1",
            method=run["method"],
            total_steps=2048,
            seed=run["seed"],
            helpers=tuple(core.HelperSpec(**h) for h in run["helpers"]),
            hyperparameters=run["config"],
            device="cpu",
        )
        assert core.config_from_dict(resolved) == expected
    assert sorted({r["seed"] for r in runs}) == [1, 2]
    refused = client.post("/api/sweeps", json=sweep_body(device="tpu"))
    assert refused.status_code == 422 and refused.json()["detail"][0]["loc"] == ["body", "device"]
