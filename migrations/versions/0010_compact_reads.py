"""compact reads: the row per read of ``reads`` becomes a compressed block per (pass, EPC) in ``read_blocks``

Revision ID: 0010_compact_reads
Revises: 0009_sharded_jobs
Create Date: 2026-12-17

Moves every stored read, pass by pass, in pages of ``PAGE_READS`` rows read in primary-key order
(bounded memory whatever the size of ``reads``): each page becomes one block per EPC it holds.
The floats keep what the database held (4 bytes on PostgreSQL, 8 on SQLite), so
``load_reads`` gives back the same table before and after. The delete trigger of 0001 keeps its
name and now deletes blocks. The downgrade decodes the blocks back into rows.

Only the pure codec (``shelfscan.passes.blocks``) is taken from the code: its block formats stay
decodable in every later version; the SQL here is this revision's own.

Not a rolling upgrade: a server of 0009 or older writes rows into ``reads``, which is gone, so
stop the old servers and workers before running it.
"""

import json
from collections.abc import Sequence

import numpy as np
import sqlalchemy as sa
from alembic import op
from shelfscan.passes.blocks import decode_blocks, encode_blocks

# revision identifiers, used by Alembic.
revision: str = "0010_compact_reads"
down_revision: str | Sequence[str] | None = "0009_sharded_jobs"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

#: The one revision that is not expand-only (docs/operations.md, upgrades): stop the old version first.
BREAKS_OLD_VERSION = "a server of 0009 or older writes and reads rows of `reads`, which this revision replaces by `read_blocks`"

#: Rows of ``reads`` per page (about 12 MB of Python tuples).
PAGE_READS = 20_000
#: Blocks per page in the downgrade.
PAGE_BLOCKS = 1_000

_MEASURED = (
    "phase_rad",
    "rssi_dbm",
    "antenna_x_m",
    "antenna_y_m",
    "antenna_z_m",
    "boresight_x",
    "boresight_y",
    "boresight_z",
    "doppler_hz",
)
_ROW_COLUMNS = (
    "epc_pk",
    "seq",
    "t_s",
    "antenna_port",
    "phase_rad",
    "rssi_dbm",
    "frequency_hz",
    "antenna_x_m",
    "antenna_y_m",
    "antenna_z_m",
    "boresight_x",
    "boresight_y",
    "boresight_z",
    "channel_index",
    "doppler_hz",
    "reader_id",
)


def _set_trigger(table: str) -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute(
            "CREATE OR REPLACE FUNCTION shelfscan_delete_pass_reads() RETURNS trigger LANGUAGE plpgsql AS "
            f"$$ BEGIN DELETE FROM {table} WHERE pass_pk = OLD.id; RETURN OLD; END $$"
        )
    else:
        op.execute("DROP TRIGGER IF EXISTS trg_passes_delete_reads")
        op.execute(
            "CREATE TRIGGER trg_passes_delete_reads AFTER DELETE ON passes "
            f"FOR EACH ROW BEGIN DELETE FROM {table} WHERE pass_pk = OLD.id; END"
        )


def upgrade() -> None:
    bind = op.get_bind()
    postgres = bind.dialect.name == "postgresql"
    op.create_table(
        "read_blocks",
        sa.Column("pass_pk", sa.Integer(), nullable=False),
        sa.Column("epc_pk", sa.Integer(), nullable=False),
        sa.Column("first_seq", sa.Integer(), nullable=False),
        sa.Column("n_reads", sa.Integer(), nullable=False),
        sa.Column("readers", sa.Text(), nullable=True),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.PrimaryKeyConstraint("pass_pk", "epc_pk", "first_seq", name=op.f("pk_read_blocks")),
    )
    if postgres:
        # the blocks are zlib already: pglz would only spend time failing to shrink them
        op.execute("ALTER TABLE read_blocks ALTER COLUMN data SET STORAGE EXTERNAL")
    float_bytes = 4 if postgres else 8
    if postgres:
        # fresh statistics, so each page is an index range scan (without them, a freshly loaded
        # table is planned as a bitmap scan of everything after the key, sorted, page after page)
        op.execute("ANALYZE reads")
    pass_pks = [pk for (pk,) in bind.execute(sa.text("SELECT DISTINCT pass_pk FROM reads ORDER BY pass_pk"))]
    # float4 -> float8 in SQL is exact; float4 sent as text is its shortest decimal, which a
    # client parses to a nearby double, not to the float4's own value
    selected = [f"CAST({c} AS DOUBLE PRECISION)" if postgres and c in _MEASURED else c for c in _ROW_COLUMNS]
    select_page = sa.text(
        f"SELECT {', '.join(selected)} FROM reads WHERE pass_pk = :p "
        "AND (epc_pk, seq) > (:e, :s) ORDER BY epc_pk, seq LIMIT :n"  # a row value: one index range
    )
    insert = sa.text(
        "INSERT INTO read_blocks (pass_pk, epc_pk, first_seq, n_reads, readers, data) "
        "VALUES (:pass_pk, :epc_pk, :first_seq, :n_reads, :readers, :data)"
    ).bindparams(sa.bindparam("data", type_=sa.LargeBinary()))
    for pass_pk in pass_pks:
        after = (-1, -1)
        while True:
            rows = bind.execute(
                select_page, {"p": pass_pk, "e": after[0], "s": after[1], "n": PAGE_READS}
            ).all()
            if not rows:
                break
            after = (rows[-1][0], rows[-1][1])
            bind.execute(insert, _blocks_of_page(pass_pk, rows, float_bytes))
            if len(rows) < PAGE_READS:
                break
    _set_trigger("read_blocks")
    op.drop_table("reads")


