"""The rollout API: a finished short Hopper run, a rollout of its checkpoint, the viewer and the recording.

The trained Hopper flow runs on SQLite (one training: its files, not the store, are what these tests read); the
tests of the rollout store itself (409s, failing unfinished rollouts at start-up) run on both stores.
"""

from __future__ import annotations

import urllib.request
import warnings
from pathlib import Path

import pytest

from app.config import Settings
from app.main import create_app
from tests.service_fixtures import TINY_CONFIG, fresh_store_url, trained_run, wait_until

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message=".*starlette.testclient.*")
    from fastapi.testclient import TestClient

HOPPER_RUN = {
    "env": "Hopper-v5",
    "method": "naive",
    "helpers": [{"name": "upright", "expression": "-abs(torso_angle)"}],
    "total_steps": 128,
    "seed": 1,
    "config": TINY_CONFIG,
}


@pytest.fixture(scope="module")
def hopper_flow(tmp_path_factory, request):
    """One service with real workers, a finished 128-step Hopper run and a ready rollout of it (shared, on
    SQLite: built once, whichever store the module's other tests are on)."""
    tmp = tmp_path_factory.mktemp("rollouts")
    settings = Settings(
        host="127.0.0.1",
        database_url=fresh_store_url(request, "sqlite", tmp),
        artifact_root=tmp / "runs",
        token=None,
        worker_niceness=0,
        scheduler_tick_s=0.1,
        viewer_port=0,
    )
    with TestClient(create_app(settings)) as client:
        run_id = trained_run(client, HOPPER_RUN, timeout=60)["id"]
        response = client.post(
            f"/api/runs/{run_id}/rollouts", json={"checkpoint": "latest", "seed": 0}
        )
        rollout = wait_until(
            lambda: (
                (r := client.get(f"/api/runs/{run_id}/rollouts/{response.json()['id']}").json())[
                    "status"
                ]
                in ("ready", "failed")
                and r
            ),
            timeout=60,
        )
        yield client, run_id, response, rollout, tmp


def test_a_rollout_of_a_finished_hopper_run_becomes_ready(hopper_flow):
    client, run_id, response, rollout, tmp = hopper_flow
    assert response.status_code == 201, response.text
    created = response.json()
    assert created["status"] in ("pending", "running", "ready")
    assert created["run_id"] == run_id and created["checkpoint"] == "latest"
    assert created["checkpoint_step"] == 128 and created["seed"] == 0
    assert rollout["status"] == "ready", rollout
    assert rollout["error"] is None and rollout["num_steps"] >= 1
    assert rollout["ready_at"] is not None and rollout["episode_return"] is not None
    folder = tmp / "runs" / str(run_id) / "rollouts" / str(rollout["id"])
    assert {p.name for p in folder.iterdir()} >= {"rollout.npz", "rollout.json", "recording.viser"}

    listed = client.get(f"/api/runs/{run_id}/rollouts").json()
    assert listed["count"] == 1 and listed["data"][0]["id"] == rollout["id"]


def test_the_viewer_url_redirects_to_the_live_viser_client(hopper_flow):
    client, run_id, _, rollout, _ = hopper_flow
    response = client.get(rollout["viewer_url"], follow_redirects=False)
    assert response.status_code == 307
    viewer = client.app.state.viewer.get((run_id, rollout["id"]))
    assert viewer is not None and viewer.loaded_key == (run_id, rollout["id"])
    assert response.headers["location"] == f"http://127.0.0.1:{viewer.port}/"
    again = client.get(rollout["viewer_url"], follow_redirects=False)
    assert again.headers["location"] == response.headers["location"]
    assert set(viewer.scene.body_handles) == {"torso", "thigh", "leg", "foot"}
    with urllib.request.urlopen(response.headers["location"], timeout=10) as page:
        html = page.read().decode()
    assert "<title>Viser</title>" in html


def test_the_recording_downloads_and_viser_client_is_served_for_replay(hopper_flow):
    client, _, _, rollout, _ = hopper_flow
    recording = client.get(rollout["recording_url"])
    assert recording.status_code == 200 and len(recording.content) > 1000
    assert rollout["replay_url"] == f"/viser-client/?playbackPath={rollout['recording_url']}"
    replay = client.get(rollout["replay_url"])
    assert replay.status_code == 200 and "<title>Viser</title>" in replay.text


def test_the_video_renders_once_offscreen_and_downloads_as_an_mp4(hopper_flow, tmp_path):
    import imageio_ffmpeg

    from app.viewer.video import MUJOCO_SIZE, frame_stride

    client, run_id, _, rollout, _ = hopper_flow
    assert rollout["video_url"] == f"/api/runs/{run_id}/rollouts/{rollout['id']}/video.mp4"
    response = client.get(rollout["video_url"])
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "video/mp4"
    assert f"run-{run_id}-rollout-{rollout['id']}.mp4" in response.headers["content-disposition"]
    assert response.content[4:8] == b"ftyp"
    path = tmp_path / "video.mp4"
    path.write_bytes(response.content)
    frames = rollout["num_steps"] + 1
    # Hopper steps 125 times a second: the video keeps every other frame (62.5 fps, real time).
    stride = frame_stride(0.008)
    assert stride == 2
    assert imageio_ffmpeg.count_frames_and_secs(str(path))[0] == len(range(0, frames, stride))
    reader = imageio_ffmpeg.read_frames(str(path))
    assert tuple(next(reader)["size"]) == MUJOCO_SIZE
    reader.close()
    again = client.get(rollout["video_url"])  # kept next to the rollout's data: the same file
    assert again.status_code == 200 and again.content == response.content


