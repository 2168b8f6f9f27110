"""sharded jobs: a job may be a part (a shard) of a parent job

Revision ID: 0009_sharded_jobs
Revises: 0008_slot_aisle_index
Create Date: 2026-12-17

Two nullable columns: ``jobs.parent_pk`` (existing jobs have no parent and keep working as before)
and ``jobs.context`` (what a parent computed once for its children).
The new state ``waiting`` needs no schema change (``state`` is a plain string column).
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

# revision identifiers, used by Alembic.
revision: str = "0009_sharded_jobs"
down_revision: str | Sequence[str] | None = "0008_slot_aisle_index"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("parent_pk", sa.Integer(), nullable=True))
        batch_op.add_column(
            sa.Column(
                "context",
                sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql"),
                nullable=True,
            )
        )
        batch_op.create_index(batch_op.f("ix_jobs_parent_pk"), ["parent_pk"], unique=False)
        batch_op.create_foreign_key(
            batch_op.f("fk_jobs_parent_pk_jobs"), "jobs", ["parent_pk"], ["id"], ondelete="CASCADE"
        )


def downgrade() -> None:
    # a waiting parent cannot be represented any more: its shards are dropped with the column
    op.execute("DELETE FROM jobs WHERE parent_pk IS NOT NULL")
    op.execute("UPDATE jobs SET state = 'queued' WHERE state = 'waiting'")
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("fk_jobs_parent_pk_jobs"), type_="foreignkey")
        batch_op.drop_index(batch_op.f("ix_jobs_parent_pk"))
        batch_op.drop_column("context")
        batch_op.drop_column("parent_pk")
