"""Metric keys and series: what the charts, the CSV export and the helper-weight verdicts read.

Points are written by :mod:`app.db.crud.recording`; metric key names are stored once (``metric_keys``) and
points refer to them by id.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from operator import itemgetter
from typing import Any

import numpy as np
import numpy.typing as npt
from sqlalchemy import insert, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

import core
from app.db.crud.driver import fetch_tuples
from app.db.models import EpisodePoint, MetricKey, MetricPoint, Run

EPISODE_RETURN_SERIES = "episode/return"
EPISODE_LENGTH_SERIES = "episode/length"
EPISODE_SERIES = (EPISODE_RETURN_SERIES, EPISODE_LENGTH_SERIES)
"""Series served from ``episode_points`` (one point per finished episode) next to the metric keys."""

HELPER_WEIGHT_KEYS = {
    "mean": "shaping/helper_weight_mean",
    "std": "shaping/helper_weight_std",
    "p10": "shaping/helper_weight_p10",
    "p90": "shaping/helper_weight_p90",
    "flipped_fraction": "shaping/helper_weight_flipped_fraction",
}


def metric_key_ids(
    *, session: Session, names: Sequence[str], cache: dict[str, int] | None = None
) -> dict[str, int]:
    """The ids of metric key names, adding the new ones; ``cache`` (name -> id) saves the lookups."""
    cache = {} if cache is None else cache
    missing = [name for name in names if name not in cache]
    if missing:
        cache.update(
            session.execute(
                select(MetricKey.name, MetricKey.id).where(MetricKey.name.in_(missing))
            ).all()
        )
        new = [name for name in missing if name not in cache]
        if new:
            try:
                with session.begin_nested():
                    session.execute(insert(MetricKey), [{"name": name} for name in new])
            except IntegrityError:
                pass  # a concurrent writer added some (only where writers bypass make_engine's lock)
            cache.update(
                session.execute(
                    select(MetricKey.name, MetricKey.id).where(MetricKey.name.in_(new))
                ).all()
            )
    return {name: cache[name] for name in names}


SeriesArrays = tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]
"""A series as arrays: steps and values, in step order."""


def read_metric_arrays(
    *, session: Session, run_id: int, keys: Sequence[str] | None, after: int | None
) -> dict[str, SeriesArrays]:
    """The points of the wanted metric keys (every key when None) with step > ``after`` (all when None), in
    one query, as arrays; keys without such points are left out."""
    names_query = select(MetricKey.id, MetricKey.name)
    if keys is not None:
        names_query = names_query.where(MetricKey.name.in_(keys))
    names = dict(session.execute(names_query).all())
    if not names:
        return {}
    query = select(MetricPoint.key_id, MetricPoint.step, MetricPoint.value).where(
        MetricPoint.run_id == run_id
    )
    if keys is not None:
        query = query.where(MetricPoint.key_id.in_(list(names)))
    if after is not None:
        query = query.where(MetricPoint.step > after)
    rows = fetch_tuples(session, query.order_by(MetricPoint.key_id, MetricPoint.step))
    count = len(rows)
    key_ids = np.fromiter(map(itemgetter(0), rows), dtype=np.int64, count=count)
    steps = np.fromiter(map(itemgetter(1), rows), dtype=np.int64, count=count)
    values = np.fromiter(map(itemgetter(2), rows), dtype=np.float64, count=count)
    present = np.unique(key_ids)  # rows are sorted by key id: each key is one slice
    starts = np.searchsorted(key_ids, present, side="left")
    ends = np.searchsorted(key_ids, present, side="right")
    return {
        names[int(key_id)]: (steps[start:end], values[start:end])
        for key_id, start, end in zip(present, starts, ends, strict=True)
    }


def read_episode_arrays(
    *, session: Session, run_id: int, after_number: int | None
) -> tuple[
    npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.float64]
]:
    """The run's episodes numbered after ``after_number`` (all when None), in order: their numbers, the env
    steps when each ended, their returns and their lengths."""
    query = select(
        EpisodePoint.number,
        EpisodePoint.env_steps,
        EpisodePoint.episode_return,
        EpisodePoint.length,
    ).where(EpisodePoint.run_id == run_id)
    if after_number is not None:
        query = query.where(EpisodePoint.number > after_number)
    rows = fetch_tuples(session, query.order_by(EpisodePoint.number))
    count = len(rows)
    return (
        np.fromiter(map(itemgetter(0), rows), dtype=np.int64, count=count),
        np.fromiter(map(itemgetter(1), rows), dtype=np.int64, count=count),
        np.fromiter(map(itemgetter(2), rows), dtype=np.float64, count=count),
        np.fromiter(map(itemgetter(3), rows), dtype=np.float64, count=count),
    )


def read_series_arrays(
    *,
    session: Session,
    run_id: int,
    keys: Sequence[str] | None = None,
    after: int | None = None,
) -> dict[str, SeriesArrays]:
    """``key -> (steps, values)`` as arrays, in step order, keys sorted; only points with step > ``after``;
    ``keys=None``: every key and the episode series."""
    wanted_metric_keys = None if keys is None else [k for k in keys if k not in EPISODE_SERIES]
    series = (
        read_metric_arrays(session=session, run_id=run_id, keys=wanted_metric_keys, after=after)
        if wanted_metric_keys is None or wanted_metric_keys
        else {}
    )
    wanted_episode_series = (
        EPISODE_SERIES if keys is None else [k for k in keys if k in EPISODE_SERIES]
    )
    if wanted_episode_series:
        _, steps, returns, lengths = read_episode_arrays(
            session=session, run_id=run_id, after_number=None
        )
        if after is not None:
            newer = steps > after
            steps, returns, lengths = steps[newer], returns[newer], lengths[newer]
        if steps.size:
            by_name = {EPISODE_RETURN_SERIES: returns, EPISODE_LENGTH_SERIES: lengths}
            series.update({name: (steps, by_name[name]) for name in wanted_episode_series})
    return dict(sorted(series.items()))


def read_metric_series(
    *,
    session: Session,
    run_id: int,
    keys: Sequence[str] | None = None,
    after: int | None = None,
) -> dict[str, tuple[list[int], list[float]]]:
    """:func:`read_series_arrays` as lists."""
    return {
        key: (steps.tolist(), values.tolist())
        for key, (steps, values) in read_series_arrays(
            session=session, run_id=run_id, keys=keys, after=after
        ).items()
    }


def iter_metric_rows(*, session: Session, run_id: int) -> Iterator[tuple[str, int, float]]:
    """Every stored point as ``(key, step, value)``: the metric keys in order, then the episode series."""
    for key, (steps, values) in read_metric_series(session=session, run_id=run_id).items():
        yield from ((key, step, value) for step, value in zip(steps, values, strict=True))


def read_helper_weights(
    *,
    session: Session,
    run: Run,
    read_series: Callable[[list[str]], Mapping[str, tuple[Sequence[int], Sequence[float]]]]
    | None = None,
) -> list[dict[str, Any]]:
    """Per helper of the run: steps, the weight statistics at each (None where one was not reported) and the
    verdict so far (``core.helper_verdict``; None until two outer steps were logged).

    ``read_series(keys)`` reads the series (default: from the store, in ``session``)."""
    names = [h["name"] for h in run.helpers]
    keys = [f"{key}/{name}" for name in names for key in HELPER_WEIGHT_KEYS.values()]
    series = (
        read_metric_series(session=session, run_id=run.id, keys=keys)
        if read_series is None
        else read_series(keys)
    )
    result = []
    for name in names:
        by_stat = {
            stat: dict(zip(*series.get(f"{key}/{name}", ([], [])), strict=True))
            for stat, key in HELPER_WEIGHT_KEYS.items()
        }
        steps = sorted(set().union(*by_stat.values()))
        stats = {stat: [points.get(step) for step in steps] for stat, points in by_stat.items()}
        result.append(
            {"name": name, "steps": steps, **stats, "verdict": _verdict(steps, stats, run)}
        )
    return result


def _verdict(
    steps: Sequence[int], stats: Mapping[str, Sequence[float | None]], run: Run
) -> core.HelperVerdict | None:
    """The verdict on the iterations that logged a mean z (a std where it was logged, as old runs lack it)."""
    rows = [
        (step, mean, std)
        for step, mean, std in zip(steps, stats["mean"], stats["std"], strict=True)
        if mean is not None
    ]
    if not rows:
        return None
    stds = [std for _, _, std in rows]
    config = run.config or {}
    defaults = core.PPOConfig()
    batch_size = int(config.get("num_envs", defaults.num_envs)) * int(
        config.get("num_steps", defaults.num_steps)
    )
    return core.helper_verdict(
        [float(step) for step, _, _ in rows],
        [float(mean) for _, mean, _ in rows],
        None
        if any(std is None for std in stds)
        else [float(std) for std in stds if std is not None],
        batch_size=batch_size,
    )


def read_metric_points(*, session: Session, run_id: int, key: str) -> list[tuple[int, float]]:
    """``(step, value)`` of one metric series of a run, in step order."""
    steps_values = read_metric_series(session=session, run_id=run_id, keys=[key]).get(key)
    if steps_values is None:
        return []
    steps, values = steps_values
    return list(zip(steps, values, strict=True))
