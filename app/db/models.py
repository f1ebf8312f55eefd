"""ORM models of the run store (tables are plural snake case, classes singular).

A run's live state (status, heartbeat, env steps, summary) is one row of ``runs``; its measurements are
``metric_points`` (one row per key and env step) and ``episode_points`` (one row per finished episode);
``run_events`` is the append-only log that the Server-Sent Events streams replay by id; ``rollouts`` are the
episodes of a run's checkpoints computed for the 3D viewer (their data lives in files under the run's folder);
``sweeps`` are grids of runs submitted together.

The schema is changed only by a migration in ``app/db/migrations/versions`` (a test checks these models and
the migrations' head agree).
"""

from __future__ import annotations

import datetime as dt
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Double,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    text,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.types import TypeDecorator

RUN_STATUSES = ("queued", "running", "finished", "failed", "cancelled", "interrupted")
ACTIVE_STATUSES = ("queued", "running")
TERMINAL_STATUSES = ("finished", "failed", "cancelled", "interrupted")
ROLLOUT_STATUSES = ("pending", "running", "ready", "failed")


def utc_now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class UTCDateTime(TypeDecorator[dt.datetime]):
    """Timezone-aware UTC datetimes on every backend (SQLite itself keeps no time zone)."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(
        self, value: dt.datetime | None, _dialect: Dialect
    ) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetimes are ambiguous; pass an aware UTC datetime")
        return value.astimezone(dt.UTC).replace(tzinfo=None)

    def process_result_value(
        self, value: dt.datetime | None, _dialect: Dialect
    ) -> dt.datetime | None:
        return None if value is None else value.replace(tzinfo=dt.UTC)


class Base(DeclarativeBase):
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        dict[str, Any]: JSON,
        dict[str, Any] | None: JSON,
        list[dict[str, str]]: JSON,
        list[dict[str, Any]]: JSON,
        dt.datetime: UTCDateTime,
    }


class Run(Base):
    """One training run: what was asked for, and where it stands."""

    __tablename__ = "runs"
    # AUTOINCREMENT on SQLite: a deleted run's id is never handed out again (URLs and event streams name ids).
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    status: Mapped[str] = mapped_column(String(16), index=True)
    source: Mapped[str] = mapped_column(String(8), default="api")
    """``api`` (started by the service's runner) or ``cli`` (``rewardlab train``)."""
    env: Mapped[str] = mapped_column(String(128), index=True)
    method: Mapped[str] = mapped_column(String(64), index=True)
    helpers: Mapped[list[dict[str, str]]] = mapped_column(default=list)
    total_steps: Mapped[int] = mapped_column(Integer)
    seed: Mapped[int] = mapped_column(Integer)
    delay: Mapped[int] = mapped_column(Integer, default=0)
    config: Mapped[dict[str, Any]] = mapped_column(default=dict)
    """The flat hyperparameters as submitted (only those that differ from the defaults)."""
    resolved_config: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    """Every setting the run trains with (``core.config_to_dict``), built once when it was accepted; the
    worker trains exactly this. None for runs stored before RewardLab kept it."""
    provenance: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    """What trained it (``core.run_provenance``): versions, git commit, device; set when training starts."""
    notes: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[dt.datetime] = mapped_column(default=utc_now, index=True)
    started_at: Mapped[dt.datetime | None] = mapped_column(default=None)
    finished_at: Mapped[dt.datetime | None] = mapped_column(default=None)
    heartbeat_at: Mapped[dt.datetime | None] = mapped_column(default=None)
    iteration: Mapped[int] = mapped_column(Integer, default=0)
    env_steps: Mapped[int] = mapped_column(Integer, default=0)
    error: Mapped[str | None] = mapped_column(Text, default=None)
    summary: Mapped[dict[str, Any]] = mapped_column(default=dict)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    worker_pid: Mapped[int | None] = mapped_column(Integer, default=None)
    worker_host: Mapped[str | None] = mapped_column(String(255), default=None)
    runner_pid: Mapped[int | None] = mapped_column(Integer, default=None)
    """The service process whose runner launched the worker (None for CLI runs)."""
    run_dir: Mapped[str | None] = mapped_column(Text, default=None)
    owns_run_dir: Mapped[bool] = mapped_column(Boolean, default=False)
    """Whether deleting the run deletes ``run_dir`` (true for service runs; a CLI ``--out`` folder is the user's)."""
    sweep_id: Mapped[int | None] = mapped_column(
        ForeignKey("sweeps.id", name="fk_runs_sweep_id", ondelete="SET NULL"),
        index=True,
        default=None,
    )
    sweep_point: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    """The run's point of its sweep's grid: axis -> value label (``{"method": "ppo", "seed": 2}``)."""
    resume_checkpoint: Mapped[str | None] = mapped_column(Text, default=None)
    """The checkpoint the run's next worker continues from (set by a resume; None trains from the start)."""
    resumes: Mapped[int] = mapped_column(Integer, default=0, server_default=text("0"))
    """How many times the run was resumed."""

    tags: Mapped[list[RunTag]] = relationship(
        back_populates="run",
        cascade="all, delete-orphan",
        lazy="selectin",
        order_by="RunTag.position",
    )

    @property
    def tag_names(self) -> list[str]:
        return [t.tag for t in self.tags]


class RunTag(Base):
    __tablename__ = "run_tags"

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    tag: Mapped[str] = mapped_column(String(64), primary_key=True, index=True)
    position: Mapped[int] = mapped_column(Integer, default=0)
    """Order of the tag as the user gave it."""
    run: Mapped[Run] = relationship(back_populates="tags")


class MetricKey(Base):
    """A metric key (``train/value_loss``, ``shaping/helper_weight_mean/upright``), stored once.

    Points refer to keys by a small integer: a run stores about thirty keys per iteration, and reading 100k
    points back is twice as fast when each row carries an integer rather than a repeated string.
    """

    __tablename__ = "metric_keys"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(160), unique=True)


