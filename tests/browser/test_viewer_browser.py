"""The 3D viewer in headless Chromium: the run page's button opens a viewer URL whose WebGL canvas draws the
rollout, and viser's own client replays the rollout's recording.

WebGL renders in software here (SwiftShader), which is enough to check the scene is really drawn: a blank
canvas is one colour, a scene has a floor grid, shading and bodies. Screenshots go to test-artifacts/.
"""

from __future__ import annotations

import io
import json
import re
import time
import urllib.request
from collections.abc import Callable

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import Page, expect

from tests.browser.conftest import ARTIFACTS
from tests.service_fixtures import wait_until

pytestmark = pytest.mark.browser

TINY = {"num_steps": 64, "num_minibatches": 2, "num_epochs": 2}
HOPPER_RUN = {
    "env": "Hopper-v5",
    "method": "implicit",
    "helpers": [{"name": "upright", "expression": "-abs(torso_angle)"}],
    "total_steps": 128,
    "seed": 1,
    "config": TINY,
}
VIEWPORT = {"width": 720, "height": 450}
"""Small pages for the viewer: software WebGL's cost grows with the pixels."""
WATCH_VIEWPORT = {"width": 1200, "height": 700}
"""The smallest page that holds the Watch page's two viewers side by side."""
MIN_COLOURS = 64
"""Distinct colours a drawn scene shows at least (a blank canvas has one; the floor grid alone some 150-300)."""
MIN_STD = 3.0
"""Standard deviation of the grey levels a drawn scene shows at least (a blank canvas: 0; the floor grid: 7-11)."""
PANEL_PX = 290
"""How far viser's GUI panel (and its margin) reaches in from a viewer's right edge."""
BELOW_NOTICE = 0.45
"""Where a viewer's part free of overlays begins, as a fraction of its height: viser's "Software WebGL rendering
detected" notice covers the top left above it, and it alone has hundreds of colours, so it must not count."""


TRAIN_TIMEOUT_S = 180
"""A bound on waiting for training under a loaded machine (xdist), not a speed check."""
SCREENSHOT_TIMEOUT_MS = 120_000
"""Waits on viser's WebGL canvas (its client starting, a software-rendered frame): a slow machine takes far
longer than the pages' default 15 s (CI saw both time out on a machine running Python about 5x slower)."""


def canvas_image(page: Page) -> Image.Image:
    """The part of the page's WebGL canvas that no HTML overlays (see :func:`scene_part`)."""
    box = page.locator("canvas").first.bounding_box(timeout=SCREENSHOT_TIMEOUT_MS)
    shot = Image.open(io.BytesIO(page.screenshot(timeout=SCREENSHOT_TIMEOUT_MS))).convert("RGB")
    return scene_part(shot, box, shot.width / page.viewport_size["width"])


def scene_part(shot: Image.Image, box: dict | None, scale: float) -> Image.Image:
    """The part of a viewer's box on a page screenshot where only the WebGL canvas draws: left of viser's GUI
    panel and below its software-rendering notice."""
    assert box is not None
    left, right = box["x"], box["x"] + box["width"] - PANEL_PX
    top, bottom = box["y"] + BELOW_NOTICE * box["height"], box["y"] + box["height"]
    assert right - left >= 100, (
        f"a viewer {box['width']:.0f} px wide leaves no room left of its panel"
    )
    return shot.crop(tuple(int(v * scale) for v in (left, top, right, bottom)))


def is_drawn(image: Image.Image) -> bool:
    pixels = np.asarray(image)
    colours = len(np.unique(pixels.reshape(-1, 3), axis=0))
    return colours >= MIN_COLOURS and float(np.asarray(image.convert("L")).std()) >= MIN_STD


def wait_for_scene(page: Page, timeout: float = 20.0) -> Image.Image:
    """The canvas once it shows a drawn scene (screenshots in software rendering take a second: few tries)."""
    page.locator("canvas").first.wait_for(state="visible", timeout=SCREENSHOT_TIMEOUT_MS)
    page.wait_for_timeout(1000)
    deadline = time.monotonic() + timeout
    while True:
        image = canvas_image(page)
        if is_drawn(image):
            return image
        if time.monotonic() > deadline:
            pixels = np.asarray(image)
            raise AssertionError(
                f"canvas still blank: {len(np.unique(pixels.reshape(-1, 3), axis=0))} colours, "
                f"std {np.asarray(image.convert('L')).std():.1f}"
            )
        time.sleep(0.5)


