"""Our PPO against Stable-Baselines3's PPO on Hopper-v5, same hyperparameters, one env, one thread, alternating.

    python benchmarks/ppo_throughput.py [--steps 20480] [--rounds 3] [--env Hopper-v5] [--before REF]

Prints each one's env-steps/s per round, the medians, their ratio, and the bare env's random-action step rate
(the ceiling). ``--before REF`` also runs this PPO as it was at an older commit (a temporary git worktree, first
on ``sys.path`` of a child process) in every round, so a change is measured against its base on the same
minutes of the same machine. SB3 is the `benchmark` extra: ``pip install -e ".[benchmark]"``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from ppo_returns import final_return  # benchmarks/ is on sys.path (this script's folder)

from core import make_env


def ours(env_id: str, steps: int, seed: int) -> tuple[float, float]:
    start = time.perf_counter()
    final = final_return(env_id, steps, seed)
    return steps / (time.perf_counter() - start), final


REPO = Path(__file__).resolve().parent.parent

_OURS_AT = """
import sys
sys.path.insert(0, {path!r})
import torch
torch.set_num_threads(1)
sys.path.insert(1, {benchmarks!r})
from ppo_throughput import ours
rate, ret = ours({env!r}, {steps}, {seed})
print(rate, ret)
"""


def ours_at(worktree: Path, env_id: str, steps: int, seed: int) -> tuple[float, float]:
    """:func:`ours` with the ``core`` of another checkout, in a child process."""
    code = _OURS_AT.format(
        path=str(worktree), benchmarks=str(REPO / "benchmarks"), env=env_id, steps=steps, seed=seed
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=worktree
    )
    rate, ret = done.stdout.split()[-2:]
    return float(rate), float(ret)


def stable_baselines3(env_id: str, steps: int, seed: int) -> tuple[float, float]:
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    start = time.perf_counter()
    env = VecNormalize(
        make_vec_env(env_id, n_envs=1, seed=seed), norm_obs=True, norm_reward=True, clip_obs=10.0
    )
    model = PPO(
        "MlpPolicy",
        env,
        learning_rate=lambda progress: 3e-4 * progress,  # linear annealing, as ours
        n_steps=2048,
        batch_size=64,
        n_epochs=10,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.2,
        clip_range_vf=0.2,  # ours clips the value loss too (CleanRL)
        ent_coef=0.0,
        vf_coef=0.5,
        max_grad_norm=0.5,
        policy_kwargs={
            "net_arch": {"pi": [64, 64], "vf": [64, 64]},
            "activation_fn": torch.nn.Tanh,
        },
        device="cpu",
        seed=seed,
        verbose=0,
    )
    model.learn(total_timesteps=steps)
    elapsed = time.perf_counter() - start
    rewards = [info["r"] for info in model.ep_info_buffer][-20:]
    env.close()
    return steps / elapsed, float(np.mean(rewards)) if rewards else float("nan")


def bare_env(env_id: str, steps: int) -> float:
    env = make_env(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=20_480)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--before", help="a commit whose PPO to measure too, in the same rounds")
    args = parser.parse_args()
    # SB3 makes a log folder (/tmp/SB3-<time>) even when it logs nothing: one temporary folder holds them.
    sb3_logs = tempfile.TemporaryDirectory(prefix="sb3-logs-")
    os.environ["SB3_LOGDIR"] = sb3_logs.name
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        worktree = Path(folder) / "before"
        if args.before:
            subprocess.run(
                ["git", "-C", str(REPO), "worktree", "add", "--detach", str(worktree), args.before],
                check=True,
                capture_output=True,
            )
        try:
            rates = measure(args, worktree if args.before else None)
        finally:
            if args.before:
                subprocess.run(
                    ["git", "-C", str(REPO), "worktree", "remove", "--force", str(worktree)],
                    check=False,
                )
    ceiling = bare_env(args.env, 20_000)
    sb3_median = statistics.median(rates["sb3"])
    print(f"\n{args.env}, {args.steps} steps x {args.rounds} rounds, 1 env, 1 thread")
    for name, values in rates.items():
        median = statistics.median(values)
        print(f"{name:18s} {median:7.0f} env-steps/s (median), {median / sb3_median:5.2f}x SB3")
    print(f"bare env (random)  {ceiling:7.0f} env-steps/s (ceiling)")


def measure(args: argparse.Namespace, before: Path | None) -> dict[str, list[float]]:
    """Each round runs every case once, with the seed of its round; returns their env-steps/s per round."""
    rates: dict[str, list[float]] = {"rewardlab": [], "sb3": []}
    if before is not None:
        rates[f"rewardlab@{args.before}"] = []
    for round_index in range(args.rounds):
        seed = round_index + 1
        for name in rates:
            if name == "rewardlab":
                rate, ret = ours(args.env, args.steps, seed)
            elif name == "sb3":
                rate, ret = stable_baselines3(args.env, args.steps, seed)
            else:
                assert before is not None
                rate, ret = ours_at(before, args.env, args.steps, seed)
            rates[name].append(rate)
            print(
                f"round {round_index + 1}: {name:18s} {rate:7.0f} steps/s (return {ret:7.1f})",
                flush=True,
            )
    return rates


if __name__ == "__main__":
    main()
