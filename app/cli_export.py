"""``rewardlab export`` and ``rewardlab evaluate``: a recorded run's reward, policy and metrics, outside RewardLab."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import core

if TYPE_CHECKING:  # imported when a command runs, so that building the parser stays light
    from sqlalchemy.orm import Session

    from app.config import Settings
    from app.db.models import Run

_CHECKPOINT_HELP = (
    "'latest' (default), 'best' (the highest return logged when it was saved) or its env steps"
)


def add_export_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "export",
        help="write a run's learned reward as a bundle (load it with core.load_shaped_reward)",
        description="Write RUN_ID's learned reward (reward-model weights, policy, observation statistics, the "
        "full config with the helper expressions, versions and a README) to --out. "
        "core.load_shaped_reward(OUT) wraps any Gymnasium env of the run's task with it.",
    )
    _add_run_arguments(parser)
    parser.add_argument("--out", type=Path, default=None, help="folder to write the bundle into")
    parser.add_argument(
        "--tensorboard",
        type=Path,
        default=None,
        metavar="DIR",
        help="write the run's metrics as TensorBoard event files into DIR (SB3's key names where they exist)",
    )
    parser.set_defaults(handler=_run_export)


def add_evaluate_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "evaluate",
        help="run a recorded run's policy for whole episodes and print its primary return",
        description="Roll out RUN_ID's policy (deterministic: the Gaussian mean or the most likely action) for "
        "--episodes episodes of its task, without the delay a delayed run trained with, and print the mean "
        "primary return +- its standard error.",
    )
    _add_run_arguments(parser)
    parser.add_argument("--episodes", type=int, default=10, help="episodes to run (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="first episode's seed (then +1 each)")
    parser.add_argument(
        "--stochastic", action="store_true", help="sample actions instead of the deterministic ones"
    )
    parser.set_defaults(handler=_run_evaluate)


def _add_run_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_id", type=int, help="the run's id (as in the dashboard and the API)")
    parser.add_argument("--checkpoint", default="latest", help=_CHECKPOINT_HELP)
    parser.add_argument(
        "--db", default=None, help="run store (default: REWARDLAB_DB or experiments.db)"
    )


def _checkpoint(args: argparse.Namespace, parser: argparse.ArgumentParser) -> tuple[str, int, str]:
    """``(description, env_steps, path)`` of the checkpoint ``--checkpoint`` names; exits with the reason."""
    from app.checkpoints import available_checkpoints, choose_checkpoint, returns_at_checkpoints

    wanted = args.checkpoint
    if wanted not in ("latest", "best") and not wanted.isdigit():
        parser.error(f"--checkpoint must be latest, best or env steps, not {wanted!r}")
    with _stored_run(args, parser) as (session, run, settings):
        checkpoints = available_checkpoints(session, run, Path(settings.artifact_root))
        steps = sorted(checkpoints)
        returns = returns_at_checkpoints(session, run, steps)
        described = f"run {run.id} ({run.method} on {run.env})"
    if not steps:
        parser.error(f"run {args.run_id} has no checkpoint on disk")
    chosen = choose_checkpoint(steps, returns, wanted)
    if chosen is None:
        parser.error(
            f"run {args.run_id} has no checkpoint at {wanted} env steps; "
            f"it has: {', '.join(str(s) for s in steps)}"
        )
    return described, chosen, checkpoints[chosen]


def _run_export(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    if args.out is None and args.tensorboard is None:
        parser.error(
            "say what to export: --out DIR (the reward bundle), --tensorboard DIR, or both"
        )
    if args.tensorboard is not None:
        _export_tensorboard(args, parser)
    if args.out is not None:
        described, steps, path = _checkpoint(args, parser)
        out = core.export_bundle(path, args.out)
        print(f"{described}, checkpoint at {steps:,} env steps -> {out}")
        print(f'load it: core.load_shaped_reward("{out}")')
    return 0


def _export_tensorboard(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    from app.db.crud.metrics import read_metric_series

    with _stored_run(args, parser) as (session, run, _):
        series = read_metric_series(session=session, run_id=run.id)
        description = (
            f"run {run.id}: {run.method} on {run.env}, seed {run.seed}, {run.total_steps:,} steps, "
            f"status {run.status}; helpers: "
            + (", ".join(f"{h['name']} = {h['expression']}" for h in run.helpers) or "none")
        )
    with core.TensorBoardWriter(args.tensorboard) as writer:
        writer.write_text("run", description)
        for key, (steps, values) in series.items():
            writer.write_series(key, steps, values)
    points = sum(len(steps) for steps, _ in series.values())
    print(f"run {args.run_id}: {len(series)} series, {points:,} points -> {args.tensorboard}")
    print(f"view them: tensorboard --logdir {args.tensorboard}")


@contextlib.contextmanager
def _stored_run(
    args: argparse.Namespace, parser: argparse.ArgumentParser
) -> Iterator[tuple[Session, Run, Settings]]:
    """A read-only session on ``--db``'s store and the run ``RUN_ID`` names (exits when there is none)."""
    from sqlalchemy.orm import Session

    from app.config import Settings
    from app.db.crud.runs import read_run
    from app.db.engine import make_engine, read_only

    settings = Settings(**({"db": args.db, "database_url": ""} if args.db is not None else {}))
    engine = make_engine(settings.database_url, pool_size=1)
    try:
        with Session(read_only(engine)) as session:
            run = read_run(session=session, run_id=args.run_id)
            if run is None:
                parser.error(f"no run {args.run_id} in the store {settings.database_url}")
            yield session, run, settings
    finally:
        engine.dispose()


def _run_evaluate(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    described, steps, path = _checkpoint(args, parser)
    result = core.evaluate_policy(
        path, episodes=args.episodes, seed=args.seed, deterministic=not args.stochastic
    )
    print(
        f"{described}, checkpoint at {steps:,} env steps: primary return "
        f"{result.mean:.1f} +- {result.standard_error:.1f} (s.e., {len(result.returns)} episodes, "
        f"{'stochastic' if args.stochastic else 'deterministic'})"
    )
    return 0
