"""error models: per pass, plugin and subject (items, tags), how far its sigmas held

Revision ID: 0004_pass_error_models
Revises: 0003_pass_calibration
Create Date: 2026-12-17

Passes localized before this revision have no row, read as "the plugin's sigma as it was";
``shelfscan localize --since DATE`` re-runs stored passes and fits their models
(docs/operations.md).
"""

from collections.abc import Sequence

import shelfscan.db.base
import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0004_pass_error_models"
down_revision: str | Sequence[str] | None = "0003_pass_calibration"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "pass_error_models",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("pass_pk", sa.Integer(), nullable=False),
        sa.Column("plugin", sa.String(length=64), nullable=False),
        sa.Column("subject", sa.String(length=8), nullable=False),
        sa.Column("sigma_scale", sa.Float(), nullable=False),
        sa.Column("p_outlier", sa.Float(), nullable=False),
        sa.Column("outlier_sigma_x_m", sa.Float(), nullable=False),
        sa.Column("outlier_sigma_y_m", sa.Float(), nullable=False),
        sa.Column("outlier_sigma_z_m", sa.Float(), nullable=False),
        sa.Column("outlier_dof", sa.Float(), nullable=True),
        sa.Column("items_used", sa.Integer(), nullable=False),
        sa.Column("created_at", shelfscan.db.base.UtcDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["pass_pk"], ["passes.id"], name=op.f("fk_pass_error_models_pass_pk_passes"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_pass_error_models")),
        sa.UniqueConstraint(
            "pass_pk", "plugin", "subject", name=op.f("uq_pass_error_models_pass_pk_plugin_subject")
        ),
    )
    with op.batch_alter_table("pass_error_models", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_pass_error_models_pass_pk"), ["pass_pk"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("pass_error_models", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_pass_error_models_pass_pk"))
    op.drop_table("pass_error_models")
