"""POST /api/helper-rewards/validate and /evaluate: positions of errors, values, and refused samples.

SQLite only: expressions are checked without the store.
"""

import pytest


def test_a_valid_expression_is_accepted(client):
    response = client.post(
        "/api/helper-rewards/validate",
        json={"env": "CartPole-v1", "expression": "-0.1 * (abs(theta) < 0.05)"},
    )
    assert response.status_code == 200
    assert response.json()["valid"] is True


@pytest.mark.parametrize(
    ("expression", "position", "end_position", "fragment"),
    [
        ("theta + thetaa", 8, 14, "unknown name 'thetaa'"),
        ("theta +", 7, 7, "syntax error"),
        ("obs.x", 3, 5, "attribute access is not allowed"),
        ("log(-1 + 0*theta)", 0, 17, "no finite value"),
    ],
)
def test_a_refused_expression_gets_422_with_its_0_based_position(
    client, expression, position, end_position, fragment
):
    response = client.post(
        "/api/helper-rewards/validate", json={"env": "CartPole-v1", "expression": expression}
    )
    assert response.status_code == 422
    (error,) = response.json()["detail"]
    assert fragment in error["msg"]
    assert (error["position"], error["end_position"]) == (position, end_position)
    assert error["type"] == "helper_reward"


def test_a_discrete_action_is_one_number_and_a_vector_result_names_the_reductions(client):
    samples = [
        {"obs": [0.0, 0.0, theta, 0.0], "action": index, "next_obs": [0.0] * 4}
        for theta, index in ((0.1, 1), (0.1, 0), (-0.1, 0), (-0.1, 1))
    ]
    body = client.post(
        "/api/helper-rewards/evaluate",
        json={
            "env": "CartPole-v1",
            "expression": "(theta > 0) == (action > 0.5)",
            "samples": samples,
        },
    ).json()
    assert body["values"] == [1.0, 0.0, 1.0, 0.0]
    response = client.post(
        "/api/helper-rewards/validate", json={"env": "Hopper-v5", "expression": " abs(action)"}
    )
    assert response.status_code == 422
    (error,) = response.json()["detail"]
    assert error["msg"] == (
        "the expression gives a vector of 3 numbers per step; reduce it to one number with "
        "sum(...), mean(...), norm(...), max(...) or min(...), e.g. sum(abs(action))"
    )
    assert (error["position"], error["end_position"]) == (1, 12)


def test_validate_names_an_unknown_env(client):
    response = client.post(
        "/api/helper-rewards/validate", json={"env": "NoSuchEnv-v0", "expression": "1"}
    )
    assert response.status_code == 422
    (error,) = response.json()["detail"]
    assert error["loc"] == ["body", "env"] and "NoSuchEnv-v0" in error["msg"]


def test_validate_refuses_a_missing_field(client):
    response = client.post("/api/helper-rewards/validate", json={"env": "CartPole-v1"})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "expression"]


def test_evaluate_returns_one_value_per_sample(client):
    samples = [
        {"obs": [0.0, 0.0, 0.1, 0.0], "action": 1, "next_obs": [0.0, 0.0, 0.2, 0.0]},
        {
            "obs": [0.0, 0.0, -0.3, 0.0],
            "action": 0,
            "next_obs": [0.0, 0.0, 0.0, 0.0],
            "t": 7,
            "done": True,
        },
    ]
    response = client.post(
        "/api/helper-rewards/evaluate",
        json={
            "env": "CartPole-v1",
            "expression": "2 * theta + action[0] + 10 * done + t",
            "samples": samples,
        },
    )
    assert response.status_code == 200, response.json()
    body = response.json()
    assert body["values"] == pytest.approx([2 * 0.1 + 1, 2 * -0.3 + 0 + 10 + 7])
    assert body["num_nonfinite"] == 0 and body["num_clipped"] == 0


def test_evaluate_reports_non_finite_values_as_zero_and_counts_them(client):
    samples = [
        {"obs": [0.0, 0.0, theta, 0.0], "action": 0, "next_obs": [0.0, 0.0, 0.0, 0.0]}
        for theta in (1.0, -1.0)
    ]
    body = client.post(
        "/api/helper-rewards/evaluate",
        json={"env": "CartPole-v1", "expression": "log(theta)", "samples": samples},
    ).json()
    assert body["values"] == [0.0, 0.0]
    assert body["num_nonfinite"] == 1
    assert body["broken"] is True  # 1 of 2 samples is far over core.HELPER_WARNING_FRACTION


