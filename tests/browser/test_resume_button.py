"""The run page's Resume button, against the real service: a run whose worker was SIGKILLed (failed, as after
an out-of-memory kill) resumes from its newest checkpoint and finishes with exactly its requested steps."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from playwright.sync_api import Page, expect

from tests.service_fixtures import LiveServer

pytestmark = pytest.mark.browser

TOTAL_STEPS = 64 * 200
TRAIN_TIMEOUT_MS = (
    180_000  # a bound on waiting for training under a loaded machine (xdist), not a speed check
)


def test_a_run_whose_worker_died_resumes_from_the_run_page(
    live_server: LiveServer, page: Page, console, screenshot: Callable[[str], Path]
) -> None:
    server = live_server
    run = server.post_json(
        "/api/runs",
        {
            "env": "CartPole-v1",
            "method": "ppo",
            "total_steps": TOTAL_STEPS,
            "config": {"num_steps": 64, "num_minibatches": 2, "num_epochs": 2},
        },
    )
    run_id = run["id"]
    page.goto(server.url + f"/#/runs/{run_id}")
    deadline = time.monotonic() + TRAIN_TIMEOUT_MS / 1000
    while (run := server.get_json(f"/api/runs/{run_id}"))["env_steps"] < TOTAL_STEPS // 3:
        assert run["status"] in ("queued", "running") and time.monotonic() < deadline, run
        time.sleep(0.05)
    os.kill(run["worker_pid"], signal.SIGKILL)

    resume = page.get_by_role("button", name="Resume run")
    expect(page.locator(".badge-host")).to_contain_text("failed", timeout=TRAIN_TIMEOUT_MS)
    expect(resume).to_be_visible()
    screenshot("run-resume-button")
    resume.click()
    expect(page.locator(".badge-host")).to_contain_text("finished", timeout=TRAIN_TIMEOUT_MS)
    expect(resume).to_be_hidden()
    finished = server.get_json(f"/api/runs/{run_id}")
    assert finished["env_steps"] == TOTAL_STEPS and finished["resumes"] == 1
    steps = server.get_json(f"/api/runs/{run_id}/metrics?keys=train/entropy")["series"][
        "train/entropy"
    ]["steps"]
    assert steps == list(range(64, TOTAL_STEPS + 1, 64))
    assert console.errors == []