def _blocks_of_page(pass_pk: int, rows: list, float_bytes: int) -> list[dict]:
    col = dict(zip(_ROW_COLUMNS, zip(*rows, strict=True), strict=True))
    epc_pk = np.asarray(col["epc_pk"], dtype=np.int64)
    n = len(epc_pk)
    starts = np.flatnonzero(np.concatenate([[True], epc_pk[1:] != epc_pk[:-1]]))
    bounds = [*starts.tolist(), n]
    reader_code = np.full(n, -1, dtype=np.int64)
    reader_lists: list[str | None] = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        names = sorted({r for r in col["reader_id"][a:b] if r is not None})
        reader_lists.append(json.dumps(names) if names else None)
        if names:
            rank = {r: i for i, r in enumerate(names)}
            reader_code[a:b] = [-1 if r is None else rank[r] for r in col["reader_id"][a:b]]
    channel = np.asarray([-1 if v is None else v for v in col["channel_index"]], dtype=np.int64)
    columns = {
        "seq": np.asarray(col["seq"], dtype=np.int64),
        "t_s": np.asarray(col["t_s"], dtype=np.float64),
        "antenna_port": np.asarray(col["antenna_port"], dtype=np.int64),
        "reader_code": reader_code,
        "frequency_hz": np.asarray(col["frequency_hz"], dtype=np.int64),
        "channel_index": channel,
        # None (NULL) becomes NaN, the codec's "unknown"
        **{name: np.asarray(col[name], dtype=np.float64) for name in _MEASURED},
    }
    payloads = encode_blocks(columns, starts, float_bytes)
    return [
        {
            "pass_pk": pass_pk,
            "epc_pk": int(epc_pk[a]),
            "first_seq": int(columns["seq"][a]),
            "n_reads": b - a,
            "readers": readers,
            "data": payload,
        }
        for a, b, readers, payload in zip(bounds[:-1], bounds[1:], reader_lists, payloads, strict=True)
    ]


def downgrade() -> None:
    bind = op.get_bind()
    op.create_table(
        "reads",
        sa.Column("pass_pk", sa.Integer(), nullable=False),
        sa.Column("epc_pk", sa.Integer(), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("t_s", sa.Float(precision=53), nullable=False),
        sa.Column("antenna_port", sa.SmallInteger(), nullable=False),
        sa.Column("phase_rad", sa.REAL(), nullable=False),
        sa.Column("rssi_dbm", sa.REAL(), nullable=False),
        sa.Column("frequency_hz", sa.Integer(), nullable=False),
        sa.Column("antenna_x_m", sa.REAL(), nullable=False),
        sa.Column("antenna_y_m", sa.REAL(), nullable=False),
        sa.Column("antenna_z_m", sa.REAL(), nullable=False),
        sa.Column("boresight_x", sa.REAL(), nullable=True),
        sa.Column("boresight_y", sa.REAL(), nullable=True),
        sa.Column("boresight_z", sa.REAL(), nullable=True),
        sa.Column("channel_index", sa.SmallInteger(), nullable=True),
        sa.Column("doppler_hz", sa.REAL(), nullable=True),
        sa.Column("reader_id", sa.String(length=64), nullable=True),
        sa.PrimaryKeyConstraint("pass_pk", "epc_pk", "seq", name=op.f("pk_reads")),
        sqlite_with_rowid=False,
    )
    select_page = sa.text(
        "SELECT pass_pk, epc_pk, first_seq, n_reads, readers, data FROM read_blocks "
        "WHERE (pass_pk, epc_pk, first_seq) > (:p, :e, :s) "
        "ORDER BY pass_pk, epc_pk, first_seq LIMIT :n"
    )
    insert = sa.text(
        f"INSERT INTO reads (pass_pk, {', '.join(_ROW_COLUMNS)}) "
        f"VALUES (:pass_pk, {', '.join(':' + c for c in _ROW_COLUMNS)})"
    )
    after = (-1, -1, -1)
    while True:
        blocks = bind.execute(
            select_page, {"p": after[0], "e": after[1], "s": after[2], "n": PAGE_BLOCKS}
        ).all()
        if not blocks:
            break
        after = (blocks[-1][0], blocks[-1][1], blocks[-1][2])
        bind.execute(insert, _rows_of_blocks(blocks))
        if len(blocks) < PAGE_BLOCKS:
            break
    _set_trigger("reads")
    op.drop_table("read_blocks")


def _rows_of_blocks(blocks: list) -> list[dict]:
    pass_pk, epc_pk, first_seq, n_reads, reader_lists, data = zip(*blocks, strict=True)
    raw = decode_blocks([bytes(d) for d in data], n_reads, first_seq)
    counts = np.asarray(n_reads, dtype=np.int64)
    names = [json.loads(r) if r else [] for r in reader_lists]
    reader = [
        None if code < 0 else names[k][code]
        for k, code in zip(
            np.repeat(np.arange(len(blocks)), counts).tolist(), raw["reader_code"].tolist(), strict=True
        )
    ]
    out = {
        "pass_pk": np.repeat(np.asarray(pass_pk), counts).tolist(),
        "epc_pk": np.repeat(np.asarray(epc_pk), counts).tolist(),
        "seq": raw["seq"].tolist(),
        "t_s": raw["t_s"].tolist(),
        "antenna_port": raw["antenna_port"].tolist(),
        "frequency_hz": [int(f) for f in raw["frequency_hz"].tolist()],
        "channel_index": [None if c < 0 else c for c in raw["channel_index"].tolist()],
        "reader_id": reader,
        **{name: [None if v != v else v for v in raw[name].tolist()] for name in _MEASURED},  # NaN -> NULL
    }
    return [dict(zip(out, values, strict=True)) for values in zip(*out.values(), strict=True)]
