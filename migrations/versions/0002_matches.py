"""Record what each pair was trained with (given, estimated or no matches).

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13
"""
import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # Nullable: sequences trained before this revision simply have no record.
    with op.batch_alter_table("sequences") as batch:
        batch.add_column(sa.Column("matches", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("sequences") as batch:
        batch.drop_column("matches")
