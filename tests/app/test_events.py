"""Server-Sent Events against a live server: status and metric events, per-run filtering, Last-Event-ID."""

import json
import random
import threading
import time

import httpx
import pytest
from sqlalchemy import Engine, select
from sqlalchemy.orm import Session

import core
from app.db.crud import recording as run_recording
from app.db.crud.events import append_event, read_events_after
from app.db.engine import make_engine, read_only
from app.db.models import RunEvent
from app.db.schema import upgrade_schema

pytestmark = pytest.mark.all_stores


class SSEReader:
    """Reads a text/event-stream response into ``{"id", "event", "data"}`` dicts (and keep-alive comments)."""

    def __init__(self, response: httpx.Response):
        self.lines = response.iter_lines()
        self.comments: list[str] = []

    def next_event(self):
        event: dict = {}
        for line in self.lines:
            if line == "":
                if "data" in event:
                    return event
                continue
            if line.startswith(":"):
                self.comments.append(line[1:].strip())
                continue
            field, _, value = line.partition(":")
            value = value[1:] if value.startswith(" ") else value
            if field == "data":
                event["data"] = json.loads(value)
            elif field in ("id", "event"):
                event[field] = value
        raise AssertionError("stream ended")

    def take(self, count):
        return [self.next_event() for _ in range(count)]


def open_stream(server, path, **kwargs):
    return httpx.stream("GET", server.url + path, timeout=httpx.Timeout(10.0), **kwargs)


def post_run(server, **overrides):
    body = {
        "env": "CartPole-v1",
        "method": "ppo",
        "total_steps": 128,
        "config": {"num_steps": 64, "num_minibatches": 2},
    }
    body.update(overrides)
    response = httpx.post(server.url + "/api/runs", json=body)
    assert response.status_code == 201, response.json()
    return response.json()["id"]


def record_metrics(session_factory, run_id, env_steps, value):
    with session_factory() as session, session.begin():
        run_recording.record_metrics(
            session=session,
            run_id=run_id,
            event=core.Metrics(
                iteration=env_steps // 64,
                env_steps=env_steps,
                values={"train/value_loss": value},
                episodes=(core.Episode(env_steps=env_steps - 1, episode_return=12.0, length=12),),
            ),
        )


def later(delay, action):
    """Run ``action`` in a moment, once the stream is open (a stream starts at the newest event)."""
    thread = threading.Timer(delay, action)
    thread.start()
    return thread


def test_the_global_stream_delivers_status_and_metric_events_of_every_run(
    live_server, session_factory
):
    first = post_run(live_server)
    with open_stream(live_server, "/api/events") as response:
        assert response.status_code == 200
        assert response.headers["content-type"].startswith("text/event-stream")
        reader = SSEReader(response)

        def produce():
            second = post_run(live_server)
            record_metrics(session_factory, first, 64, 0.5)
            httpx.post(live_server.url + f"/api/runs/{second}/cancel")

        later(0.3, produce).join()
        created, metrics, cancelled = reader.take(3)
    assert created["event"] == "status" and created["data"]["status"] == "queued"
    assert metrics["event"] == "metrics"
    assert metrics["data"]["run_id"] == first and metrics["data"]["env_steps"] == 64
    assert metrics["data"]["values"] == {"train/value_loss": 0.5}
    assert metrics["data"]["episodes"] == [{"env_steps": 63, "return": 12.0, "length": 12}]
    assert cancelled["data"] == {
        "run_id": created["data"]["run_id"],
        "status": "cancelled",
        "error": None,
        "env_steps": 0,
    }
    ids = [int(e["id"]) for e in (created, metrics, cancelled)]
    assert ids == sorted(ids) and len(set(ids)) == 3


def test_a_run_stream_carries_only_that_run_and_resumes_after_last_event_id(
    live_server, session_factory
):
    run_id = post_run(live_server)
    other = post_run(live_server)
    with open_stream(live_server, f"/api/runs/{run_id}/events") as response:
        reader = SSEReader(response)

        def produce():
            record_metrics(session_factory, other, 64, 9.0)
            record_metrics(session_factory, run_id, 64, 1.0)
            record_metrics(session_factory, run_id, 128, 2.0)

        later(0.3, produce).join()
        first, second = reader.take(2)
    assert [e["data"]["run_id"] for e in (first, second)] == [run_id, run_id]
    assert [e["data"]["values"]["train/value_loss"] for e in (first, second)] == [1.0, 2.0]

    # Missed while disconnected: one more metrics event and the cancellation.
    record_metrics(session_factory, run_id, 192, 3.0)
    httpx.post(live_server.url + f"/api/runs/{run_id}/cancel")
    with open_stream(
        live_server, f"/api/runs/{run_id}/events", headers={"Last-Event-ID": first["id"]}
    ) as response:
        resumed = SSEReader(response).take(3)
    assert resumed[0]["id"] == second["id"]
    assert [e["event"] for e in resumed] == ["metrics", "metrics", "status"]
    assert resumed[1]["data"]["values"]["train/value_loss"] == 3.0
    assert resumed[2]["data"]["status"] == "cancelled"


