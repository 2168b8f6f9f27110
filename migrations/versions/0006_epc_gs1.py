"""GS1 identities of EPCs: coding scheme, pure identity URI, element string, GTIN, serial; the
GS1 locations (GLN/SGLN) of sites and slots

Revision ID: 0006_epc_gs1
Revises: 0005_orientation_candidates
Create Date: 2026-12-17

Besides the columns, decodes every EPC already stored (the same decoder ingestion uses), so an
upgraded database answers GTIN queries about the tags it already had.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from shelfscan.epcs.service import epc_row

# revision identifiers, used by Alembic.
revision: str = "0006_epc_gs1"
down_revision: str | Sequence[str] | None = "0005_orientation_candidates"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

#: EPC rows read and decoded per round trip: memory stays flat however many EPCs are stored.
_PAGE = 5_000

_epcs = sa.table(
    "epcs",
    sa.column("id", sa.Integer),
    sa.column("epc", sa.String),
    sa.column("gs1_scheme", sa.String),
    sa.column("epc_uri", sa.String),
    sa.column("gs1_element_string", sa.String),
    sa.column("gtin", sa.String),
    sa.column("serial", sa.String),
)


def upgrade() -> None:
    """Upgrade schema."""
    with op.batch_alter_table("epcs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("gs1_scheme", sa.String(length=16), nullable=True))
        batch_op.add_column(sa.Column("epc_uri", sa.String(length=160), nullable=True))
        batch_op.add_column(sa.Column("gs1_element_string", sa.String(length=96), nullable=True))
        batch_op.add_column(sa.Column("gtin", sa.String(length=14), nullable=True))
        batch_op.add_column(sa.Column("serial", sa.String(length=64), nullable=True))
        batch_op.create_index("ix_epcs_epc_uri", ["epc_uri"], unique=False)
        batch_op.create_index("ix_epcs_gs1_element_string", ["gs1_element_string"], unique=False)
        batch_op.create_index("ix_epcs_gtin", ["gtin"], unique=False)
    with op.batch_alter_table("sites", schema=None) as batch_op:
        batch_op.add_column(sa.Column("gln", sa.String(length=128), nullable=True))
    with op.batch_alter_table("slots", schema=None) as batch_op:
        batch_op.add_column(sa.Column("gln", sa.String(length=128), nullable=True))
    _decode_stored()


def _decode_stored() -> None:
    connection = op.get_bind()
    update = (
        _epcs.update()
        .where(_epcs.c.id == sa.bindparam("pk"))
        .values(
            gs1_scheme=sa.bindparam("gs1_scheme"),
            epc_uri=sa.bindparam("epc_uri"),
            gs1_element_string=sa.bindparam("gs1_element_string"),
            gtin=sa.bindparam("gtin"),
            serial=sa.bindparam("serial"),
        )
    )
    after = 0
    while True:
        page = connection.execute(
            sa.select(_epcs.c.id, _epcs.c.epc).where(_epcs.c.id > after).order_by(_epcs.c.id).limit(_PAGE)
        ).all()
        if not page:
            return
        rows = [{"pk": pk, **epc_row(epc)} for pk, epc in page]
        decoded = [row for row in rows if row["epc_uri"] is not None]
        if decoded:
            connection.execute(update, [{k: v for k, v in row.items() if k != "epc"} for row in decoded])
        after = page[-1][0]


def downgrade() -> None:
    """Downgrade schema."""
    with op.batch_alter_table("slots", schema=None) as batch_op:
        batch_op.drop_column("gln")
    with op.batch_alter_table("sites", schema=None) as batch_op:
        batch_op.drop_column("gln")
    with op.batch_alter_table("epcs", schema=None) as batch_op:
        batch_op.drop_index("ix_epcs_gtin")
        batch_op.drop_index("ix_epcs_gs1_element_string")
        batch_op.drop_index("ix_epcs_epc_uri")
        batch_op.drop_column("serial")
        batch_op.drop_column("gtin")
        batch_op.drop_column("gs1_element_string")
        batch_op.drop_column("epc_uri")
        batch_op.drop_column("gs1_scheme")
