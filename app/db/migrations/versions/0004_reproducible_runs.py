"""Reproducible runs: every run's whole resolved config, and what trained it (versions, git commit, device).

Revision ID: 0004
Revises: 0003
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("runs", sa.Column("resolved_config", sa.JSON))
    op.add_column("runs", sa.Column("provenance", sa.JSON))


def downgrade() -> None:
    op.drop_column("runs", "provenance")
    op.drop_column("runs", "resolved_config")
