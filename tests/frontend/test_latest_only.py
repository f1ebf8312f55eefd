"""dom.js's ``latestOnly``, which the compare page and the runs list refetch through: run by node on scenarios
where answers arrive out of order (``latest_only_scenarios.mjs``)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from tests.frontend.node_module import NODE

SCENARIOS = Path(__file__).with_name("latest_only_scenarios.mjs")


def run_scenarios() -> dict:
    done = subprocess.run(
        [NODE, str(SCENARIOS)], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_the_last_fetch_starts_after_the_last_change_and_a_slow_older_answer_never_wins():
    result = run_scenarios()["eventsDuringASlowFetch"]
    # Three refetches asked during the first fetch make one more fetch, which sees the final store.
    assert result["starts"] == [0, 3]
    assert result["shown"] == result["store"] == 3


def test_a_failed_fetch_still_lets_the_queued_one_run():
    result = run_scenarios()["aFailedFetchDoesNotStopTheNext"]
    assert result == {"first": "offline", "second": "ok", "calls": 2}
