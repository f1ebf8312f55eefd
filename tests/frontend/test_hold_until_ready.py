"""dom.js's ``holdUntilReady``, through which the run and compare pages take their live events: what arrives
while a page loads is held, then replayed in order once it is ready (run by node)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from tests.frontend.node_module import NODE

SCENARIO = Path(__file__).with_name("hold_until_ready_scenarios.mjs")


def test_events_during_the_load_are_replayed_in_order_once_and_later_ones_pass_straight_through():
    done = subprocess.run(
        [NODE, str(SCENARIO)], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["beforeReady"] == 0  # nothing reaches the page before it is ready
    assert result["seen"] == [
        {"event": "queued", "whileReady": True},
        {"event": "running", "whileReady": True},
        {"event": "finished", "whileReady": True},
        {"event": "deleted", "whileReady": True},
    ]
