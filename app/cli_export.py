"""``rewardlab export``: a run's learned reward as a bundle that works outside RewardLab."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from app.config import Settings
from app.db import crud
from app.db.engine import make_engine, read_only
from core import export_bundle


def add_export_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "export",
        help="write a run's learned reward as a bundle (load it with core.load_shaped_reward)",
        description="Write RUN_ID's learned reward (reward-model weights, policy, observation statistics, the "
        "full config with the helper expressions, versions and a README) to --out. "
        "core.load_shaped_reward(OUT) wraps any Gymnasium env of the run's task with it.",
    )
    parser.add_argument("run_id", type=int, help="the run's id (as in the dashboard and the API)")
    parser.add_argument("--out", type=Path, required=True, help="folder to write the bundle into")
    parser.add_argument(
        "--checkpoint",
        default="latest",
        help="'latest' (default) or the env steps of one of the run's checkpoints",
    )
    parser.add_argument(
        "--db", default=None, help="run store (default: REWARDLAB_DB or experiments.db)"
    )
    parser.set_defaults(handler=_run_export)


def _run_export(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    given = {"db": args.db, "database_url": ""} if args.db is not None else {}
    engine = make_engine(Settings(**given).database_url, pool_size=1)
    try:
        with Session(read_only(engine)) as session:
            run = crud.read_run(session=session, run_id=args.run_id)
            checkpoints = crud.read_checkpoints(session=session, run_id=args.run_id)
    finally:
        engine.dispose()
    if run is None:
        parser.error(f"no run {args.run_id} in the store")
    available = [(steps, path) for steps, path in checkpoints if Path(path).is_file()]
    if not available:
        parser.error(
            f"run {args.run_id} has no checkpoint on disk (its runs folder may be elsewhere)"
        )
    if args.checkpoint == "latest":
        steps, path = available[-1]
    else:
        wanted = {str(s): (s, p) for s, p in available}
        if args.checkpoint not in wanted:
            parser.error(
                f"run {args.run_id} has no checkpoint at {args.checkpoint} env steps; "
                f"it has: {', '.join(str(s) for s, _ in available)}"
            )
        steps, path = wanted[args.checkpoint]
    out = export_bundle(path, args.out)
    print(
        f"run {args.run_id} ({run.method} on {run.env}), checkpoint at {steps:,} env steps -> {out}"
    )
    print(f'load it: core.load_shaped_reward("{out}")')
    return 0
