"""Benchmark (not a test): how long the run page takes to draw a run of 100k metric points.

Seeds a fresh SQLite database through the app's own crud layer (``runs.create_run``,
``recording.record_metrics`` once per iteration, ``runs.transition_run`` to finish it), serves it with
``create_app`` on a free loopback port (with a runner that starts nothing), opens ``/#/runs/1`` in Debian's
headless chromium at 1366 x 768 and reads the performance marks the page sets itself:

* ``run-page:first-chart-draw``: uPlot's first draw of the return chart with data, measured from navigation
  start (so it includes loading the page's modules, fetching the run and all its metrics as JSON, smoothing
  every series and building every chart);
* ``run-page:mount-to-first-draw``: from the run page's mount (modules loaded) to that draw;
* when the frame that shows that draw is laid out, ready to paint (what the page builds before that frame,
  such as other charts, counts here and not in the draw);
* the ``/api/runs/1/metrics`` request itself (server time plus transfer), from the resource timing.

Default: 100,000 iterations that each carry ``rollout/episode_return`` (one 100k-point curve, the case uPlot was
measured on). ``--keys all`` puts ten metric keys on every iteration instead (the same number of iterations
gives ten times the points, drawn on every chart of the page).

Run: ``python benchmarks/dashboard_draw.py`` (seeding 100k iterations takes about a minute on 2 cores).
``--before REF`` also serves the page of an older commit (its ``frontend_static/``, from ``git archive``) with
this API and the same database, and measures both in one run, their loads alternating (this machine's speed
swings by a third over minutes: pages measured one after the other can differ by that alone), then prints
the ratio of their medians. Target (issue 17): the first chart in under 300 ms.

``--page compare [--runs 10]`` seeds that many such runs instead and opens the compare page of all of them
on ``rollout/episode_return`` (each run's series reduced for drawing, with its final value and area under the
curve computed by the server at full resolution), timed to the compare chart's first draw
(``compare-page:first-chart-draw``). Target (issue 17): under 1 s for 10 runs.

The first page load of a run reads its series from the store; the service keeps them in memory
(``app/series_cache.py``), so later loads read only what was stored since: the first of "all" is the cold
load, the median the warm one.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import socket
import statistics
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any
from unittest import mock

import uvicorn
from playwright.sync_api import sync_playwright
from sqlalchemy.orm import Session

import core
from app.config import Settings
from app.db.crud.recording import record_metrics_many
from app.db.crud.runs import NewRun, create_run, transition_run
from app.db.engine import make_engine
from app.db.schema import upgrade_schema
from app.main import create_app
from app.worker.runner import WorkerStatus

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
REPO = Path(__file__).resolve().parent.parent
STEPS_PER_ITERATION = 2048
ALL_KEYS = (
    "rollout/episode_return",
    "rollout/shaped_return",
    "rollout/episode_length",
    "train/policy_loss",
    "train/value_loss",
    "train/entropy",
    "train/approx_kl",
    "time/steps_per_second",
    "shaping/helper_weight_mean/upright",
    "shaping/helper_weight_p10/upright",
)
BATCH = 2000
"""Iterations recorded per transaction while seeding."""


class IdleRunner:
    """A runner that starts nothing: the seeded run is already finished."""

    def start(self, run_id: int) -> None: ...

    def cancel(self, run_id: int, *, force: bool = False) -> None: ...

    def status(self, run_id: int) -> WorkerStatus:
        return WorkerStatus(run_id, "not_started")

    def shutdown(self) -> None: ...


def metric_values(iteration: int, keys: tuple[str, ...]) -> dict[str, float]:
    """A learning-curve shape with noise, deterministic in the iteration."""
    x = iteration / 1000
    noise = math.sin(iteration * 12.9898) * 43758.5453 % 1 - 0.5
    base = 500 * (1 - math.exp(-x / 20)) + 40 * noise
    return {key: base / (1 + i) + i for i, key in enumerate(keys)}


def seed_database(database_url: str, iterations: int, keys: tuple[str, ...], runs: int = 1) -> int:
    """``runs`` finished runs (ids 1..runs, seeds 1..runs) of ``iterations`` Metrics events each, recorded
    as a worker records them (``record_metrics_many``, a batch per transaction); returns the points stored."""
    engine = make_engine(database_url)
    upgrade_schema(engine)
    key_ids: dict[str, int] = {}
    for seed in range(1, runs + 1):
        with Session(engine) as session, session.begin():
            run = create_run(
                session=session,
                run=NewRun(
                    env="CartPole-v1",
                    method="implicit",
                    helpers=[{"name": "upright", "expression": "-0.1 * (abs(theta) < 0.05)"}],
                    total_steps=iterations * STEPS_PER_ITERATION,
                    seed=seed,
                    tags=["benchmark"],
                    notes="dashboard_draw.py",
                    status="running",
                ),
            )
            run_id = run.id
        summary = None
        for start in range(1, iterations + 1, BATCH):
            events = [
                core.Metrics(
                    iteration=iteration,
                    env_steps=iteration * STEPS_PER_ITERATION,
                    values=metric_values(iteration + 7919 * seed, keys),
                )
                for iteration in range(start, min(iterations, start + BATCH - 1) + 1)
            ]
            with Session(engine) as session, session.begin():
                summary, _ = record_metrics_many(
                    session=session, run_id=run_id, events=events, key_ids=key_ids, summary=summary
                )
        with Session(engine) as session, session.begin():
            transition_run(
                session=session, run_id=run_id, to="finished", from_statuses=("running",)
            )
    engine.dispose()
    return runs * iterations * len(keys)


class Server:
    def __init__(self, settings: Settings, frontend: Path | None = None) -> None:
        # IPPROTO_TCP named: asyncio sets TCP_NODELAY only on a socket that says it is TCP, and without it
        # each small answer (the run, /api/methods) waits ~40 ms for a delayed ACK, as `rewardlab serve` never does.
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP)
        self.socket.bind(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self.socket.getsockname()[1]}"
        if frontend is None:
            app = create_app(settings, runner=IdleRunner())
        else:  # another commit's page on this API
            with mock.patch("app.main.find_frontend_dir", return_value=frontend):
                app = create_app(settings, runner=IdleRunner())
        self.server = uvicorn.Server(
            uvicorn.Config(app, log_level="warning", timeout_graceful_shutdown=1)
        )
        self.thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [self.socket]}, daemon=True
        )

    def __enter__(self) -> Server:
        self.thread.start()
        while not self.server.started:
            time.sleep(0.02)
        return self

    def __exit__(self, *_exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)
        self.socket.close()


PAINT_PROBE_JS = """(() => {
  // The frame that shows the first chart, timed once its style and layout are done (painting it takes ~2 ms
  // more): a callback of the next animation frame after the page's first-draw mark runs after the page's own
  // (what they draw counts), then forces that frame's layout and reads the clock. Set by the benchmark, so
  // any commit's page is timed alike.
  const mark = performance.mark.bind(performance);
  performance.mark = (name, ...rest) => {
    if (name.endsWith(":first-chart-draw") && window.rewardlabFirstChartPainted === undefined) {
      window.rewardlabFirstChartPainted = null;
      requestAnimationFrame(() => {
        document.body.getBoundingClientRect();
        window.rewardlabFirstChartPainted = performance.now();
      });
    }
    return mark(name, ...rest);
  };
})();"""

MEASURE_JS = """() => {
  const first = performance.getEntriesByName("run-page:first-chart-draw")[0];
  const mount = performance.getEntriesByName("run-page:mount-to-first-draw")[0];
  const loaded = performance.getEntriesByName("run-page:data-loaded")[0];
  const metrics = performance.getEntriesByType("resource").find((r) => r.name.includes("/api/runs/1/metrics"));
  const chart = document.querySelector('[data-chart="return"] .chart');
  return {
    firstDrawMs: first.startTime,
    firstPaintedMs: window.rewardlabFirstChartPainted,
    mountToFirstDrawMs: mount.duration,
    dataLoadedMs: loaded.startTime,
    metricsRequestMs: metrics ? metrics.duration : null,
    metricsBytes: metrics ? metrics.encodedBodySize : null,
    points: Number(chart.dataset.points),
  };
}"""


MEASURE_COMPARE_JS = """() => {
  const first = performance.getEntriesByName("compare-page:first-chart-draw")[0];
  const mount = performance.getEntriesByName("compare-page:mount-to-first-draw")[0];
  const metrics = performance.getEntriesByType("resource").filter((r) => /\\/api\\/runs\\/\\d+\\/metrics/.test(r.name));
  return {
    firstDrawMs: first.startTime,
    firstPaintedMs: window.rewardlabFirstChartPainted,
    mountToFirstDrawMs: mount.duration,
    metricsRequests: metrics.length,
    slowestMetricsRequestMs: Math.max(...metrics.map((r) => r.duration)),
    metricsBytes: metrics.reduce((total, r) => total + r.encodedBodySize, 0),
    points: Number(document.querySelector(".chart").dataset.points),
  };
}"""


def measure(urls: list[str], repeats: int, runs: int | None = None) -> list[list[dict[str, Any]]]:
    """Page loads of the run page of run 1, or (``runs``) of the compare page of runs 1..runs, on each server
    in ``urls``: one load of each in turn, ``repeats`` times, so that a slow stretch of the machine falls on
    every page alike. Returns each server's loads."""
    if runs is None:
        path, script = "/#/runs/1", MEASURE_JS
    else:
        ids = ",".join(str(i) for i in range(1, runs + 1))
        path = f"/#/compare?runs={ids}&metric=rollout/episode_return"
        script = MEASURE_COMPARE_JS
    results: list[list[dict[str, Any]]] = [[] for _ in urls]
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        for _ in range(repeats):
            for url, loads in zip(urls, results, strict=True):
                context = browser.new_context(viewport={"width": 1366, "height": 768})
                context.add_init_script(PAINT_PROBE_JS)
                page = context.new_page()
                page.goto(url + path)
                page.wait_for_function(
                    "() => Boolean(window.rewardlabFirstChartPainted)", timeout=120_000
                )
                loads.append(page.evaluate(script))
                context.close()
        browser.close()
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--iterations", type=int, default=100_000)
    parser.add_argument("--keys", choices=("return", "all"), default="return")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--page",
        choices=("run", "compare"),
        default="run",
        help="the run page of one run, or the compare page of --runs runs",
    )
    parser.add_argument("--runs", type=int, default=10, help="runs on the compare page")
    parser.add_argument(
        "--db", type=Path, help="keep the seeded database here, and reuse it if it exists"
    )
    parser.add_argument(
        "--before", default=None, metavar="REF", help="also measure the page of this commit"
    )
    args = parser.parse_args()
    keys = ALL_KEYS if args.keys == "all" else ALL_KEYS[:1]
    with tempfile.TemporaryDirectory() as folder:
        db = args.db or Path(folder) / "bench.db"
        database_url = f"sqlite:///{db}"
        if db.exists():
            print(f"reusing {db}")
        else:
            start = time.perf_counter()
            runs = args.runs if args.page == "compare" else 1
            points = seed_database(database_url, args.iterations, keys, runs=runs)
            print(
                f"seeded {points:,} metric points ({runs} runs x {args.iterations:,} iterations x "
                f"{len(keys)} keys) in {time.perf_counter() - start:.1f} s"
            )
        settings = Settings(database_url=database_url, artifact_root=Path(folder) / "runs")
        pages: dict[str, Path | None] = {}
        if args.before is not None:
            old = Path(folder) / "before"
            old.mkdir()
            archive = subprocess.run(
                ["git", "-C", str(REPO), "archive", args.before, "frontend_static"],
                capture_output=True,
                check=True,
            ).stdout
            subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
            pages[f"page at {args.before}"] = old / "frontend_static"
        pages["page now"] = None
        with contextlib.ExitStack() as stack:
            urls = [stack.enter_context(Server(settings, f)).url for f in pages.values()]
            runs = args.runs if args.page == "compare" else None
            loads = measure(urls, args.repeats, runs=runs)
        for label, results in zip(pages, loads, strict=True):
            (report_compare if runs else report)(label, results)
        if len(loads) == 2:
            # The first load of each is cold (its series read from the store); the ratio is of the rest.
            for name, text in (("firstDrawMs", "draw"), ("firstPaintedMs", "painted")):
                before, now = (statistics.median(r[name] for r in rs[1:]) for rs in loads)
                print(
                    f"first chart {text}, now / before (median of loads 2-{args.repeats}): "
                    f"{now / before:.2f}"
                )