def _post_json(url: str, body: dict) -> dict:
    request = urllib.request.Request(
        url, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"}
    )
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.loads(response.read())


def test_a_designer_maps_z_opens_the_3d_view_downloads_a_video_clones_and_watches_two_side_by_side(
    make_settings: Callable, make_live_server: Callable, make_page, console
):
    """One journey through issue 18's pieces on the real service: ours (implicit) and PPO on Hopper train; the
    run page maps z, opens the 3D view, downloads the mp4 and clones the run; the compare page plays both
    rollouts side by side, each in a viewer of its own."""
    with make_live_server(make_settings(viewer_port=0)) as server:
        ours = _post_json(server.url + "/api/runs", HOPPER_RUN)
        ppo = _post_json(server.url + "/api/runs", {**HOPPER_RUN, "method": "ppo", "helpers": []})
        for run in (ours, ppo):
            ended = wait_until(
                lambda run=run: (
                    server.get_json(f"/api/runs/{run['id']}")["status"] in ("finished", "failed")
                ),
                timeout=TRAIN_TIMEOUT_S,
                interval=0.2,
            )
            assert ended and server.get_json(f"/api/runs/{run['id']}")["status"] == "finished"
        page = make_page()
        page.goto(f"{server.url}/#/runs/{ours['id']}")

        # The map of z at the run's last checkpoint.
        last = server.get_json(f"/api/runs/{ours['id']}/checkpoints")["data"][-1]["env_steps"]
        card = page.get_by_role("region", name="z over the state space")
        expect(card.get_by_test_id("z-map-canvas")).to_have_attribute(
            "data-checkpoint", str(last), timeout=60_000
        )
        expect(card.get_by_test_id("z-map-legend")).to_contain_text("z of upright")

        # The 3D view, in a tab of its own.
        button = page.get_by_role("button", name="Open 3D view")
        expect(button).to_be_enabled()
        with page.expect_popup(timeout=30_000) as popup_info:
            button.click()
        viewer = popup_info.value
        viewer.set_viewport_size(VIEWPORT)
        viewer.wait_for_url(re.compile(r"^http://127\.0\.0\.1:\d+/$"), timeout=30_000)
        ARTIFACTS.mkdir(exist_ok=True)
        wait_for_scene(viewer).save(ARTIFACTS / "viewer-hopper.png")  # the part checked
        expect(viewer.get_by_text("Rewards per step")).to_be_visible()
        viewer.close()
        expect(page.get_by_role("link", name="Download recording (.viser)")).to_be_visible()

        # The mp4, rendered offscreen by the rollout worker on this first request (EGL, in software): the
        # click waits for the response to begin, which is the rendering's time.
        with page.expect_download(timeout=SCREENSHOT_TIMEOUT_MS) as download_info:
            page.get_by_role("link", name="Download video (.mp4)").click(
                timeout=SCREENSHOT_TIMEOUT_MS
            )
        download = download_info.value
        assert download.suggested_filename == f"run-{ours['id']}-rollout-1.mp4"
        video = download.path().read_bytes()
        assert len(video) > 1000 and video[4:8] == b"ftyp"
        replay = page.get_by_role("link", name="Replay recording").get_attribute("href")
        assert replay is not None and "playbackPath=" in replay

        # Clone: the form comes back filled with the run's env, method and helpers.
        page.get_by_role("link", name="Clone run").click()
        expect(page).to_have_url(re.compile(rf"#/new\?clone={ours['id']}$"))
        expect(page.get_by_label("Environment", exact=True)).to_have_value("Hopper-v5")
        expect(page.get_by_label("Method", exact=True)).to_have_value("implicit")
        expect(page.locator(".expr-input")).to_have_value("-abs(torso_angle)")

        # Ours and PPO side by side: each rollout plays in its own viewer, on its own port.
        page.set_viewport_size(WATCH_VIEWPORT)
        page.goto(f"{server.url}/#/compare?runs={ours['id']},{ppo['id']}")
        page.get_by_role("link", name="Watch side by side").click()
        expect(page).to_have_url(re.compile(rf"#/watch\?runs={ours['id']},{ppo['id']}$"))
        frames = page.locator("iframe.watch-viewer")
        expect(frames).to_have_count(2, timeout=SCREENSHOT_TIMEOUT_MS)
        sources = [frames.nth(i).get_attribute("src") for i in range(2)]
        assert sources[0] != sources[1], sources  # two viewers, two ports
        # Ours reuses the rollout the run page made (its latest checkpoint, seed 0); PPO gets a new one.
        assert sources[0].endswith(f"/api/runs/{ours['id']}/rollouts/1/view"), sources
        for i in range(2):
            page.frame_locator("iframe.watch-viewer").nth(i).locator("canvas").first.wait_for(
                state="visible", timeout=SCREENSHOT_TIMEOUT_MS
            )
        # Software WebGL makes each screenshot slow: one of the page per try, cut into the two viewers.
        boxes = [frames.nth(i).bounding_box(timeout=SCREENSHOT_TIMEOUT_MS) for i in range(2)]
        shot_path = ARTIFACTS / "watch-side-by-side.png"
        deadline = time.monotonic() + 60
        while True:
            page.wait_for_timeout(1000)
            page.screenshot(path=str(shot_path), timeout=SCREENSHOT_TIMEOUT_MS)
            shot = Image.open(shot_path).convert("RGB")
            scale = shot.width / page.viewport_size["width"]
            blank = [i for i, b in enumerate(boxes) if not is_drawn(scene_part(shot, b, scale))]
            if not blank:
                break
            assert time.monotonic() < deadline, f"viewers {blank} still blank"

        # viser's own client replays the recording without the live viewer: it fetches the recording and
        # draws into its canvas (rendering checked above for the live viewer; a replay animates, so skip
        # the slow software-rendered screenshots here). The Watch page closes first: its two viewers keep
        # redrawing in software, which would slow the replay's page several times over.
        page.close()
        replay_page = make_page()
        replay_page.set_viewport_size(VIEWPORT)
        with replay_page.expect_response(re.compile(r"/recording\.viser")) as response_info:
            replay_page.goto(server.url + replay)
        recording = response_info.value
        assert recording.ok and len(recording.body()) > 1000
        replay_page.locator("canvas").first.wait_for(state="visible", timeout=SCREENSHOT_TIMEOUT_MS)
        replay_page.close()
    assert not console.errors, console.errors


