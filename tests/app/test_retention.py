"""The event log stays bounded: metrics events live ``event_retention_s``, their points for good; deleting a run
frees its rows, its events and its files."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import func, select

import core
from app.db.crud.events import prune_events
from app.db.crud.queue import claim_run
from app.db.crud.recording import record_metrics
from app.db.crud.runs import transition_run
from app.db.models import EpisodePoint, MetricPoint, RunEvent
from tests.service_fixtures import submit


def event_kinds(session_factory, run_id):
    with session_factory() as session:
        return sorted(session.scalars(select(RunEvent.kind).where(RunEvent.run_id == run_id)).all())


def age_events(session_factory, seconds):
    """Make every stored event ``seconds`` older."""
    with session_factory() as session, session.begin():
        for event in session.scalars(select(RunEvent)).all():
            event.created_at = event.created_at - dt.timedelta(seconds=seconds)


def record_iterations(session_factory, run_id, count):
    with session_factory() as session, session.begin():
        for iteration in range(1, count + 1):
            record_metrics(
                session=session,
                run_id=run_id,
                event=core.Metrics(
                    iteration=iteration,
                    env_steps=64 * iteration,
                    values={"train/value_loss": 1.0 / iteration},
                    episodes=(
                        core.Episode(env_steps=64 * iteration, episode_return=20.0, length=20),
                    ),
                ),
            )


def test_old_metrics_events_are_pruned_and_their_points_stay(client, session_factory):
    ended, live = submit(client), submit(client, seed=2)
    record_iterations(session_factory, ended, 30)
    with session_factory() as session, session.begin():
        transition_run(session=session, run_id=ended, to="finished", from_statuses=("queued",))
    age_events(session_factory, 700)
    record_iterations(session_factory, live, 3)  # recent: within the retention

    with session_factory() as session, session.begin():
        pruned = prune_events(session=session, retain_s=600)
    assert pruned == 30
    # The old run keeps its lifecycle (created, finished), not its thirty metrics events...
    assert event_kinds(session_factory, ended) == ["status", "status"]
    assert event_kinds(session_factory, live) == ["metrics"] * 3 + ["status"]
    # ... while every point stays readable, which is what a stream reader that comes back late fetches.
    metrics = client.get(f"/api/runs/{ended}/metrics").json()["series"]
    assert metrics["train/value_loss"]["steps"] == [64 * i for i in range(1, 31)]
    assert len(metrics["episode/return"]["steps"]) == 30


def test_a_deleted_run_frees_its_rows_and_its_events_after_the_retention(
    client, session_factory, settings
):
    run_id, other = submit(client), submit(client, seed=2)
    record_iterations(session_factory, run_id, 5)
    record_iterations(session_factory, other, 5)
    run_dir = settings.artifact_root / str(run_id)
    with session_factory() as session, session.begin():
        claim_run(session=session, run_id=run_id, runner_pid=1, host="h", run_dir=str(run_dir))
    (run_dir / "rollouts" / "1").mkdir(parents=True)
    (run_dir / "rollouts" / "1" / "rollout.npz").write_bytes(b"x" * 1000)

    assert client.delete(f"/api/runs/{run_id}").status_code == 204
    assert not run_dir.exists()
    with session_factory() as session:
        for model in (MetricPoint, EpisodePoint):
            rows = session.scalars(select(model.run_id)).all()
            assert set(rows) == {other}, model.__name__
    # Only the ``deleted`` event is left of the run, for streams to pass on...
    assert event_kinds(session_factory, run_id) == ["deleted"]
    # ... until the retention has passed.
    age_events(session_factory, 700)
    with session_factory() as session, session.begin():
        prune_events(session=session, retain_s=600)
    assert event_kinds(session_factory, run_id) == []
    with session_factory() as session:
        remaining = session.scalar(select(func.count()).select_from(RunEvent))
    assert remaining == 1  # the other run's "queued" status event: its metrics events were as old


def test_the_service_applies_the_retention_by_itself(make_settings, make_client, fake_runner, poll):
    settings = make_settings(event_retention_s=0.0, event_prune_interval_s=0.05)
    client = make_client(settings, runner=fake_runner)
    run_id = submit(client)
    from sqlalchemy.orm import Session

    from app.db.engine import make_engine

    engine = make_engine(settings.database_url, pool_size=1)
    try:
        record_iterations(lambda: Session(engine), run_id, 4)
        poll(lambda: "metrics" not in event_kinds(lambda: Session(engine), run_id), timeout=10)
    finally:
        engine.dispose()
    assert (
        len(client.get(f"/api/runs/{run_id}/metrics").json()["series"]["train/value_loss"]["steps"])
        == 4
    )