def test_checkpoint_choices_and_errors(hopper_flow):
    client, run_id, _, _, _ = hopper_flow
    # A service run saves a checkpoint every tenth of its steps: here after each of its two iterations.
    returns = client.get(
        f"/api/runs/{run_id}/metrics", params={"keys": "rollout/episode_return"}
    ).json()["series"]["rollout/episode_return"]
    best_step = returns["steps"][returns["values"].index(max(returns["values"]))]
    best = client.post(f"/api/runs/{run_id}/rollouts", json={"checkpoint": "best", "seed": 3})
    assert best.status_code == 201 and best.json()["checkpoint_step"] == best_step
    by_step = client.post(f"/api/runs/{run_id}/rollouts", json={"checkpoint": 128, "seed": 1})
    assert by_step.status_code == 201 and by_step.json()["checkpoint"] == "128"
    missing = client.post(f"/api/runs/{run_id}/rollouts", json={"checkpoint": 96})
    assert missing.status_code == 422 and "64, 128" in missing.json()["detail"]
    assert client.post("/api/runs/999/rollouts", json={}).status_code == 404
    assert client.get(f"/api/runs/{run_id}/rollouts/999").status_code == 404
    bad = client.post(f"/api/runs/{run_id}/rollouts", json={"checkpoint": "newest"})
    assert bad.status_code == 422


@pytest.mark.all_stores
def test_a_run_without_checkpoint_is_a_409_and_a_pending_rollout_cannot_be_viewed(client, settings):
    run = client.post("/api/runs", json={**HOPPER_RUN, "total_steps": 64}).json()
    response = client.post(f"/api/runs/{run['id']}/rollouts", json={"checkpoint": "latest"})
    assert response.status_code == 409
    assert "no checkpoint" in response.json()["detail"]
    assert client.get(f"/api/runs/{run['id']}/rollouts").json() == {"data": [], "count": 0}


def test_rollout_routes_need_the_token(make_settings, make_client, fake_runner):
    client = make_client(make_settings(token="s3cret", viewer=False), fake_runner)
    assert client.get("/api/runs/1/rollouts").status_code == 401
    assert client.post("/api/runs/1/rollouts", json={}).status_code == 401
    authorised = client.get("/api/runs/1/rollouts", headers={"Authorization": "Bearer s3cret"})
    assert authorised.status_code == 404


@pytest.mark.all_stores
def test_unfinished_rollouts_are_failed_at_start_up(make_settings, make_client, fake_runner):
    from sqlalchemy.orm import Session

    from app.db.crud.rollouts import create_rollout
    from app.db.engine import make_engine

    settings = make_settings(viewer=False)
    with TestClient(create_app(settings, runner=fake_runner)) as client:
        run = client.post("/api/runs", json=HOPPER_RUN).json()
    engine = make_engine(settings.database_url, pool_size=1)
    with Session(engine) as session, session.begin():
        create_rollout(
            session=session,
            run_id=run["id"],
            checkpoint="latest",
            checkpoint_step=1,
            checkpoint_path=str(Path("nowhere.pt")),
            seed=0,
            max_steps=10,
        )
    engine.dispose()
    again = make_client(settings, fake_runner)
    rollout = again.get(f"/api/runs/{run['id']}/rollouts").json()["data"][0]
    assert rollout["status"] == "failed" and "service stopped" in rollout["error"]
    video = again.get(rollout["video_url"])
    assert video.status_code == 409 and "failed" in video.json()["detail"]
    assert again.get(f"/api/runs/{run['id']}/rollouts/999/video.mp4").status_code == 404
    assert again.get("/api/runs/999/rollouts/1/video.mp4").status_code == 404


def test_the_runs_checkpoints_are_listed_and_download_as_loadable_files(hopper_flow):
    client, run_id, _, _, tmp = hopper_flow
    listing = client.get(f"/api/runs/{run_id}/checkpoints")
    assert listing.status_code == 200, listing.text
    body = listing.json()
    steps = [c["env_steps"] for c in body["data"]]
    assert steps == sorted(steps) and steps[-1] == 128 and body["count"] == len(steps)
    assert body["latest"] == 128 and body["best"] in steps
    entry = body["data"][-1]
    assert entry["size_bytes"] > 1000
    assert entry["download_url"] == f"/api/runs/{run_id}/checkpoints/128"
    files = [client.get(f"/api/runs/{run_id}/checkpoints/{ref}") for ref in ("latest", "128")]
    assert all(f.status_code == 200 for f in files)
    assert files[0].content == files[1].content
    best = client.get(f"/api/runs/{run_id}/checkpoints/best")
    assert best.headers["content-disposition"].endswith(f'"run-{run_id}-step-{body["best"]}.pt"')
    assert files[0].headers["content-disposition"].endswith(f'"run-{run_id}-step-128.pt"')
    assert int(entry["size_bytes"]) == len(files[0].content)
    downloaded = tmp / "downloaded.pt"
    downloaded.write_bytes(files[0].content)
    import core  # loading needs torch: imported here, as the module's other tests do not

    policy = core.load_policy(downloaded)  # weights_only: tensors and plain values only
    assert policy.env_id == "Hopper-v5" and policy.env_steps == 128
    action, _ = policy.predict(core.make_env("Hopper-v5").reset(seed=0)[0])
    assert action.shape == (3,)


def test_a_checkpoint_that_does_not_exist_is_named(hopper_flow):
    client, run_id, _, _, _ = hopper_flow
    missing = client.get(f"/api/runs/{run_id}/checkpoints/1")
    assert missing.status_code == 422 and "has no checkpoint at step 1; it has " in missing.text
    assert client.get(f"/api/runs/{run_id}/checkpoints/newest").status_code == 422
    assert client.get("/api/runs/99999/checkpoints").status_code == 404
    assert client.get("/api/runs/99999/checkpoints/latest").status_code == 404
