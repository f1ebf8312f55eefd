"""What the OpenAPI document promises beyond the fuzzer: auth as it runs, readable operationIds, Location
headers on 201, 405 with the path's methods, tags as the schema states them."""

from __future__ import annotations

from fastapi.testclient import TestClient

from app.api import documented_methods
from app.main import create_app
from tests.service_fixtures import FakeRunner

RUN = {"env": "CartPole-v1", "method": "ppo", "total_steps": 256}


def test_without_a_token_no_route_declares_auth(client) -> None:
    document = client.get("/openapi.json").json()
    operations = [op for ops in document["paths"].values() for op in ops.values()]
    assert all("security" not in op and "401" not in op["responses"] for op in operations)
    assert "securitySchemes" not in document.get("components", {})
    assert "no token" in document["info"]["description"]


def test_with_a_token_every_route_but_health_declares_it(make_settings) -> None:
    app = create_app(make_settings(token="secret", viewer=False), runner=FakeRunner())
    with TestClient(app) as client:
        document = client.get("/openapi.json").json()
        assert client.get("/api/runs").status_code == 401
        assert client.get("/api/health").status_code == 200
    for path, operations in document["paths"].items():
        for operation in operations.values():
            if path == "/api/health":
                assert "security" not in operation
            else:
                assert operation["security"] == [{"HTTPBearer": []}, {"APIKeyQuery": []}]
                assert operation["responses"]["401"]["content"]


def test_operation_ids_are_the_route_names(client) -> None:
    document = client.get("/openapi.json").json()
    ids = [op["operationId"] for ops in document["paths"].values() for op in ops.values()]
    assert len(ids) == len(set(ids))
    assert {"create_run", "read_runs", "read_run", "create_sweep", "create_rollout"} <= set(ids)


def test_a_created_run_and_sweep_say_where_they_are(client) -> None:
    created = client.post("/api/runs", json=RUN)
    assert created.status_code == 201
    assert created.headers["location"] == f"/api/runs/{created.json()['id']}"
    assert client.get(created.headers["location"]).json()["id"] == created.json()["id"]
    sweep = client.post("/api/sweeps", json={**RUN, "name": "s", "grid": {"seed": [1, 2]}})
    assert sweep.status_code == 201, sweep.text
    assert sweep.headers["location"] == f"/api/sweeps/{sweep.json()['id']}"


def test_a_method_a_path_does_not_serve_is_405_with_its_methods(client) -> None:
    for method, path, allowed in [
        ("OPTIONS", "/api/runs/1", "DELETE, GET, PATCH"),
        (
            "GET",
            "/api/helper-rewards/validate",
            "POST",
        ),  # the dashboard's static mount answered 404
        ("PUT", "/api/runs", "GET, POST"),
        # Not the 422 of PATCH /api/runs/{run_id} for a run_id "estimate":
        ("PATCH", "/api/runs/estimate", "POST"),
        ("DELETE", "/api/runs/estimate", "POST"),
    ]:
        answer = client.request(method, path)
        assert answer.status_code == 405, (method, path)
        assert answer.headers["allow"] == allowed
    assert client.get("/api/no-such-thing").status_code == 404


def test_the_405_table_is_the_openapi_documents_paths_and_methods_in_its_order(client) -> None:
    # The error handler reads the routers (cheap) instead of generating the document (0.3-1 s a new app).
    document = client.get("/openapi.json").json()
    from_document = [
        (path, sorted(method.upper() for method in ops)) for path, ops in document["paths"].items()
    ]
    from_routers = [(path, sorted(methods)) for path, methods in documented_methods().items()]
    assert from_routers == from_document


def test_tags_the_service_would_refuse_are_outside_the_schema(client) -> None:
    run_id = client.post("/api/runs", json=RUN).json()["id"]
    for tags in ([""], ["   "], ["a\x00b"]):
        assert client.patch(f"/api/runs/{run_id}", json={"tags": tags}).status_code == 422
    assert client.patch(f"/api/runs/{run_id}", json={"tags": [" kept "]}).json()["tags"] == ["kept"]
    schema = client.get("/openapi.json").json()["components"]["schemas"]["RunUpdate"]
    tag_schema = schema["properties"]["tags"]["anyOf"][0]["items"]
    assert tag_schema["minLength"] == 1 and "pattern" in tag_schema