def test_follow_body_moves_a_connected_browsers_camera_with_the_torso(make_page, console, tmp_path):
    from app.viewer.session import ViewerSession
    from tests.service_fixtures import train_and_roll_out

    hopper = train_and_roll_out(tmp_path, "Hopper-v5")
    viewer = ViewerSession(port=0)
    try:
        viewer.load(hopper, autoplay=False)
        page = make_page()
        page.set_viewport_size(VIEWPORT)
        page.goto(viewer.url)
        page.locator("canvas").first.wait_for(state="visible", timeout=SCREENSHOT_TIMEOUT_MS)

        def reported_camera():  # the browser's client has connected and sent its camera once
            clients = list(viewer.server.get_clients().values())
            try:
                return clients and clients[0].camera.update_timestamp > 0 and clients[0]
            except AssertionError:
                return False

        client = wait_until(reported_camera, timeout=60)
        torso = hopper.body_names.index("torso")
        last = hopper.num_frames - 1
        offset = client.camera.position - client.camera.look_at
        viewer.show_frame(last)
        x, y, _ = hopper.body_positions[last, torso]
        expected = [x, y, viewer._loaded.camera_z]
        np.testing.assert_allclose(client.camera.look_at, expected, atol=1e-6)
        np.testing.assert_allclose(
            client.camera.position - client.camera.look_at, offset, atol=1e-6
        )
        viewer.set_follow(False)
        viewer.show_frame(0)
        np.testing.assert_allclose(client.camera.look_at, expected, atol=1e-6)
        page.close()
    finally:
        viewer.close()
    assert not console.errors, console.errors
