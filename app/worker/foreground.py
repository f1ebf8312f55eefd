"""A run trained in the foreground by ``rewardlab train``, recorded in the store exactly as a worker's run.

It shows in the dashboard like any run (``source: "cli"``), heartbeats from a thread, and stops when it is
cancelled from the service. If the process dies, the service's sweep marks the run failed (its pid is gone).
"""

from __future__ import annotations

import dataclasses
import os

from sqlalchemy import Engine
from sqlalchemy.orm import Session

import core
from app.db.crud.runs import NewRun, config_as_json, create_run
from app.db.engine import checkpoint_wal, make_engine
from app.db.schema import upgrade_schema
from app.worker.recording import Heartbeat, RunRecorder
from app.worker.recovery import this_host


class ForegroundRun:
    """The store's record of one ``rewardlab train`` run."""

    def __init__(self, *, engine: Engine, run_id: int, database: str, heartbeat: Heartbeat) -> None:
        self.engine = engine
        self.run_id = run_id
        self.database = database
        self._recorder = RunRecorder(engine=engine, run_id=run_id)
        self._heartbeat = heartbeat

    @classmethod
    def open(
        cls,
        *,
        database_url: str,
        config: core.TrainConfig,
        heartbeat_interval_s: float,
        tags: list[str] | None = None,
        notes: str = "",
    ) -> ForegroundRun:
        """Create the store if needed and insert the run as ``running`` in this process."""
        engine = make_engine(database_url, pool_size=2)
        try:
            upgrade_schema(engine)
            with Session(engine) as session, session.begin():
                run = create_run(
                    session=session,
                    run=NewRun(
                        env=config.env_id,
                        method=config.method,
                        helpers=[
                            {"name": h.name, "expression": h.expression} for h in config.helpers
                        ],
                        total_steps=config.total_steps,
                        seed=config.seed,
                        delay=config.delay,
                        config=config_as_json(config),
                        resolved_config=core.config_to_dict(
                            dataclasses.replace(config, run_dir=None)
                        ),
                        provenance=core.run_provenance(core.resolve_device(config.device)),
                        tags=tags if tags is not None else ["cli"],
                        notes=notes,
                        status="running",
                        source="cli",
                        worker_pid=os.getpid(),
                        worker_host=this_host(),
                        run_dir=config.run_dir,
                        owns_run_dir=False,
                    ),
                )
                run_id = run.id
        except BaseException:  # not opened after all: release the engine, re-raise
            engine.dispose()
            raise
        heartbeat = Heartbeat(engine=engine, run_id=run_id, interval_s=heartbeat_interval_s)
        heartbeat.start()
        return cls(
            engine=engine,
            run_id=run_id,
            database=engine.url.render_as_string(),
            heartbeat=heartbeat,
        )

    def record(self, event: core.Event) -> bool:
        """Store ``event``; True when the run was cancelled from the service."""
        return self._recorder.record(event)

    def end(self, status: str, *, error: str | None = None) -> None:
        self._recorder.mark(status, error=error)

    def close(self) -> None:
        self._heartbeat.stop()
        checkpoint_wal(self.engine)
        self.engine.dispose()
