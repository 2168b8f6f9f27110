"""Writing reads into ``read_blocks``: one block per EPC of each chunk written.

The caller hands rows grouped by EPC and in ``seq`` order inside each EPC (the order the old
row-per-read table was written in); every run of one EPC becomes one block. PostgreSQL gets a
binary ``COPY`` of the block rows, SQLite one ``executemany``: a chunk of 50,000 reads is a few
hundred to a few thousand block rows, so the per-row cost of either no longer matters.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence

import numpy as np
from sqlalchemy import Connection

from shelfscan.passes.blocks import FLOAT_FIELDS, encode_blocks

_COLUMNS = ("pass_pk", "epc_pk", "first_seq", "n_reads", "readers", "data")
_COPY_SQL = f"COPY read_blocks ({', '.join(_COLUMNS)}) FROM STDIN (FORMAT BINARY)"
_INSERT_SQL = f"INSERT INTO read_blocks ({', '.join(_COLUMNS)}) VALUES ({', '.join('?' * len(_COLUMNS))})"


def float_bytes(connection: Connection) -> int:
    """Width of the stored measured floats: what each database's ``REAL`` held before blocks."""
    return 4 if connection.dialect.name == "postgresql" else 8


def write_blocks(
    connection: Connection,
    pass_pk: int,
    epc_pk: np.ndarray,
    columns: Mapping[str, np.ndarray],
    reader_ids: np.ndarray,
) -> int:
    """Store rows as blocks; returns how many blocks. Rows are grouped by ``epc_pk``, ``seq`` ascending.

    ``columns``: ``seq``, ``t_s``, ``antenna_port``, the measured floats (NaN = unknown),
    ``frequency_hz`` (whole hertz), ``channel_index`` (-1 = unknown); ``reader_ids`` str or None.
    """
    n = len(epc_pk)
    if n == 0:
        return 0
    epc_pk = np.asarray(epc_pk, dtype=np.int64)
    starts = np.flatnonzero(np.concatenate([[True], epc_pk[1:] != epc_pk[:-1]]))
    if len(np.unique(epc_pk[starts])) != len(starts):
        raise ValueError("rows of one EPC must be consecutive")
    codes, readers = _reader_codes(reader_ids, starts, n)
    payloads = encode_blocks({**columns, "reader_code": codes}, starts, float_bytes(connection))
    counts = np.diff(np.append(starts, n))
    rows = list(
        zip(
            [pass_pk] * len(starts),
            epc_pk[starts].tolist(),
            np.asarray(columns["seq"], dtype=np.int64)[starts].tolist(),
            counts.tolist(),
            readers,
            payloads,
            strict=True,
        )
    )
    cursor = connection.connection.dbapi_connection.cursor()  # type: ignore[union-attr]
    try:
        if connection.dialect.name == "postgresql":
            with cursor.copy(_COPY_SQL) as copy:
                copy.set_types(["int4", "int4", "int4", "int4", "text", "bytea"])
                for row in rows:
                    copy.write_row(row)
        else:
            cursor.executemany(_INSERT_SQL, rows)
    finally:
        cursor.close()
    return len(starts)


def _reader_codes(reader_ids: np.ndarray, starts: np.ndarray, n: int) -> tuple[np.ndarray, list[str | None]]:
    """Per row the index of its reader in its block's sorted reader list (-1: none); the lists as JSON."""
    values = reader_ids.tolist()
    if all(r is None for r in values):
        return np.full(n, -1, dtype=np.int64), [None] * len(starts)
    codes = np.full(n, -1, dtype=np.int64)
    lists: list[str | None] = []
    bounds = [*starts.tolist(), n]
    for a, b in zip(bounds[:-1], bounds[1:], strict=False):
        names = sorted({str(r) for r in values[a:b] if r is not None})
        if not names:
            lists.append(None)
            continue
        position = {r: i for i, r in enumerate(names)}
        codes[a:b] = [-1 if r is None else position[str(r)] for r in values[a:b]]
        lists.append(json.dumps(names))
    return codes, lists


def write_rows(connection: Connection, pass_pk: int, rows: Sequence[Mapping[str, object]]) -> int:
    """Store reads given one mapping per read, with the field names of the row-per-read layout
    (``epc_pk``, ``seq``, ``t_s``, ..., optional ones absent or None); for small hand-made passes."""
    if not rows:
        return 0
    rows = sorted(rows, key=lambda r: (int(r["epc_pk"]), int(r["seq"])))  # type: ignore[arg-type]

    def column(name: str, unknown: float | int, dtype: type) -> np.ndarray:
        values = [r.get(name) for r in rows]
        return np.asarray([unknown if v is None else v for v in values], dtype=dtype)

    columns = {
        "seq": column("seq", 0, np.int64),
        "t_s": column("t_s", np.nan, np.float64),
        "antenna_port": column("antenna_port", 0, np.int64),
        "frequency_hz": np.rint(column("frequency_hz", 0, np.float64)).astype(np.int64),
        "channel_index": column("channel_index", -1, np.int64),
        **{name: column(name, np.nan, np.float64) for name in FLOAT_FIELDS},
    }
    readers = np.asarray([r.get("reader_id") for r in rows], dtype=object)
    return write_blocks(connection, pass_pk, column("epc_pk", 0, np.int64), columns, readers)
