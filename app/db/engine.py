"""``make_engine(url)``: one SQLAlchemy engine per process, with SQLite made safe for several writer processes.

SQLite is used by the API process and by every worker process at once. Three things make that reliable:

* ``journal_mode=WAL``: readers never block the writer, and the writer never blocks readers.
* ``BEGIN IMMEDIATE`` for write transactions (SQLAlchemy's documented pysqlite recipe: take transaction control
  away from the driver, then emit BEGIN ourselves). A plain deferred BEGIN takes the write lock only at the first
  write; if another process wrote in between, SQLite cannot wait and fails at once with "database is locked",
  whatever the busy timeout. IMMEDIATE takes the lock up front, so a writer waits its turn (up to the busy
  timeout) instead. Sessions that only read use :func:`read_only` and keep the deferred BEGIN, so dashboards
  never queue behind the writers.
* ``wal_autocheckpoint=0`` on every connection: SQLite before 3.51.3 has a rare WAL-reset corruption race
  between two checkpoints and a commit from different connections. Only one connection at a time checkpoints:
  :func:`checkpoint_wal`, called by the service's scheduler thread (and by ``rewardlab train`` when it ends).

On PostgreSQL the same two kinds of session get the same guarantees, from the server's own means:

* Writers take turns: every transaction of a writing session first takes one transaction-scoped advisory lock,
  :data:`POSTGRES_WRITE_LOCK_KEY` (PostgreSQL's BEGIN IMMEDIATE). Besides giving crud the serialised writers
  it was written for, this keeps the SSE event ids in commit order: ``run_events.id`` comes from a sequence,
  and two concurrent writers could otherwise commit ids 11 then 10, so that a stream that had read 11 would
  never send 10. The lock is released only after the commit is visible, so the next writer's ids are always
  larger than every id a reader can already see. A lock taken first in every writer cannot deadlock with
  row locks, as one taken in the middle of a transaction could.
* Readers see one snapshot (``REPEATABLE READ, READ ONLY``), as a SQLite read transaction does; under the
  default READ COMMITTED every statement would see newer commits than the one before (a metric key added
  between reading the keys and reading the points), and a read-only session cannot insert an event without
  the lock by mistake.

None of this changes the SQL: crud issues the same statements on both.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url

SQLITE_BUSY_TIMEOUT_MS = 60_000
"""How long a writer waits for the write lock before giving up; transactions here last milliseconds (the
same on PostgreSQL, as every connection's ``lock_timeout``)."""
POSTGRES_CONNECT_TIMEOUT_S = 10
"""How long to wait for a PostgreSQL server to answer a new connection (libpq waits forever by default)."""
BEGIN_MODE_OPTION = "rewardlab_sqlite_begin"
"""Execution option naming the kind of transaction a connection begins: ``DEFERRED`` (read-only) or, by
default, a writer's (``BEGIN IMMEDIATE`` on SQLite, the write lock on PostgreSQL)."""
POSTGRES_WRITE_LOCK_KEY = 0x524C5752  # "RLWR"
"""``pg_advisory_xact_lock`` key that every writing transaction on PostgreSQL takes first (the write lock)."""


def make_engine(database_url: str, *, pool_size: int = 20) -> Engine:
    """An engine for ``database_url``; on SQLite with WAL, foreign keys, a busy timeout and BEGIN IMMEDIATE;
    on PostgreSQL with the write lock and snapshot readers (see the module docstring).

    Build a new one in every process (an engine's pooled connections must not cross a fork or a spawn).

    Args:
        database_url: SQLAlchemy URL, e.g. ``sqlite:///experiments.db`` or ``postgresql+psycopg://...``.
        pool_size: connections kept open; the API serves many concurrent readers.
    """
    url = make_url(database_url)
    if url.get_backend_name() == "postgresql":
        # Every connection is a server process here: the API's 20 + 20 match its thread pool (40 requests
        # at once), a worker's 2 + 2 its recorder and heartbeat; the server's default max_connections is 100.
        # A server connection can be closed under the pool (a restarted server, an idle timeout): pre-ping
        # replaces it at checkout instead of failing the request.
        connect_args: dict[str, Any] = {}
        if "connect_timeout" not in url.query:
            connect_args["connect_timeout"] = POSTGRES_CONNECT_TIMEOUT_S
        # lock_timeout for the whole session, sent with the connection's startup packet (no round trip): a
        # writer gives up after the same wait as on SQLite rather than hanging behind a stuck one.
        options = url.query.get("options", "")
        options = options if isinstance(options, str) else " ".join(options)
        if "lock_timeout" not in options:
            connect_args["options"] = f"{options} -c lock_timeout={SQLITE_BUSY_TIMEOUT_MS}".strip()
        engine = create_engine(
            url,
            connect_args=connect_args,
            pool_size=pool_size,
            max_overflow=pool_size,
            pool_pre_ping=True,
        )
        _install_postgresql_listeners(engine)
        return engine
    if url.get_backend_name() != "sqlite":
        raise ValueError(
            f"unsupported run store {url.get_backend_name()!r}: use sqlite:///path or postgresql+psycopg://..."
        )
    if url.database in (None, "", ":memory:"):
        raise ValueError(
            "the run store must be a SQLite file (worker processes open it too), not an in-memory database"
        )
    engine = create_engine(
        url,
        connect_args={"check_same_thread": False, "timeout": SQLITE_BUSY_TIMEOUT_MS / 1000},
        pool_size=pool_size,
        max_overflow=pool_size,
    )
    _install_sqlite_listeners(engine)
    return engine


def read_only(engine: Engine) -> Engine:
    """The same engine and pool for sessions that never write: a plain (deferred) BEGIN on SQLite, a
    ``REPEATABLE READ, READ ONLY`` transaction without the write lock on PostgreSQL."""
    return engine.execution_options(**{BEGIN_MODE_OPTION: "DEFERRED"})


def _install_sqlite_listeners(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _connection_record: Any) -> None:
        # Stop pysqlite from issuing its own BEGIN (and from committing before DDL); "begin" below does it.
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        try:
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
            # NORMAL is durable across process crashes in WAL mode; only a power loss can drop the last commits.
            cursor.execute("PRAGMA synchronous=NORMAL")
            cursor.execute("PRAGMA wal_autocheckpoint=0")
        finally:
            cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Any) -> None:
        mode = connection.get_execution_options().get(BEGIN_MODE_OPTION, "IMMEDIATE")
        connection.exec_driver_sql("BEGIN" if mode == "DEFERRED" else "BEGIN IMMEDIATE")


def _install_postgresql_listeners(engine: Engine) -> None:
    @event.listens_for(engine, "begin")
    def _on_begin(connection: Any) -> None:
        # The first statement of the transaction (the driver emits BEGIN itself just before it).
        if connection.get_execution_options().get(BEGIN_MODE_OPTION) == "DEFERRED":
            connection.exec_driver_sql("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ, READ ONLY")
        else:
            # The session's lock_timeout (set at connect) bounds this wait.
            connection.exec_driver_sql(f"SELECT pg_advisory_xact_lock({POSTGRES_WRITE_LOCK_KEY})")


def checkpoint_wal(engine: Engine) -> None:
    """Copy the SQLite write-ahead log back into the database file (PASSIVE: never waits for anyone).

    A no-op on other databases. Call it from one place at a time (see the module docstring).
    """
    if engine.dialect.name != "sqlite":
        return
    # Outside any transaction: a checkpoint cannot run inside one, and the pooled connection is in autocommit
    # mode at the driver level (see _on_connect).
    connection = engine.raw_connection()
    try:
        connection.cursor().execute("PRAGMA wal_checkpoint(PASSIVE)")
    finally:
        connection.close()
