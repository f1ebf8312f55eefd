"""Alembic's environment: runs the migrations on the connection that ``upgrade_schema`` hands it.

The service migrates at start, inside its own transaction (see :mod:`app.db.schema`); this file only binds
that connection. Run from the command line (``alembic revision --autogenerate -m ...`` with the repository's
alembic.ini), it opens ``REWARDLAB_DATABASE_URL`` (or ``sqlite:///experiments.db``) instead.

No batch mode on SQLite: batch operations copy a table and drop the original, and with foreign keys on, the
drop of ``runs`` would cascade-delete every metric point. Migrations here use only what SQLite's ALTER TABLE
does in place (add a column, create or drop a table or index).
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection

from app.db.models import Base


def _run(connection: Connection) -> None:
    context.configure(connection=connection, target_metadata=Base.metadata, compare_type=True)
    with context.begin_transaction():
        context.run_migrations()


def _main() -> None:
    connection = context.config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    from app.config import get_settings
    from app.db.engine import make_engine

    engine = make_engine(get_settings().database_url, pool_size=1)
    try:
        with engine.begin() as own_connection:
            _run(own_connection)
    finally:
        engine.dispose()


_main()
