"""The worker's batching recorder: every event stored once and in order, a cancel seen, the first point at once."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session

import core
from app.db.crud.metrics import read_metric_series
from app.db.crud.queue import claim_run, request_cancel
from app.db.crud.runs import read_run
from app.db.engine import make_engine
from app.db.models import MetricPoint, RunEvent
from app.worker.recording import BatchingRecorder, RunRecorder
from tests.service_fixtures import submit

pytestmark = pytest.mark.all_stores


def metrics(iteration: int) -> core.Metrics:
    return core.Metrics(
        iteration=iteration, env_steps=64 * iteration, values={"train/value_loss": float(iteration)}
    )


@pytest.fixture
def recorder(client, settings):
    run_id = submit(client)
    engine = make_engine(settings.database_url, pool_size=2)
    with Session(engine) as session, session.begin():
        claim_run(session=session, run_id=run_id, runner_pid=1, host="h", run_dir="/tmp/x")
    yield RunRecorder(engine=engine, run_id=run_id)
    engine.dispose()


def stored_steps(recorder: RunRecorder) -> list[int]:
    with Session(recorder.engine) as session:
        return sorted(
            session.scalars(
                select(MetricPoint.step).where(MetricPoint.run_id == recorder.run_id)
            ).all()
        )


def metrics_payloads(recorder: RunRecorder) -> list[dict]:
    """The run's stored ``metrics`` stream events, in order."""
    with Session(recorder.engine) as session:
        return list(
            session.scalars(
                select(RunEvent.payload)
                .where(RunEvent.run_id == recorder.run_id, RunEvent.kind == "metrics")
                .order_by(RunEvent.id)
            ).all()
        )


def test_events_are_grouped_kept_in_order_and_the_end_is_written_at_once(recorder):
    batches = BatchingRecorder(recorder, flush_interval_s=3600)  # nothing flushes by time here
    assert batches.submit(metrics(1)) is False
    assert stored_steps(recorder) == [64]  # the first point is written at once
    for iteration in range(2, 101):
        batches.submit(metrics(iteration))
    assert stored_steps(recorder) == [64]  # the rest wait for the group...
    batches.submit(core.RunFinished(env_steps=64 * 100, summary={}))  # ... which the end writes
    assert stored_steps(recorder) == [64 * i for i in range(1, 101)]
    events = metrics_payloads(recorder)
    with Session(recorder.engine) as session:
        run = read_run(session=session, run_id=recorder.run_id)
    assert [e["iteration"] for e in events] == list(range(1, 101))
    assert run is not None and run.status == "finished" and run.iteration == 100


def test_a_group_is_written_once_the_interval_has_passed(recorder):
    batches = BatchingRecorder(recorder, flush_interval_s=0.0)
    for iteration in range(1, 6):
        batches.submit(metrics(iteration))
        assert stored_steps(recorder)[-1] == 64 * iteration


def test_a_cancel_is_seen_at_the_next_write(recorder):
    batches = BatchingRecorder(recorder, flush_interval_s=3600)
    batches.submit(metrics(1))
    with Session(recorder.engine) as session, session.begin():
        request_cancel(session=session, run_id=recorder.run_id)
    assert batches.submit(metrics(2)) is False  # grouped, not written yet
    assert batches.flush() is True
    with Session(recorder.engine) as session:
        count = session.scalar(
            select(func.count())
            .select_from(MetricPoint)
            .where(MetricPoint.run_id == recorder.run_id)
        )
    assert count == 2


def test_a_cancel_is_seen_whatever_the_group_ends_with(recorder, tmp_path):
    # The metrics' own update reads the cancel flag; a group of checkpoints alone asks for it separately.
    checkpoint = core.CheckpointSaved(env_steps=128, path=tmp_path / "step_128.pt")
    assert recorder.record_many([metrics(1), checkpoint]) is False
    with Session(recorder.engine) as session, session.begin():
        request_cancel(session=session, run_id=recorder.run_id)
    assert recorder.record_many([metrics(2), checkpoint]) is True
    assert recorder.record_many([checkpoint]) is True
    assert recorder.record_many([metrics(3)]) is True


def episode(env_steps: int, episode_return: float) -> core.Episode:
    return core.Episode(env_steps=env_steps, episode_return=episode_return, length=env_steps)


def test_episodes_reported_early_are_stored_numbered_and_streamed_before_their_iteration(recorder):
    batches = BatchingRecorder(recorder, flush_interval_s=3600)
    early = core.EpisodesEnded(iteration=1, env_steps=20, episodes=(episode(20, 20.0),))
    assert batches.submit(early) is False  # the run's first event: written at once
    with Session(recorder.engine) as session:
        run = read_run(session=session, run_id=recorder.run_id)
        assert run is not None and (run.env_steps, run.iteration) == (20, 0)
        assert run.summary["episodes"] == 1 and "latest_return" not in run.summary
    batches.submit(core.EpisodesEnded(iteration=1, env_steps=41, episodes=(episode(41, 21.0),)))
    batches.submit(
        core.Metrics(
            iteration=1,
            env_steps=64,
            values={"rollout/episode_return": 21.0},
            episodes=(episode(60, 19.0),),
        )
    )
    batches.submit(core.RunFinished(env_steps=64, summary={}))
    payloads = metrics_payloads(recorder)
    with Session(recorder.engine) as session:
        run = read_run(session=session, run_id=recorder.run_id)
        series = read_metric_series(
            session=session, run_id=recorder.run_id, keys=["episode/return"]
        )["episode/return"]
    assert [(p["iteration"], p["env_steps"], p["values"]) for p in payloads] == [
        (0, 20, {}),
        (0, 41, {}),
        (1, 64, {"rollout/episode_return": 21.0}),
    ]
    assert [[e["return"] for e in p["episodes"]] for p in payloads] == [[20.0], [21.0], [19.0]]
    assert series == ([20, 41, 60], [20.0, 21.0, 19.0])  # each episode once, in order
    assert run is not None and run.iteration == 1 and run.summary["episodes"] == 3
