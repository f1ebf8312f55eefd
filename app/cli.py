"""The ``rewardlab`` command: ``train`` runs one job in the foreground with a live progress bar (and records it
in the run store), ``serve`` runs the service, ``reproduce`` reruns a paper experiment, ``sweep`` submits a
grid of runs to the service (:mod:`app.cli_sweep`)."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import logging
import sys
import time
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import core
from app.cli_export import add_evaluate_parser, add_export_parser
from app.cli_sweep import add_sweep_parser
from core import EXPERIMENTS, METHODS, HelperSpec, PPOConfig, describe_hyperparameters, list_env_ids

if TYPE_CHECKING:
    from app.config import Settings
    from app.worker.foreground import ForegroundRun
    from core import Metrics, RunProgress, TrainConfig

# Building the parser imports no torch, Gymnasium, SQLAlchemy or pydantic (core's names are imported on first
# use), so --help and argument errors answer at once; each command imports what it needs when it runs.


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rewardlab`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.handler(args, parser))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rewardlab",
        description="Learn how much to trust your helper rewards while PPO trains.",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    _add_train_parser(commands)
    _add_serve_parser(commands)
    _add_reproduce_parser(commands)
    add_sweep_parser(commands)
    add_export_parser(commands)
    add_evaluate_parser(commands)
    return parser


def _add_train_parser(commands: Any) -> None:
    train_parser = commands.add_parser(
        "train",
        help="train one run in the foreground",
        description="Train one run and show its progress. Every hyperparameter has a flag; defaults are "
        "Stable-Baselines3's and CleanRL's PPO defaults.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    train_parser.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="CONFIG_YAML",
        help="train exactly the run that this config.yaml describes (every run folder has one; "
        "GET /api/runs/{id} has it as resolved_config); --out, --device, --checkpoint-every, --db, "
        "--no-record and --tensorboard still apply, the run's own settings are the file's",
    )
    # Run settings default to None so that --config can tell which were given (and refuse them).
    train_parser.add_argument(
        "--env",
        default=None,
        help=f"Gymnasium env id ({', '.join(list_env_ids())}, or any registered id; default CartPole-v1)",
    )
    train_parser.add_argument(
        "--method", default=None, choices=sorted(METHODS), help="training method (default ppo)"
    )
    train_parser.add_argument(
        "--steps", type=int, default=None, help="total environment steps (default 100000)"
    )
    train_parser.add_argument("--seed", type=int, default=None, help="random seed (default 1)")
    train_parser.add_argument(
        "--delay",
        type=int,
        default=None,
        help="release the primary reward every N steps (default 0: off)",
    )
    train_parser.add_argument(
        "--device",
        default=None,
        help="auto (a CUDA GPU when torch sees one, else the CPU), cpu, cuda or cuda:N (default auto, "
        "or the --config file's)",
    )
    train_parser.add_argument(
        "--helper",
        action="append",
        default=[],
        metavar="NAME=EXPR",
        help="a helper reward r_h, e.g. upright='-0.1 * (abs(theta) < 0.05)'; repeatable",
    )
    train_parser.add_argument(
        "--strict-helpers",
        action="store_true",
        help="fail the run at the first step where a helper is NaN or infinite (by default such values "
        "become 0 and are counted)",
    )
    train_parser.add_argument(
        "--out", default=None, help="run folder for checkpoints (none saved if omitted)"
    )
    train_parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=0,
        help="save a checkpoint every N env steps (0 = only at the end)",
    )
    groups: list[tuple[str, type, str]] = [("ppo", PPOConfig, "PPO hyperparameters")]
    groups += [
        (spec.id, spec.config_cls, f"{spec.id} hyperparameters")
        for spec in METHODS.values()
        if spec.config_cls
    ]
    seen: set[str] = set()
    for group_id, cls, title in groups:
        group = train_parser.add_argument_group(title)
        hints = typing.get_type_hints(cls)
        for param in describe_hyperparameters(cls, group=group_id):
            if param.name in seen:
                continue
            seen.add(param.name)
            _add_hyperparameter(group, hints[param.name], param.name, param.default, param.doc)
    train_parser.add_argument(
        "--db",
        default=None,
        help="record the run in this store (a SQLite file or a database URL), so it shows in the dashboard "
        "(default: REWARDLAB_DB or experiments.db)",
    )
    train_parser.add_argument(
        "--no-record",
        action="store_true",
        help="do not record the run in the store (the metrics then go to --tensorboard, or to a CSV: "
        "OUT/metrics.csv, or rewardlab-metrics-<time>.csv here without --out)",
    )
    train_parser.add_argument(
        "--tensorboard",
        default=None,
        metavar="DIR",
        help="also write the metrics live as TensorBoard event files into DIR (SB3's key names where "
        "they exist; needs the tensorboard package)",
    )
    train_parser.set_defaults(handler=_run_train)


def _add_hyperparameter(group: Any, hint: Any, name: str, default: Any, doc: str) -> None:
    flag = "--" + name.replace("_", "-")
    kwargs: dict[str, Any] = {
        "dest": f"hp_{name}",
        "default": argparse.SUPPRESS,
        "help": f"{doc} (default: {default})",
    }
    origin = typing.get_origin(hint)
    if hint is bool:
        kwargs["action"] = argparse.BooleanOptionalAction
    elif origin is typing.Literal:
        kwargs["choices"] = list(typing.get_args(hint))
    elif origin is tuple:
        kwargs["type"] = _int_tuple
        kwargs["metavar"] = "W1,W2"
    elif origin in (typing.Union, types.UnionType):
        inner = next(a for a in typing.get_args(hint) if a is not type(None))
        kwargs["type"] = _optional(inner)
    else:
        kwargs["type"] = hint
    if "type" in kwargs and "metavar" not in kwargs:
        kwargs["metavar"] = name.upper()
    group.add_argument(flag, **kwargs)


def _int_tuple(text: str) -> tuple[int, ...]:
    return tuple(int(part) for part in text.split(",") if part.strip())


def _optional(inner: type) -> Any:
    def parse(text: str) -> Any:
        return None if text.lower() == "none" else inner(text)

    return parse


def parse_helpers(values: Sequence[str]) -> tuple[HelperSpec, ...]:
    """``NAME=EXPR`` strings to helper specs."""
    helpers = []
    for value in values:
        name, sep, expression = value.partition("=")
        if not sep or not name.strip() or not expression.strip():
            raise ValueError(f"--helper expects NAME=EXPR, got {value!r}")
        helpers.append(HelperSpec(name=name.strip(), expression=expression.strip()))
    return tuple(helpers)


RUN_SETTING_FLAGS = {name: f"--{name}" for name in ("env", "method", "steps", "seed", "delay")}


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The run's TrainConfig: from the flags, or from ``--config``'s file with only its place changed.

    Raises:
        ValueError: invalid settings, or run settings given beside ``--config`` (named).
    """
    # A flag of another method's hyperparameter is refused by make_train_config, naming the valid ones.
    hyperparameters = {k[3:]: v for k, v in vars(args).items() if k.startswith("hp_")}
    if args.config is not None:
        given = [
            flag for name, flag in RUN_SETTING_FLAGS.items() if getattr(args, name) is not None
        ]
        given += ["--helper"] * bool(args.helper)
        given += ["--" + name.replace("_", "-") for name in hyperparameters]
        if given:
            raise ValueError(
                f"--config {args.config} sets the whole run; drop {', '.join(given)} "
                "(or edit the file)"
            )
        data, _provenance = core.read_run_config(args.config)
        config = dataclasses.replace(
            core.config_from_dict(data),
            run_dir=args.out,
            checkpoint_every_steps=args.checkpoint_every,
        )
        if args.strict_helpers:
            config = dataclasses.replace(config, strict_helpers=True)
        return config if args.device is None else dataclasses.replace(config, device=args.device)
    return core.make_train_config(
        env_id="CartPole-v1" if args.env is None else args.env,
        method="ppo" if args.method is None else args.method,
        total_steps=100_000 if args.steps is None else args.steps,
        seed=1 if args.seed is None else args.seed,
        delay=0 if args.delay is None else args.delay,
        helpers=parse_helpers(args.helper),
        hyperparameters=hyperparameters,
        run_dir=args.out,
        checkpoint_every_steps=args.checkpoint_every,
        device="auto" if args.device is None else args.device,
        strict_helpers=args.strict_helpers,
    )


