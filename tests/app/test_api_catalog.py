"""GET /api/health, /api/envs, /api/methods, /api/presets, the docs and the static frontend.

SQLite only: the catalog reads no store.
"""

import core
from tests.service_fixtures import registered_env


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


def test_presets_are_cores_experiments_curve_by_curve(client):
    body = client.get("/api/presets").json()
    assert body["count"] == len(body["data"]) > 0
    by_id = {p["id"]: p for p in body["data"]}
    for experiment in core.EXPERIMENTS.values():
        for label, config in core.reproduction_configs(experiment, seeds=1):
            name, env_id, curve, _seed = label.split("/")
            preset = by_id[f"{name}/{env_id}/{curve}"]
            run = preset["run"]
            # What the figure trains: the same env, method, helper, delay, budget and hyperparameters.
            assert (run["env"], run["method"], run["delay"], run["total_steps"]) == (
                config.env_id,
                config.method,
                config.delay,
                config.total_steps,
            )
            assert [h["expression"] for h in run["helpers"]] == [
                h.expression for h in config.helpers
            ]
            rebuilt = core.make_train_config(
                env_id=run["env"],
                method=run["method"],
                total_steps=run["total_steps"],
                delay=run["delay"],
                hyperparameters={
                    k: tuple(v) if isinstance(v, list) else v for k, v in run["config"].items()
                },
            )
            assert rebuilt.ppo == config.ppo, preset["id"]
            assert rebuilt.method_config == config.method_config, preset["id"]
    delayed = [p for p in body["data"] if p["experiment"] == "mujoco-delayed"]
    assert delayed and all(p["run"]["delay"] == 20 and not p["run"]["helpers"] for p in delayed)
    assert {
        p["run"]["config"].get("mode") for p in delayed if p["run"]["method"] == "implicit"
    } == {
        "intrinsic",
        "intrinsic_only",
    }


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


def test_any_registered_env_is_described_by_id(client):
    registered = client.get("/api/envs/registered").json()
    assert registered["listed"] == list(core.list_env_ids())
    assert registered["data"][: len(registered["listed"])] == registered["listed"]
    assert {"Pendulum-v1", "Acrobot-v1", "InvertedPendulum-v5", "Ant-v5"} <= set(registered["data"])
    assert registered["count"] == len(registered["data"]) == len(set(registered["data"]))
    pendulum = client.get("/api/envs/Pendulum-v1").json()
    assert pendulum["action_kind"] == "continuous" and pendulum["obs_dim"] == 3
    assert pendulum["action_low"] == [-2.0] and pendulum["max_episode_steps"] == 200
    assert client.get("/api/envs/CartPole-v1").json() == next(
        e for e in client.get("/api/envs").json()["data"] if e["id"] == "CartPole-v1"
    )


def test_an_env_says_what_action_is_in_a_helper(client):
    def action(env_id):
        builtins = client.get(f"/api/envs/{env_id}").json()["builtin_variables"]
        assert [b["name"] for b in builtins] == ["obs", "next_obs", "action", "t", "done"]
        return next(b for b in builtins if b["name"] == "action")

    assert action("CartPole-v1") == {
        "name": "action",
        "width": None,
        "description": "the index of the action taken (0 or 1), one number per step; "
        "action[0] is the same number",
    }
    assert action("Hopper-v5") == {
        "name": "action",
        "width": 3,
        "description": "the action taken, a vector of 3 numbers per step (action[0] to action[2], "
        "each in [-1, 1]); reduce it to one number with sum, mean, norm, max or min",
    }
    pendulum = action("Pendulum-v1")  # unlisted, one continuous entry: still a vector
    assert pendulum["width"] == 1 and "action[0] is that number" in pendulum["description"]


def test_an_unknown_env_id_is_a_404_that_suggests_the_close_ones_and_lists_once(client):
    response = client.get("/api/envs/cartpole-v1")
    assert response.status_code == 404
    detail = response.json()["detail"]
    assert "did you mean 'CartPole-v1'?" in detail
    assert detail.count("Hopper-v5") == 1
    refused = client.post(
        "/api/runs", json={"env": "Hoper-v5", "method": "ppo", "total_steps": 64}
    ).json()["detail"]
    (item,) = refused
    assert item["loc"] == ["body", "env"] and "did you mean 'Hopper-v5'" in item["msg"]
    assert item["msg"].count("CartPole-v1") == 1


def test_a_registered_env_that_cannot_be_used_is_a_422_that_says_why(client):
    # Ant-v2 needs mujoco-py, which RewardLab does not install.
    response = client.get("/api/envs/Ant-v2")
    assert response.status_code == 422
    assert "cannot be used" in response.json()["detail"]


def test_each_env_says_how_the_3d_viewer_draws_it(client):
    scenes = {
        env_id: client.get(f"/api/envs/{env_id}").json()["viewer"]
        for env_id in ("Ant-v5", "InvertedPendulum-v5", "CartPole-v1", "Acrobot-v1", "Pendulum-v1")
    }
    assert scenes["Ant-v5"]["scene"] == scenes["InvertedPendulum-v5"]["scene"] == "mujoco"
    assert scenes["CartPole-v1"]["scene"] == "cartpole"
    assert scenes["Acrobot-v1"]["scene"] == scenes["Pendulum-v1"]["scene"] == "frames"
    assert "renderer" in scenes["Acrobot-v1"]["reason"]


def test_a_rollout_of_an_env_with_no_3d_view_is_refused_before_it_is_queued(client):
    with registered_env("Blind-v0"):
        described = client.get("/api/envs/Blind-v0").json()
        assert described["viewer"]["scene"] is None
        assert described["viewer"]["reason"].startswith("no 3D scene for Blind-v0")
        run = client.post("/api/runs", json={"env": "Blind-v0", "method": "ppo", "total_steps": 64})
        assert run.status_code == 201, run.text
        refused = client.post(f"/api/runs/{run.json()['id']}/rollouts", json={})
        assert refused.status_code == 422
        assert refused.json()["detail"] == described["viewer"]["reason"]
        assert client.get(f"/api/runs/{run.json()['id']}/rollouts").json()["count"] == 0


def test_a_namespaced_env_id_is_described_and_sampled_by_its_path(client):
    with registered_env("myorg/Blind-v0"):
        described = client.get("/api/envs/myorg/Blind-v0")
        assert described.status_code == 200, described.text
        assert described.json()["id"] == "myorg/Blind-v0"
        assert client.get("/api/envs/myorg%2FBlind-v0").json()["id"] == "myorg/Blind-v0"
        samples = client.get("/api/envs/myorg/Blind-v0/samples", params={"count": 4}).json()
        assert samples["env"] == "myorg/Blind-v0" and samples["count"] == 4
        assert client.get("/api/envs/myorg/Blnd-v0").status_code == 404
