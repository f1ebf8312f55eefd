"""GET /api/health, /api/envs, /api/methods, /api/presets, the docs and the static frontend."""

import pytest

import core
from app.presets import EXPERIMENTS, PRESET_METHODS

pytestmark = pytest.mark.all_stores


def test_health_is_ok(client):
    response = client.get("/api/health")
    assert response.status_code == 200
    assert response.json() == {"status": "ok"}


def test_envs_list_every_listed_env_with_its_action_kind_and_variables(client):
    body = client.get("/api/envs").json()
    assert body["count"] == len(core.list_env_ids())
    by_id = {env["id"]: env for env in body["data"]}
    assert set(by_id) == set(core.list_env_ids())
    cartpole = by_id["CartPole-v1"]
    assert cartpole["action_kind"] == "discrete"
    assert cartpole["num_actions"] == 2
    assert [v["name"] for v in cartpole["variables"]] == ["x", "x_dot", "theta", "theta_dot"]
    assert by_id["Hopper-v5"]["action_kind"] == "continuous"
    assert by_id["Hopper-v5"]["action_dim"] == 3


def test_methods_list_every_hyperparameter_with_default_type_doc_and_group(client):
    body = client.get("/api/methods").json()
    assert [m["id"] for m in body["data"]] == list(core.METHODS)
    for method in body["data"]:
        spec = core.METHODS[method["id"]]
        assert method["description"] == spec.description
        expected = spec.hyperparameters()
        assert [h["name"] for h in method["hyperparameters"]] == [h.name for h in expected]
        for got, want in zip(method["hyperparameters"], expected, strict=True):
            assert set(got) == {"name", "default", "type", "doc", "group", "choices"}
            assert (
                got["doc"] == want.doc and got["group"] == want.group and got["type"] == want.type
            )
            assert got["choices"] == (list(want.choices) if want.choices is not None else None)
    implicit = next(m for m in body["data"] if m["id"] == "implicit")
    solver = next(h for h in implicit["hyperparameters"] if h["name"] == "solver")
    assert solver["choices"] == ["fisher", "cg", "neumann", "identity"]
    ppo = next(m for m in body["data"] if m["id"] == "ppo")
    hidden = next(h for h in ppo["hyperparameters"] if h["name"] == "hidden_sizes")
    assert hidden["default"] == [64, 64]


def test_presets_cover_the_papers_experiments_with_registered_methods_only(client):
    body = client.get("/api/presets").json()
    assert body["count"] == len(body["data"]) > 0
    experiments = {p["experiment"] for p in body["data"]}
    assert experiments == {e.id for e in EXPERIMENTS}
    methods = {p["run"]["method"] for p in body["data"]}
    assert methods == {m for m in PRESET_METHODS if m in core.METHODS}
    envs = {p["run"]["env"] for p in body["data"]}
    assert {
        "CartPole-v1",
        "ContinuousCartPole-v0",
        "Hopper-v5",
        "HalfCheetah-v5",
        "Walker2d-v5",
    } <= envs
    delayed = [p for p in body["data"] if p["experiment"] == "mujoco-delayed"]
    assert delayed and all(p["run"]["delay"] == 20 for p in delayed)


def test_every_preset_is_a_run_body_the_api_accepts(client, fake_runner):
    presets = client.get("/api/presets").json()["data"]
    for preset in presets:
        response = client.post("/api/runs", json=preset["run"])
        assert response.status_code == 201, (preset["id"], response.json())
    assert client.get("/api/runs").json()["count"] == len(presets)


def test_openapi_docs_and_the_frontend_are_served(client):
    assert client.get("/docs").status_code == 200
    schema = client.get("/openapi.json").json()
    assert "/api/runs" in schema["paths"] and "/api/runs/{run_id}/metrics.csv" in schema["paths"]
    page = client.get("/")
    assert page.status_code == 200 and "<html" in page.text.lower()
