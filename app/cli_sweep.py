"""``rewardlab sweep FILE``: submit a sweep (YAML or JSON) to a running service, and optionally follow it.

The file is the body of ``POST /api/sweeps``::

    name: harmful-helper
    env: CartPole-v1
    total_steps: 50000
    grid:
      method: [ppo, implicit]
      helpers:
        harmful: [{name: harmful, expression: "-0.1*(abs(theta)<0.05)"}]
      seed: [1, 2, 3]

``--dry-run`` expands and validates it here, without a service, and prints the runs it stands for.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # imported when the command runs, so that building the parser stays light
    from app.client import Client


def add_sweep_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "sweep",
        help="submit a grid of runs (a YAML or JSON file) to a running service",
        description="Expand FILE's grid (seeds, helper sets, methods, hyperparameters) into runs and queue "
        "them on the service at --url, which runs them --max-workers at a time locally or spreads them "
        "over a Ray cluster. Prints the sweep's id and the compare page that groups its runs by axis.",
    )
    parser.add_argument(
        "file", type=Path, help="the sweep: YAML or JSON, the body of POST /api/sweeps"
    )
    parser.add_argument(
        "--url",
        default=None,
        help="the service (default $REWARDLAB_URL, else http://127.0.0.1:$REWARDLAB_PORT, port 8000)",
    )
    parser.add_argument(
        "--token", default=None, help="API token (default $REWARDLAB_TOKEN, if the service has one)"
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="validate and list the runs here, without a service; submit nothing",
    )
    parser.add_argument(
        "--wait", action="store_true", help="follow the sweep until every run ended, then summarise"
    )
    parser.add_argument(
        "--poll-interval", type=float, default=2.0, help="seconds between looks when --wait"
    )
    parser.set_defaults(handler=run_sweep_command)


def load_sweep_file(path: Path) -> dict[str, Any]:
    """The sweep in ``path``: YAML (JSON is YAML too), a mapping at the top."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except OSError as error:
        raise ValueError(f"cannot read {path}: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise ValueError(f"{path} is not valid YAML or JSON: {error}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: the sweep must be a mapping (name, env, method, grid, ...)")
    return data


def run_sweep_command(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    import httpx

    from app.client import ApiError, Client, default_url, format_detail

    try:
        body = load_sweep_file(args.file)
    except ValueError as error:
        parser.error(str(error))
    if args.dry_run:
        return _dry_run(body)
    url = (args.url or default_url()).rstrip("/")
    with Client(url, token=args.token) as client:
        try:
            sweep = client.create_sweep(body)
        except ApiError as error:
            print(
                f"the service refused the sweep (HTTP {error.status_code}):\n"
                f"{format_detail(error.detail)}",
                file=sys.stderr,
            )
            return 2
        except httpx.TransportError as error:
            print(f"cannot reach the service at {url}: {error}", file=sys.stderr)
            print("start it with `rewardlab serve`, or pass --url", file=sys.stderr)
            return 2
        print(
            f"sweep {sweep.id} ({sweep.name}): {sweep.num_runs} runs queued, "
            f"runs {_id_ranges(sweep.run_ids)}"
        )
        print(f"compare: {url}/#/compare?sweep={sweep.id}")
        if not args.wait:
            return 0
        return _follow(client, sweep.id, args.poll_interval)


def _dry_run(body: dict[str, Any]) -> int:
    from pydantic import ValidationError

    from app.client import format_detail
    from app.run_config import RunValidationError
    from app.schemas import SweepCreate
    from app.sweeps import label_text, plan_sweep

    try:
        plan = plan_sweep(SweepCreate.model_validate(body))
    except ValidationError as error:
        items = [{**e, "loc": ["body", *e["loc"]]} for e in error.errors(include_url=False)]
        print(f"the sweep is not valid:\n{format_detail(items)}", file=sys.stderr)
        return 2
    except RunValidationError as error:
        print(f"the sweep is not valid:\n{format_detail(error.errors)}", file=sys.stderr)
        return 2
    axes = [axis.name for axis in plan.axes]
    print(f"{len(plan.runs)} runs over {' x '.join(axes)}:")
    for number, run in enumerate(plan.runs, start=1):
        point = ", ".join(f"{k}={label_text(v)}" for k, v in run.point.items())
        print(f"  {number:3d}. {run.env} {run.method} seed {run.seed}: {point}")
    return 0


def _follow(client: Client, sweep_id: int, poll_interval: float) -> int:
    from app.schemas import SweepPublic

    def show(sweep: SweepPublic) -> None:
        counts = ", ".join(f"{n} {s}" for s, n in sorted(sweep.status_counts.items()))
        print(f"sweep {sweep.id}: {counts}", flush=True)

    sweep = client.wait_sweep(sweep_id, poll_interval=poll_interval, on_change=show)
    runs = [run.model_dump(mode="json") for run in client.runs(sweep=sweep_id, sort="id")]
    print(summarise(runs, [axis.name for axis in sweep.axes]))
    return 0 if sweep.status == "finished" else 1


def summarise(runs: list[dict[str, Any]], axes: list[str]) -> str:
    """Final return per group of runs that differ only in seed: mean ± standard error over seeds."""
    from app.sweeps import label_text

    keys = [axis for axis in axes if axis != "seed"]
    groups: dict[str, list[dict[str, Any]]] = {}
    for run in runs:
        point = run.get("sweep_point") or {}
        label = ", ".join(f"{k}={label_text(point.get(k))}" for k in keys) or "all runs"
        groups.setdefault(label, []).append(run)
    lines = ["final return (mean of the last 20 episodes), mean ± s.e. over seeds:"]
    for label, members in groups.items():
        finals = [
            r["summary"]["final_return"]
            for r in members
            if r["summary"].get("final_return") is not None
        ]
        not_finished = sum(1 for r in members if r["status"] != "finished")
        note = f"  ({not_finished} not finished)" if not_finished else ""
        lines.append(f"  {label}: {_mean_se(finals)}  n={len(finals)}{note}")
    return "\n".join(lines)


def _mean_se(values: list[float]) -> str:
    if not values:
        return "-"
    mean = sum(values) / len(values)
    if len(values) == 1:
        return f"{mean:.1f}"
    variance = sum((v - mean) ** 2 for v in values) / (len(values) - 1)
    return f"{mean:.1f} ± {math.sqrt(variance / len(values)):.1f}"


def _id_ranges(ids: list[int]) -> str:
    if not ids:
        return "none"
    return (
        f"{ids[0]}-{ids[-1]}"
        if ids == list(range(ids[0], ids[-1] + 1))
        else ", ".join(map(str, ids))
    )
