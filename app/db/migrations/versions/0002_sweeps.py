"""Sweeps: a grid of runs submitted together; each run may belong to one, at one point of its grid.

Also drops ``schema_info``, the version table of the pre-migration store (``alembic_version`` replaces it).

Revision ID: 0002
Revises: 0001
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "sweeps",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("name", sa.String(64), nullable=False),
        sa.Column("spec", sa.JSON, nullable=False),
        sa.Column("axes", sa.JSON, nullable=False),
        sa.Column("created_at", sa.DateTime, nullable=False),
        sa.Column("cancelled_at", sa.DateTime),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_sweeps_created_at", "sweeps", ["created_at"])
    if op.get_bind().dialect.name == "sqlite":
        # SQLite adds a nullable column with a REFERENCES clause in place; Alembic would want batch mode
        # (a table copy), which env.py rules out.
        op.execute(
            "ALTER TABLE runs ADD COLUMN sweep_id INTEGER "
            "CONSTRAINT fk_runs_sweep_id REFERENCES sweeps (id) ON DELETE SET NULL"
        )
    else:
        op.add_column(
            "runs",
            sa.Column(
                "sweep_id",
                sa.Integer,
                sa.ForeignKey("sweeps.id", name="fk_runs_sweep_id", ondelete="SET NULL"),
            ),
        )
    op.add_column("runs", sa.Column("sweep_point", sa.JSON))
    op.create_index("ix_runs_sweep_id", "runs", ["sweep_id"])
    op.drop_table("schema_info")


def downgrade() -> None:
    op.create_table(
        "schema_info",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("version", sa.Integer, nullable=False),
    )
    op.execute("INSERT INTO schema_info (id, version) VALUES (1, 1)")
    op.drop_index("ix_runs_sweep_id", "runs")
    op.drop_column("runs", "sweep_point")
    if op.get_bind().dialect.name != "sqlite":
        op.drop_constraint("fk_runs_sweep_id", "runs", type_="foreignkey")
    op.drop_column(
        "runs", "sweep_id"
    )  # SQLite 3.35+ drops a column that only references another table
    op.drop_index("ix_sweeps_created_at", "sweeps")
    op.drop_table("sweeps")
