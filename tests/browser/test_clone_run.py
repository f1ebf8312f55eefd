"""Edit and rerun: "Clone run" on a run's page opens the new-run form filled with everything the run trained
with; the designer changes the seed and starts it, and the new run has the original's config but the seed.
On a service whose runs stay queued (nothing trains, so this is quick)."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from typing import Any

import pytest
from playwright.sync_api import Page, expect

from app.config import Settings
from tests.browser.conftest import ARTIFACTS
from tests.service_fixtures import LiveServer

pytestmark = pytest.mark.browser

RUN = {
    "env": "CartPole-v1",
    "method": "implicit",
    "helpers": [
        {"name": "lean", "expression": "-abs(theta)"},
        {"name": "centre", "expression": "0.05 * (abs(x) < 0.5)"},
    ],
    "total_steps": 3000,
    "seed": 7,
    "delay": 3,
    "device": "cpu",
    "strict_helpers": True,
    "config": {
        "num_steps": 256,
        "learning_rate": 0.001,
        "anneal_lr": False,
        "hidden_sizes": [32, 32],
        "target_kl": 0.02,
        "activation": "relu",
        "solver": "cg",
        "outer_learning_rate": 0.01,
        "learn_bonus": True,
    },
    "tags": ["clone-me", "baseline"],
    "notes": "The original: seed 7.",
}
"""A run far from the form's defaults in every field it has."""


def as_typed(value: Any) -> str:
    """A value as the form's field shows it (JavaScript's ``String``: 10.0 is "10", a tuple "32, 32")."""
    if value is None:
        return ""
    if isinstance(value, list):
        return ", ".join(as_typed(v) for v in value)
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def expect_form_shows(page: Page, run: dict[str, Any]) -> None:
    """Every field of the new-run form holds ``run``'s value (helpers, budget, labels, each hyperparameter)."""
    resolved = run["resolved_config"]
    expect(page.get_by_label("Environment", exact=True)).to_have_value(run["env"])
    expect(page.get_by_label("Method", exact=True)).to_have_value(run["method"])
    names = page.get_by_label("Helper name", exact=True)
    expressions = page.get_by_label("Expression", exact=True)
    expect(names).to_have_count(len(run["helpers"]))
    for i, helper in enumerate(run["helpers"]):
        expect(names.nth(i)).to_have_value(helper["name"])
        expect(expressions.nth(i)).to_have_value(helper["expression"])
    expect(page.get_by_label("Steps", exact=True)).to_have_value(str(run["total_steps"]))
    expect(page.get_by_label("Seed", exact=True)).to_have_value(str(run["seed"]))
    expect(page.get_by_label("Delay", exact=True)).to_have_value(str(run["delay"]))
    expect(page.get_by_label("Device", exact=True)).to_have_value(resolved["device"])
    strict = page.get_by_label("Strict helpers", exact=True)
    expect(strict).to_be_checked(checked=resolved["strict_helpers"])
    expect(page.get_by_label("Tags", exact=True)).to_have_value(", ".join(run["tags"]))
    expect(page.get_by_label("Notes", exact=True)).to_have_value(run["notes"])
    hyperparameters = {**resolved["ppo"], **resolved["method_config"]}
    expect(page.locator(".hp-field")).to_have_count(len(hyperparameters))
    for name, value in hyperparameters.items():
        control = page.locator(f"#hp-{name}")
        if isinstance(value, bool):
            expect(control).to_be_checked(checked=value)
        else:
            expect(control).to_have_value(as_typed(value))


