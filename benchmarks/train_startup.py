"""A training process's start-up: from launching a fresh interpreter to its first env step on Hopper-v5, for
``core.train`` (PPO) and for Stable-Baselines3's PPO, side by side in one run (rounds alternate).

    python benchmarks/train_startup.py [--rounds 7] [--before REF]

Each round launches ``python -c`` with a script that replaces ``HopperEnv.step`` by one that prints the wall
clock at its first call and exits; the parent takes the clock just before the launch. ``--before REF`` also
measures ``core.train`` of an older commit (checked out into a temporary git worktree, first on
``sys.path``). Target (issue 17): at most SB3's start-up.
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

REPO = Path(__file__).resolve().parent.parent

_FIRST_STEP = """
import os, sys, time
sys.path.insert(0, {path!r})
from gymnasium.envs.mujoco.hopper_v5 import HopperEnv
def first_step(self, action):
    print(time.time(), flush=True)
    os._exit(0)
HopperEnv.step = first_step
"""

TRAINERS = {
    "core.train (ppo)": """
import core
for _ in core.train(core.TrainConfig(env_id="Hopper-v5", method="ppo", total_steps=2048, seed=1)):
    pass
""",
    "stable-baselines3 PPO": """
import gymnasium as gym
from stable_baselines3 import PPO
PPO("MlpPolicy", gym.make("Hopper-v5"), seed=1, device="cpu").learn(2048)
""",
}


def _seconds_to_first_step(code: str, path: Path) -> float:
    start = time.time()
    done = subprocess.run(
        [sys.executable, "-c", _FIRST_STEP.format(path=str(path)) + code],
        capture_output=True,
        text=True,
        check=False,
        cwd=path,
    )
    if done.returncode != 0 or not done.stdout.strip():
        raise RuntimeError(f"no first step: {done.stderr[-2000:]}")
    return float(done.stdout.split()[-1]) - start


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--before", help="a commit whose core.train to measure too")
    args = parser.parse_args()
    # SB3 makes a log folder (/tmp/SB3-<time>) even when it logs nothing: one temporary folder holds them.
    sb3_logs = tempfile.TemporaryDirectory(prefix="sb3-logs-")
    os.environ["SB3_LOGDIR"] = sb3_logs.name
    with tempfile.TemporaryDirectory() as folder:
        cases = {name: (code, REPO) for name, code in TRAINERS.items()}
        if args.before:
            worktree = Path(folder) / "before"
            subprocess.run(
                ["git", "-C", str(REPO), "worktree", "add", "--detach", str(worktree), args.before],
                check=True,
                capture_output=True,
            )
            cases[f"core.train (ppo) at {args.before}"] = (TRAINERS["core.train (ppo)"], worktree)
        try:
            times: dict[str, list[float]] = {name: [] for name in cases}
            for _ in range(args.rounds):
                for name, (code, path) in cases.items():
                    times[name].append(_seconds_to_first_step(code, path))
        finally:
            if args.before:
                subprocess.run(
                    ["git", "-C", str(REPO), "worktree", "remove", "--force", str(worktree)],
                    check=False,
                )
    sb3 = statistics.median(times["stable-baselines3 PPO"])
    print(f"process launch -> first Hopper-v5 env step, median of {args.rounds}:")
    for name, values in times.items():
        median = statistics.median(values)
        print(
            f"  {name:40s} {median:5.2f} s  ({median / sb3:.2f}x SB3; all: "
            f"{', '.join(f'{v:.2f}' for v in values)})"
        )


if __name__ == "__main__":
    main()