def test_last_event_id_zero_replays_the_stored_history(live_server):
    run_id = post_run(live_server)
    with open_stream(live_server, "/api/events", params={"last_event_id": 0}) as response:
        (created,) = SSEReader(response).take(1)
    assert created["data"] == {"run_id": run_id, "status": "queued", "error": None, "env_steps": 0}


def test_an_idle_stream_gets_keep_alive_comments(live_server, monkeypatch):
    import fastapi.routing

    monkeypatch.setattr(fastapi.routing, "_PING_INTERVAL", 0.2)
    with open_stream(live_server, "/api/events") as response:
        reader = SSEReader(response)
        deadline = time.monotonic() + 5
        for line in reader.lines:
            if line.startswith(": ping") or time.monotonic() > deadline:
                break
    assert line.startswith(": ping")


def test_the_run_stream_of_an_unknown_run_is_404(live_server):
    response = httpx.get(live_server.url + "/api/runs/999/events")
    assert response.status_code == 404 and response.json() == {"detail": "Run not found"}


def test_streams_need_the_token_which_may_be_a_query_parameter(
    make_settings, make_live_server, fake_runner
):
    with make_live_server(make_settings(token="t0ken"), fake_runner) as server:
        assert httpx.get(server.url + "/api/events").status_code == 401
        with open_stream(
            server, "/api/events", params={"token": "t0ken", "last_event_id": 0}
        ) as response:
            assert response.status_code == 200
        with open_stream(
            server, "/api/events", headers={"Authorization": "Bearer t0ken"}
        ) as response:
            assert response.status_code == 200


WRITERS = 4
EVENTS_PER_WRITER = 40


def follow_events_while_writing(engine: Engine) -> tuple[list[int], list[int]]:
    """Writer threads append events, each holding its transaction open a moment after the insert, while a
    reader follows the log by id as an SSE stream does; returns (ids the reader saw, ids stored)."""
    barrier = threading.Barrier(WRITERS + 1)

    def write(writer: int) -> None:
        pause = random.Random(writer)
        barrier.wait()
        for i in range(EVENTS_PER_WRITER):
            with Session(engine) as session, session.begin():
                append_event(
                    session=session, run_id=1, kind="test", payload={"writer": writer, "i": i}
                )
                # The id is taken, the commit is still to come: the window in which another writer's
                # later id could commit first (and a reader that saw it would never ask for this one).
                time.sleep(pause.uniform(0, 0.003))

    writers = [threading.Thread(target=write, args=(w,)) for w in range(WRITERS)]
    for thread in writers:
        thread.start()
    seen: list[int] = []
    cursor = 0
    barrier.wait()
    while True:
        finished = not any(thread.is_alive() for thread in writers)
        with Session(read_only(engine)) as session, session.begin():
            batch = [e.id for e in read_events_after(session=session, after_id=cursor)]
        seen += batch
        cursor = seen[-1] if seen else cursor
        if finished and not batch:
            break
        # An SSE stream polls too; a busy loop would only starve the writer threads.
        time.sleep(0.001)
    for thread in writers:
        thread.join()
    with Session(read_only(engine)) as session, session.begin():
        stored = list(session.scalars(select(RunEvent.id).order_by(RunEvent.id)).all())
    return seen, stored


def test_a_reader_following_event_ids_sees_every_event_of_concurrent_writers_once(settings):
    # On PostgreSQL, ids come from a sequence and concurrent transactions could commit them out of order;
    # the engine's write lock keeps commit order and id order the same (see app.db.engine).
    engine = make_engine(settings.database_url, pool_size=WRITERS + 1)
    upgrade_schema(engine)
    try:
        seen, stored = follow_events_while_writing(engine)
    finally:
        engine.dispose()
    assert len(stored) == WRITERS * EVENTS_PER_WRITER
    assert seen == stored
