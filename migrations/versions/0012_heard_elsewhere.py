"""heard elsewhere: per pass error model, how many items were left out of its fit

Revision ID: 0012_heard_elsewhere
Revises: 0011_heard_height
Create Date: 2026-12-18

Adds one nullable column (expand-only): ``pass_error_models.items_heard_elsewhere``, the items
of the pass heard too far from their assigned slot to stand in it, which the fit leaves out
(``shelfscan.inventory.heard_from``). Models stored before it read as none left out; their
passes keep the models they were fitted with until localized again (``shelfscan localize
--since``, docs/service.md).
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0012_heard_elsewhere"
down_revision: str | Sequence[str] | None = "0011_heard_height"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("pass_error_models") as batch:
        batch.add_column(sa.Column("items_heard_elsewhere", sa.Integer(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("pass_error_models") as batch:
        batch.drop_column("items_heard_elsewhere")
