"""RunPublic read from a stored Run's attributes: the derived fields, and a client's round trip of the JSON."""

from __future__ import annotations

import datetime as dt
from typing import Any

from app.db.models import Run, RunTag
from app.run_config import validate_run_request
from app.schemas import RunPublic

CREATED = dt.datetime(2024, 1, 1, tzinfo=dt.UTC)


def stored_run(**changes: Any) -> Run:
    """A Run as the store would hand it over (not added to any session)."""
    columns: dict[str, Any] = {
        "id": 7,
        "status": "queued",
        "source": "api",
        "env": "CartPole-v1",
        "method": "naive",
        "helpers": [{"name": "up", "expression": "1.0"}],
        "total_steps": 1000,
        "seed": 1,
        "delay": 0,
        "config": {"num_steps": 64},
        "notes": "",
        "created_at": CREATED,
        "iteration": 0,
        "env_steps": 0,
        "cancel_requested": False,
        "summary": {},
        "resumes": 0,
        "tags": [RunTag(tag="second", position=0), RunTag(tag="first", position=1)],
    }
    columns.update(changes)
    return Run(**columns)


def test_a_running_run_shows_its_pid_plan_eta_and_broken_helpers():
    accepted = validate_run_request(
        env="CartPole-v1",
        method="naive",
        helpers=[("up", "1.0")],
        total_steps=1000,
        seed=1,
        delay=0,
        config={"num_steps": 64},
    )
    run = stored_run(
        status="running",
        worker_pid=4321,
        env_steps=256,
        resolved_config=accepted.resolved_config,
        summary={"steps_per_second": 128.0, "helper_nonfinite": {"up": 64, "ok": 0}},
    )
    public = RunPublic.model_validate(run, from_attributes=True)
    assert accepted.resolved_config["ppo"]["num_envs"] == 1  # rollouts of 1 x 64 steps
    assert public.tags == ["second", "first"]
    assert public.worker_pid == 4321
    assert public.planned_steps == 1024  # 1000 rounded up to 16 rollouts
    assert public.eta_seconds == (1024 - 256) / 128.0
    assert public.summary.helper_nonfinite_fraction == {"up": 0.25, "ok": 0.0}
    assert public.broken_helpers == ["up"]
    (warning,) = public.warnings
    assert warning.startswith("helper 'up' was NaN or infinite on 25% of the steps so far;")


def test_an_ended_run_shows_no_pid_no_eta_and_warns_without_so_far():
    run = stored_run(
        status="failed",
        worker_pid=99,  # a stale pid is not shown
        env_steps=100,
        summary={"steps_per_second": 50.0, "helper_nonfinite": {"up": 2}},
    )
    public = RunPublic.model_validate(run, from_attributes=True)
    assert public.worker_pid is None and public.eta_seconds is None
    assert public.planned_steps is None  # no resolved config stored
    assert public.summary.helper_nonfinite_fraction == {"up": 0.02}
    (warning,) = public.warnings
    assert "on 2% of the steps;" in warning


def test_json_nulls_in_stored_columns_read_as_empty():
    run = stored_run(helpers=None, config=None, summary=None, resumes=None, tags=[])
    public = RunPublic.model_validate(run, from_attributes=True)
    assert (public.helpers, public.config, public.resumes, public.tags) == ([], {}, 0, [])
    assert public.summary.episodes == 0 and public.warnings == []


def test_a_client_reads_back_exactly_what_the_service_sent():
    run = stored_run(
        status="running", worker_pid=5, env_steps=10, summary={"helper_nonfinite": {"up": 9}}
    )
    sent = RunPublic.model_validate(run, from_attributes=True).model_dump_json()
    assert RunPublic.model_validate_json(sent).model_dump_json() == sent
