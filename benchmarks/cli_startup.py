"""How long the CLI takes to answer when it has nothing to train: ``rewardlab --help``, ``rewardlab train --help``
and an argument error, against a bare ``python -c pass``, and (with ``--before REF``) against the CLI of an
older commit, side by side in one run.

    python benchmarks/cli_startup.py [--rounds 7] [--before 0339ee3]

Each command runs as ``python -m app ...`` in a fresh interpreter; the median wall time of ``--rounds`` runs is
reported. ``--before`` checks REF out into a temporary git worktree and runs its CLI from there (the working
directory comes first on ``sys.path``, ahead of the editable install). Target (issue 17): ``--help`` and
argument errors in under 0.5 s.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
COMMANDS = {
    "python -c pass": ["-c", "pass"],
    "rewardlab --help": ["-m", "app", "--help"],
    "rewardlab train --help": ["-m", "app", "train", "--help"],
    "rewardlab train --steps abc (error)": ["-m", "app", "train", "--steps", "abc"],
}


def _median_seconds(arguments: list[str], *, cwd: Path, rounds: int) -> float:
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, *arguments],
            cwd=cwd,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            check=False,
        )
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument(
        "--before", default=None, metavar="REF", help="also time the CLI of this commit"
    )
    args = parser.parse_args()
    trees = {"now": REPO}
    with tempfile.TemporaryDirectory() as folder:
        if args.before is not None:
            before = Path(folder) / "before"
            subprocess.run(
                [
                    "git",
                    "-C",
                    str(REPO),
                    "worktree",
                    "add",
                    "--detach",
                    "-q",
                    str(before),
                    args.before,
                ],
                check=True,
            )
            trees = {f"at {args.before}": before, "now": REPO}
        try:
            print(f"median of {args.rounds} runs, seconds")
            print("| command | " + " | ".join(trees) + " |")
            print("| --- |" + " ---: |" * len(trees))
            for label, arguments in COMMANDS.items():
                cells = [
                    _median_seconds(arguments, cwd=tree, rounds=args.rounds)
                    for tree in trees.values()
                ]
                ratio = (
                    f" ({cells[0] / cells[-1]:.1f}x)"
                    if len(cells) == 2 and label != "python -c pass"
                    else ""
                )
                print(f"| {label} | " + " | ".join(f"{c:.2f}" for c in cells) + ratio + " |")
        finally:
            if args.before is not None:
                subprocess.run(
                    ["git", "-C", str(REPO), "worktree", "remove", "--force", str(before)],
                    check=False,
                )


if __name__ == "__main__":
    main()
