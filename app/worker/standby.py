"""The body of a local worker process: import what training needs, wait for one run, train it, exit.

The local runner starts these ahead of time (``warm_workers``), so that a run posted to an idle service starts
training at once rather than after a fresh interpreter spent seconds importing torch. Each process still trains
at most one run: a crash, a leak or a stuck CUDA context stays with that run, and the runner starts a fresh
process for the next one.
"""

from __future__ import annotations

import os
import signal
from multiprocessing.connection import Connection
from typing import Any


def preload() -> None:
    """Import and touch what every run needs, so that its first iteration pays none of it."""
    import torch

    import app.worker.job  # noqa: F401  (the project: core, sqlalchemy, the recorder)
    import core

    torch.set_num_threads(1)
    # The first optimiser step imports torch._dynamo (torch.optim does it lazily): about 1.7 s on 2 cores.
    parameter = torch.zeros(1, requires_grad=True)
    parameter.sum().backward()
    torch.optim.Adam([parameter], foreach=True).step()
    core.git_commit()  # cached per process; the commit whose code this process imported
    for env_id in ("CartPole-v1", "Hopper-v5"):
        # Registers and imports the env's modules (mujoco for Hopper); describe_env caches per process.
        core.describe_env(env_id)


def standby_main(jobs: Connection, niceness: int, *, ahead: bool) -> None:
    """Train the run whose :func:`~app.worker.job.run_job` arguments arrive on ``jobs``.

    ``ahead``: the process was started before there was a run for it, so it preloads while it waits. A
    process started for a waiting run imports only what that run needs, as soon as it has it. Ends without
    training when ``jobs`` is closed first (the service shut down or no longer needs it).
    """
    # As in run_job: Ctrl-C in the service's terminal reaches the whole process group; the service decides.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if niceness:
        os.nice(
            niceness
        )  # the imports too: they must not slow the API or the runs already training
    if ahead:
        preload()
    try:
        job: dict[str, Any] | None = jobs.recv()
    except EOFError:
        return
    finally:
        jobs.close()
    if job is None:
        return
    from app.worker.job import run_job

    run_job(**job, niceness=0)  # niced above already
