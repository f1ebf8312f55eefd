"""The form takes any registered Gymnasium id: by link (``#/new?env=...``) or typed, with its variables shown,
and a mistyped id answered with the close ones, never a silent fallback."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import Page, expect

pytestmark = pytest.mark.browser


def test_an_unlisted_env_from_a_link_shows_its_own_variables(
    page: Page, live_server, console
) -> None:
    page.goto(live_server.url + "/#/new?env=Pendulum-v1")
    environment = page.get_by_label("Environment", exact=True)
    expect(environment).to_have_value("Pendulum-v1")
    reference = page.get_by_role("complementary", name="Expression reference")
    expect(reference.get_by_text("Variables of Pendulum-v1")).to_be_visible()
    for name in ("cos_theta", "sin_theta", "theta_dot"):
        expect(reference.get_by_role("button", name=name)).to_be_visible()
    expect(page.locator("#env-status")).to_contain_text(
        "Not one of RewardLab's listed environments"
    )
    # Every registered id is offered, the listed ones first.
    options = page.locator("#env-options option")
    expect(options.first).to_have_attribute("value", "CartPole-v1")
    expect(page.locator('#env-options option[value="Ant-v5"]')).to_have_count(1)
    # The helper is checked against Pendulum's variables.
    expression = page.get_by_label("Expression", exact=True)
    expression.fill("-abs(theta_dot)")
    expect(page.get_by_role("status").filter(has_text="Valid")).to_be_visible()
    expression.fill("-abs(x)")
    expect(page.get_by_text("'x' is a variable of CartPole-v1")).to_be_visible()
    assert console.errors == []


def test_a_mistyped_env_is_answered_with_the_close_ids(page: Page, live_server, console) -> None:
    console.allowed.append((404, "/api/envs/cartpole-v1"))
    page.goto(live_server.url + "/#/new")
    environment = page.get_by_label("Environment", exact=True)
    expect(environment).to_have_value("CartPole-v1")
    environment.fill("cartpole-v1")
    environment.dispatch_event("change")
    expect(page.locator("#env-status")).to_contain_text("did you mean 'CartPole-v1'?")
    expect(environment).to_have_attribute("aria-invalid", "true")
    environment.fill("Acrobot-v1")
    environment.dispatch_event("change")
    expect(environment).not_to_have_attribute("aria-invalid", "true")
    expect(page.get_by_role("button", name="theta2_dot")).to_be_visible()
    assert console.errors == []


def test_a_refused_run_marks_each_field_and_says_why_in_words(
    page: Page, live_server, console
) -> None:
    console.allowed.append((422, "/api/runs"))
    page.goto(live_server.url + "/#/new")
    page.get_by_label("Expression", exact=True).fill("-0.1 * (abs(theta) < 0.05)")
    steps, seed = page.get_by_label("Steps", exact=True), page.get_by_label("Seed", exact=True)
    steps.fill("20000000")
    seed.fill("-1")
    page.get_by_role("button", name="Start run").click()
    expect(steps).to_have_attribute("aria-invalid", "true")
    expect(seed).to_have_attribute("aria-invalid", "true")
    expect(page.get_by_text("at most 10,000,000 (got 20,000,000)").first).to_be_visible()
    errors = page.locator(".submit-errors li")
    expect(errors).to_have_text(
        ["Steps: at most 10,000,000 (got 20,000,000)", "Seed: at least 0 (got -1)"]
    )
    # Mended, the marks go at the next try.
    steps.fill("2048")
    seed.fill("1")
    page.get_by_role("button", name="Start run").click()
    expect(page).to_have_url(re.compile(r"#/runs/\d+$"))
    assert console.errors == []


def test_a_broken_helper_joins_the_list_when_the_api_refuses_the_fields_first(
    page: Page, live_server, console
) -> None:
    console.allowed.append((422, "/api/runs"))
    console.allowed.append((422, "/api/helper-rewards/validate"))
    page.goto(live_server.url + "/#/new")
    page.get_by_label("Expression", exact=True).fill("-abs(theta) +")
    expect(page.locator(".expr-error-message").first).to_contain_text("syntax error")
    page.get_by_label("Steps", exact=True).fill("20000000")
    page.get_by_role("button", name="Start run").click()
    errors = page.locator(".submit-errors li")
    expect(errors).to_have_count(2)
    expect(errors.nth(0)).to_have_text("Steps: at most 10,000,000 (got 20,000,000)")
    expect(errors.nth(1)).to_contain_text("syntax error")
    expect(errors.nth(1)).to_contain_text("Helper ")
    assert console.errors == []


def test_the_form_sends_the_device_and_strict_helpers(page: Page, live_server, console) -> None:
    page.goto(live_server.url + "/#/new")
    page.get_by_label("Expression", exact=True).fill("-0.1 * (abs(theta) < 0.05)")
    page.get_by_label("Steps", exact=True).fill("256")
    page.get_by_label("Device", exact=True).fill("cpu")
    # The helper's check and the env's variables land asynchronously and move the form down; a click
    # before they have (a loaded CI machine) can land beside the checkbox. Wait for the form to settle.
    expect(page.get_by_role("status").filter(has_text="Valid")).to_have_count(1, timeout=30_000)
    strict = page.get_by_label("Strict helpers", exact=True)
    strict.check()
    expect(strict).to_be_checked()
    page.get_by_role("button", name="Start run").click()
    expect(page).to_have_url(re.compile(r"#/runs/\d+$"))
    run_id = int(page.url.rsplit("/", 1)[1])
    config = live_server.get_json(f"/api/runs/{run_id}")["resolved_config"]
    assert config["device"] == "cpu" and config["strict_helpers"] is True
    assert console.errors == []
