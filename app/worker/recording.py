"""Writing one run's training events to the store, and a heartbeat thread: used by workers and the CLI."""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session

import core
from app.db.crud.queue import cancel_requested, record_heartbeat
from app.db.crud.recording import record_checkpoint, record_finished, record_metrics_many
from app.db.crud.runs import transition_run
from app.errors import describe_exception

logger = logging.getLogger(__name__)

EPISODE_REPORT_INTERVAL_S = 0.5
"""How often a recorded run reports episodes while it collects (core's EpisodesEnded): its first return is
on the dashboard within milliseconds of its start, not after its first PPO iteration; at the recorder's
flush interval, so it adds no transactions."""


class RunRecorder:
    """Records a run's events, one transaction per event (so a crash loses at most the event in flight)."""

    def __init__(self, *, engine: Engine, run_id: int) -> None:
        self.engine = engine
        self.run_id = run_id
        self._key_ids: dict[str, int] = {}
        self._summary: dict[str, Any] | None = None

    def record(self, event: core.Event) -> bool:
        """Store ``event``; returns True when training should stop (cancel requested, or the run is gone)."""
        return self.record_many([event])

    def record_many(self, events: Sequence[core.Event]) -> bool:
        """Store ``events`` in order, in one transaction; True when training should stop (see ``record``)."""
        try:
            with Session(self.engine) as session, session.begin():
                metrics: list[core.Metrics | core.EpisodesEnded] = []
                # Read in the same transaction as the writes, under the write lock: still true at its end.
                stop: bool | None = None
                for event in [*events, None]:
                    if isinstance(event, core.Metrics | core.EpisodesEnded):
                        metrics.append(event)
                        continue
                    if (
                        metrics
                    ):  # a run of Metrics and EpisodesEnded events: recorded together, in order
                        self._summary, stop = record_metrics_many(
                            session=session,
                            run_id=self.run_id,
                            events=metrics,
                            key_ids=self._key_ids,
                            summary=self._summary,
                        )
                        metrics = []
                    if isinstance(event, core.CheckpointSaved):
                        record_checkpoint(session=session, run_id=self.run_id, event=event)
                    elif isinstance(event, core.RunFinished):
                        record_finished(session=session, run_id=self.run_id, event=event)
                        return False
                if stop is None:
                    stop = cancel_requested(session=session, run_id=self.run_id)
                return stop
        except LookupError:  # the run was deleted meanwhile: nothing left to record for
            self._forget()
            return True
        except BaseException:  # whatever it was, the transaction rolled back: forget, re-raise
            self._forget()
            raise

    def _forget(self) -> None:
        # The transaction rolled back: keys it added do not exist, and the summary is the stored one again.
        self._key_ids.clear()
        self._summary = None

    def mark(self, status: str, *, error: str | None = None) -> bool:
        """Move the still-running run to a terminal status; False if it had already left ``running``."""
        with Session(self.engine) as session, session.begin():
            return transition_run(
                session=session,
                run_id=self.run_id,
                to=status,
                from_statuses=("running",),
                error=error,
            )


class BatchingRecorder:
    """Records a run's events in groups: one transaction per ``flush_interval_s`` rather than per event.

    A transaction costs the same few round trips however many events it holds (six on PostgreSQL, about
    5 ms with the work around them), so at rollouts of a few milliseconds a transaction per event slows
    training by a fifth; every half second it costs about 2% (``benchmarks/service_overhead.py``, which times
    this thread's writing directly). Half a second is also how often the dashboard's curves move, as in
    TensorBoard's or W&B's live views. Events are kept in order; the first one, checkpoints and the end are written at once (the
    dashboard sees a new run's first point without waiting); the rest wait at most ``flush_interval_s``,
    which is also how late a cancel is noticed and what a crash can lose (a resume repeats from the last
    checkpoint anyway). A writer thread was measured instead and was slower: its GIL hand-offs cost the
    training thread more than the round trips did.
    """

    def __init__(self, recorder: RunRecorder, *, flush_interval_s: float = 0.5) -> None:
        self.recorder = recorder
        self.flush_interval_s = flush_interval_s
        self._pending: list[core.Event] = []
        self._last_flush: float | None = None

    def submit(self, event: core.Event) -> bool:
        """Record ``event`` (now or with the next group); True when training should stop (see ``record``)."""
        self._pending.append(event)
        now = time.monotonic()
        if (
            self._last_flush is None
            or now - self._last_flush >= self.flush_interval_s
            or not isinstance(event, core.Metrics | core.EpisodesEnded)
        ):
            return self.flush()
        return False

    def flush(self) -> bool:
        """Write what is pending in one transaction; True when training should stop."""
        self._last_flush = time.monotonic()
        if not self._pending:
            return False
        events, self._pending = self._pending, []
        return self.recorder.record_many(events)


