"""A stored run as the new-run form's values (frontend_static/runClone.js), run by node on known runs."""

from __future__ import annotations

import copy
from typing import Any

from tests.frontend.node_module import call_module

METHODS = [
    {
        "id": "implicit",
        "hyperparameters": [
            {"name": "learning_rate"},
            {"name": "num_steps"},
            {"name": "hidden_sizes"},
            {"name": "target_kl"},
            {"name": "solver"},
        ],
    },
    {
        "id": "ppo",
        "hyperparameters": [
            {"name": "learning_rate"},
            {"name": "num_steps"},
            {"name": "hidden_sizes"},
            {"name": "target_kl"},
        ],
    },
]

RUN: dict[str, Any] = {
    "id": 12,
    "env": "CartPole-v1",
    "method": "implicit",
    "helpers": [{"name": "lean", "expression": "-abs(theta)"}],
    "total_steps": 4096,
    "seed": 7,
    "delay": 3,
    "config": {"learning_rate": 0.001},
    "tags": ["a", "b"],
    "notes": "first try",
    "resolved_config": {
        "env_id": "CartPole-v1",
        "total_steps": 4096,
        "seed": 7,
        "delay": 3,
        "helpers": [{"name": "lean", "expression": "-abs(theta)"}],
        "ppo": {
            "learning_rate": 0.001,
            "num_steps": 2048,
            "hidden_sizes": [64, 64],
            "target_kl": None,
        },
        "device": "cpu",
        "torch_threads": 1,
        "run_dir": None,
        "checkpoint_every_steps": 0,
        "strict_helpers": True,
        "method": "implicit",
        "method_config": {"solver": "cg"},
    },
}


def clone(run: dict[str, Any], env_ids: list[str] | None = None) -> dict[str, Any]:
    offer = {"methods": METHODS, "envIds": env_ids}
    return call_module("runClone.js", ("cloneOfRun", [run, offer]))[0]


def test_every_setting_of_the_resolved_config_fills_its_field():
    result = clone(RUN, ["CartPole-v1", "Pendulum-v1"])
    assert result["sourceId"] == 12
    assert result["values"] == {
        "env": "CartPole-v1",
        "method": "implicit",
        "helpers": [{"name": "lean", "expression": "-abs(theta)"}],
        "total_steps": 4096,
        "seed": 7,
        "delay": 3,
        "device": "cpu",
        "strict_helpers": True,
        "tags": ["a", "b"],
        "notes": "first try",
    }
    # Every hyperparameter it trained with, not only the one its request changed (config).
    assert result["hyperparameters"] == {
        "learning_rate": 0.001,
        "num_steps": 2048,
        "hidden_sizes": [64, 64],
        "target_kl": None,
        "solver": "cg",
    }
    assert result["problems"] == []


def test_the_services_own_settings_are_listed_as_not_carried():
    names = [(s["name"], s["value"]) for s in clone(RUN)["notCarried"]]
    assert names == [("torch_threads", 1), ("run_dir", None), ("checkpoint_every_steps", 0)]


def test_a_method_no_longer_offered_is_a_problem_and_its_field_stays_unset():
    run = copy.deepcopy(RUN)
    run["method"] = run["resolved_config"]["method"] = "retired_method"
    result = clone(run)
    assert result["values"]["method"] is None
    assert result["problems"] == [
        "Run #12 trained with the method retired_method, which this service no longer offers: "
        "pick another method."
    ]


def test_an_env_not_offered_is_a_problem_only_when_the_server_lists_its_envs():
    run = copy.deepcopy(RUN)
    run["env"] = run["resolved_config"]["env_id"] = "Gone-v0"
    assert clone(run, ["CartPole-v1"])["problems"] == [
        "Run #12 trained on the environment Gone-v0, which this service does not offer: "
        "pick another environment."
    ]
    assert clone(run, [])["problems"] == []  # the server cannot say: the form's own check answers
    assert clone(run, ["CartPole-v1"])["values"]["env"] == "Gone-v0"  # still shown, to be edited


def test_a_run_without_a_resolved_config_carries_its_request_and_says_what_it_lacks():
    run = copy.deepcopy(RUN)
    run["resolved_config"] = None
    result = clone(run)
    assert result["hyperparameters"] == {"learning_rate": 0.001}
    assert result["values"]["device"] is None and result["values"]["strict_helpers"] is None
    assert result["values"]["seed"] == 7 and result["values"]["helpers"] == RUN["helpers"]
    assert [s["name"] for s in result["notCarried"]] == [
        "device",
        "strict_helpers",
        "unchanged hyperparameters",
    ]


def test_a_run_without_helpers_gives_no_helper_rows():
    run = copy.deepcopy(RUN)
    run["helpers"] = run["resolved_config"]["helpers"] = []
    assert clone(run)["values"]["helpers"] == []


def test_hyperparameters_the_chosen_method_does_not_list_are_not_carried():
    hyperparameters = clone(RUN)["hyperparameters"]
    implicit, ppo = METHODS
    results = call_module(
        "runClone.js",
        ("hyperparametersNotCarried", [hyperparameters, implicit]),
        ("hyperparametersNotCarried", [hyperparameters, ppo]),
        ("hyperparametersNotCarried", [{"num_steps": 64}, None]),
    )
    assert results == [
        [],
        [{"name": "solver", "value": "cg"}],
        [{"name": "num_steps", "value": 64}],
    ]


def test_values_are_described_as_a_designer_writes_them():
    values = [[64, 64], "cg", None, 0.001, True]
    described = call_module("runClone.js", *[("describeValue", [v]) for v in values])
    assert described == ["64, 64", "cg", "null", "0.001", "true"]


def test_settings_not_carried_are_one_sentence_grouped_by_reason():
    run = copy.deepcopy(RUN)
    old = copy.deepcopy(RUN)
    old["resolved_config"] = None
    sentences = call_module(
        "runClone.js",
        ("notCarriedSentence", [clone(run)["notCarried"]]),
        ("notCarriedSentence", [clone(old)["notCarried"]]),
        ("notCarriedSentence", [[]]),
    )
    assert sentences == [
        "Not carried: torch_threads 1, run_dir, checkpoint_every_steps 0 (set by the service for each run, "
        "not by the form).",
        "Not carried: device, strict_helpers (not stored with this run, which predates resolved configs: "
        "the form's defaults are used); unchanged hyperparameters (this run stored only the hyperparameters its "
        "request changed: the others take today's defaults).",
        "",
    ]