def test_a_helper_broken_on_at_most_the_threshold_of_the_samples_is_not_broken(client):
    # One NaN in 101 samples: 0.99 %, just under core.HELPER_WARNING_FRACTION (1 %); two are over it.
    def body(num_nan):
        thetas = [-1.0] * num_nan + [1.0] * (101 - num_nan)
        samples = [
            {"obs": [0.0, 0.0, th, 0.0], "action": 0, "next_obs": [0.0] * 4} for th in thetas
        ]
        return {"env": "CartPole-v1", "expression": "log(theta)", "samples": samples}

    one = client.post("/api/helper-rewards/evaluate", json=body(1)).json()
    two = client.post("/api/helper-rewards/evaluate", json=body(2)).json()
    assert (one["num_nonfinite"], one["broken"]) == (1, False)
    assert (two["num_nonfinite"], two["broken"]) == (2, True)


def test_evaluate_takes_continuous_actions_as_vectors(client):
    samples = [{"obs": [0.0] * 11, "action": [0.5, -0.5, 1.0], "next_obs": [0.0] * 11}]
    body = client.post(
        "/api/helper-rewards/evaluate",
        json={"env": "Hopper-v5", "expression": "mean(abs(action))", "samples": samples},
    ).json()
    assert body["values"] == pytest.approx([2.0 / 3.0])


def test_evaluate_names_the_sample_and_field_of_a_wrong_shape(client):
    samples = [
        {"obs": [0.0] * 4, "action": 0, "next_obs": [0.0] * 4},
        {"obs": [0.0] * 3, "action": 0, "next_obs": [0.0] * 4},
    ]
    response = client.post(
        "/api/helper-rewards/evaluate",
        json={"env": "CartPole-v1", "expression": "theta", "samples": samples},
    )
    assert response.status_code == 422
    (error,) = response.json()["detail"]
    assert error["loc"] == ["body", "samples", 1, "obs"]
    assert "samples[1].obs" in error["msg"] and "4" in error["msg"] and "3" in error["msg"]


def test_evaluate_refuses_a_bad_expression_with_its_position(client):
    samples = [{"obs": [0.0] * 4, "action": 0, "next_obs": [0.0] * 4}]
    response = client.post(
        "/api/helper-rewards/evaluate",
        json={"env": "CartPole-v1", "expression": "thetaa", "samples": samples},
    )
    assert response.status_code == 422
    (error,) = response.json()["detail"]
    assert (error["position"], error["end_position"]) == (0, 6)


def test_evaluate_needs_at_least_one_sample(client):
    response = client.post(
        "/api/helper-rewards/evaluate",
        json={"env": "CartPole-v1", "expression": "1", "samples": []},
    )
    assert response.status_code == 422


def test_the_languages_functions_are_listed(client):
    body = client.get("/api/helper-rewards/functions").json()
    by_name = {f["name"]: f for f in body["data"]}
    assert body["count"] == len(by_name) and {"abs", "clip", "mean", "rand"} <= set(by_name)
    assert by_name["clip"]["signature"] == "clip(x, lo, hi)"


def test_env_samples_are_real_transitions_that_evaluate_accepts(client):
    body = client.get("/api/envs/CartPole-v1/samples", params={"count": 16, "seed": 3}).json()
    assert (body["env"], body["seed"], body["count"]) == ("CartPole-v1", 3, 16)
    assert all(
        len(s["obs"]) == 4 and len(s["next_obs"]) == 4 and len(s["action"]) == 1
        for s in body["samples"]
    )
    assert (
        body == client.get("/api/envs/CartPole-v1/samples", params={"count": 16, "seed": 3}).json()
    )
    values = client.post(
        "/api/helper-rewards/evaluate",
        json={"env": "CartPole-v1", "expression": "theta", "samples": body["samples"]},
    ).json()["values"]
    assert values == [s["obs"][2] for s in body["samples"]]
    assert client.get("/api/envs/NoSuchEnv-v0/samples").status_code == 404
    assert client.get("/api/envs/CartPole-v1/samples", params={"count": 0}).status_code == 422
