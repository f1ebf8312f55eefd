"""``app.client.Client`` against a real service on a socket: runs train in real workers, events arrive over SSE,
errors keep the service's detail, and the event stream resumes after a dropped connection."""

import httpx
import numpy as np
import pytest

import core
from app.client import ApiError, Client, Event, format_detail
from app.schemas import HelperWeightsPublic, RunPublic
from tests.service_fixtures import TINY_CONFIG

UPRIGHT = "-0.1 * (abs(theta) < 0.05)"


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A real service (two worker slots) and one implicit run followed to its end by ``Client.wait``."""
    from app.main import create_app
    from tests.service_fixtures import LiveServer, service_settings

    root = tmp_path_factory.mktemp("client")
    settings = service_settings(root)
    with LiveServer(create_app(settings)) as server, Client(server.url) as lab:
        run = lab.create_run(
            "CartPole-v1",
            "implicit",
            helpers={"upright": UPRIGHT},
            total_steps=256,
            seed=2,
            config=TINY_CONFIG,
            device="cpu",
            tags=["client"],
        )
        seen: list[Event] = []
        ended = lab.wait(run.id, timeout=300, on_event=seen.append)
        replayed = list(lab.events(run.id, last_event_id=0, timeout=3))
        yield {
            "lab": lab,
            "server": server,
            "root": root,
            "created": run,
            "ended": ended,
            "seen": seen,
            "replayed": replayed,
        }


def test_a_run_created_through_the_client_is_followed_to_its_end(trained):
    created, ended = trained["created"], trained["ended"]
    assert isinstance(created, RunPublic) and created.status == "queued"
    assert created.resolved_config is not None and created.resolved_config.method == "implicit"
    assert ended.id == created.id and ended.status == "finished" and ended.env_steps == 256
    assert ended.provenance is not None and ended.provenance.device == "cpu"
    kinds = [event.kind for event in trained["seen"]]
    assert "metrics" in kinds and kinds[-1] == "status"
    assert trained["seen"][-1].data["status"] == "finished"


def test_the_event_stream_replays_every_stored_event_in_order(trained):
    replayed = trained["replayed"]
    ids = [event.id for event in replayed]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    statuses = [e.data["status"] for e in replayed if e.kind == "status"]
    assert statuses[0] == "queued" and statuses[-1] == "finished" and "running" in statuses
    metrics = [e for e in replayed if e.kind == "metrics"]
    iterations = [e for e in metrics if e.data["values"]]
    assert [e.data["env_steps"] for e in iterations] == [64, 128, 192, 256]
    # Episodes that ended while an iteration collected come before it, with no values; the first is the
    # run's first metrics event.
    early = [e for e in metrics if not e.data["values"]]
    assert early and metrics[0] is early[0] and all(e.data["episodes"] for e in early)
    assert all(e.data["iteration"] == 0 for e in early if e.data["env_steps"] < 64)


def test_metrics_come_as_numpy_arrays_matching_the_json(trained):
    lab, run_id = trained["lab"], trained["ended"].id
    series = lab.metrics(run_id)
    returns = series["episode/return"]
    assert returns.steps.dtype == np.int64 and returns.values.dtype == np.float64
    assert len(returns) == trained["ended"].summary.episodes
    raw = httpx.get(f"{trained['server'].url}/api/runs/{run_id}/metrics").json()["series"]
    assert set(series) == set(raw)
    for key, points in raw.items():
        assert series[key].steps.tolist() == points["steps"]
        assert series[key].values.tolist() == points["values"]
    only = lab.metrics(run_id, keys=["train/value_loss"], after=128)
    assert set(only) == {"train/value_loss"} and only["train/value_loss"].steps.tolist() == [
        192,
        256,
    ]


def test_helper_weights_and_checkpoints_of_the_run(trained, tmp_path):
    lab, run_id = trained["lab"], trained["ended"].id
    weights = lab.helper_weights(run_id)
    assert isinstance(weights, HelperWeightsPublic) and weights.final
    (upright,) = weights.helpers
    assert upright.name == "upright" and len(upright.steps) == 4
    checkpoints = lab.checkpoints(run_id)
    assert checkpoints.latest == 256 and checkpoints.count >= 1
    path = lab.download_checkpoint(run_id, tmp_path)
    assert path.name == f"run-{run_id}-step-256.pt"
    policy = core.load_policy(path)
    action, _ = policy.predict(np.zeros(4, dtype=np.float32))
    assert action in (0, 1)
    with pytest.raises(ApiError) as refused:
        lab.download_checkpoint(run_id, tmp_path / "x.pt", checkpoint=7)
    assert refused.value.status_code == 422 and "no checkpoint at step 7" in str(refused.value)
    assert not (tmp_path / "x.pt").exists() and not (tmp_path / "x.pt.part").exists()


@pytest.fixture
def lab(live_server):
    with Client(live_server.url) as client:
        yield client


def test_a_refused_run_raises_with_every_item_and_its_position(lab, fake_runner):
    with pytest.raises(ApiError) as refused:
        lab.create_run("CartPole-v1", "naive", helpers={"bad": "theta +* 2"}, config={"no_such": 1})
    error = refused.value
    assert error.status_code == 422
    by_field = {tuple(item["loc"][1:]): item for item in error.errors}
    assert by_field[("helpers", 0, "expression")]["position"] == 7
    assert ("config", "no_such") in by_field
    assert "helpers.0.expression:" in str(error) and "(characters 7-" in str(error)
    assert fake_runner.started == []


def test_helper_validation_and_evaluation(lab):
    assert lab.validate_helper("CartPole-v1", UPRIGHT).valid
    with pytest.raises(ApiError) as refused:
        lab.validate_helper("CartPole-v1", "thetaa")
    assert refused.value.status_code == 422 and refused.value.errors[0]["position"] == 0
    values = lab.evaluate_helper("CartPole-v1", "theta * 2", seed=3)
    samples = lab.env_samples("CartPole-v1", seed=3).samples
    assert values.values == pytest.approx([2 * s.obs[2] for s in samples])


def test_list_update_cancel_and_delete_runs(lab):
    ids = [
        lab.create_run(
            "CartPole-v1", "ppo", seed=seed, config=TINY_CONFIG, tags=[f"s{seed % 2}"]
        ).id
        for seed in range(5)
    ]
    page = lab.list_runs(tag="s0", sort="id")
    assert page.count == 3 and [r.id for r in page.data] == ids[0::2]
    assert [r.id for r in lab.runs(sort="id")] == ids
    assert lab.list_runs(limit=2, offset=1, sort="id").data[0].id == ids[1]
    updated = lab.update_run(ids[0], notes="looked at it")
    assert updated.notes == "looked at it" and updated.tags == ["s0"]
    assert lab.cancel_run(ids[1]).status == "cancelled"
    assert [r.id for r in lab.list_runs(status=["cancelled"]).data] == [ids[1]]
    lab.delete_run(ids[2])
    with pytest.raises(ApiError) as missing:
        lab.get_run(ids[2])
    assert missing.value.status_code == 404


def test_sweeps_through_the_client(lab, fake_runner):
    sweep = lab.create_sweep(
        {
            "name": "from-client",
            "env": "CartPole-v1",
            "method": "ppo",
            "total_steps": 128,
            "config": TINY_CONFIG,
            "grid": {"seed": [1, 2, 3]},
        }
    )
    assert sweep.num_runs == 3 and fake_runner.started == sweep.run_ids
    assert lab.get_sweep(sweep.id).name == "from-client"
    assert [s.id for s in lab.list_sweeps().data] == [sweep.id]
    cancelled = lab.cancel_sweep(sweep.id)
    assert cancelled.status_counts == {"cancelled": 3}
    assert lab.wait_sweep(sweep.id, timeout=5).status == "cancelled"


def test_the_token_is_sent_and_a_missing_one_is_refused(
    make_settings, make_live_server, fake_runner
):
    with make_live_server(make_settings(token="s3cret"), fake_runner) as server:
        with Client(server.url, token="") as anonymous:
            assert anonymous.health() == {"status": "ok"}
            with pytest.raises(ApiError) as refused:
                anonymous.list_runs()
            assert refused.value.status_code == 401
        with Client(server.url, token="s3cret") as lab:
            assert lab.list_runs().count == 0
            assert [m.id for m in lab.methods().data] == list(core.METHODS)


def test_the_event_stream_reconnects_after_the_last_event_it_saw():
    """A connection that drops mid-stream is opened again with ``last_event_id`` of the last event yielded."""
    requests: list[httpx.Request] = []
    bodies = [
        b": connected\nretry: 2000\n\n"
        b'id: 4\nevent: status\ndata: {"run_id": 1, "status": "running"}\n\n'
        b'id: 5\nevent: metrics\ndata: {"run_id": 1,\ndata:  "env_steps": 64}\n\n'
        b"id: 6\nevent: metr",  # cut off mid-event
        b': connected\n\nid: 6\nevent: status\ndata: {"run_id": 1, "status": "finished"}\n\n',
    ]

    def handler(request: httpx.Request) -> httpx.Response:
        requests.append(request)
        body = bodies[min(len(requests), len(bodies)) - 1] if len(requests) <= len(bodies) else b""
        return httpx.Response(200, content=body, headers={"content-type": "text/event-stream"})

    with Client("http://rewardlab.test", transport=httpx.MockTransport(handler)) as lab:
        stream = lab.events(1, last_event_id=3, timeout=5)
        events = [next(stream) for _ in range(3)]
        stream.close()
    assert [(e.id, e.kind) for e in events] == [(4, "status"), (5, "metrics"), (6, "status")]
    assert events[1].data == {"run_id": 1, "env_steps": 64}
    assert requests[0].url.params["last_event_id"] == "3"
    assert requests[1].url.params["last_event_id"] == "5"


def test_format_detail_names_where_and_what():
    text = format_detail(
        [
            {
                "loc": ["body", "helpers", 0, "expression"],
                "msg": "unknown name",
                "position": 3,
                "end_position": 5,
            },
            {"loc": ["body"], "msg": "bad"},
        ]
    )
    assert text == "  helpers.0.expression: unknown name (characters 3-5)\n  (body): bad"
    assert format_detail("Run not found") == "  Run not found"
