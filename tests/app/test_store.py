"""The store: SQLite pragmas and PostgreSQL session settings, several writer processes without "database is locked", schema upgrades.

This module imports no torch: the writer processes it spawns import it to find their target function.
"""

import multiprocessing

from sqlalchemy import (
    func,
    select,
    text,
    update,
)
from sqlalchemy.orm import Session

from app.db.engine import checkpoint_wal, make_engine, read_only
from app.db.models import Run, RunEvent, utc_now
from app.db.schema import upgrade_schema

WRITERS = 4
TRANSACTIONS_PER_WRITER = 40


def _write_concurrently(database_url: str, writer: int, barrier, results) -> None:
    """Read-then-write transactions racing the other writers; reports how many failed (should be none)."""
    engine = make_engine(database_url, pool_size=1)
    failures = 0
    barrier.wait()
    for i in range(TRANSACTIONS_PER_WRITER):
        try:
            with Session(engine) as session, session.begin():
                steps = session.scalar(select(Run.env_steps).where(Run.id == 1))
                session.add(RunEvent(run_id=1, kind="test", payload={"writer": writer, "i": i}))
                session.execute(update(Run).where(Run.id == 1).values(env_steps=steps + 1))
        except Exception:
            failures += 1
    engine.dispose()
    results.put(failures)


def _new_run(session):
    session.add(
        Run(
            id=1,
            status="running",
            env="CartPole-v1",
            method="ppo",
            helpers=[],
            total_steps=1,
            seed=1,
            config={},
            created_at=utc_now(),
            env_steps=0,
            summary={},
        )
    )


def test_connections_use_wal_foreign_keys_and_a_busy_timeout(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 's.db'}")
    with engine.connect() as connection:
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert connection.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert connection.execute(text("PRAGMA busy_timeout")).scalar() >= 10_000
    engine.dispose()


def test_postgresql_connections_carry_the_lock_timeout_and_keep_the_urls_options(postgres_server):
    # Set at connect, not per transaction: the write lock's wait is bounded without a round trip per BEGIN.
    url = postgres_server.create_database()
    for engine, statement_timeout in (
        (make_engine(url, pool_size=1), "0"),
        (make_engine(url + "?options=-c%20statement_timeout%3D5000", pool_size=1), "5s"),
    ):
        with engine.connect() as connection:
            assert connection.execute(text("SHOW lock_timeout")).scalar() == "1min"
            assert connection.execute(text("SHOW statement_timeout")).scalar() == statement_timeout
        engine.dispose()


def test_several_writer_processes_lose_no_transaction(tmp_path):
    url = f"sqlite:///{tmp_path / 'w.db'}"
    engine = make_engine(url)
    upgrade_schema(engine)
    with Session(engine) as session, session.begin():
        _new_run(session)
    context = multiprocessing.get_context("spawn")
    barrier, results = context.Barrier(WRITERS), context.Queue()
    writers = [
        context.Process(target=_write_concurrently, args=(url, w, barrier, results))
        for w in range(WRITERS)
    ]
    for process in writers:
        process.start()
    failures = [results.get(timeout=60) for _ in writers]
    for process in writers:
        process.join(timeout=10)
        assert process.exitcode == 0
    assert failures == [0] * WRITERS
    with Session(read_only(engine)) as session:
        assert session.scalar(select(Run.env_steps)) == WRITERS * TRANSACTIONS_PER_WRITER
        assert (
            session.scalar(select(func.count()).select_from(RunEvent))
            == WRITERS * TRANSACTIONS_PER_WRITER
        )
    checkpoint_wal(engine)
    engine.dispose()
