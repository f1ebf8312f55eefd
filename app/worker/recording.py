"""Writing one run's training events to the store, and a heartbeat thread: used by workers and the CLI."""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import threading
from collections.abc import Callable, Sequence
from typing import Any, cast

from sqlalchemy import Engine
from sqlalchemy.orm import Session

import core
from app.db import crud

logger = logging.getLogger(__name__)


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
                for event in events:
                    if isinstance(event, core.Metrics):
                        self._summary = crud.record_metrics(
                            session=session,
                            run_id=self.run_id,
                            event=event,
                            key_ids=self._key_ids,
                            summary=self._summary,
                        )
                    elif isinstance(event, core.CheckpointSaved):
                        crud.record_checkpoint(session=session, run_id=self.run_id, event=event)
                    elif isinstance(event, core.RunFinished):
                        crud.record_finished(session=session, run_id=self.run_id, event=event)
                        return False
                # Read in the same transaction as the write, under the write lock.
                return crud.cancel_requested(session=session, run_id=self.run_id)
        except LookupError:  # the run was deleted meanwhile: nothing left to record for
            self._forget()
            return True
        except Exception:
            self._forget()
            raise

    def _forget(self) -> None:
        # The transaction rolled back: keys it added do not exist, and the summary is the stored one again.
        self._key_ids.clear()
        self._summary = None

    def mark(self, status: str, *, error: str | None = None) -> bool:
        """Move the still-running run to a terminal status; False if it had already left ``running``."""
        with Session(self.engine) as session, session.begin():
            return crud.transition_run(
                session=session,
                run_id=self.run_id,
                to=status,
                from_statuses=("running",),
                error=error,
            )


_CLOSE = object()
"""Queued by ``BackgroundRecorder.close``: write what came before, then stop."""


class BackgroundRecorder:
    """Records a run's events from a writer thread, so training never waits on the store's round trips.

    Events that arrive while a transaction commits are written together in the next one (a group commit): on
    PostgreSQL, where one event's transaction is about seven round trips, training would otherwise wait for
    each. The order of events is kept; at most ``max_pending`` wait (then ``submit`` blocks, so a slow store
    slows training rather than filling memory), and a crash loses at most those.
    """

    MAX_BATCH = 64

    def __init__(self, recorder: RunRecorder, *, max_pending: int = 256) -> None:
        self.recorder = recorder
        self._queue: queue.Queue[object] = queue.Queue(maxsize=max_pending)
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(
            target=self._write, name=f"rewardlab-recorder-{recorder.run_id}", daemon=True
        )
        self._thread.start()

    def submit(self, event: core.Event) -> bool:
        """Queue ``event``; True once a commit saw that training should stop (cancelled, or run deleted).

        Raises:
            Exception: what recording an earlier event raised.
        """
        self._raise_error()
        self._queue.put(event)
        return self._stop.is_set()

    def close(self) -> bool:
        """Write everything queued and stop the thread; whether training should have stopped (see submit)."""
        self._queue.put(_CLOSE)
        self._thread.join()
        self._raise_error()
        return self._stop.is_set()

    def _raise_error(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def _write(self) -> None:
        while True:
            batch = [self._queue.get()]
            while batch[-1] is not _CLOSE and len(batch) < self.MAX_BATCH:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            events = [cast(core.Event, item) for item in batch if item is not _CLOSE]
            # After a stop or an error, nothing more is written: the trainer stops at its next event.
            if events and not self._stop.is_set() and self._error is None:
                try:
                    if self.recorder.record_many(events):
                        self._stop.set()
                except Exception as error:
                    self._error = error
            if batch[-1] is _CLOSE:
                return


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
                    crud.record_heartbeat(session=session, run_id=self.run_id)
            except Exception:  # a missed beat is not fatal; the next one may succeed
                logger.exception("run %d: heartbeat failed", self.run_id)

    def stop(self) -> None:
        self._stop_event.set()
        if self.is_alive() and threading.current_thread() is not self:
            self.join(timeout=5)


def describe_exception(error: BaseException) -> str:
    """One line for ``runs.error``: the exception type and message."""
    text = str(error).strip() or "(no message)"
    return f"{type(error).__name__}: {text}"


def train_and_record(
    *,
    engine: Engine,
    run_id: int,
    config: core.TrainConfig,
    on_event: Callable[[core.Event], None] | None = None,
    resume_from: str | None = None,
) -> str:
    """Run ``core.train(config)`` (from the checkpoint ``resume_from``, if given), recording every event
    from a :class:`BackgroundRecorder`; returns the final status.

    ``finished`` after RunFinished; ``cancelled`` when a cancel was requested (the generator is closed, which
    stops core at the next event and releases its envs); ``failed`` with the error text when training or
    recording raised. KeyboardInterrupt is the caller's to handle (the generator is closed first).
    """
    recorder = RunRecorder(engine=engine, run_id=run_id)
    writer = BackgroundRecorder(recorder)
    events = core.train(config, resume_from=resume_from)
    try:
        stop = False
        for event in events:
            if on_event is not None:
                on_event(event)
            if writer.submit(event):
                stop = True
                break
        events.close()
        if writer.close() or stop:
            recorder.mark("cancelled")
            return "cancelled"
    except Exception as error:
        events.close()
        with contextlib.suppress(Exception):  # the error being reported is the first one
            writer.close()
        logger.exception("run %d failed", run_id)
        recorder.mark("failed", error=describe_exception(error))
        return "failed"
    except BaseException:
        events.close()
        raise
    if recorder.mark("failed", error="training ended without a RunFinished event"):
        return "failed"
    return "finished"
