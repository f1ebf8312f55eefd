"""The local runner's processes started ahead (``warm_workers``): one per free slot, each trains one run.

Runs on SQLite only: the pool is the runner's own bookkeeping of processes; the store's part (the run's
worker pid) is what every test of test_worker.py checks on both stores.
"""

import os
import signal

from app.worker.recovery import pid_alive
from tests.service_fixtures import submit

STARTS_WITHIN_S = 120
EXITS_WITHIN_S = 60


def test_a_run_goes_to_a_process_started_ahead_and_a_fresh_one_takes_each_free_slot(
    make_settings, make_client, wait_for_status, poll
):
    client = make_client(make_settings(max_workers=2))
    runner = client.app.state.runner
    ahead = poll(
        lambda: sorted(runner.standby_pids) if len(runner.standby_pids) == 2 else None,
        timeout=STARTS_WITHIN_S,
    )

    long_run = submit(client, total_steps=1_000_000)
    pid = poll(
        lambda: client.get(f"/api/runs/{long_run}").json()["worker_pid"], timeout=STARTS_WITHIN_S
    )
    assert pid in ahead, "the run did not go to a process started ahead"
    poll(
        lambda: client.get(f"/api/runs/{long_run}").json()["env_steps"] > 0, timeout=STARTS_WITHIN_S
    )
    # One slot is busy, so one process waits: the other one started ahead, not a new one beside it.
    assert runner.standby_pids == [p for p in ahead if p != pid]

    client.post(f"/api/runs/{long_run}/cancel")
    assert (
        wait_for_status(client, long_run, {"cancelled"}, timeout=EXITS_WITHIN_S)["status"]
        == "cancelled"
    )
    poll(lambda: not pid_alive(pid), timeout=EXITS_WITHIN_S)
    # The trained process is gone for good; its slot gets a fresh process, never the used one.
    refilled = poll(
        lambda: runner.standby_pids if len(runner.standby_pids) == 2 else None,
        timeout=STARTS_WITHIN_S,
    )
    assert pid not in refilled

    runner.shutdown()  # ends the waiting processes too (the client's own shutdown then does nothing)
    poll(lambda: not any(pid_alive(p) for p in refilled), timeout=EXITS_WITHIN_S)


def test_a_process_that_died_while_waiting_is_replaced_and_the_next_run_still_trains(
    make_settings, make_client, wait_for_status, poll
):
    client = make_client(make_settings(max_workers=1))
    runner = client.app.state.runner
    [dead] = poll(lambda: runner.standby_pids, timeout=STARTS_WITHIN_S)
    os.kill(dead, signal.SIGKILL)
    [fresh] = poll(lambda: [p for p in runner.standby_pids if p != dead], timeout=STARTS_WITHIN_S)

    run_id = submit(client)
    run = wait_for_status(client, run_id, {"finished", "failed"}, timeout=STARTS_WITHIN_S)
    assert run["status"] == "finished", run["error"]
    assert runner.status(run_id).pid == fresh


def test_without_warm_workers_nothing_waits_and_each_run_gets_a_process_of_its_own(
    make_settings, make_client, wait_for_status, poll
):
    client = make_client(make_settings(max_workers=1, warm_workers=False))
    runner = client.app.state.runner
    first, second = submit(client), submit(client, seed=2)
    pids = []
    for run_id in (first, second):
        run = wait_for_status(client, run_id, {"finished", "failed"}, timeout=STARTS_WITHIN_S)
        assert run["status"] == "finished", run["error"]
        pids.append(runner.status(run_id).pid)
    assert None not in pids and pids[0] != pids[1]
    assert runner.standby_pids == []
