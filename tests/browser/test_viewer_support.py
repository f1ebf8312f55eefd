"""The run page says before any rollout how the 3D view draws the run's env, and turns the button off, saying
why, for an env it cannot draw."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import Page, expect

from tests.service_fixtures import registered_env

pytestmark = pytest.mark.browser


@pytest.fixture
def blind_env():
    with registered_env("Blind-v0") as env_id:
        yield env_id


def test_the_run_page_turns_the_3d_view_off_for_an_env_it_cannot_draw_and_says_why(
    make_live_server, make_settings, idle_runner, make_page, console, blind_env
) -> None:
    with make_live_server(make_settings(), runner=idle_runner) as server:
        blind = server.post_json(
            "/api/runs", {"env": blind_env, "method": "ppo", "total_steps": 64}
        )
        acrobot = server.post_json(
            "/api/runs", {"env": "Acrobot-v1", "method": "ppo", "total_steps": 64}
        )
        page: Page = make_page()
        page.goto(f"{server.url}/#/runs/{blind['id']}")
        button = page.get_by_role("button", name="Open 3D view")
        expect(button).to_be_disabled()
        note = page.get_by_test_id("no-3d-view")
        expect(note).to_contain_text("No 3D scene for Blind-v0: it is not a MuJoCo env")
        expect(button).to_have_attribute("title", re.compile("rgb_array"))

        page.goto(f"{server.url}/#/runs/{acrobot['id']}")
        button = page.get_by_role("button", name="Open 3D view")
        expect(button).to_have_attribute("title", re.compile("env's own renderer"))
        expect(button).to_be_enabled()
        expect(page.get_by_test_id("no-3d-view")).to_have_count(0)
    assert console.errors == []