class MetricPoint(Base):
    """One scalar of one Metrics event: the value of a key at ``step`` env steps."""

    __tablename__ = "metric_points"
    # The primary key is the read order (a run's series, key by key, in step order); WITHOUT ROWID on SQLite
    # stores the rows in that order, so a series is read sequentially rather than row by row through an index.
    __table_args__ = ({"sqlite_with_rowid": False},)

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    key_id: Mapped[int] = mapped_column(ForeignKey("metric_keys.id"), primary_key=True)
    step: Mapped[int] = mapped_column(Integer, primary_key=True)
    value: Mapped[float] = mapped_column(Double)


class EpisodePoint(Base):
    """One finished episode at full resolution (its true primary return)."""

    __tablename__ = "episode_points"
    __table_args__ = (Index("ix_episode_points_run_step", "run_id", "env_steps"),)

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    number: Mapped[int] = mapped_column(Integer, primary_key=True)
    """1 for the run's first episode, then 2, 3, ..."""
    env_steps: Mapped[int] = mapped_column(Integer)
    episode_return: Mapped[float] = mapped_column(Double)
    length: Mapped[int] = mapped_column(Integer)


class Checkpoint(Base):
    __tablename__ = "checkpoints"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    env_steps: Mapped[int] = mapped_column(Integer)
    path: Mapped[str] = mapped_column(Text)
    created_at: Mapped[dt.datetime] = mapped_column(default=utc_now)


class Rollout(Base):
    """One episode of a run's checkpoint, rolled out by a worker process for the 3D viewer.

    The per-step data and the ``.viser`` recording are files in ``<run_dir>/rollouts/<id>/``; the row tracks
    where the job stands (``pending`` -> ``running`` -> ``ready`` | ``failed``).
    """

    __tablename__ = "rollouts"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    checkpoint: Mapped[str] = mapped_column(String(32))
    """What was asked for: ``latest``, ``best`` or the env step number as text."""
    checkpoint_step: Mapped[int] = mapped_column(Integer)
    """Env steps of the checkpoint it was resolved to."""
    checkpoint_path: Mapped[str] = mapped_column(Text)
    seed: Mapped[int] = mapped_column(Integer)
    max_steps: Mapped[int] = mapped_column(Integer, default=1000)
    status: Mapped[str] = mapped_column(String(16), default="pending")
    error: Mapped[str | None] = mapped_column(Text, default=None)
    created_at: Mapped[dt.datetime] = mapped_column(default=utc_now)
    ready_at: Mapped[dt.datetime | None] = mapped_column(default=None)
    num_steps: Mapped[int | None] = mapped_column(Integer, default=None)
    episode_return: Mapped[float | None] = mapped_column(Double, default=None)
    data_dir: Mapped[str | None] = mapped_column(Text, default=None)
    """``<run_dir>/rollouts/<id>/``: ``rollout.npz``, ``rollout.json`` and ``recording.viser``."""


class RunEvent(Base):
    """One entry of the event log the SSE streams send; ``id`` is the SSE event id (Last-Event-ID)."""

    __tablename__ = "run_events"
    # AUTOINCREMENT: ids only grow, even after the newest events are deleted, so a client's Last-Event-ID
    # never points at a reused id.
    __table_args__ = (
        Index("ix_run_events_run_id_id", "run_id", "id"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(Integer)
    """Not a foreign key: the ``deleted`` event of a run outlives the run."""
    kind: Mapped[str] = mapped_column(String(16))
    payload: Mapped[dict[str, Any]] = mapped_column(default=dict)
    created_at: Mapped[dt.datetime] = mapped_column(default=utc_now)


class Sweep(Base):
    """A grid of runs submitted together (``POST /api/sweeps``); its runs point back with ``sweep_id``."""

    __tablename__ = "sweeps"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64))
    spec: Mapped[dict[str, Any]] = mapped_column()
    """The sweep as submitted (base run and grid), normalised."""
    axes: Mapped[list[dict[str, Any]]] = mapped_column()
    """The grid's axes in order: ``[{"name": "method", "values": ["ppo", "implicit"]}, ...]`` (value labels)."""
    created_at: Mapped[dt.datetime] = mapped_column(default=utc_now, index=True)
    cancelled_at: Mapped[dt.datetime | None] = mapped_column(default=None)
