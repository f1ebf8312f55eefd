"""Statements sent to the DBAPI driver directly, for the paths too hot for SQLAlchemy's result machinery.

Every statement is still built and compiled by SQLAlchemy for the connection's dialect, so nothing here is
one database's SQL; what is skipped is SQLAlchemy's per-row work (Row objects, parameter processing), which
on the recording path and on the 100k-point reads of metric series costs more than the driver itself.
"""

from __future__ import annotations

from typing import Any, cast

from sqlalchemy import Table, bindparam, func, select
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import Session
from sqlalchemy.sql import ClauseElement
from sqlalchemy.sql.compiler import SQLCompiler

from app.db.models import EpisodePoint, MetricPoint, Run, RunEvent

# Core tables of the models, for the statements on the hot paths (SQLAlchemy Core skips the ORM's unit of work).
RUNS = cast(Table, Run.__table__)
METRIC_POINTS = cast(Table, MetricPoint.__table__)
EPISODE_POINTS = cast(Table, EpisodePoint.__table__)
RUN_EVENTS = cast(Table, RunEvent.__table__)

_RUNS_VERSION = select(
    select(func.max(RunEvent.id)).scalar_subquery(),
    select(func.max(Run.heartbeat_at)).where(Run.status == "running").scalar_subquery(),
)


_RUNS_VERSION_SQL: dict[str, tuple[str, Any]] = {}


def runs_version(*, dbapi_connection: Any, dialect: Dialect) -> tuple[Any, ...]:
    """Changes whenever anything a run listing shows changes.

    Every such write appends an event, except heartbeats, which move the newest heartbeat of the running
    runs; so a listing's ``heartbeat_at`` of one run may lag by up to one heartbeat interval of another
    (``GET /api/runs/{id}`` is always exact).

    It is read on every poll of the list, so it runs as one statement on the driver's connection: no
    SQLAlchemy Row, and on SQLite no BEGIN and ROLLBACK around it. Pass the connection of an open session
    to read it in that session's snapshot.
    """
    compiled = _RUNS_VERSION_SQL.get(dialect.name)
    if compiled is None:  # its parameters are constants, so text and arguments are compiled once
        compiled = _RUNS_VERSION_SQL[dialect.name] = _compiled(_RUNS_VERSION, dialect)
    sql, args = compiled
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute(sql, args)
        return tuple(cursor.fetchone())
    finally:
        cursor.close()


def _compiled(statement: ClauseElement, dialect: Dialect) -> tuple[str, Any]:
    """SQL text and driver parameters of ``statement`` for ``dialect``."""
    compiled = cast(
        SQLCompiler,
        statement.compile(dialect=dialect, compile_kwargs={"render_postcompile": True}),
    )
    params = compiled.construct_params() or {}
    if compiled.positional:
        return str(compiled), tuple(params[name] for name in compiled.positiontup or ())
    return str(compiled), params


def fetch_tuples(session: Session, statement: ClauseElement) -> list[tuple[Any, ...]]:
    """All rows of ``statement`` as plain DBAPI tuples.

    For the 100k-point reads of metric series, building SQLAlchemy Row objects costs twice the fetch itself.
    The statement is still compiled by SQLAlchemy for the session's dialect, so nothing here is SQLite's.
    """
    connection = session.connection()
    sql, args = _compiled(statement, connection.dialect)
    cursor = connection.connection.dbapi_connection.cursor()  # type: ignore[union-attr]  # a live connection
    try:
        cursor.execute(sql, args)
        return list(cursor.fetchall())
    finally:
        cursor.close()


_INSERT_SQL: dict[tuple[Any, ...], tuple[str, tuple[str, ...] | None]] = {}
"""Compiled INSERTs by (table, dialect) and, for ``unnest``, the column names."""


def insert_many(session: Session, table: Table, rows: list[dict[str, Any]]) -> None:
    """``INSERT`` rows through the driver's ``executemany``: SQLAlchemy's own executemany spends more time
    preparing each row's parameters than the driver spends inserting it. The SQL is SQLAlchemy's, compiled
    once per table and dialect."""
    connection = session.connection()
    dialect = connection.dialect
    if dialect.name == "postgresql":
        insert_unnest(connection, table, rows)
        return
    compiled = _INSERT_SQL.get((table.name, dialect.name))
    if compiled is None:
        statement = table.insert().values({name: bindparam(name) for name in rows[0]})
        sql_compiler = statement.compile(dialect=dialect)
        order = tuple(sql_compiler.positiontup or ()) if sql_compiler.positional else None
        compiled = _INSERT_SQL[(table.name, dialect.name)] = (str(sql_compiler), order)
    sql, order = compiled
    parameters = [tuple(row[name] for name in order) for row in rows] if order is not None else rows
    cursor = connection.connection.dbapi_connection.cursor()  # type: ignore[union-attr]  # a live connection
    try:
        cursor.executemany(sql, parameters)
    finally:
        cursor.close()


def insert_unnest(connection: Any, table: Table, rows: list[dict[str, Any]]) -> None:
    """PostgreSQL: ``INSERT ... SELECT * FROM unnest(array, array, ...)``, one statement with one array per
    column. psycopg's executemany sends one INSERT per row (pipelined, but the server still runs each): at a
    few hundred rows per flush that is most of the recording's cost. Numeric columns go as array literals
    (``{1,2,3}``) built with ``str.join``: psycopg's list dumper adapts each element in Python, which cost
    more than the server's insert."""
    names = list(rows[0])
    key = (table.name, "postgresql-unnest", tuple(names))
    compiled = _INSERT_SQL.get(key)
    if compiled is None:
        dialect = connection.dialect
        types = [table.c[name].type.compile(dialect=dialect) for name in names]
        sql = (
            f"INSERT INTO {table.name} ({', '.join(names)}) SELECT * FROM unnest("
            + ", ".join(f"%s::{type_}[]" for type_ in types)
            + ")"
        )
        compiled = _INSERT_SQL[key] = (sql, tuple(names))
    sql, order = compiled
    assert order is not None
    columns = [_array_literal(table.c[name], [row[name] for row in rows]) for name in order]
    cursor = connection.connection.dbapi_connection.cursor()
    try:
        cursor.execute(sql, columns)
    finally:
        cursor.close()


def _array_literal(column: Any, values: list[Any]) -> Any:
    """A PostgreSQL array literal for a numeric column's values (``repr`` keeps every float's exact value);
    other columns' values are left to psycopg. NULLs are spelled out as the literal requires."""
    python_type = _python_type(column)
    if python_type is float:
        return "{" + ",".join("NULL" if v is None else repr(float(v)) for v in values) + "}"
    if python_type is int:
        return "{" + ",".join("NULL" if v is None else str(int(v)) for v in values) + "}"
    return values


def _python_type(column: Any) -> type | None:
    try:
        return cast(type, column.type.python_type)
    except NotImplementedError:
        return None