class Heartbeat(threading.Thread):
    """Writes the run's heartbeat every ``interval_s`` from a thread, so long iterations still show life.

    ``orphaned`` is polled at each beat; when it returns True (the service that launched this worker is
    gone) the run is marked ``interrupted`` and the process exits at once, so no worker trains unwatched.
    """

    def __init__(
        self,
        *,
        engine: Engine,
        run_id: int,
        interval_s: float,
        orphaned: Callable[[], bool] = lambda: False,
    ) -> None:
        super().__init__(name=f"rewardlab-heartbeat-{run_id}", daemon=True)
        self.engine = engine
        self.run_id = run_id
        self.interval_s = interval_s
        self.orphaned = orphaned
        self._stop_event = threading.Event()

    def run(self) -> None:
        while not self._stop_event.wait(self.interval_s):
            if self.orphaned():
                RunRecorder(engine=self.engine, run_id=self.run_id).mark(
                    "interrupted",
                    error="the service that started this worker exited while the run was training",
                )
                logger.warning("run %d: the service is gone; stopping its worker", self.run_id)
                os._exit(3)
            try:
                with Session(self.engine) as session, session.begin():
                    record_heartbeat(session=session, run_id=self.run_id)
            except SQLAlchemyError:  # the store locked or unreachable: the next beat may do
                logger.exception("run %d: heartbeat failed", self.run_id)

    def stop(self) -> None:
        self._stop_event.set()
        if self.is_alive() and threading.current_thread() is not self:
            self.join(timeout=5)


def train_and_record(
    *,
    engine: Engine,
    run_id: int,
    config: core.TrainConfig,
    on_event: Callable[[core.Event], None] | None = None,
    resume_from: str | None = None,
) -> str:
    """Run ``core.train(config)`` (from the checkpoint ``resume_from``, if given), recording every event
    through a :class:`BatchingRecorder`; returns the final status.

    ``finished`` after RunFinished; ``cancelled`` when a cancel was requested (the generator is closed, which
    stops core at the next event and releases its envs); ``failed`` with the error text when training or
    recording raised. KeyboardInterrupt is the caller's to handle (the generator is closed first).
    """
    recorder = RunRecorder(engine=engine, run_id=run_id)
    batches = BatchingRecorder(recorder)
    events = core.train(
        config, resume_from=resume_from, episode_report_interval_s=EPISODE_REPORT_INTERVAL_S
    )
    try:
        for event in events:
            if on_event is not None:
                on_event(event)
            if batches.submit(event):
                events.close()
                recorder.mark("cancelled")
                return "cancelled"
        if batches.flush():  # a generator that ended without RunFinished
            recorder.mark("cancelled")
            return "cancelled"
    except Exception as error:
        # Broad on purpose: whatever training or recording raised, the run must end as failed with the
        # reason rather than stay "running" with nobody training it.
        events.close()
        try:
            batches.flush()  # keep the points before the error
        except Exception:
            # It may fail for the same reason (the store is gone); the error to report is the first one.
            logger.exception("run %d: could not record its last points", run_id)
        logger.exception("run %d failed", run_id)
        recorder.mark("failed", error=describe_exception(error))
        return "failed"
    except BaseException:
        events.close()
        raise
    if recorder.mark("failed", error="training ended without a RunFinished event"):
        return "failed"
    return "finished"