def _run_train(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from tqdm import tqdm

    from app.errors import describe_exception

    try:
        config = config_from_args(args)
        core.resolve_device(
            config.device
        )  # a GPU asked for but absent is the user's error, before anything runs
    except ValueError as error:
        parser.error(str(error))
    store = None if args.no_record else _open_store(args, config)
    sinks = _metric_sinks(args, keep_somewhere=store is None)
    latest_return = float("nan")
    summary: dict[str, float] = {}
    env_steps = 0
    weights = _HelperWeightLog([h.name for h in config.helpers])
    with tqdm(
        total=config.total_steps, unit="step", unit_scale=True, dynamic_ncols=True, file=sys.stderr
    ) as bar:
        events = core.train(config)
        try:
            for event in events:
                if isinstance(event, core.Metrics):
                    latest_return = event.values.get("rollout/episode_return", latest_return)
                    bar.update(min(event.env_steps, config.total_steps) - bar.n)
                    bar.set_postfix(
                        {
                            "return": f"{latest_return:.1f}",
                            "steps/s": f"{event.values['time/steps_per_second']:.0f}",
                        }
                    )
                    env_steps = event.env_steps
                    weights.observe(event)
                elif isinstance(event, core.CheckpointSaved):
                    bar.write(f"checkpoint saved: {event.path}")
                elif isinstance(event, core.RunFinished):
                    summary = dict(event.summary)
                    env_steps = event.env_steps
                for sink in sinks:
                    sink.write(event)
                if store is not None and store.record(event):
                    events.close()
                    store.end(
                        "cancelled", error=f"cancelled from the service at {env_steps} env steps"
                    )
                    print(
                        f"cancelled from the service at {env_steps} env steps (run {store.run_id})"
                    )
                    return 1
        except KeyboardInterrupt:
            events.close()
            if store is not None:
                store.end("cancelled", error=f"stopped with Ctrl-C at {env_steps} env steps")
            print(f"interrupted at {env_steps} env steps")
            return 130
        except Exception as error:
            # Whatever ended the run is recorded as its failure, then re-raised.
            events.close()
            if store is not None:
                store.end("failed", error=describe_exception(error))
            raise
        finally:
            if store is not None:
                store.close()
            for sink in sinks:
                sink.close()
    recorded = f" (run {store.run_id} in {store.database})" if store is not None else ""
    _print_summary(config, summary, env_steps, weights, recorded)
    return 0


def _print_summary(
    config: TrainConfig,
    summary: dict[str, float],
    env_steps: int,
    weights: _HelperWeightLog,
    recorded: str,
) -> None:
    final = summary.get("rollout/episode_return", float("nan"))
    print(
        f"finished {config.method} on {config.env_id}: {env_steps} env steps in "
        f"{summary.get('time/elapsed_seconds', 0.0):.1f} s "
        f"({summary.get('time/steps_per_second', 0.0):.0f} steps/s), "
        f"mean return of the last 20 episodes {final:.1f}{recorded}"
    )
    for line in weights.verdict_lines(batch_size=config.ppo.batch_size):
        print(line)
    for line in weights.warning_lines(env_steps=env_steps):
        print(line, file=sys.stderr)


class _HelperWeightLog:
    """Each helper's logged weight z over the run, for the verdict lines of the summary."""

    def __init__(self, names: Sequence[str]) -> None:
        self.series: dict[str, tuple[list[float], list[float], list[float]]] = {
            name: ([], [], []) for name in names
        }
        self.nonfinite = dict.fromkeys(names, 0)

    def observe(self, event: Metrics) -> None:
        for name in self.nonfinite:
            key = core.helper_metric_key(core.HELPER_NONFINITE_KEY, name)
            self.nonfinite[name] += int(event.values.get(key, 0))
        for name, (steps, means, stds) in self.series.items():
            mean = event.values.get(f"shaping/helper_weight_mean/{name}")
            if mean is not None:
                steps.append(float(event.env_steps))
                means.append(mean)
                stds.append(event.values.get(f"shaping/helper_weight_std/{name}", 0.0))

    def verdict_lines(self, *, batch_size: int) -> list[str]:
        """``helper upright: flip (z -0.82, 95% interval [-0.95, -0.70], 97% confident)`` per helper."""
        lines = []
        for name, (steps, means, stds) in self.series.items():
            verdict = core.helper_verdict(steps, means, stds, batch_size=batch_size)
            if verdict is not None:
                low, high = verdict.interval
                lines.append(
                    f"helper {name}: {verdict.verdict} (z {verdict.weight:+.2f}, 95% interval "
                    f"[{low:+.2f}, {high:+.2f}], {verdict.confidence:.0%} confident)"
                )
        return lines

    def warning_lines(self, *, env_steps: int) -> list[str]:
        """``warning: helper risky was NaN or infinite on 49% of the steps ...`` per broken helper."""
        from app.run_summary import broken_helpers, helper_nonfinite_fractions

        fractions = helper_nonfinite_fractions(self.nonfinite, env_steps)
        return [
            f"warning: helper {name} was NaN or infinite on {fractions[name]:.0%} of the steps; "
            "those values became 0 (--strict-helpers fails such a run instead)"
            for name in broken_helpers(fractions)
        ]


def _settings(**overrides: Any) -> Settings:
    """Settings from the environment, with the flags that were given on top (a flag beats its variable)."""
    from app.config import Settings

    given = {name: value for name, value in overrides.items() if value is not None}
    if "db" in given:
        given["database_url"] = ""  # an explicit --db beats REWARDLAB_DATABASE_URL
    return Settings(**given)


class _CsvMetrics:
    """Metrics as a long CSV (``env_steps,key,value``; every episode as ``episode/return`` and
    ``episode/length``): where ``--no-record`` keeps them when no TensorBoard folder is given."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file = path.open("w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(["env_steps", "key", "value"])

    def write(self, event: Any) -> None:
        if isinstance(event, core.Metrics):
            self._csv.writerows(
                (event.env_steps, k, repr(float(v))) for k, v in event.values.items()
            )
            for episode in event.episodes:
                self._csv.writerow(
                    [episode.env_steps, "episode/return", repr(episode.episode_return)]
                )
                self._csv.writerow([episode.env_steps, "episode/length", episode.length])
            self._file.flush()

    def close(self) -> None:
        self._file.close()


def _metric_sinks(args: argparse.Namespace, *, keep_somewhere: bool) -> list[Any]:
    """Where a CLI run's metrics go besides the store: TensorBoard when asked, a CSV when nothing else
    would keep them."""
    sinks: list[Any] = []
    if args.tensorboard:
        sinks.append(core.TensorBoardWriter(args.tensorboard))
        print(f"TensorBoard: tensorboard --logdir {args.tensorboard}", file=sys.stderr)
    elif keep_somewhere:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        path = (
            Path(args.out) / "metrics.csv" if args.out else Path(f"rewardlab-metrics-{stamp}.csv")
        )
        sinks.append(_CsvMetrics(path))
        print(f"not recorded in a store: metrics go to {path}", file=sys.stderr)
    return sinks


def _open_store(
    args: argparse.Namespace,
    config: TrainConfig,
    *,
    tags: list[str] | None = None,
    notes: str = "",
) -> ForegroundRun | None:
    from sqlalchemy.exc import SQLAlchemyError

    from app.db.schema import SchemaError
    from app.worker.foreground import ForegroundRun

    settings = _settings(db=args.db)
    try:
        return ForegroundRun.open(
            database_url=settings.database_url,
            config=config,
            heartbeat_interval_s=settings.heartbeat_interval_s,
            tags=tags,
            notes=notes,
        )
    except (SQLAlchemyError, SchemaError, OSError, ImportError, ValueError) as error:
        # A store that cannot be reached, opened or upgraded, or a URL make_engine refuses: training is what
        # was asked for, and a broken store only loses the record.
        print(
            f"warning: not recording this run in {settings.database_url}: {error}", file=sys.stderr
        )
        return None


def _add_serve_parser(commands: Any) -> None:
    serve_parser = commands.add_parser(
        "serve",
        help="run the service: the API under /api, the dashboard at /, docs at /docs",
        description="Serve the RewardLab API and dashboard. Each flag can also be set by its environment "
        "variable (REWARDLAB_HOST, REWARDLAB_PORT, REWARDLAB_DB or REWARDLAB_DATABASE_URL, "
        "REWARDLAB_MAX_WORKERS, REWARDLAB_BACKEND, REWARDLAB_RAY_ADDRESS, REWARDLAB_RAY_NUM_CPUS, "
        "REWARDLAB_VIEWER_PORT); REWARDLAB_RAY_CPUS_PER_RUN and REWARDLAB_RAY_GPUS_PER_RUN size each Ray run; "
        "REWARDLAB_TOKEN sets the API token, required to listen "
        "beyond loopback.",
    )
    serve_parser.add_argument("--host", default=None, help="interface to bind (default 127.0.0.1)")
    serve_parser.add_argument("--port", type=int, default=None, help="TCP port (default 8000)")
    serve_parser.add_argument(
        "--db",
        default=None,
        help="run store: a SQLite file (default experiments.db) or a database URL such as "
        "postgresql+psycopg://user@host/rewardlab",
    )
    serve_parser.add_argument(
        "--max-workers",
        type=int,
        default=None,
        help="training processes at once with the local backend; more runs wait in the queue (default 2)",
    )
    serve_parser.add_argument(
        "--backend",
        choices=["local", "ray"],
        default=None,
        help="where runs train: local worker processes (default), or Ray tasks, as many at once as the "
        "cluster has room for (needs pip install 'rewardlab[ray]')",
    )
    serve_parser.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDRESS",
        help="with --backend ray: 'local' (default) starts a private single-node Ray on 127.0.0.1; "
        "'auto', HOST:PORT or ray://HOST:PORT joins a running cluster",
    )
    serve_parser.add_argument(
        "--ray-num-cpus",
        type=int,
        default=None,
        metavar="N",
        help="CPUs of the private Ray cluster (default: every core)",
    )
    serve_parser.add_argument(
        "--artifact-root",
        default=None,
        help="folder of the runs' checkpoints and rollouts (default runs/); on a cluster, a path "
        "every node mounts at the same place",
    )
    serve_parser.add_argument(
        "--viewer-port",
        type=int,
        default=None,
        help="port of the 3D viewer on 127.0.0.1 (default 8081; viser takes the next free one if taken)",
    )
    serve_parser.add_argument(
        "--no-viewer",
        dest="viewer",
        action="store_const",
        const=False,
        default=None,
        help="do not start the 3D viewer",
    )
    serve_parser.add_argument(
        "--resume-interrupted",
        dest="resume_interrupted",
        action="store_const",
        const=True,
        default=None,
        help="at start, resume every run a previous service left interrupted, from its newest checkpoint",
    )
    serve_parser.set_defaults(handler=_run_serve)


def _run_serve(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    import uvicorn

    from app.main import create_app
    from app.worker.ray_runner import check_ray_installed

    try:
        settings = _settings(
            host=args.host,
            port=args.port,
            db=args.db,
            max_workers=args.max_workers,
            artifact_root=args.artifact_root,
            backend=args.backend,
            ray_address=args.ray_address,
            ray_num_cpus=args.ray_num_cpus,
            viewer_port=args.viewer_port,
            viewer=args.viewer,
            resume_interrupted=args.resume_interrupted,
        )
        settings.check_exposure()
        if settings.backend == "ray":
            check_ray_installed()  # before the server starts, with the pip command to run
    except (ValueError, RuntimeError) as error:
        parser.error(str(error))
    logging.basicConfig(level=logging.INFO, format="%(levelname)s:     %(name)s: %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)  # one line per migration is ours to log
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")
    return 0


# -- rewardlab reproduce ---------------------------------------------------------------------------------------


def _add_reproduce_parser(commands: Any) -> None:
    budgets = "; ".join(
        f"{name}: {e.default_steps:,} steps x {e.default_seeds} seeds x {len(e.env_ids)} tasks x "
        f"{len(e.methods)} methods"
        for name, e in EXPERIMENTS.items()
    )
    parser = commands.add_parser(
        "reproduce",
        help="rerun one of the paper's experiments and write its report",
        description="Train every (task, method, seed) run of one of the paper's experiments, one run at a "
        "time, then write curves.csv, a PNG per task and results.md under OUT/EXPERIMENT. Finished runs "
        "are kept (one gzipped CSV each in OUT/EXPERIMENT/runs) and skipped when the command is run again, so an "
        "interrupted reproduction resumes. Default budgets are the paper's, with the seeds a reviewer "
        f"asks for: {budgets}. CartPole takes about 35 minutes per experiment on one core, MuJoCo about "
        "90 one-core hours at 1M steps: lower --steps on a small machine, and share the work between "
        "processes with --task and --seed (benchmarks/reproduce_grid.py does).",
    )
    parser.add_argument("experiment", choices=list(EXPERIMENTS), help="the experiment to rerun")
    parser.add_argument(
        "--seeds", type=int, default=None, help="seeds per curve (default: the experiment's)"
    )
    parser.add_argument(
        "--steps", type=int, default=None, help="env steps per run (default: the experiment's)"
    )
    parser.add_argument(
        "--out", default="reproduction", help="output folder (default: ./reproduction)"
    )
    parser.add_argument(
        "--task",
        action="append",
        default=None,
        metavar="ENV_ID",
        help="only this task of the experiment (repeatable; default: all of them)",
    )
    parser.add_argument(
        "--seed",
        action="append",
        type=int,
        default=None,
        metavar="K",
        help="train only seed K of 1..SEEDS (repeatable; default: all), so several processes can share "
        "a reproduction; the report covers every finished seed",
    )
    parser.add_argument(
        "--db",
        default=None,
        help="run store to record every run in, so the dashboard can compare them "
        "(default experiments.db, or REWARDLAB_DB)",
    )
    parser.add_argument(
        "--no-record", action="store_true", help="do not record the runs in the store"
    )
    parser.add_argument(
        "--statistic",
        choices=["iqm", "mean"],
        default="iqm",
        help="how seeds are aggregated in the tables and figures: iqm (interquartile mean with a 95%% "
        "stratified bootstrap interval, the default) or mean (mean +- standard error)",
    )
    parser.set_defaults(handler=_run_reproduce)


def _run_reproduce(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from tqdm import tqdm

    from app.errors import describe_exception

    experiment = EXPERIMENTS[args.experiment]
    if (args.seeds is not None and args.seeds < 1) or (args.steps is not None and args.steps < 1):
        parser.error("--seeds and --steps must be >= 1")
    steps = args.steps or experiment.default_steps
    seeds = args.seeds or experiment.default_seeds
    tasks = args.task or list(experiment.env_ids)
    unknown = sorted(set(tasks) - set(experiment.env_ids))
    if unknown:
        parser.error(
            f"{experiment.name} has no task {', '.join(unknown)}; its tasks: {', '.join(experiment.env_ids)}"
        )
    outside = sorted(set(args.seed or ()) - set(range(1, seeds + 1)))
    if outside:
        parser.error(f"--seed {outside} outside 1..{seeds}")
    total_runs = len(tasks) * len(experiment.methods) * len(args.seed or range(seeds))
    progress = core.run_reproduction(
        experiment,
        out_dir=args.out,
        seeds=seeds,
        steps=steps,
        env_ids=tasks,
        only_seeds=args.seed,
    )
    recorder = _ReproductionRecorder(args, experiment.name)
    done_steps = 0
    with tqdm(
        total=total_runs * steps, unit="step", unit_scale=True, dynamic_ncols=True, file=sys.stderr
    ) as bar:
        try:
            for event in progress:
                recorder.record(event)
                _show_reproduce_progress(bar, event, steps, done_steps)
                if event.status != "running":
                    done_steps += steps
        except KeyboardInterrupt:
            progress.close()
            recorder.stop("cancelled", "stopped with Ctrl-C")
            print(f"interrupted; finished runs are kept in {args.out}/{experiment.name}/runs")
            return 130
        except Exception as error:
            # Whatever ended the run is recorded as its failure, then re-raised.
            progress.close()
            recorder.stop("failed", describe_exception(error))
            raise
        finally:
            recorder.stop("interrupted", "the reproduction ended before this run finished")
    # Every task with finished runs, not only this command's: a grid runs one task per command, and each
    # command's report must not drop the tables of the tasks before it.
    files = core.write_report(
        experiment, out_dir=args.out, seeds=seeds, steps=steps, statistic=args.statistic
    )
    print(f"curves: {files.curves_csv}")
    for figure in files.figures:
        print(f"figure: {figure}")
    print(f"table:  {files.table}")
    return 0


class _ReproductionRecorder:
    """Stores each run of a reproduction in the run store as it trains, so the dashboard can compare them."""

    def __init__(self, args: argparse.Namespace, experiment: str) -> None:
        self.args = args
        self.experiment = experiment
        self.index: int | None = None
        self.store: ForegroundRun | None = None

    def record(self, progress: RunProgress) -> None:
        if self.args.no_record or progress.event is None:
            return
        if progress.index != self.index:
            self.stop("interrupted", "the reproduction moved on before this run finished")
            self.index = progress.index
            self.store = _open_store(
                self.args,
                progress.run.config,
                tags=["reproduce", self.experiment, progress.run.method_label],
                notes=f"rewardlab reproduce {self.experiment}: {progress.run.label}",
            )
        if self.store is not None:
            self.store.record(progress.event)
            if isinstance(progress.event, core.RunFinished):
                self.store.close()
                self.store = None

    def stop(self, status: str, reason: str) -> None:
        """End the run being recorded, if one is still open."""
        if self.store is not None:
            self.store.end(status, error=reason)
            self.store.close()
            self.store = None


def _show_reproduce_progress(bar: Any, event: RunProgress, steps: int, done_steps: int) -> None:
    within = steps if event.status != "running" else min(event.env_steps, steps)
    bar.update(done_steps + within - bar.n)
    bar.set_postfix_str(f"run {event.index + 1}/{event.total} {event.run.label} ({event.status})")
    if event.status == "finished" and event.final_return is not None:
        bar.write(f"{event.run.label}: final return {event.final_return:.1f}")
