"""The Ray backend: each run is a Ray task that runs the local backend's worker body, :func:`run_job`.

``RayRunner`` shares the local backend's scheduler (:class:`~app.worker.scheduling.SchedulingRunner`): the
database is the source of truth, a thread claims queued runs in FIFO order and launches them, ends the runs of
jobs that ended, enforces cancels and sweeps for orphaned runs. What differs:

* Concurrency is the cluster's: a run is claimed (and shows ``running``) only when Ray can place its
  request (``ray_cpus_per_run`` CPUs, ``ray_gpus_per_run`` GPUs) right now, judged each tick from
  ``ray.cluster_resources()`` and ``ray.available_resources()``, so nodes that join are used at once. The
  rest stay ``queued`` in the database, not in Ray's own queue.
* The worker records its own pid and host (``run_job(record_worker=True)``): Ray picks the node and process.
* Tasks run with ``max_retries=0`` (a retried run would record its metrics twice) and ``max_calls=1``: each
  run gets a fresh worker process, as with the local backend (no niceness, signal handlers, memory or CUDA
  state carried from one run to the next), at the price of a torch import per run (about a second).
* A task that raised or whose worker died (``WorkerCrashedError``, ``ObjectLostError``,
  ``TaskCancelledError``, a node lost...) ends its run ``failed`` with e.g. "ray worker on HOST (pid N)
  died: ...", or ``cancelled`` when a cancel was requested. A cancel is cooperative first (the worker stops at
  its next event once it sees the flag); after ``cancel_grace_s``, or at once when forced, the task is
  ``ray.cancel(ref, force=True)``-ed, which kills its worker process.

Starting Ray: an empty ``ray_address`` or ``local`` starts a private single-node cluster for this service,
bound to loopback and without the Ray dashboard; anything else (``auto``, ``HOST:PORT``, ``ray://HOST:PORT``)
connects to a running cluster, whose every node must have the same rewardlab installed (workers import
``app`` and ``core``) and reach the run store and the artifact root at the same paths.

Loopback binding of the private cluster, verified with ``ss -ltnup`` on Linux with Ray 2.61:
``_node_ip_address="127.0.0.1"`` alone is not enough, because ``ray.init`` replaces a loopback node address
by the machine's routable one (``services.resolve_ip_for_localhost``), and then the GCS, the raylet, the
workers' gRPC servers and the dashboard agent's gRPC server listen on every interface (``*:port``), and the
metrics exporters of the dashboard agent, the autoscaler monitor and the headless dashboard on ``0.0.0.0``.
With ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` in the environment before ray is imported (Ray's own switch
for single-node, loopback-only clusters, its default on macOS and Windows) the node address stays
127.0.0.1 and every listening socket of every Ray process (GCS, raylet, object manager, core workers,
dashboard agent and its metrics and HTTP ports, runtime-env agent, monitor and headless dashboard metrics)
is on 127.0.0.1 or ``::ffff:127.0.0.1``; no UDP sockets. ``include_dashboard=False`` leaves no dashboard
HTTP server (port 8265 is not opened). :func:`start_private_cluster` sets the variable, and refuses to go on
(shuts the cluster down, raises) if the node address still is not 127.0.0.1, e.g. because ray was imported
earlier. A driver joining such a loopback cluster by address (``127.0.0.1:PORT``) needs the same variable,
or ray rewrites the address to the routable one and never connects; :class:`RayRunner` sets it for loopback
addresses too. ``tests/app/test_ray_backend.py`` checks the sockets on every run.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import re
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.config import Settings, is_loopback_host
from app.db.models import Run
from app.errors import describe_exception
from app.worker.job import run_job
from app.worker.scheduling import Job, SchedulingRunner, WorkerStatus

logger = logging.getLogger(__name__)

RAY_INSTALL_HINT = "pip install 'rewardlab[ray]'"
LOCAL_ADDRESSES = frozenset({"", "local"})
"""``ray_address`` values that start a private cluster rather than connect to one."""
RAY_NAMESPACE = "rewardlab"
LOOPBACK_ONLY_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
"""Set to ``0`` before ray is imported: Ray keeps a loopback node address, and binds its servers to it."""
LOOPBACK_IP = "127.0.0.1"
FORCE_CANCEL_GIVE_UP_S = 10.0
"""A task still unresolved this long after ``ray.cancel(force=True)`` (its node unreachable) is given up."""
_ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;]*m")


def check_ray_installed() -> None:
    """Raise if ray cannot be imported, without importing it (an import now would fix its settings early).

    Raises:
        RuntimeError: ray is not installed; the message says how to install it.
    """
    if importlib.util.find_spec("ray") is None:
        raise RuntimeError(f"the ray backend needs Ray, which is not installed: {RAY_INSTALL_HINT}")


def import_ray(*, loopback_only: bool = False) -> ModuleType:
    """Import ray (only the ray backend does); ``loopback_only`` first sets :data:`LOOPBACK_ONLY_ENV`.

    Raises:
        RuntimeError: ray is not installed; the message says how to install it.
    """
    if loopback_only:
        # Read by ray at import time, and inherited by the cluster processes ray.init starts.
        os.environ[LOOPBACK_ONLY_ENV] = "0"
    try:
        import ray
    except ImportError as error:
        raise RuntimeError(
            f"the ray backend needs Ray, which is not installed: {RAY_INSTALL_HINT}"
        ) from error
    return ray


@contextlib.contextmanager
def _keeping_sigterm_handler() -> Iterator[None]:
    """Keep a SIGTERM handler the process installed (uvicorn's graceful shutdown, which marks running runs
    interrupted and then stops Ray); ray.init replaces it by one that kills the cluster and exits at once."""
    if threading.current_thread() is not threading.main_thread():
        yield  # handlers are the main thread's business: ray.init sets none from another thread
        return
    saved = signal.getsignal(signal.SIGTERM)
    try:
        yield
    finally:
        if callable(
            saved
        ):  # SIG_DFL: Ray's handler, which also stops the cluster, is better than none
            signal.signal(signal.SIGTERM, saved)


def start_private_cluster(ray: ModuleType, *, num_cpus: int | None) -> None:
    """A single-node Ray cluster owned by this process, every socket on 127.0.0.1, no dashboard.

    Raises:
        RuntimeError: Ray kept a routable node address (ray was imported before
            :data:`LOOPBACK_ONLY_ENV` was set); the cluster is shut down again.
    """
    with _keeping_sigterm_handler():
        context = ray.init(
            address="local",
            num_cpus=num_cpus or os.cpu_count() or 1,
            include_dashboard=False,
            dashboard_host=LOOPBACK_IP,
            _node_ip_address=LOOPBACK_IP,
            namespace=RAY_NAMESPACE,
        )
    node_ip = context.address_info.get("node_ip_address")
    if node_ip != LOOPBACK_IP:
        ray.shutdown()
        raise RuntimeError(
            f"the private Ray cluster got node address {node_ip}, not {LOOPBACK_IP}, so it would listen on "
            f"every interface: set {LOOPBACK_ONLY_ENV}=0 before ray is first imported"
        )


@dataclass(kw_only=True)
class _Task(Job):
    ref: Any  # ray.ObjectRef of run_job's (None) result
    pid: int | None = None
    host: str | None = None
    killed_at: float | None = None


class RayRunner(SchedulingRunner[_Task]):
    """Each run a Ray task (``run_job``), started when the cluster can place it, the rest queued in the store.

    The scheduler wakes when a task ends (a done-callback of its ref), on ``start``/``cancel``, or every
    ``tick_s``; ended tasks are collected with ``ray.wait(..., timeout=0)``.
    """

    thread_name = "rewardlab-ray-scheduler"
    force_cancel_timeout_s = FORCE_CANCEL_GIVE_UP_S + 5.0

    def __init__(
        self,
        *,
        database_url: str,
        runs_dir: Path,
        address: str = "",
        num_cpus: int | None = None,
        cpus_per_run: float = 1.0,
        gpus_per_run: float = 0.0,
        heartbeat_interval_s: float = 2.0,
        stale_heartbeat_s: float = 30.0,
        cancel_grace_s: float = 5.0,
        tick_s: float = 0.2,
        niceness: int = 10,
    ) -> None:
        if cpus_per_run < 0 or gpus_per_run < 0 or cpus_per_run + gpus_per_run <= 0:
            raise ValueError("a run must ask Ray for some CPUs or GPUs")
        self.address = address.strip()
        self.cpus_per_run = cpus_per_run
        self.gpus_per_run = gpus_per_run
        self._request = {
            name: amount
            for name, amount in (("CPU", cpus_per_run), ("GPU", gpus_per_run))
            if amount > 0
        }
        private = self.address.lower() in LOCAL_ADDRESSES
        # A cluster bound to loopback on this machine needs the same switch in its driver: without it ray
        # rewrites 127.0.0.1:PORT to this machine's routable address, where nothing listens.
        self._ray = import_ray(loopback_only=private or _is_loopback_address(self.address))
        self._owns_ray = False
        if (
            self._ray.is_initialized()
        ):  # e.g. embedded in a Ray job: that connection is not ours to end
            logger.info("using this process's existing Ray connection")
        elif private:
            started = time.monotonic()
            start_private_cluster(self._ray, num_cpus=num_cpus)
            self._owns_ray = True
            logger.info(
                "started a private Ray cluster on 127.0.0.1 (%s CPUs) in %.1f s",
                self._ray.cluster_resources().get("CPU"),
                time.monotonic() - started,
            )
        else:
            with _keeping_sigterm_handler():
                self._ray.init(address=self.address, namespace=RAY_NAMESPACE)
            self._owns_ray = True
            logger.info("connected to the Ray cluster at %s", self.address)
        self._remote = self._ray.remote(max_calls=1)(run_job)
        # Absolute: a Ray worker's working directory is not the service's on another node.
        super().__init__(
            database_url=database_url,
            runs_dir=Path(runs_dir).resolve(),
            heartbeat_interval_s=heartbeat_interval_s,
            stale_heartbeat_s=stale_heartbeat_s,
            cancel_grace_s=cancel_grace_s,
            tick_s=tick_s,
            niceness=niceness,
        )
        self._wake_event = threading.Event()
        self._warned_no_room = False
        self._lost: list[_Task] = []
        """Tasks still unresolved ``FORCE_CANCEL_GIVE_UP_S`` after a forced cancel (their node is gone)."""
        self._start_thread()

    @classmethod
    def from_settings(cls, settings: Settings) -> RayRunner:
        return cls(
            database_url=settings.database_url,
            runs_dir=settings.artifact_root,
            address=settings.ray_address,
            num_cpus=settings.ray_num_cpus,
            cpus_per_run=settings.ray_cpus_per_run,
            gpus_per_run=settings.ray_gpus_per_run,
            heartbeat_interval_s=settings.heartbeat_interval_s,
            stale_heartbeat_s=settings.stale_heartbeat_s,
            cancel_grace_s=settings.cancel_grace_s,
            tick_s=settings.scheduler_tick_s,
            niceness=settings.worker_niceness,
        )

    # --- the backend --------------------------------------------------------------------------------------

    def _launch(self, run_id: int) -> _Task | None:
        try:
            ref = self._remote.options(
                num_cpus=self.cpus_per_run,
                num_gpus=self.gpus_per_run,
                max_retries=0,
                name=f"rewardlab-run-{run_id}",
            ).remote(
                run_id=run_id,
                database_url=self.database_url,
                runs_dir=str(self.runs_dir),
                heartbeat_interval_s=self.heartbeat_interval_s,
                niceness=self.niceness,
                record_worker=True,
            )
        except Exception as error:
            # Broad on purpose: the run is claimed, so it must fail with the reason rather than stay
            # "running" with no task, and what a submission raises has no common class (Ray's errors, a
            # lost connection, gRPC's in client mode, a RuntimeError once the driver lost its cluster).
            self._fail_to_launch(
                run_id, f"could not submit a Ray task: {describe_exception(error)}"
            )
            return None
        # Wake the scheduler the moment the task ends rather than at its next tick.
        ref.future().add_done_callback(lambda _future: self._wake_event.set())
        logger.info("run %d: submitted as a Ray task", run_id)
        return _Task(run_id=run_id, ref=ref)

    def _collect_ended(self) -> list[tuple[_Task, str]]:
        tasks = self._own_jobs()
        if not tasks:
            return []
        self._learn_workers(tasks)
        ready, _ = self._ray.wait([t.ref for t in tasks], num_returns=len(tasks), timeout=0)
        done = set(ready)
        ended = []
        for task in tasks:
            if task.ref not in done:
                continue
            error: BaseException | None = None
            try:
                self._ray.get(task.ref)  # ready: returns None or raises at once
            # RayTaskError, WorkerCrashedError, TaskCancelledError, ... or the cluster's connection lost.
            except (self._ray.exceptions.RayError, ConnectionError) as raised:
                error = raised
            ended.append((task, self._describe_end(task, error)))
        lost, self._lost = self._lost, []
        ended += [(task, self._describe_end(task, None)) for task in lost if task.ref not in done]
        return ended

    def _describe_end(self, task: _Task, error: BaseException | None) -> str:
        """``ray worker on HOST (pid N) died: WorkerCrashedError: ...`` and the like, for ``runs.error``."""
        if task.pid is not None:
            where = f"ray worker on {task.host} (pid {task.pid})"
        else:
            where = "ray worker (before it reported its host and pid)"
        if error is None:
            return f"{where} ended without recording a result"
        if isinstance(error, self._ray.exceptions.RayTaskError):
            cause = error.cause if isinstance(error.cause, BaseException) else None
            return f"{where} raised {describe_exception(cause) if cause else _first_line(error)}"
        return f"{where} died: {type(error).__name__}: {_first_line(error)}"

    def _learn_workers(self, tasks: list[_Task]) -> None:
        """Read the pid and host that new workers recorded (for status() and failure reasons)."""
        unknown = [t for t in tasks if t.pid is None]
        if not unknown:
            return
        with Session(self._engine) as session:
            rows = session.execute(
                select(Run.id, Run.worker_pid, Run.worker_host).where(
                    Run.id.in_([t.run_id for t in unknown]), Run.worker_pid.is_not(None)
                )
            ).all()
        found = {row.id: row for row in rows}
        with self._lock:
            for task in unknown:
                if task.run_id in found:
                    task.pid = found[task.run_id].worker_pid
                    task.host = found[task.run_id].worker_host

    def _stop(self, task: _Task, *, wait: bool) -> None:
        """``ray.cancel(force=True)``: kills the worker process (it did not stop at an event in time)."""
        now = time.monotonic()
        if task.killed_at is None:
            logger.info("run %d: force-cancelling its ray task", task.run_id)
            # A task that ended meanwhile is no error (Ray ignores it); a cluster gone or unreachable is
            # given up on like a cancel that did not take (below).
            with contextlib.suppress(self._ray.exceptions.RayError, ConnectionError):
                self._ray.cancel(task.ref, force=True)
            task.killed_at = now
        elif now - task.killed_at > FORCE_CANCEL_GIVE_UP_S and task not in self._lost:
            logger.error(
                "run %d: ray task unresolved after a forced cancel; giving up", task.run_id
            )
            self._lost.append(task)
        if wait:
            with contextlib.suppress(self._ray.exceptions.RayError, ConnectionError):
                self._ray.wait([task.ref], timeout=5.0)

    def _free_slots(self) -> int:
        """How many more runs the cluster can place now (re-read each time: nodes join and leave)."""
        total = self._ray.cluster_resources()
        available = self._ray.available_resources()

        def runs_that_fit(resources: dict[str, float]) -> int:
            # The epsilon absorbs float sums, e.g. four runs of 0.1 CPU on 0.4 CPUs.
            return min(
                int(resources.get(name, 0.0) / amount + 1e-9)
                for name, amount in self._request.items()
            )

        capacity = runs_that_fit(total)
        if capacity == 0 and not self._warned_no_room:
            self._warned_no_room = True
            logger.warning(
                "the Ray cluster (%s) has no room for a run asking for %s: runs stay queued until nodes "
                "with those resources join",
                {k: v for k, v in total.items() if k in ("CPU", "GPU")},
                self._request,
            )
        own = len(self._own_jobs())
        # Both bounds: available_resources lags a just-submitted task by a report interval, and the total
        # does not know what other jobs on a shared cluster use.
        return max(0, min(capacity - own, runs_that_fit(available)))

    def _worker_status(self, task: _Task) -> WorkerStatus:
        return WorkerStatus(task.run_id, "running", task.pid, host=task.host)

    def _wait(self) -> None:
        self._wake_event.wait(self.tick_s)
        self._wake_event.clear()

    def _wake(self) -> None:
        self._wake_event.set()

    def _after_shutdown(self) -> None:
        if self._owns_ray:
            self._ray.shutdown()


def _is_loopback_address(address: str) -> bool:
    """``127.0.0.1:6379``, ``localhost:6379``, ``ray://127.0.0.1:10001``, ``[::1]:6379``: True."""
    host = address.split("://", 1)[-1].rsplit(":", 1)[0]
    return bool(host) and is_loopback_host(host)


def _first_line(error: BaseException) -> str:
    """The first line of a Ray error's text, without the terminal colours Ray puts in it."""
    text = _ANSI_ESCAPE.sub("", str(error)).strip()
    return text.splitlines()[0].strip() if text else "(no message)"
