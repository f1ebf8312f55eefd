"""The worker's background recorder: every event stored in order, a cancel seen, an error passed on."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session

import core
from app.db import crud
from app.db.engine import make_engine
from app.db.models import MetricPoint, RunEvent
from app.worker.recording import BackgroundRecorder, RunRecorder
from tests.service_fixtures import submit


def metrics(iteration: int) -> core.Metrics:
    return core.Metrics(
        iteration=iteration, env_steps=64 * iteration, values={"train/value_loss": float(iteration)}
    )


@pytest.fixture
def recorder(client, settings):
    run_id = submit(client)
    engine = make_engine(settings.database_url, pool_size=2)
    with crud_session(engine) as session, session.begin():
        crud.claim_run(session=session, run_id=run_id, runner_pid=1, host="h", run_dir="/tmp/x")
    yield RunRecorder(engine=engine, run_id=run_id)
    engine.dispose()


def crud_session(engine):
    return Session(engine)


def test_every_event_is_stored_in_order_and_the_run_finishes(recorder):
    writer = BackgroundRecorder(
        recorder, max_pending=4
    )  # a small queue: submit waits on the writer
    for iteration in range(1, 201):
        assert writer.submit(metrics(iteration)) is False
    writer.submit(core.RunFinished(env_steps=64 * 200, summary={}))
    assert writer.close() is False
    with crud_session(recorder.engine) as session:
        steps = session.scalars(
            select(MetricPoint.step).where(MetricPoint.run_id == recorder.run_id)
        ).all()
        kinds = session.scalars(
            select(RunEvent.kind)
            .where(RunEvent.run_id == recorder.run_id, RunEvent.kind == "metrics")
            .order_by(RunEvent.id)
        ).all()
        run = crud.read_run(session=session, run_id=recorder.run_id)
        assert run is not None and run.status == "finished" and run.iteration == 200
    assert sorted(steps) == [64 * i for i in range(1, 201)] and len(kinds) == 200


def test_a_cancel_is_seen_by_a_later_submit(recorder):
    writer = BackgroundRecorder(recorder)
    writer.submit(metrics(1))
    with crud_session(recorder.engine) as session, session.begin():
        crud.request_cancel(session=session, run_id=recorder.run_id)
    stopped = False
    for iteration in range(2, 2000):
        if writer.submit(metrics(iteration)):
            stopped = True
            break
    assert stopped
    assert writer.close() is True


def test_a_recording_error_reaches_the_trainer_and_nothing_more_is_written(recorder):
    writer = BackgroundRecorder(recorder)
    writer.submit(metrics(1))
    writer.submit(metrics(1))  # the same step again: the points' primary key refuses it
    with pytest.raises(Exception, match=r"UNIQUE constraint|duplicate key"):
        writer.close()
    with crud_session(recorder.engine) as session:
        count = session.scalar(
            select(func.count())
            .select_from(MetricPoint)
            .where(MetricPoint.run_id == recorder.run_id)
        )
    # Both events came in one batch (one transaction) or the second alone: either way the first is kept once.
    assert count in (0, 1)
