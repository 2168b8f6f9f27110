"""slot coverage: per pass and slot, covered or not, and the reads around it

Revision ID: 0007_slot_coverage
Revises: 0006_epc_gs1
Create Date: 2026-12-17

Passes localized before this revision have no rows: ``shelfscan coverage compute`` decides their
coverage from their stored reads (while retention has not pruned them), and the inventory's
"missing" reads a pass without rows as "coverage not known" (docs/service.md, "Coverage").
"""

from collections.abc import Sequence

import shelfscan.db.base
import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

# revision identifiers, used by Alembic.
revision: str = "0007_slot_coverage"
down_revision: str | Sequence[str] | None = "0006_epc_gs1"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "slot_coverage",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("pass_pk", sa.Integer(), nullable=False),
        sa.Column("slot_pk", sa.Integer(), nullable=False),
        sa.Column("covered", sa.Boolean(), nullable=False),
        sa.Column("suspicious", sa.Boolean(), nullable=False),
        sa.Column("poses_in_beam", sa.Integer(), nullable=False),
        sa.Column("nearest_range_m", sa.Float(), nullable=True),
        sa.Column("nearest_off_axis_deg", sa.Float(), nullable=True),
        sa.Column(
            "reads_per_tag",
            sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql"),
            nullable=False,
        ),
        sa.Column("tags_read", sa.Integer(), nullable=False),
        sa.Column("neighbour_slots", sa.Integer(), nullable=False),
        sa.Column("neighbour_tags", sa.Integer(), nullable=False),
        sa.Column("neighbour_tags_read", sa.Integer(), nullable=False),
        sa.Column("reference_tags", sa.Integer(), nullable=False),
        sa.Column("reference_tags_read", sa.Integer(), nullable=False),
        sa.Column("note", sa.String(length=256), nullable=True),
        sa.Column("range_m", sa.Float(), nullable=False),
        sa.Column("beam_half_width_deg", sa.Float(), nullable=False),
        sa.Column("created_at", shelfscan.db.base.UtcDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["pass_pk"], ["passes.id"], name=op.f("fk_slot_coverage_pass_pk_passes"), ondelete="CASCADE"
        ),
        sa.ForeignKeyConstraint(
            ["slot_pk"], ["slots.id"], name=op.f("fk_slot_coverage_slot_pk_slots"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_slot_coverage")),
        sa.UniqueConstraint("pass_pk", "slot_pk", name=op.f("uq_slot_coverage_pass_pk_slot_pk")),
    )
    with op.batch_alter_table("slot_coverage", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_slot_coverage_pass_pk"), ["pass_pk"], unique=False)
        batch_op.create_index(batch_op.f("ix_slot_coverage_slot_pk"), ["slot_pk"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("slot_coverage", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_slot_coverage_slot_pk"))
        batch_op.drop_index(batch_op.f("ix_slot_coverage_pass_pk"))
    op.drop_table("slot_coverage")
