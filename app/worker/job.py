"""``run_job``: the body of one worker process. It trains one stored run and records everything it yields.

It runs in a process started with the ``spawn`` method (local backend) or in a Ray worker process (Ray backend),
so it builds its own engine and imports torch itself; nothing but the run id and a few settings crosses the
process boundary.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
from pathlib import Path

from sqlalchemy.orm import Session

import core
from app.db.crud.queue import set_provenance, set_worker_pid
from app.db.crud.runs import read_run, train_config_fields
from app.db.engine import make_engine
from app.errors import describe_exception
from app.run_config import stored_train_config
from app.worker.recording import Heartbeat, RunRecorder, train_and_record
from app.worker.recovery import this_host

logger = logging.getLogger(__name__)


def run_job(
    *,
    run_id: int,
    database_url: str,
    runs_dir: str,
    heartbeat_interval_s: float = 2.0,
    niceness: int = 0,
    record_worker: bool = False,
) -> None:
    """Train run ``run_id`` (already marked ``running`` by the runner) and record its events.

    Args:
        run_id: the run to train.
        database_url: the run store.
        runs_dir: the run's checkpoints go to ``runs_dir/<run_id>/``.
        heartbeat_interval_s: seconds between heartbeats.
        niceness: ``os.nice`` increment, so training yields the CPU to the API process.
        record_worker: store this process's pid and host on the run. The Ray backend sets it: only the
            worker knows which node and process Ray placed it in (the local runner records its children).
    """
    # Ctrl-C in the terminal of `rewardlab serve` reaches the whole process group: the service, not the
    # keyboard, decides what happens to its workers (it marks them interrupted and stops them).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if niceness:
        os.nice(niceness)
    # Before the torch import, so the service can name (and a user can kill) the worker at once.
    if record_worker and not _record_worker(database_url=database_url, run_id=run_id):
        logger.error("run %d is gone, or an earlier attempt of this task trained it", run_id)
        return
    import torch  # after the signal set-up: importing torch takes a second or two

    # Small networks on few cores: one thread is fastest, and workers must not fight over cores.
    torch.set_num_threads(1)

    engine = make_engine(database_url, pool_size=2)
    parent = multiprocessing.parent_process()
    heartbeat = Heartbeat(
        engine=engine,
        run_id=run_id,
        interval_s=heartbeat_interval_s,
        # A Ray worker has no multiprocessing parent to watch: Ray ends the tasks of a driver that died, and
        # the recorder stops at the next event once the run left ``running`` (cancelled, or ended by the
        # restarted service's reconciliation).
        orphaned=(lambda: not parent.is_alive()) if parent is not None else (lambda: False),
    )
    try:
        with Session(engine) as session:
            run = read_run(session=session, run_id=run_id)
            if run is None or run.status != "running":
                return
            resolved_config, request = run.resolved_config, train_config_fields(run)
            resume_from = run.resume_checkpoint
        try:
            config = stored_train_config(
                resolved_config=resolved_config,
                request=request,
                run_dir=str(Path(runs_dir) / str(run_id)),
            )
            # Here, not in the API: this process is the one that trains (on a Ray node, with its GPU).
            provenance = core.run_provenance(core.resolve_device(config.device))
        except ValueError as error:
            # Validated at submission, but a stored row from an older version, or a device this worker
            # lacks (a Ray node without the GPU asked for), may not be: core refuses either with ValueError.
            RunRecorder(engine=engine, run_id=run_id).mark(
                "failed", error=describe_exception(error)
            )
            return
        with Session(engine) as session, session.begin():
            set_provenance(session=session, run_id=run_id, provenance=provenance)
        heartbeat.start()
        train_and_record(engine=engine, run_id=run_id, config=config, resume_from=resume_from)
    finally:
        heartbeat.stop()
        engine.dispose()


def _record_worker(*, database_url: str, run_id: int) -> bool:
    """Store this process as the run's worker; False if an earlier worker already took the run.

    Ray may run a task again after its worker died although the runner asks for ``max_retries=0``: it
    retries a task its memory monitor killed under a separate out-of-memory retry budget. A second attempt
    would record the run's metrics twice.
    """
    engine = make_engine(database_url, pool_size=1)
    try:
        with Session(engine) as session, session.begin():
            run = read_run(session=session, run_id=run_id)
            if run is None or run.worker_pid is not None:
                return False
            set_worker_pid(session=session, run_id=run_id, pid=os.getpid(), host=this_host())
            return True
    finally:
        engine.dispose()
