"""Runs' metric series at full resolution, kept in the service's memory between requests.

A run page or a compare page of long runs asks for 100k-point series; reading one from the store costs
tens of milliseconds (the driver builds a Python tuple per row), ten of them most of a second. The cache keeps
each series read as arrays and, on the next request, reads only the points stored since, so a page opened
again, or a compare page of finished runs, costs a few milliseconds per series.

What may be read incrementally:

* Metric points: a run records each iteration's values in one transaction, in step order, so once a query
  has seen step ``S`` of any key, every key's points up to ``S`` were visible to it. Each key keeps such a
  cursor, and a read asks for the points after the smallest cursor of the keys it wants (one statement: one
  snapshot on any database).
* Episodes: numbered in the order they ended; the cursor is the last number read.
* A resume deletes a run's points after its checkpoint and records them again, and a deleted run's id may be
  reused: entries belong to ``(run id, created_at, resumes)``, so either starts afresh.

Memory is bounded (least recently read runs go first); the service's own memory stays flat however many runs
a sweep adds.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from sqlalchemy.orm import Session

from app.db.crud.metrics import (
    EPISODE_LENGTH_SERIES,
    EPISODE_RETURN_SERIES,
    EPISODE_SERIES,
    SeriesArrays,
    read_episode_arrays,
    read_metric_arrays,
)
from app.db.models import Run

BEFORE_ANY_STEP = -1
"""The cursor of a key read while it had no point: env steps are never negative."""
_EMPTY: SeriesArrays = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.float64))


@dataclass
class _RunSeries:
    series: dict[str, SeriesArrays] = field(default_factory=dict)
    cursors: dict[str, int] = field(default_factory=dict)
    """Per metric key read: every point of the key up to this step is in ``series``."""
    last_episode: int | None = None
    """The number of the last episode in the episode series; None until they are read."""
    nbytes: int = 0


class SeriesCache:
    """Full-resolution series by run and key, extended by what was stored since; thread-safe."""

    def __init__(self, max_bytes: int) -> None:
        self._entries: OrderedDict[tuple[object, ...], _RunSeries] = OrderedDict()
        self._lock = threading.Lock()
        self._max_bytes = max_bytes
        self._nbytes = 0

    @property
    def nbytes(self) -> int:
        """The bytes the cached arrays take."""
        return self._nbytes

    def read(self, *, session: Session, run: Run, keys: Sequence[str]) -> dict[str, SeriesArrays]:
        """``key -> (steps, values)`` of the wanted keys that have points, at full resolution, as stored in
        ``session``'s snapshot (read in its transaction). The arrays are shared: do not modify them."""
        identity = (run.id, run.created_at, run.resumes)
        metric_keys = [key for key in dict.fromkeys(keys) if key not in EPISODE_SERIES]
        with self._lock:
            entry = self._entries.pop(identity, None) or _RunSeries()
            self._nbytes -= entry.nbytes
            if metric_keys:
                self._extend_metrics(session, run.id, entry, metric_keys)
            if any(key in EPISODE_SERIES for key in keys):
                self._extend_episodes(session, run.id, entry)
            entry.nbytes = sum(s.nbytes + v.nbytes for s, v in entry.series.values())
            self._entries[identity] = entry
            self._nbytes += entry.nbytes
            while self._nbytes > self._max_bytes and self._entries:
                _, dropped = self._entries.popitem(last=False)
                self._nbytes -= dropped.nbytes
            return {key: entry.series[key] for key in keys if entry.series.get(key, _EMPTY)[0].size}

    @staticmethod
    def _extend_metrics(session: Session, run_id: int, entry: _RunSeries, keys: list[str]) -> None:
        cursors = [entry.cursors.get(key) for key in keys]
        after = None if None in cursors else min(c for c in cursors if c is not None)
        fresh = read_metric_arrays(session=session, run_id=run_id, keys=keys, after=after)
        newest = max((int(steps[-1]) for steps, _ in fresh.values() if steps.size), default=None)
        for key in keys:
            steps, values = fresh.get(key, _EMPTY)
            cursor = entry.cursors.get(key)
            if cursor is not None:  # points up to its cursor are cached: append only the newer ones
                start = int(np.searchsorted(steps, cursor, side="right"))
                old_steps, old_values = entry.series.get(key, _EMPTY)
                steps = np.concatenate((old_steps, steps[start:]))
                values = np.concatenate((old_values, values[start:]))
            entry.series[key] = (steps, values)
            entry.cursors[key] = max(
                cursor if cursor is not None else BEFORE_ANY_STEP,
                newest if newest is not None else BEFORE_ANY_STEP,
            )

    @staticmethod
    def _extend_episodes(session: Session, run_id: int, entry: _RunSeries) -> None:
        numbers, steps, returns, lengths = read_episode_arrays(
            session=session, run_id=run_id, after_number=entry.last_episode
        )
        if entry.last_episode is not None:
            old_steps, old_returns = entry.series[EPISODE_RETURN_SERIES]
            _, old_lengths = entry.series[EPISODE_LENGTH_SERIES]
            steps = np.concatenate((old_steps, steps))
            returns = np.concatenate((old_returns, returns))
            lengths = np.concatenate((old_lengths, lengths))
        entry.series[EPISODE_RETURN_SERIES] = (steps, returns)
        entry.series[EPISODE_LENGTH_SERIES] = (steps, lengths)
        if numbers.size:
            entry.last_episode = int(numbers[-1])
        elif entry.last_episode is None:
            entry.last_episode = 0  # episodes are numbered from 1