def report(label: str, results: list[dict[str, Any]]) -> None:
    print(
        f"{label}: return chart first drawn with {results[0]['points']:,} points; "
        f"median of {len(results)} page loads:"
    )
    for name, text in (
        ("firstDrawMs", "navigation start -> first chart draw"),
        ("firstPaintedMs", "navigation start -> that frame painted"),
        ("dataLoadedMs", "navigation start -> run and metrics loaded"),
        ("metricsRequestMs", "first GET /api/runs/1/metrics (request to last byte)"),
        ("mountToFirstDrawMs", "run page mount -> first chart draw"),
    ):
        values = [r[name] for r in results if r[name] is not None]
        print(
            f"  {text:<54} {statistics.median(values):8.0f} ms  (all: {', '.join(f'{v:.0f}' for v in values)})"
        )
    size = results[0]["metricsBytes"]
    if size:
        print(f"  metrics JSON of the first paint: {size / 1e6:.2f} MB")


def report_compare(label: str, results: list[dict[str, Any]]) -> None:
    first = results[0]
    print(
        f"{label}: compare chart first drawn with {first['points']:,} points on its x grid, "
        f"{first['metricsRequests']} metrics requests ({first['metricsBytes'] / 1e6:.2f} MB); "
        f"median of {len(results)} page loads:"
    )
    for name, text in (
        ("firstDrawMs", "navigation start -> first chart draw"),
        ("firstPaintedMs", "navigation start -> that frame painted"),
        ("mountToFirstDrawMs", "compare page mount -> first chart draw"),
        ("slowestMetricsRequestMs", "slowest GET /api/runs/{id}/metrics"),
    ):
        values = [r[name] for r in results]
        print(
            f"  {text:<54} {statistics.median(values):8.0f} ms  (all: {', '.join(f'{v:.0f}' for v in values)})"
        )


if __name__ == "__main__":
    main()
