"""Resuming runs: the checkpoint a queued run continues from, and how often the run was resumed.

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("runs", sa.Column("resume_checkpoint", sa.Text))
    op.add_column(
        "runs", sa.Column("resumes", sa.Integer, nullable=False, server_default=sa.text("0"))
    )


def downgrade() -> None:
    op.drop_column("runs", "resumes")
    op.drop_column("runs", "resume_checkpoint")
