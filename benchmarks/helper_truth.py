"""Helpers of known value on CartPole: does the learned weight z_phi tell the truth about each one?

    python benchmarks/helper_truth.py [--seeds 5] [--steps 100000] [--jobs 2] [--out docs/helper_truth/after]
    python benchmarks/helper_truth.py --report-only --out docs/helper_truth/after

Every helper below has a value we know in advance (expected verdict); the expressions are core's presets:

    harmful_upright   cartpole_harmful: -0.1 when the pole is near upright        flip
    harmful_pd        cartpole_harmful_pd: -1 whenever the action is what a PD     flip
                      controller on theta and theta_dot would do (BARFI's test)
    constant_plus     +0.5 on every step: r_p = 1 per step, so only a rescale     keep, z in [0.7, 1.3]
    constant_minus    -0.5 on every step: likewise                                keep, z in [0.7, 1.3]
    random_function   cartpole_random_function: a fixed pseudo-random function    fade
                      of the state in {-1, 1}
    lean_penalty      cartpole_helpful_penalty: -0.1 when the pole leans far      keep
    upright_bonus     cartpole_helpful_bonus: +0.1 when the pole is near upright  keep

The implicit method trains with the service's defaults (``make_train_config`` with no hyperparameters) on
CartPole-v1 and ContinuousCartPole-v0; ``ppo`` and ``naive`` also train with the PD helper, for returns.

Each run is written to ``<out>/runs/<env>__<helper>__<method>__s<seed>.json`` as soon as it finishes (an
interrupted benchmark resumes where it stopped); ``summary.md`` holds the verdict table (expected vs got, seeds
agreeing) and the returns table. The script uses only ``core``'s public API, so it can be pointed at an older
checkout to measure a learner "before" a change (run it there with ``PYTHONPATH`` set to that checkout).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ENVS = ("CartPole-v1", "ContinuousCartPole-v0")


@dataclass(frozen=True)
class KnownHelper:
    name: str
    expected: str
    """keep, fade or flip."""
    preset_discrete: str
    preset_continuous: str
    """Names in core.HELPER_PRESETS, for CartPole-v1 and ContinuousCartPole-v0."""
    scale_only: bool = False
    """A pure rescaling of r_p: z must also stay within SCALE_ONLY_BAND."""

    def expression(self, env_id: str) -> str:
        from core import HELPER_PRESETS

        name = self.preset_discrete if env_id == "CartPole-v1" else self.preset_continuous
        return HELPER_PRESETS[name].expression


HELPERS = (
    KnownHelper("harmful_upright", "flip", "cartpole_harmful", "cartpole_harmful"),
    KnownHelper("harmful_pd", "flip", "cartpole_harmful_pd", "continuous_cartpole_harmful_pd"),
    KnownHelper("constant_plus", "keep", "constant_plus", "constant_plus", scale_only=True),
    KnownHelper("constant_minus", "keep", "constant_minus", "constant_minus", scale_only=True),
    KnownHelper("random_function", "fade", "cartpole_random_function", "cartpole_random_function"),
    KnownHelper("lean_penalty", "keep", "cartpole_helpful_penalty", "cartpole_helpful_penalty"),
    KnownHelper("upright_bonus", "keep", "cartpole_helpful_bonus", "cartpole_helpful_bonus"),
)
HELPERS_BY_NAME = {helper.name: helper for helper in HELPERS}
SCALE_ONLY_BAND = (0.7, 1.3)
RETURN_HELPER = "harmful_pd"
"""The helper whose returns are compared across ppo, naive and implicit."""


@dataclass(frozen=True)
class RunKey:
    env_id: str
    helper: str
    method: str
    seed: int

    @property
    def filename(self) -> str:
        return f"{self.env_id}__{self.helper}__{self.method}__s{self.seed}.json"


def run_one(key: RunKey, steps: int, out: Path, hyperparameters: dict[str, Any]) -> str:
    """Train one run and write its per-iteration z statistics and every episode's return."""
    import torch

    from core import HelperSpec, Metrics, make_train_config, train

    torch.set_num_threads(1)
    helper = HELPERS_BY_NAME[key.helper]
    config = make_train_config(
        env_id=key.env_id,
        method=key.method,
        total_steps=steps,
        seed=key.seed,
        helpers=(HelperSpec(name="h", expression=helper.expression(key.env_id)),),
        hyperparameters=hyperparameters if key.method == "implicit" else {},
    )
    iterations: list[dict[str, float]] = []
    episodes: list[tuple[int, float]] = []
    start = time.perf_counter()
    for event in train(config):
        if isinstance(event, Metrics):
            row = {"env_steps": float(event.env_steps)}
            for stat in ("mean", "std", "p10", "p90", "flipped_fraction", "gradient"):
                value = event.values.get(f"shaping/helper_weight_{stat}/h")
                if value is not None:
                    row[stat] = value
            iterations.append(row)
            episodes += [(e.env_steps, e.episode_return) for e in event.episodes]
    record = {
        "key": key.__dict__,
        "steps": steps,
        "expression": helper.expression(key.env_id),
        "hyperparameters": hyperparameters,
        "wall_seconds": time.perf_counter() - start,
        "iterations": iterations,
        "episodes": episodes,
    }
    path = out / "runs" / key.filename
    temporary = path.with_suffix(".tmp")
    temporary.write_text(json.dumps(record))
    os.replace(temporary, path)
    return f"{key.filename}: {record['wall_seconds']:.0f} s"


