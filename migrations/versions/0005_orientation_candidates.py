"""orientation candidates with their probabilities on item estimates and positions

Revision ID: 0005_orientation_candidates
Revises: 0004_pass_error_models
Create Date: 2026-12-17

"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

# revision identifiers, used by Alembic.
revision: str = "0005_orientation_candidates"
down_revision: str | Sequence[str] | None = "0004_pass_error_models"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def _json() -> sa.types.TypeEngine:
    return sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql")


def upgrade() -> None:
    """Upgrade schema: two nullable JSON columns; existing rows keep null (no posterior was given)."""
    with op.batch_alter_table("item_estimates", schema=None) as batch_op:
        batch_op.add_column(sa.Column("orientation_candidates", _json(), nullable=True))
    with op.batch_alter_table("item_positions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("orientation_candidates", _json(), nullable=True))


def downgrade() -> None:
    """Downgrade schema."""
    with op.batch_alter_table("item_positions", schema=None) as batch_op:
        batch_op.drop_column("orientation_candidates")
    with op.batch_alter_table("item_estimates", schema=None) as batch_op:
        batch_op.drop_column("orientation_candidates")
