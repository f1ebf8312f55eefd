"""The map of a helper's z over two state variables (GET /api/runs/{id}/helper-weights/map), against a short
real implicit CartPole run: the grid's z equals the reward model evaluated by hand on the same inputs, the held
values are the medians of the visited states, checkpoints are chosen by env step, and each refusal says why."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

import core
from app.config import Settings
from app.main import create_app
from tests.service_fixtures import TINY_CONFIG, fresh_store_url, run_body, submit, trained_run

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message=".*starlette.testclient.*")
    from fastapi.testclient import TestClient

HARMFUL = {"name": "harmful", "expression": "-0.1 * (abs(theta) < 0.05)"}
CONSTANT = {"name": "constant", "expression": "0.5"}
IMPLICIT_RUN = {
    "env": "CartPole-v1",
    "method": "implicit",
    "helpers": [HARMFUL, CONSTANT],
    "total_steps": 384,
    "seed": 1,
    # A state-dependent z, so that the map is not flat.
    "config": {**TINY_CONFIG, "state_dependent_weights": True},
}
CARTPOLE = ("x", "x_dot", "theta", "theta_dot")


@pytest.fixture(scope="module")
def trained(tmp_path_factory, store, request):
    """One service with real workers and a finished 384-step implicit CartPole run (its id and folder)."""
    tmp = tmp_path_factory.mktemp("zmap")
    settings = Settings(
        host="127.0.0.1",
        database_url=fresh_store_url(request, store, tmp),
        artifact_root=tmp / "runs",
        token=None,
        worker_niceness=0,
        scheduler_tick_s=0.1,
        viewer=False,
    )
    with TestClient(create_app(settings)) as client:
        run_id = trained_run(client, IMPLICIT_RUN, timeout=120)["id"]
        yield client, run_id, tmp / "runs" / str(run_id) / "checkpoints"


def checkpoint_file(folder, step: int):
    return folder / f"step_{step:09d}.pt"


def by_hand(path, body: dict, helper_index: int) -> np.ndarray:
    """z of the reward model on the map's grid, every input built here: raw states from the response's grid
    and held values, the checkpoint's normaliser, the policy's deterministic action, the stored centre."""
    learned = core.LearnedReward(path)
    shape = (len(body["y_values"]), len(body["x_values"]))
    values = {name: np.full(shape, v) for name, v in body["held"].items()}
    values[body["x"]] = np.broadcast_to(np.asarray(body["x_values"])[None, :], shape)
    values[body["y"]] = np.broadcast_to(np.asarray(body["y_values"])[:, None], shape)
    raw = np.stack([values[name] for name in CARTPOLE], axis=-1).reshape(-1, 4)
    policy = learned.policy
    obs = torch.as_tensor(policy.normalizer.normalize(raw), dtype=torch.float32)
    actions = torch.as_tensor(policy.act(raw, deterministic=True).astype(np.int64))
    model = learned.transform.reward_model  # type: ignore[attr-defined]
    with torch.no_grad():
        z = model.helper_weights(obs, actions, centre="stored")[:, helper_index]
    return z.double().numpy().reshape(len(body["y_values"]), len(body["x_values"]))


def test_the_map_is_the_reward_models_z_on_the_same_grid(trained):
    client, run_id, folder = trained
    for helper_index, helper in enumerate(("harmful", "constant")):
        response = client.get(
            f"/api/runs/{run_id}/helper-weights/map", params={"helper": helper, "size": 12}
        )
        assert response.status_code == 200, response.text
        body = response.json()
        assert body["helper"] == helper and body["helpers"] == ["harmful", "constant"]
        assert (body["x"], body["y"]) == ("theta", "theta_dot")  # CartPole's defaults
        assert body["variables"] == list(CARTPOLE)
        assert len(body["x_values"]) == len(body["y_values"]) == 12
        assert len(body["z"]) == 12 and all(len(row) == 12 for row in body["z"])
        expected = by_hand(checkpoint_file(folder, body["checkpoint"]), body, helper_index)
        np.testing.assert_allclose(np.asarray(body["z"]), expected, rtol=0, atol=1e-6)
        assert np.ptp(expected) > 0  # state-dependent: the map is not flat
        assert body["state_dependent"] is True
        bound = max(1.0, float(np.abs(expected).max()))
        assert body["colour_bound"] == pytest.approx(bound, abs=1e-9)


def test_with_the_default_config_the_map_is_flat_at_the_learned_weight(trained):
    # The service's default: one learned z per helper (no state-dependent part), so the map is z̄ everywhere.
    client, _, _ = trained
    run_id = trained_run(client, {**IMPLICIT_RUN, "config": TINY_CONFIG}, timeout=120)["id"]
    response = client.get(f"/api/runs/{run_id}/helper-weights/map", params={"size": 8})
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["state_dependent"] is False
    z = np.asarray(body["z"])
    np.testing.assert_allclose(z, body["base_weight"], rtol=0, atol=1e-9)
    assert body["base_weight"] != 1.0  # learned: it moved from its initial 1


def test_visited_states_are_a_seeded_deterministic_episode_and_held_values_their_medians(trained):
    client, run_id, folder = trained
    body = client.get(
        f"/api/runs/{run_id}/helper-weights/map", params={"seed": 3, "size": 8}
    ).json()
    policy = core.load_policy(checkpoint_file(folder, body["checkpoint"]))
    env = core.make_env("CartPole-v1")
    obs, _ = env.reset(seed=3)
    states = []
    for _ in range(1000):
        states.append(np.asarray(obs, dtype=np.float64))
        action = int(policy.act(np.asarray(obs)[None], deterministic=True)[0])
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    states_array = np.asarray(states)
    np.testing.assert_allclose(np.asarray(body["visited"]), states_array[:, [2, 3]], atol=1e-12)
    assert body["held"] == pytest.approx(
        {"x": float(np.median(states_array[:, 0])), "x_dot": float(np.median(states_array[:, 1]))},
        abs=1e-12,
    )
    # The default ranges are the visited ones widened by 20% of their span on each side.
    for axis, column in (("x_values", 2), ("y_values", 3)):
        low, high = states_array[:, column].min(), states_array[:, column].max()
        pad = 0.2 * (high - low)
        assert body[axis][0] == pytest.approx(low - pad) and body[axis][-1] == pytest.approx(
            high + pad
        )


def test_a_checkpoint_is_chosen_by_its_env_steps_and_the_latest_by_default(trained):
    client, run_id, folder = trained
    listed = [c["env_steps"] for c in client.get(f"/api/runs/{run_id}/checkpoints").json()["data"]]
    assert len(listed) >= 3
    latest = client.get(f"/api/runs/{run_id}/helper-weights/map", params={"size": 8}).json()
    assert latest["checkpoints"] == listed and latest["checkpoint"] == listed[-1]
    first = client.get(
        f"/api/runs/{run_id}/helper-weights/map", params={"size": 8, "checkpoint": listed[0]}
    ).json()
    assert first["checkpoint"] == listed[0] and first["checkpoints"] == listed
    expected = by_hand(checkpoint_file(folder, listed[0]), first, 0)
    np.testing.assert_allclose(np.asarray(first["z"]), expected, rtol=0, atol=1e-6)
    assert first["z"] != latest["z"]


def test_given_ranges_and_other_variables_are_honoured(trained):
    client, run_id, folder = trained
    params = {"x": "x", "y": "theta", "x_min": -1.0, "x_max": 1.0, "y_min": -0.2, "size": 9}
    body = client.get(f"/api/runs/{run_id}/helper-weights/map", params=params).json()
    assert (body["x"], body["y"]) == ("x", "theta")
    assert body["x_values"] == pytest.approx(list(np.linspace(-1.0, 1.0, 9)))
    assert body["y_values"][0] == pytest.approx(-0.2) and body["y_values"][-1] > -0.2
    assert set(body["held"]) == {"x_dot", "theta_dot"}
    expected = by_hand(checkpoint_file(folder, body["checkpoint"]), body, 0)
    np.testing.assert_allclose(np.asarray(body["z"]), expected, rtol=0, atol=1e-6)


def test_refusals_of_the_trained_run_say_why(trained):
    client, run_id, _ = trained
    url = f"/api/runs/{run_id}/helper-weights/map"
    unknown_helper = client.get(url, params={"helper": "upright"})
    assert unknown_helper.status_code == 422
    item = unknown_helper.json()["detail"][0]
    assert item["loc"] == ["query", "helper"] and item["valid"] == ["harmful", "constant"]
    assert "no helper 'upright'" in item["msg"]
    unknown_variable = client.get(url, params={"y": "torso_z"})
    assert unknown_variable.status_code == 422
    item = unknown_variable.json()["detail"][0]
    assert item["loc"] == ["query", "y"] and item["valid"] == list(CARTPOLE)
    assert "x, x_dot, theta, theta_dot" in item["msg"]
    same = client.get(url, params={"x": "theta", "y": "theta"})
    assert same.status_code == 422 and "two different variables" in same.json()["detail"]
    missing = client.get(url, params={"checkpoint": 7})
    steps = [c["env_steps"] for c in client.get(f"/api/runs/{run_id}/checkpoints").json()["data"]]
    assert missing.status_code == 422
    assert ", ".join(map(str, steps)) in missing.json()["detail"]
    empty = client.get(url, params={"x_min": 0.5, "x_max": 0.5})
    assert empty.status_code == 422 and "min < max" in empty.json()["detail"]
    assert client.get(url, params={"size": 7}).status_code == 422
    assert client.get(url, params={"size": 65}).status_code == 422
    assert client.get("/api/runs/9999/helper-weights/map").status_code == 404


def test_runs_without_helper_weights_or_checkpoints_are_409s(client):
    naive = submit(client, helpers=[HARMFUL])
    response = client.get(f"/api/runs/{naive}/helper-weights/map")
    assert response.status_code == 409
    assert "method naive learns no helper weights" in response.json()["detail"]
    assert "implicit" in response.json()["detail"]
    no_helpers = submit(client, method="implicit")
    response = client.get(f"/api/runs/{no_helpers}/helper-weights/map")
    assert response.status_code == 409 and "no helpers" in response.json()["detail"]
    queued = client.post("/api/runs", json=run_body(method="implicit", helpers=[HARMFUL])).json()
    response = client.get(f"/api/runs/{queued['id']}/helper-weights/map")
    assert response.status_code == 409 and "no checkpoint yet" in response.json()["detail"]


def test_the_core_function_refuses_a_method_without_helper_weights(tmp_path):
    config = core.make_train_config(
        env_id="CartPole-v1",
        method="naive",
        total_steps=64,
        helpers=(core.HelperSpec(name="harmful", expression=HARMFUL["expression"]),),
        hyperparameters=TINY_CONFIG,
        run_dir=str(tmp_path),
    )
    paths = [e.path for e in core.train(config) if isinstance(e, core.CheckpointSaved)]
    with pytest.raises(core.HelperWeightMapError, match="learns no helper weight") as error:
        core.helper_weight_map(paths[-1], helper="harmful", x="theta", y="theta_dot")
    assert error.value.kind == "no_helper_weights"
