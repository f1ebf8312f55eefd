"""``upgrade_schema(engine)``: bring the run store to the newest schema, at every start of the service and of
``rewardlab train``.

Schema versions are Alembic revisions (``app/db/migrations/versions``), the same on SQLite and PostgreSQL. A
new database gets every revision; one made by a RewardLab from before migrations (it has ``schema_info``
instead of ``alembic_version``) is stamped with ``0001``, the schema that version made, and upgraded from
there, in place, keeping its runs.

Several processes may start at once on one store (the service, a ``rewardlab train``): the whole upgrade runs
in one transaction that first takes the store's write lock (``BEGIN IMMEDIATE`` on SQLite, the advisory
write lock on PostgreSQL: see :mod:`app.db.engine`), so one of them migrates and the others then find nothing to do. DDL is transactional on both
engines, so a failed migration leaves the store as it was.
"""

from __future__ import annotations

import logging
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, Engine, inspect, text

logger = logging.getLogger(__name__)

MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"
PRE_MIGRATION_REVISION = "0001"
"""The revision that equals the schema of the last version before migrations (``schema_info`` version 1)."""


class SchemaError(RuntimeError):
    """The store cannot be upgraded (made by a newer RewardLab, or not a RewardLab store)."""


def alembic_config(connection: Connection | None = None) -> Config:
    """Alembic's configuration for the migrations shipped in the package, bound to ``connection``."""
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    if connection is not None:
        config.attributes["connection"] = connection
    return config


def head_revision() -> str:
    """The newest revision: what :func:`upgrade_schema` brings every store to."""
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    assert head is not None  # the package ships at least one revision
    return head


def current_revision(connection: Connection) -> str | None:
    """The store's revision, or None for a store that Alembic has not stamped."""
    return MigrationContext.configure(connection).get_current_revision()


def upgrade_schema(engine: Engine) -> str:
    """Run the pending migrations (stamping a pre-migration store first); returns the revision reached.

    Raises:
        SchemaError: the store is newer than this RewardLab, or has tables but is not a RewardLab store.
    """
    with engine.begin() as connection:
        config = alembic_config(connection)
        scripts = ScriptDirectory.from_config(config)
        head = scripts.get_current_head()
        assert head is not None  # the package ships at least one revision
        revision = current_revision(connection)
        if revision is None and _is_pre_migration_store(connection):
            logger.info("stamping a run store from before migrations as revision 0001")
            command.stamp(config, PRE_MIGRATION_REVISION)
            revision = PRE_MIGRATION_REVISION
        known = {script.revision for script in scripts.walk_revisions()}
        if revision is not None and revision not in known:
            raise SchemaError(
                f"the run store is at schema revision {revision!r}, which this RewardLab does not know "
                f"(its newest is {head!r}): it was made by a newer version; upgrade RewardLab"
            )
        if revision != head:
            logger.info("upgrading the run store from revision %s to %s", revision, head)
            command.upgrade(config, "head")
    return head


def _is_pre_migration_store(connection: Connection) -> bool:
    tables = set(inspect(connection).get_table_names())
    if not tables:
        return False
    if "schema_info" not in tables or "runs" not in tables:
        raise SchemaError(
            "the database has tables but no RewardLab schema version (neither alembic_version nor "
            f"schema_info): {', '.join(sorted(tables))}; point RewardLab at a new or a RewardLab store"
        )
    version = connection.execute(text("SELECT version FROM schema_info WHERE id = 1")).scalar()
    if version != 1:
        raise SchemaError(f"unknown pre-migration schema version {version!r} (expected 1)")
    return True
