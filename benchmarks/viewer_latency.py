"""How long a 1,000-step rollout takes from the click (POST) to its first frame in the 3D viewer.

A tiny HalfCheetah-v5 run (HalfCheetah never terminates, so its episodes are exactly 1,000 steps) is trained in
the service's own worker; then, for a cold rollout worker (the first request spawns it and imports torch) and
warm ones, it times: POST /api/runs/{id}/rollouts -> the rollout ``ready`` (polled every 20 ms) -> GET its
``viewer_url`` answered with the 307 (data loaded into the viser server, scene built) -> and, in headless
Chromium, the viewer page's WebGL canvas drawn (software rendering here; a GPU browser is faster).

    python benchmarks/viewer_latency.py [--repeats 3] [--no-browser]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import warnings
from pathlib import Path

from app.config import Settings
from app.main import create_app

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message=".*starlette.testclient.*")
    from fastapi.testclient import TestClient

RUN = {
    "env": "HalfCheetah-v5",
    "method": "implicit",
    "helpers": [{"name": "forward", "expression": "0.5 * tip_x_vel"}],
    "total_steps": 256,
    "seed": 1,
    "config": {"num_steps": 128, "num_minibatches": 2, "num_epochs": 1},
}
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def wait(client: TestClient, path: str, done: set[str], timeout: float = 120) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        body = client.get(path).json()
        if body["status"] in done:
            return body
        if time.monotonic() > deadline:
            raise TimeoutError(body)
        time.sleep(0.02)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="warm rollouts after the cold one")
    parser.add_argument(
        "--no-browser", action="store_true", help="skip the Chromium first-frame time"
    )
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="viewer-latency-"))
    settings = Settings(
        database_url=f"sqlite:///{tmp / 'bench.db'}", artifact_root=tmp / "runs", viewer_port=0
    )
    browser = playwright = None
    if not args.no_browser:
        from playwright.sync_api import sync_playwright

        playwright = sync_playwright().start()
        browser = playwright.chromium.launch(
            executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS
        )
    with TestClient(create_app(settings)) as client:
        run = client.post("/api/runs", json=RUN).json()
        assert (
            wait(client, f"/api/runs/{run['id']}", {"finished", "failed"})["status"] == "finished"
        )
        rows = []
        for attempt in range(1 + args.repeats):
            t0 = time.perf_counter()
            rollout = client.post(
                f"/api/runs/{run['id']}/rollouts", json={"checkpoint": "latest", "seed": attempt}
            ).json()
            ready = wait(
                client, f"/api/runs/{run['id']}/rollouts/{rollout['id']}", {"ready", "failed"}
            )
            t_ready = time.perf_counter()
            if ready["status"] != "ready" or ready["num_steps"] != 1000:
                raise RuntimeError(f"unexpected rollout: {ready}")
            view = client.get(ready["viewer_url"], follow_redirects=False)
            t_loaded = time.perf_counter()
            assert view.status_code == 307
            t_frame = None
            if browser is not None:
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(view.headers["location"])
                page.locator("canvas").first.wait_for(state="visible")
                page.get_by_text("Rewards per step").wait_for()
                # The first frame drawn: the client received the scene and rendered it (rAF after it).
                page.evaluate("() => new Promise(r => requestAnimationFrame(() => r(null)))")
                t_frame = time.perf_counter()
                page.close()
            rows.append((t_ready - t0, t_loaded - t0, None if t_frame is None else t_frame - t0))
            label = "cold" if attempt == 0 else f"warm {attempt}"
            frame = "" if t_frame is None else f", first frame in Chromium {t_frame - t0:.2f} s"
            print(
                f"{label}: ready {t_ready - t0:.2f} s, viewer loaded (307) {t_loaded - t0:.2f} s{frame}"
            )
        if len(rows) > 1:
            warm = rows[1:]
            print(
                "warm median: ready {:.2f} s, viewer loaded {:.2f} s{}".format(
                    statistics.median(r[0] for r in warm),
                    statistics.median(r[1] for r in warm),
                    ""
                    if warm[0][2] is None
                    else f", first frame {statistics.median(r[2] for r in warm):.2f} s",
                )
            )
    if browser is not None:
        browser.close()
        playwright.stop()


if __name__ == "__main__":
    main()
