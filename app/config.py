"""The service's settings, in one place: flags of ``rewardlab serve`` and ``REWARDLAB_*`` environment variables.

Nothing is read at import time: :func:`get_settings` builds a fresh :class:`Settings` from the environment, and
tests construct ``Settings(...)`` directly.
"""

from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Literal

from pydantic import AliasChoices, Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

MAX_TOTAL_STEPS = 10_000_000
"""Largest ``total_steps`` a run may ask for (about a day of Hopper training on one core)."""
MAX_SEED = 2**31 - 1
"""Seeds are non-negative 32-bit integers (numpy, torch and gymnasium all accept them)."""
MAX_DELAY = 1_000
"""Longest reward delay in steps; the paper's delayed setting uses 20."""
MAX_HELPERS = 16
"""Most helper rewards per run."""

LOOPBACK_HOST_NAMES = frozenset({"localhost", "ip6-localhost"})


class Settings(BaseSettings):
    """Service settings. Every field is also the environment variable ``REWARDLAB_<FIELD>``."""

    model_config = SettingsConfigDict(env_prefix="REWARDLAB_", extra="ignore")

    host: str = "127.0.0.1"
    """Interface to bind. Anything beyond loopback needs ``token``."""
    port: int = Field(default=8000, ge=0, le=65535)
    """TCP port (0 picks a free one)."""
    db: str = "experiments.db"
    """The run store: a SQLite file, or a database URL (``postgresql+psycopg://user@host/db``); ignored
    when ``database_url`` is given."""
    database_url: str = ""
    """SQLAlchemy URL of the run store (``sqlite:///path`` or ``postgresql+psycopg://...``); empty = ``db``."""
    artifact_root: Path = Field(
        default=Path("runs"),
        # REWARDLAB_RUNS_DIR was its name before there were cluster backends; the new name wins.
        validation_alias=AliasChoices(
            "artifact_root", "REWARDLAB_ARTIFACT_ROOT", "REWARDLAB_RUNS_DIR"
        ),
    )
    """Folder of the runs' files, never the database: each service run gets ``<run id>/`` here for its
    checkpoints and rollout recordings. On a cluster, a path that every node mounts at the same place."""
    max_workers: int = Field(default=2, ge=1, le=64)
    """Training processes at once; further runs wait in the queue. Two suit a 2-core machine."""
    backend: Literal["local", "ray"] = "local"
    """Where runs train: ``local`` worker processes (at most ``max_workers``), or ``ray`` tasks on a Ray cluster
    (as many at once as the cluster has room for; needs ``pip install 'rewardlab[ray]'``)."""
    ray_address: str = ""
    """Ray cluster of the ``ray`` backend: empty or ``local`` starts a private single-node cluster bound to
    127.0.0.1; ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT`` connects to a running one."""
    ray_num_cpus: int | None = Field(default=None, ge=1)
    """CPUs of the private Ray cluster (default: every core of this machine); ignored for a running cluster."""
    ray_cpus_per_run: float = Field(default=1.0, gt=0)
    """CPUs each run asks Ray for: a run starts only when a node has them free."""
    ray_gpus_per_run: float = Field(default=0.0, ge=0)
    """GPUs each run asks Ray for (0: none; a fraction shares a GPU). Ray then sets the worker's
    ``CUDA_VISIBLE_DEVICES`` to the GPU it reserved, and a run on device ``auto`` (the default) trains on
    it; with 0, Ray hides every GPU and ``auto`` trains on the CPU."""
    token: str | None = None
    """When set, every /api request except ``GET /api/health`` needs ``Authorization: Bearer <token>``."""
    heartbeat_interval_s: float = Field(default=2.0, gt=0)
    """How often a worker writes its heartbeat."""
    stale_heartbeat_s: float = Field(default=30.0, gt=0)
    """A running run whose worker cannot be checked directly counts as dead after this long without one."""
    cancel_grace_s: float = Field(default=5.0, ge=0)
    """After a cancel request, how long a worker may take to stop by itself before it is terminated."""
    scheduler_tick_s: float = Field(default=0.2, gt=0)
    """Longest the scheduler sleeps between looks at its workers and the queue."""
    warm_workers: bool = True
    """Fork each local worker from a fork server that imported torch, Gymnasium and the project once at start,
    so a run starts training in about 0.1 s rather than after a fresh interpreter's imports (seconds). Each run
    still gets a process of its own; false spawns a fresh interpreter per run."""
    worker_niceness: int = Field(default=10, ge=0, le=19)
    """``os.nice`` increment of the training processes, so the API stays responsive while they use every core."""
    sse_poll_interval_s: float = Field(default=0.25, gt=0)
    """How often an event stream looks for new stored events."""
    series_cache_mib: int = Field(default=128, ge=0)
    """Memory for runs' metric series kept between requests (least recently read runs go first): a page of
    long runs opened again reads only the points stored since (0: read every request from the store)."""
    viewer: bool = True
    """Start the 3D viewer (one viser server on 127.0.0.1) with the service; false skips it (tests, headless)."""
    event_retention_s: float = Field(default=600.0, ge=0)
    """How long the event log keeps ``metrics`` events (and a deleted run's events) for streams to replay;
    older metric points are read from ``GET /api/runs/{id}/metrics``
    (see :func:`app.db.crud.events.prune_events`)."""
    event_prune_interval_s: float = Field(default=60.0, gt=0)
    """How often the service applies the event retention."""
    resume_interrupted: bool = False
    """At start, resume every interrupted service run from its newest checkpoint (``serve --resume-interrupted``)."""
    viewer_port: int = Field(default=8081, ge=0, le=65535)
    """Port of the 3D viewer; viser takes the next free one when it is taken (0 picks any free one). The
    viewer always binds 127.0.0.1: it has no token check of its own."""
    viewer_max: int = Field(default=4, ge=1, le=64)
    """Most 3D viewers open at once, one per opened rollout (each on its own port, from ``viewer_port`` on);
    opening one more reuses the viewer opened least recently."""

    @model_validator(mode="after")
    def _default_database_url(self) -> Settings:
        if not self.database_url:
            self.database_url = database_url_for(self.db)
        if self.token is not None and not self.token.strip():
            self.token = None
        return self

    def check_exposure(self) -> None:
        """Refuse to serve beyond loopback without a token.

        Raises:
            ValueError: ``host`` is not a loopback address and no token is set.
        """
        if self.token is None and not is_loopback_host(self.host):
            raise ValueError(
                f"refusing to listen on {self.host!r} without a token: anyone who can reach it could start "
                "training jobs. Set REWARDLAB_TOKEN, or bind 127.0.0.1."
            )


def database_url_for(db: str | Path) -> str:
    """``db`` as a SQLAlchemy URL: a URL (``postgresql+psycopg://...``) as it is, a file path as SQLite."""
    text = str(db)
    return text if "://" in text else f"sqlite:///{text}"


def is_loopback_host(host: str) -> bool:
    """True for ``127.0.0.0/8``, ``::1`` and ``localhost``; false for ``0.0.0.0``, ``::`` and real addresses."""
    if host.lower() in LOOPBACK_HOST_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def get_settings() -> Settings:
    """Settings from ``REWARDLAB_*`` environment variables (a new object each call; no import-time singleton)."""
    return Settings()
