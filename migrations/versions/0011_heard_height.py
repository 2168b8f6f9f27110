"""heard height: per item estimate, the height it was heard best from; per pass, the map of it

Revision ID: 0011_heard_height
Revises: 0010_compact_reads
Create Date: 2026-12-18

Adds nullable columns only (expand-only): ``item_estimates.heard_height_m`` and the heard
height's map on ``pass_error_models``. Estimates stored before it have no heard height, and
their slot decisions stay the position's alone until the pass is localized again
(``shelfscan localize --since``, docs/service.md).
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0011_heard_height"
down_revision: str | Sequence[str] | None = "0010_compact_reads"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_MAP_COLUMNS = ("height_offset_m", "height_slope", "height_scale_m", "height_z_min_m", "height_z_max_m")


def upgrade() -> None:
    with op.batch_alter_table("item_estimates") as batch:
        batch.add_column(sa.Column("heard_height_m", sa.Float(), nullable=True))
    with op.batch_alter_table("pass_error_models") as batch:
        for name in _MAP_COLUMNS:
            batch.add_column(sa.Column(name, sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("pass_error_models") as batch:
        for name in reversed(_MAP_COLUMNS):
            batch.drop_column(name)
    with op.batch_alter_table("item_estimates") as batch:
        batch.drop_column("heard_height_m")
