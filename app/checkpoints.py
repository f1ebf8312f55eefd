"""Which of a run's checkpoints a request names (``latest``, ``best`` or env steps): shared by the API and the CLI."""

from __future__ import annotations

import bisect
from pathlib import Path

from sqlalchemy.orm import Session

from app.db.crud.metrics import read_metric_points
from app.db.crud.runs import read_checkpoints
from app.db.models import Run

BEST_METRIC = "rollout/episode_return"
"""``best`` picks the checkpoint whose latest value of this metric at or before its step is highest."""


def run_folder(run: Run, runs_dir: Path) -> Path:
    return Path(run.run_dir) if run.run_dir else Path(runs_dir) / str(run.id)


def available_checkpoints(session: Session, run: Run, runs_dir: Path) -> dict[int, str]:
    """``env_steps -> path`` of the run's checkpoints whose file exists: the recorded ones, and any
    ``checkpoints/step_XXXXXXXXX.pt`` in the run's folder (a run recorded without its events, say)."""
    found = dict(read_checkpoints(session=session, run_id=run.id))
    folder = run_folder(run, runs_dir) / "checkpoints"
    if folder.is_dir():
        for path in folder.glob("step_*.pt"):
            try:
                found.setdefault(int(path.stem.removeprefix("step_")), str(path))
            except ValueError:
                continue
    return {steps: path for steps, path in sorted(found.items()) if Path(path).is_file()}


def returns_at_checkpoints(session: Session, run: Run, steps: list[int]) -> list[float | None]:
    """For each checkpoint step, the last ``rollout/episode_return`` logged at or before it (None if none)."""
    points = read_metric_points(session=session, run_id=run.id, key=BEST_METRIC)
    point_steps = [s for s, _ in points]
    found: list[float | None] = []
    for step in steps:
        i = bisect.bisect_right(point_steps, step) - 1
        found.append(points[i][1] if i >= 0 else None)
    return found


def choose_checkpoint(
    steps: list[int], returns: list[float | None], wanted: str | int
) -> int | None:
    """The env steps ``wanted`` names among ``steps`` (ascending), or None for a step that is not there.

    ``latest``: the most env steps. ``best``: the highest return of the policy that was saved, as training
    measured it; the later checkpoint on a tie; with no such metric yet, the latest.
    """
    if wanted == "latest":
        return steps[-1]
    if wanted == "best":
        scored = [(r, s) for r, s in zip(returns, steps, strict=True) if r is not None]
        return max(scored)[1] if scored else steps[-1]
    return int(wanted) if int(wanted) in steps else None
