"""error model: per item estimate, how far its pass's sigmas held (fitted on the pass's items)

Revision ID: 0004_estimate_error_model
Revises: 0003_pass_calibration
Create Date: 2026-12-17

Estimates stored before this revision get nulls, read as the identity model (the plugin's sigma
as it was); ``shelfscan localize --since DATE`` re-runs stored passes and fits their models
(docs/operations.md).
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0004_estimate_error_model"
down_revision: str | Sequence[str] | None = "0003_pass_calibration"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("item_estimates", schema=None) as batch_op:
        batch_op.add_column(sa.Column("sigma_scale", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("p_outlier", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("outlier_sigma_x_m", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("outlier_sigma_y_m", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("outlier_sigma_z_m", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("outlier_dof", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("item_estimates", schema=None) as batch_op:
        batch_op.drop_column("outlier_dof")
        batch_op.drop_column("outlier_sigma_z_m")
        batch_op.drop_column("outlier_sigma_y_m")
        batch_op.drop_column("outlier_sigma_x_m")
        batch_op.drop_column("p_outlier")
        batch_op.drop_column("sigma_scale")
