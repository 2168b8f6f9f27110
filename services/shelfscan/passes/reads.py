"""Loading a pass's reads back as a :data:`~shelfscan.passes.table.ReadTable`.

Rows are fetched in primary-key order ``(pass_pk, epc_pk, seq)``, which the index serves without
sorting, through the raw DBAPI cursor (no ORM objects); the final order by EPC string, reader,
antenna and time is one numpy lexsort.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from sqlalchemy import Connection, Engine, select
from sqlalchemy.orm import Session

from shelfscan.passes.models import Epc
from shelfscan.passes.table import ReadTable, empty_table, make_table

_SELECT = ("SELECT epc_pk, t_s, antenna_port, reader_id, phase_rad, rssi_dbm, frequency_hz, antenna_x_m, antenna_y_m, "
           "antenna_z_m, boresight_x, boresight_y, boresight_z, channel_index, doppler_hz FROM reads WHERE pass_pk = {p}")
#: EPC keys per ``IN (...)`` list: below SQLite's bound-parameter limit.
_BATCH = 5_000


def _fetch(connection: Connection, pass_pk: int, epc_pks: list[int] | None) -> list[tuple]:
    cursor = connection.connection.dbapi_connection.cursor()  # type: ignore[union-attr]
    mark = "%s" if connection.dialect.name == "postgresql" else "?"
    try:
        if epc_pks is None:
            cursor.execute(_SELECT.format(p=mark) + " ORDER BY epc_pk, seq", (pass_pk,))
            return cursor.fetchall()
        rows: list[tuple] = []
        for start in range(0, len(epc_pks), _BATCH):
            batch = epc_pks[start:start + _BATCH]
            sql = _SELECT.format(p=mark) + f" AND epc_pk IN ({', '.join([mark] * len(batch))}) ORDER BY epc_pk, seq"
            cursor.execute(sql, (pass_pk, *batch))
            rows.extend(cursor.fetchall())
        return rows
    finally:
        cursor.close()


def _epc_keys(connection: Connection, epcs: Sequence[str]) -> dict[int, str]:
    wanted = sorted({e.upper() for e in epcs})
    found: dict[int, str] = {}
    for start in range(0, len(wanted), _BATCH):
        batch = wanted[start:start + _BATCH]
        found.update({pk: epc for epc, pk in connection.execute(select(Epc.epc, Epc.id).where(Epc.epc.in_(batch)))})
    return found


def _epc_names(connection: Connection, pks: list[int]) -> dict[int, str]:
    names: dict[int, str] = {}
    for start in range(0, len(pks), _BATCH):
        batch = pks[start:start + _BATCH]
        names.update(dict(connection.execute(select(Epc.id, Epc.epc).where(Epc.id.in_(batch))).all()))
    return names


def load_reads(engine_or_session: Engine | Session | Connection, pass_pk: int, epcs: Sequence[str] | None = None) -> ReadTable:
    """The reads of pass ``pass_pk`` (all, or those of ``epcs``), sorted by (epc, reader_id, antenna_port, t_s).

    Unknown values come back as the table's "unknown" (NaN, -1, None), as ingestion stored them.
    """
    if isinstance(engine_or_session, Engine):
        with engine_or_session.connect() as connection:
            return _load(connection, pass_pk, epcs)
    if isinstance(engine_or_session, Session):
        return _load(engine_or_session.connection(), pass_pk, epcs)
    return _load(engine_or_session, pass_pk, epcs)


def _load(connection: Connection, pass_pk: int, epcs: Sequence[str] | None) -> ReadTable:
    if epcs is None:
        names = None
        rows = _fetch(connection, pass_pk, None)
    else:
        names = _epc_keys(connection, epcs)
        if not names:
            return empty_table()
        rows = _fetch(connection, pass_pk, sorted(names))
    if not rows:
        return empty_table()
    columns = list(zip(*rows))
    epc_pk = np.asarray(columns[0], dtype=np.int64)
    distinct = np.unique(epc_pk).tolist()
    if names is None:
        names = _epc_names(connection, distinct)
    # Codes that sort like the EPC strings, so one lexsort orders by EPC.
    ordered = sorted(distinct, key=names.__getitem__)
    rank = {pk: i for i, pk in enumerate(ordered)}
    epc_code = np.fromiter((rank[pk] for pk in columns[0]), dtype=np.int64, count=len(rows))
    reader = np.asarray(columns[3], dtype=object)
    readers = sorted({r for r in reader.tolist() if r is not None})
    reader_rank = {None: -1, **{r: i for i, r in enumerate(readers)}}
    reader_code = np.fromiter((reader_rank[r] for r in reader.tolist()), dtype=np.int64, count=len(rows))

    def floats(k: int) -> np.ndarray:
        return np.asarray(columns[k], dtype=np.float64)  # numpy turns NULL (None) into NaN

    t_s = np.asarray(columns[1], dtype=np.float64)
    port = np.asarray(columns[2], dtype=np.int64)
    order = np.lexsort((t_s, port, reader_code, epc_code))
    epc_strings = np.asarray([names[pk] for pk in ordered], dtype=object)[epc_code]
    table = make_table(
        {
            "t_s": t_s, "epc": epc_strings, "antenna_port": port, "reader_id": reader,
            "phase_rad": floats(4), "rssi_dbm": floats(5), "frequency_hz": floats(6),
            "antenna_x_m": floats(7), "antenna_y_m": floats(8), "antenna_z_m": floats(9),
            "boresight_x": floats(10), "boresight_y": floats(11), "boresight_z": floats(12),
            "channel_index": np.nan_to_num(floats(13), nan=-1.0).astype(np.int64),
            "doppler_hz": floats(14),
        }
    )
    return {name: column[order] for name, column in table.items()}