def _run_star(arguments: tuple[RunKey, int, Path, dict[str, Any]]) -> str:
    return run_one(*arguments)


def planned_runs(
    envs: list[str], seeds: int, methods: list[str], helpers: list[str] | None = None
) -> list[RunKey]:
    """Every run of the benchmark; ``helpers``: the implicit method's runs of those helpers only."""
    chosen = [helper.name for helper in HELPERS if helpers is None or helper.name in helpers]
    keys = []
    for env_id in envs:
        for seed in range(1, seeds + 1):
            if "implicit" in methods:
                keys += [RunKey(env_id, name, "implicit", seed) for name in chosen]
            keys += [
                RunKey(env_id, RETURN_HELPER, method, seed)
                for method in methods
                if method in ("ppo", "naive")
            ]
    return keys


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--envs", default=",".join(ENVS))
    parser.add_argument("--methods", default="implicit,ppo,naive")
    parser.add_argument("--jobs", type=int, default=2, help="training processes at once")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="an implicit hyperparameter (JSON value), e.g. --set outer_learning_rate=0.01",
    )
    parser.add_argument(
        "--helpers",
        default=None,
        help=f"comma-separated: the implicit method's runs of these helpers only (of {', '.join(HELPERS_BY_NAME)})",
    )
    parser.add_argument("--out", default="docs/helper_truth/after")
    parser.add_argument("--report-only", action="store_true", help="only rewrite summary.md")
    parser.add_argument(
        "--ppo-from",
        default=None,
        help="another --out folder whose ppo and naive runs to reuse in the returns table",
    )
    args = parser.parse_args()
    out = Path(args.out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    hyperparameters = {
        name: json.loads(value) for name, value in (item.split("=", 1) for item in args.set)
    }
    helpers = args.helpers.split(",") if args.helpers else None
    unknown = sorted(set(helpers or ()) - set(HELPERS_BY_NAME))
    if unknown:
        parser.error(
            f"--helpers: no helper named {', '.join(unknown)} (the helpers: {', '.join(HELPERS_BY_NAME)})"
        )
    keys = planned_runs(args.envs.split(","), args.seeds, args.methods.split(","), helpers)
    if not args.report_only:
        todo = [key for key in keys if not (out / "runs" / key.filename).exists()]
        print(f"{len(keys) - len(todo)} of {len(keys)} runs done; training {len(todo)}", flush=True)
        work = [(key, args.steps, out, hyperparameters) for key in todo]
        if args.jobs > 1:
            with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
                for line in pool.imap_unordered(_run_star, work):
                    print(line, flush=True)
        else:
            for item in work:
                print(_run_star(item), flush=True)
    extra = [Path(args.ppo_from)] if args.ppo_from else []
    print(write_summary(out, keys, extra_run_dirs=extra))


def _load(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.exists() else None


def _verdict(record: dict[str, Any]) -> Any:
    """core's verdict of one run from its per-iteration z statistics (std where the run logged it)."""
    from core import PPOConfig, helper_verdict

    rows = [row for row in record["iterations"] if "mean" in row]
    stds = [row.get("std") for row in rows]
    defaults = PPOConfig()
    return helper_verdict(
        [row["env_steps"] for row in rows],
        [row["mean"] for row in rows],
        None if any(std is None for std in stds) else stds,
        batch_size=defaults.num_envs * defaults.num_steps,
    )


def _returns(record: dict[str, Any], steps: int) -> tuple[float, float]:
    """(final return: mean of the episodes ending in the last 10% of the budget; AUC: the mean over a grid of
    the last-20-episode moving average, i.e. the area under that curve divided by the budget)."""
    import numpy as np

    episodes = np.asarray(record["episodes"], dtype=np.float64).reshape(-1, 2)
    if not len(episodes):
        return float("nan"), float("nan")
    at, returns = episodes[:, 0], episodes[:, 1]
    final = returns[at >= 0.9 * steps]
    grid = np.linspace(steps / 100, steps, 100)
    smoothed = []
    for point in grid:
        seen = returns[at <= point][-20:]
        smoothed.append(seen.mean() if len(seen) else 0.0)
    return float(final.mean() if len(final) else returns[-20:].mean()), float(np.mean(smoothed))


def _mean_se(values: list[float]) -> str:
    import numpy as np

    array = np.asarray([v for v in values if v == v])
    if not len(array):
        return "–"
    if len(array) == 1:
        return f"{array[0]:.1f}"
    return f"{array.mean():.1f} ± {array.std(ddof=1) / np.sqrt(len(array)):.1f}"


def _plot_weights(
    out: Path, env_id: str, records: dict[RunKey, dict[str, Any] | None], seeds: list[int]
) -> Path:
    """``z_<env>.png``: z̄ over training per helper, every seed (thin) and their mean (thick), the bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    figure, axes = plt.subplots(1, len(HELPERS), figsize=(3.1 * len(HELPERS), 2.9), sharey=True)
    for axis, helper in zip(axes, HELPERS, strict=True):
        curves = []
        for seed in seeds:
            record = records.get(RunKey(env_id, helper.name, "implicit", seed))
            if not record:
                continue
            rows = [row for row in record["iterations"] if "mean" in row]
            steps = np.array([row["env_steps"] for row in rows])
            weights = np.array([row["mean"] for row in rows])
            axis.plot(steps, weights, color="tab:blue", alpha=0.3, lw=0.8)
            curves.append((steps, weights))
        if curves:
            length = min(len(w) for _, w in curves)
            axis.plot(
                curves[0][0][:length],
                np.mean([w[:length] for _, w in curves], 0),
                color="tab:blue",
                lw=2,
            )
        axis.axhspan(0.5, 10, color="tab:green", alpha=0.06)
        axis.axhspan(-10, -0.25, color="tab:red", alpha=0.06)
        axis.axhline(1.0, color="k", lw=0.5, ls=":")
        axis.axhline(0.0, color="k", lw=0.5)
        axis.set_title(f"{helper.name}\n(expected: {helper.expected})", fontsize=9)
        axis.set_xlabel("env steps", fontsize=8)
        axis.tick_params(labelsize=7)
    axes[0].set_ylabel("z̄ (batch mean of z)")
    axes[0].set_ylim(-2.5, 3.0)
    figure.suptitle(
        f"{env_id}: z per helper, {len(seeds)} seeds (green: keep band, red: flip band)",
        fontsize=10,
    )
    figure.tight_layout()
    path = out / f"z_{env_id}.png"
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


def write_summary(out: Path, keys: list[RunKey], *, extra_run_dirs: list[Path]) -> str:
    """The verdict and returns tables of the finished runs, written to ``<out>/summary.md``."""
    from core import seed_agreement

    records = {key: _load(out / "runs" / key.filename) for key in keys}
    for directory in extra_run_dirs:
        for key in keys:
            if records.get(key) is None and key.method in ("ppo", "naive"):
                records[key] = _load(directory / "runs" / key.filename)
    envs = sorted({key.env_id for key in keys}, key=ENVS.index)
    seeds = sorted({key.seed for key in keys})
    steps = next((r["steps"] for r in records.values() if r), 0)
    lines = [
        f"# Helpers of known value: {steps:,} env steps, seeds {seeds[0]}-{seeds[-1]}, service defaults",
        "",
        "Verdict per run: z̄ = mean z over the last quarter of the outer steps; keep at z̄ ≥ 0.5, flip at",
        "z̄ ≤ −0.25, fade between (core.shaping.verdict). Group: the band of the seeds' mean z̄, and how many",
        "seeds agree. Scale-only helpers must also keep z̄ within [0.7, 1.3] in every seed.",
        "",
        "| env | helper | expected | got | seeds agreeing | mean z̄ ± s.e. | z̄ per seed | pass |",
        "| --- | --- | --- | --- | ---: | ---: | --- | --- |",
    ]
    passed = total = 0
    for env_id in envs:
        for helper in HELPERS:
            runs = [records.get(RunKey(env_id, helper.name, "implicit", seed)) for seed in seeds]
            verdicts = [v for v in (_verdict(r) for r in runs if r) if v is not None]
            agreement = seed_agreement(verdicts)
            if agreement is None:
                continue
            in_band = all(SCALE_ONLY_BAND[0] <= v.weight <= SCALE_ONLY_BAND[1] for v in verdicts)
            ok = agreement.verdict == helper.expected and (in_band or not helper.scale_only)
            passed += ok
            total += 1
            weights = ", ".join(f"{v.weight:+.2f}" for v in verdicts)
            lines.append(
                f"| {env_id} | {helper.name} | {helper.expected} | {agreement.verdict} | "
                f"{agreement.agreeing}/{agreement.seeds} | {agreement.weight:+.2f} ± "
                f"{agreement.standard_error:.2f} | {weights} | {'yes' if ok else 'NO'} |"
            )
    lines += ["", f"{passed} of {total} helpers as expected.", ""]
    lines += [
        f"## Returns with the {RETURN_HELPER} helper",
        "",
        "Final: mean return of the episodes ending in the last 10% of the budget; AUC: the moving average",
        "of the last 20 episodes, averaged over the budget (area under the curve / steps). Mean ± s.e. over seeds.",
        "",
        "| env | method | final return | AUC | seeds |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    for env_id in envs:
        for method in ("ppo", "naive", "implicit"):
            found = [records.get(RunKey(env_id, RETURN_HELPER, method, seed)) for seed in seeds]
            found = [r for r in found if r]
            if not found:
                continue
            finals, aucs = zip(*(_returns(r, steps) for r in found), strict=True)
            lines.append(
                f"| {env_id} | {method} | {_mean_se(list(finals))} | {_mean_se(list(aucs))} | {len(found)} |"
            )
    wall = sum(r["wall_seconds"] for r in records.values() if r)
    lines += ["", f"Training time of these runs: {wall / 3600:.2f} h of one core."]
    for env_id in envs:
        figure = _plot_weights(out, env_id, records, seeds)
        lines += ["", f"![z per helper on {env_id}]({figure.name})"]
    text = "\n".join(lines) + "\n"
    (out / "summary.md").write_text(text)
    return text


if __name__ == "__main__":
    main()