def test_clone_fills_the_form_with_the_run_and_starts_a_new_run_with_only_the_edit(
    make_settings: Callable[..., Settings],
    make_live_server: Callable[..., LiveServer],
    idle_runner,
    make_page: Callable[[], Page],
    console,
    stand_ins,
) -> None:
    with make_live_server(make_settings(), idle_runner) as server:
        page = make_page()
        stand_ins(page, server)
        original = server.post_json("/api/runs", RUN)
        original = server.get_json(f"/api/runs/{original['id']}")
        run_id = original["id"]

        page.goto(f"{server.url}/#/runs/{run_id}")
        expect(page.get_by_role("heading", name=f"Run {run_id}", exact=True)).to_be_visible()
        page.get_by_role("link", name="Clone run").click()
        expect(page).to_have_url(re.compile(rf"#/new\?clone={run_id}$"))
        banner = page.get_by_test_id("clone-banner")
        expect(banner).to_contain_text(f"Cloned from run #{run_id} — edit and start.")
        expect(banner.get_by_role("link", name=f"run #{run_id}")).to_have_attribute(
            "href", f"#/runs/{run_id}"
        )
        expect(page).to_have_title(f"Clone of run {run_id} · RewardLab")
        # The method's card is open: the changed hyperparameters are in sight, and counted.
        expect(page.locator("details.advanced")).to_have_attribute("open", "")
        expect(page.locator(".summary-count")).to_have_text(f"{len(RUN['config'])} changed")
        # What the form has no field for is named; nothing keeps the clone from training as the original.
        expect(page.get_by_test_id("clone-settings-not-carried")).to_contain_text(
            "Not carried: torch_threads 1, run_dir, checkpoint_every_steps 0 (set by the service for"
            " each run, not by the form)."
        )
        expect(page.get_by_test_id("clone-hyperparameters-not-carried")).to_be_hidden()
        expect(banner.locator(".clone-problems")).to_have_count(0)
        expect_form_shows(page, original)
        expect(page.get_by_role("status").filter(has_text="Valid")).to_have_count(2)
        # Not the screenshot fixture: it starts the real-worker live_server on this test's database too,
        # whose scheduler would then train these queued runs.
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "new-run-clone.png"), full_page=True, timeout=60_000)

        # It survives a reload: the URL says what to clone.
        page.reload()
        expect_form_shows(page, original)

        # Switching to a method without some of its hyperparameters says which the new run would lack.
        page.get_by_label("Method", exact=True).select_option("ppo")
        expect(page.get_by_test_id("clone-hyperparameters-not-carried")).to_contain_text(
            "Not carried: mode shaping, learn_helper_weights true, learn_bonus true"
        )
        page.get_by_label("Method", exact=True).select_option("implicit")
        expect(page.get_by_test_id("clone-hyperparameters-not-carried")).to_be_hidden()

        page.get_by_label("Seed", exact=True).fill("8")
        page.get_by_role("button", name="Start run").click()
        expect(page).to_have_url(re.compile(rf"#/runs/{run_id + 1}$"))
        expect(page.get_by_role("heading", name=f"Run {run_id + 1}", exact=True)).to_be_visible()

        clone = server.get_json(f"/api/runs/{run_id + 1}")
        assert clone["seed"] == 8 and clone["resolved_config"]["seed"] == 8
        assert clone["resolved_config"] == {**original["resolved_config"], "seed": 8}
        for key in ("env", "method", "helpers", "total_steps", "delay", "config", "tags", "notes"):
            assert clone[key] == original[key], key
        # The original is left as it was (and nothing trains here: it is still queued).
        assert server.get_json(f"/api/runs/{run_id}") == original
        assert console.errors == [], console.errors


def test_a_clone_says_when_its_method_is_gone_or_its_run_is_missing(
    make_settings: Callable[..., Settings],
    make_live_server: Callable[..., LiveServer],
    idle_runner,
    make_page: Callable[[], Page],
    console,
    stand_ins,
) -> None:
    with make_live_server(make_settings(), idle_runner) as server:
        page = make_page()
        stand_ins(page, server)
        run = server.post_json("/api/runs", RUN)
        # A run of a method this service no longer has (as after an upgrade): its stored JSON says so.
        gone = {**run, "method": "old_method"}
        gone["resolved_config"] = {**run["resolved_config"], "method": "old_method"}
        page.route(
            re.compile(rf".*/api/runs/{run['id']}$"),
            lambda route: route.fulfill(
                status=200, content_type="application/json", body=json.dumps(gone)
            ),
        )
        page.goto(f"{server.url}/#/new?clone={run['id']}")
        problems = page.get_by_test_id("clone-banner").locator(".clone-problems")
        expect(problems).to_have_text(
            f"Run #{run['id']} trained with the method old_method, which this service no longer"
            " offers: pick another method."
        )
        expect(page.get_by_label("Seed", exact=True)).to_have_value("7")
        # A preset replaces every field: the page stops calling itself a clone, and so does its URL.
        page.get_by_label("Preset", exact=True).select_option(
            label="CartPole with a harmful helper: CartPole-v1, implicit"
        )
        expect(page.get_by_test_id("clone-banner")).to_have_count(0)
        expect(page).to_have_url(re.compile(r"#/new$"))
        expect(page).to_have_title("New run · RewardLab")

        # A run that is not there: said, and the form starts from scratch.
        console.allowed.append((404, "/api/runs/999"))
        page.goto(f"{server.url}/#/new?clone=999")
        expect(page.get_by_test_id("clone-banner")).to_have_text(
            "Run #999 was not found, so there is nothing to clone: the form starts from scratch."
        )
        expect(page.get_by_label("Seed", exact=True)).to_have_value("1")
        expect(page.get_by_label("Helper name", exact=True)).to_have_value("upright")
        assert console.errors == [], console.errors
