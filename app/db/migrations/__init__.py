"""Alembic migrations of the run store; :func:`app.db.schema.upgrade_schema` runs them at every start."""
