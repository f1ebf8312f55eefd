"""The service's cache of metric series (app/series_cache.py): every answer equals a fresh read of the store,
while points keep arriving, for any order of keys, after a resume and after a run id is reused."""

from __future__ import annotations

import numpy as np
import pytest

import core
from app.db.crud.metrics import read_metric_series
from app.db.crud.queue import resume_run
from app.db.crud.recording import record_metrics
from app.db.crud.runs import transition_run
from app.db.models import Run
from app.series_cache import SeriesCache
from tests.service_fixtures import FakeRunner

pytestmark = pytest.mark.all_stores

RUN = {
    "env": "CartPole-v1",
    "method": "naive",
    "helpers": [{"name": "upright", "expression": "-0.1 * (abs(theta) < 0.05)"}],
    "total_steps": 1_000_000,
    "seed": 3,
}
KEYS = ["rollout/episode_return", "train/value_loss", "episode/return", "episode/length"]


def record(session_factory, run_id: int, iterations: range, *, offset: float = 0.0) -> None:
    """Iterations as core's Metrics events: every one has a return, every third a value loss, every other one
    ends two episodes (at the same env step, as two envs can)."""
    with session_factory() as session, session.begin():
        for i in iterations:
            values = {"rollout/episode_return": i + offset}
            if i % 3 == 0:
                values["train/value_loss"] = 1 / i + offset
            episodes = (
                tuple(
                    core.Episode(env_steps=64 * i - 1, episode_return=i + k + offset, length=k + 1)
                    for k in range(2)
                )
                if i % 2 == 0
                else ()
            )
            record_metrics(
                session=session,
                run_id=run_id,
                event=core.Metrics(iteration=i, env_steps=64 * i, values=values, episodes=episodes),
            )


def stored(session_factory, run_id: int, keys: list[str]) -> dict[str, tuple[list, list]]:
    with session_factory() as session, session.begin():
        return read_metric_series(session=session, run_id=run_id, keys=keys)


def served(client, run_id: int, keys: list[str]) -> dict[str, tuple[list, list]]:
    body = client.get(f"/api/runs/{run_id}/metrics", params={"keys": ",".join(keys)}).json()
    return {key: (s["steps"], s["values"]) for key, s in body["series"].items()}


def test_reads_equal_the_store_while_points_arrive_for_any_order_of_keys(client, session_factory):
    run_id = client.post("/api/runs", json=RUN).json()["id"]
    assert served(client, run_id, KEYS) == {}  # nothing yet: cached as read, with nothing
    batches = [range(1, 40), range(40, 41), range(41, 90), range(90, 91), range(91, 130)]
    # Each batch's reads ask for other keys first, so that the keys' cursors differ.
    orders = [KEYS[:1], KEYS[1:2], KEYS[2:], [KEYS[1], KEYS[0]], KEYS[::-1]]
    for batch, first in zip(batches, orders, strict=True):
        record(session_factory, run_id, batch)
        for keys in (first, KEYS, KEYS[1:3]):
            assert served(client, run_id, keys) == stored(session_factory, run_id, keys), keys
    assert client.app.state.series_cache.nbytes > 0


def test_a_resumed_run_serves_its_newly_recorded_points(client, session_factory):
    run_id = client.post("/api/runs", json=RUN).json()["id"]
    record(session_factory, run_id, range(1, 30))
    assert served(client, run_id, KEYS) == stored(session_factory, run_id, KEYS)
    with session_factory() as session, session.begin():
        transition_run(session=session, run_id=run_id, to="failed", from_statuses=("queued",))
        resumption = resume_run(session=session, run_id=run_id, checkpoint_usable=lambda _: True)
        assert resumption is not None and resumption.from_step == 0  # no checkpoint: from scratch
    record(session_factory, run_id, range(1, 20), offset=0.5)  # other values at the same steps
    again = served(client, run_id, KEYS)
    assert again == stored(session_factory, run_id, KEYS)
    assert again["rollout/episode_return"][1][:2] == [1.5, 2.5]


def test_a_run_id_used_again_serves_the_new_runs_points(client, session_factory):
    first = client.post("/api/runs", json=RUN).json()["id"]
    record(session_factory, first, range(1, 30))
    served(client, first, KEYS)
    assert client.delete(f"/api/runs/{first}").status_code == 204
    second = client.post("/api/runs", json=RUN).json()[
        "id"
    ]  # SQLite gives the id again; PostgreSQL not
    record(session_factory, second, range(1, 10), offset=0.25)
    assert served(client, second, KEYS) == stored(session_factory, second, KEYS)


def test_memory_stays_within_its_bound_and_an_evicted_run_is_read_again(client, session_factory):
    run_ids = [client.post("/api/runs", json=RUN).json()["id"] for _ in range(3)]
    for run_id in run_ids:
        record(session_factory, run_id, range(1, 200))
    with session_factory() as session, session.begin():
        one_run = SeriesCache(max_bytes=1 << 30)
        one_run.read(session=session, run=session.get(Run, run_ids[0]), keys=KEYS)
    bound = one_run.nbytes + one_run.nbytes // 2  # room for one run's series, not two
    cache = SeriesCache(max_bytes=bound)
    for run_id in run_ids + run_ids[:1]:
        with session_factory() as session, session.begin():
            series = cache.read(session=session, run=session.get(Run, run_id), keys=KEYS)
            expected = read_metric_series(session=session, run_id=run_id, keys=KEYS)
        assert {k: (s.tolist(), v.tolist()) for k, (s, v) in series.items()} == expected
        assert 0 < cache.nbytes <= bound


def test_a_series_summary_is_exact_at_full_resolution_while_the_drawing_is_reduced(
    client, session_factory
):
    run_id = client.post("/api/runs", json=RUN).json()["id"]
    record(session_factory, run_id, range(1, 1001))
    body = client.get(
        f"/api/runs/{run_id}/metrics",
        params={"keys": "rollout/episode_return", "max_points": 100, "final_points": 10},
    ).json()
    series = body["series"]["rollout/episode_return"]
    assert series["points"] == 1000 and len(series["steps"]) <= 100
    # Returns 1..1000 at steps 64..64,000: the last ten average 995.5; a line's average height is its middle.
    assert series["final"] == pytest.approx(995.5)
    assert series["area"] == pytest.approx(500.5)
    after = client.get(
        f"/api/runs/{run_id}/metrics",
        params={"keys": "rollout/episode_return", "after": 64 * 990, "final_points": 4},
    ).json()["series"]["rollout/episode_return"]
    assert after["steps"] == [64 * i for i in range(991, 1001)]
    assert after["final"] == pytest.approx(np.mean([997, 998, 999, 1000]))
    assert after["area"] == pytest.approx(995.5)


def test_a_cache_of_no_memory_still_answers_exactly(make_client, make_settings, session_factory):
    client = make_client(make_settings(series_cache_mib=0), runner=FakeRunner())
    run_id = client.post("/api/runs", json=RUN).json()["id"]
    record(session_factory, run_id, range(1, 50))
    for keys in (KEYS, KEYS[:1]):
        assert served(client, run_id, keys) == stored(session_factory, run_id, keys)
    assert client.app.state.series_cache.nbytes == 0
