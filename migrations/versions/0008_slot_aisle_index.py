"""an index on slots.aisle_id: one aisle's slots, and the list of aisles, without a scan of every slot

Revision ID: 0008_slot_aisle_index
Revises: 0007_slot_coverage
Create Date: 2026-12-17

The console's aisle page loads one aisle's slots and the sorted list of aisle ids on every request;
on a site of 40,000 slots both were full scans of the slots table. The index changes no data.
"""

from collections.abc import Sequence

from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0008_slot_aisle_index"
down_revision: str | Sequence[str] | None = "0007_slot_coverage"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("slots", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_slots_aisle_id"), ["aisle_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("slots", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_slots_aisle_id"))
