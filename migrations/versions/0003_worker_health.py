"""Worker health beside liveness: a stalled pool and the reaper's errors.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15
"""
import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("workers") as batch:
        batch.add_column(sa.Column("stalled_since", sa.DateTime(), nullable=True))
        batch.add_column(sa.Column("reaper_errors", sa.Integer(), nullable=False,
                                   server_default="0"))
        batch.add_column(sa.Column("last_error", sa.Text(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("workers") as batch:
        batch.drop_column("last_error")
        batch.drop_column("reaper_errors")
        batch.drop_column("stalled_since")
