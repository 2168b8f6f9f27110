"""heard position: where along the track each item was heard from, and each pass's map of it

Revision ID: 0013_heard_position
Revises: 0012_heard_elsewhere
Create Date: 2026-12-18

Adds nullable columns only (expand-only): ``item_estimates.heard_x_m``, ``heard_y_m`` and
``track_heading_rad`` (``shelfscan.localize.heard_position``, W2) and the along-track map of
each pass's error model, ``pass_error_models.along_*`` (``shelfscan.inventory.along_track_evidence``,
A1). Estimates stored before it have no heard position and their passes' models no map: their
decisions stay as they were until the pass is localized again (``shelfscan localize --since``,
docs/service.md).
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0013_heard_position"
down_revision: str | Sequence[str] | None = "0012_heard_elsewhere"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

ESTIMATE_COLUMNS = ("heard_x_m", "heard_y_m", "track_heading_rad")
MAP_COLUMNS = (
    "along_offset_m",
    "along_scale_m",
    "along_x_min_m",
    "along_x_max_m",
    "along_y_min_m",
    "along_y_max_m",
)


def upgrade() -> None:
    with op.batch_alter_table("item_estimates") as batch:
        for name in ESTIMATE_COLUMNS:
            batch.add_column(sa.Column(name, sa.Float(), nullable=True))
    with op.batch_alter_table("pass_error_models") as batch:
        for name in MAP_COLUMNS:
            batch.add_column(sa.Column(name, sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("pass_error_models") as batch:
        for name in MAP_COLUMNS:
            batch.drop_column(name)
    with op.batch_alter_table("item_estimates") as batch:
        for name in ESTIMATE_COLUMNS:
            batch.drop_column(name)
