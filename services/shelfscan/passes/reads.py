"""Loading a pass's reads back from ``read_blocks`` as a :data:`~shelfscan.passes.table.ReadTable`.

Blocks are fetched in primary-key order ``(pass_pk, epc_pk, first_seq)``, which the index serves
without sorting, through the raw DBAPI cursor; :func:`~shelfscan.passes.blocks.decode_blocks`
turns them into columns in ``(epc_pk, seq)`` order, and the final order by EPC string, reader,
antenna and time is one numpy lexsort (stable, so equal keys keep file order).
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from sqlalchemy import Connection, Engine, select
from sqlalchemy.orm import Session

from shelfscan.epcs.models import Epc
from shelfscan.passes.blocks import decode_blocks
from shelfscan.passes.table import ReadTable, empty_table, make_table

_SELECT = "SELECT epc_pk, first_seq, n_reads, readers, data FROM read_blocks WHERE pass_pk = {p}"
#: EPC keys per ``IN (...)`` list: below SQLite's bound-parameter limit.
_BATCH = 5_000
#: Blocks per round trip when streaming a pass (about 10^5 reads, a few MB decoded).
STREAM_BLOCKS = 2_000


def _fetch(connection: Connection, pass_pk: int, epc_pks: list[int] | None) -> list[tuple]:
    cursor = connection.connection.dbapi_connection.cursor()  # type: ignore[union-attr]
    postgres = connection.dialect.name == "postgresql"
    mark = "%s" if postgres else "?"
    try:
        if epc_pks is None:
            cursor.execute(_SELECT.format(p=mark) + " ORDER BY epc_pk, first_seq", (pass_pk,))
            return cursor.fetchall()
        if postgres:
            cursor.execute(
                _SELECT.format(p=mark) + " AND epc_pk = ANY(%s) ORDER BY epc_pk, first_seq",
                (pass_pk, epc_pks),
            )
            return cursor.fetchall()
        rows: list[tuple] = []
        for start in range(0, len(epc_pks), _BATCH):
            batch = epc_pks[start : start + _BATCH]
            sql = (
                _SELECT.format(p=mark)
                + f" AND epc_pk IN ({', '.join([mark] * len(batch))}) ORDER BY epc_pk, first_seq"
            )
            cursor.execute(sql, (pass_pk, *batch))
            rows.extend(cursor.fetchall())
        return rows
    finally:
        cursor.close()


def _decode(rows: list[tuple]) -> tuple[dict[str, np.ndarray], list[str]]:
    """Columns of the fetched block rows (plus ``epc_pk`` and each read's block's
    ``block_first_seq``); ``reader_code`` indexes the returned sorted reader list of these rows
    (-1 = unknown)."""
    epc_pk, first_seq, n_reads, reader_lists, data = zip(*rows)
    raw = decode_blocks(data, n_reads, first_seq)
    counts = np.asarray(n_reads, dtype=np.int64)
    raw["epc_pk"] = np.repeat(np.asarray(epc_pk, dtype=np.int64), counts)
    raw["block_first_seq"] = np.repeat(np.asarray(first_seq, dtype=np.int64), counts)
    named = [(k, json.loads(r)) for k, r in enumerate(reader_lists) if r is not None]
    readers = sorted({name for _, names in named for name in names})
    if named:
        # block-local codes -> codes into the pass-wide list
        rank = {name: i for i, name in enumerate(readers)}
        ends = np.cumsum(counts)
        code = raw["reader_code"]
        for k, names in named:
            local = code[ends[k] - counts[k] : ends[k]]
            to_global = np.asarray([rank[name] for name in names] + [-1], dtype=np.int64)
            local[:] = to_global[local]  # -1 picks the appended -1
    return raw, readers


def iter_reads(
    connection: Connection, pass_pk: int, epc_pks: Sequence[int] | None = None, blocks: int = STREAM_BLOCKS
) -> Iterator[tuple[dict[str, np.ndarray], list[str]]]:
    """The pass's decoded reads a few thousand blocks at a time, in ``(epc_pk, seq)`` order, in
    bounded memory (keyset pagination on the primary key); per chunk as :func:`_decode`."""
    if epc_pks is None:
        yield from _pages(connection, pass_pk, None, blocks)
        return
    keys = sorted({int(k) for k in epc_pks})
    for start in range(0, len(keys), _BATCH):
        yield from _pages(connection, pass_pk, keys[start : start + _BATCH], blocks)


def _pages(
    connection: Connection, pass_pk: int, keys: list[int] | None, blocks: int
) -> Iterator[tuple[dict[str, np.ndarray], list[str]]]:
    postgres = connection.dialect.name == "postgresql"
    mark = "%s" if postgres else "?"
    wanted = ""
    extra: tuple = ()
    if keys is not None:
        if postgres:
            wanted, extra = " AND epc_pk = ANY(%s)", (keys,)
        else:
            wanted, extra = f" AND epc_pk IN ({', '.join(['?'] * len(keys))})", tuple(keys)
    sql = (
        _SELECT.format(p=mark)
        + wanted
        + f" AND (epc_pk, first_seq) > ({mark}, {mark})"  # a row value: one index range
        + f" ORDER BY epc_pk, first_seq LIMIT {int(blocks)}"
    )
    after = (-1, -1)
    cursor = connection.connection.dbapi_connection.cursor()  # type: ignore[union-attr]
    try:
        while True:
            cursor.execute(sql, (pass_pk, *extra, *after))
            rows = cursor.fetchall()
            if not rows:
                return
            after = (rows[-1][0], rows[-1][1])
            yield _decode(rows)
            if len(rows) < blocks:
                return
    finally:
        cursor.close()


@dataclass(frozen=True)
class BlockIndex:
    """A pass's blocks without their data, in primary-key order ``(epc_pk, first_seq)``."""

    epc_pk: np.ndarray
    first_seq: np.ndarray
    n_reads: np.ndarray

    def reads_per_epc_pk(self) -> tuple[np.ndarray, np.ndarray]:
        """The distinct ``epc_pk`` (ascending) and each one's number of reads."""
        if self.epc_pk.size == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        starts = np.flatnonzero(np.r_[True, self.epc_pk[1:] != self.epc_pk[:-1]])
        return self.epc_pk[starts], np.add.reduceat(self.n_reads, starts)

    def windows(self, reads: int) -> list[tuple[int, int | None]]:
        """``first_seq`` ranges ``[lo, hi)`` (``hi`` None: no bound) of about ``reads`` reads
        each, in ``first_seq`` order: the pass in about file order, a window at a time."""
        if self.first_seq.size == 0:
            return []
        order = np.argsort(self.first_seq, kind="stable")
        seqs, before = self.first_seq[order], np.cumsum(self.n_reads[order]) - self.n_reads[order]
        starts = np.flatnonzero(np.r_[True, np.diff(before // max(1, reads)) > 0])
        lows = seqs[starts].tolist()
        return [(lo, hi) for lo, hi in zip(lows, [*lows[1:], None], strict=True)]

    def window_of(self, first_seq: np.ndarray, windows: list[tuple[int, int | None]]) -> np.ndarray:
        """The window (index into ``windows``) that holds the blocks starting at ``first_seq``."""
        lows = np.asarray([lo for lo, _ in windows], dtype=np.int64)
        return np.searchsorted(lows, first_seq, side="right") - 1


def block_index(connection: Connection, pass_pk: int, fetch: int = 50_000) -> BlockIndex:
    """The keys and read counts of pass ``pass_pk``'s blocks, without decoding any (an index range)."""
    cursor = connection.connection.dbapi_connection.cursor()  # type: ignore[union-attr]
    mark = "%s" if connection.dialect.name == "postgresql" else "?"
    parts: list[np.ndarray] = []
    try:
        cursor.execute(
            f"SELECT epc_pk, first_seq, n_reads FROM read_blocks WHERE pass_pk = {mark} ORDER BY epc_pk, first_seq",
            (pass_pk,),
        )
        while rows := cursor.fetchmany(fetch):
            parts.append(np.asarray(rows, dtype=np.int64).reshape(-1, 3))
    finally:
        cursor.close()
    keys = np.vstack(parts) if parts else np.zeros((0, 3), dtype=np.int64)
    return BlockIndex(keys[:, 0].copy(), keys[:, 1].copy(), keys[:, 2].copy())


def iter_windows(
    connection: Connection, pass_pk: int, index: BlockIndex, windows: list[tuple[int, int | None]]
) -> Iterator[tuple[dict[str, np.ndarray], list[str]]]:
    """The pass's decoded reads one ``first_seq`` window (:meth:`BlockIndex.windows`) at a time,
    as :func:`_decode` gives them: each window's blocks fetched by their EPC keys and seq range
    (index ranges of the primary key), so a window costs its own blocks, not a scan of the pass."""
    postgres = connection.dialect.name == "postgresql"
    mark = "%s" if postgres else "?"
    window = index.window_of(index.first_seq, windows)
    order = np.argsort(window, kind="stable")
    bounds = np.searchsorted(window[order], np.arange(len(windows) + 1))
    cursor = connection.connection.dbapi_connection.cursor()  # type: ignore[union-attr]
    try:
        for w, (lo, hi) in enumerate(windows):
            keys = np.unique(index.epc_pk[order[bounds[w] : bounds[w + 1]]]).tolist()
            seq = f" AND first_seq >= {mark}" + ("" if hi is None else f" AND first_seq < {mark}")
            seq_args = (lo,) if hi is None else (lo, hi)
            rows: list[tuple] = []
            for start in range(0, len(keys), _BATCH):
                batch = keys[start : start + _BATCH]
                if postgres:
                    cursor.execute(
                        _SELECT.format(p=mark) + " AND epc_pk = ANY(%s)" + seq, (pass_pk, batch, *seq_args)
                    )
                else:
                    listed = ", ".join([mark] * len(batch))
                    cursor.execute(
                        _SELECT.format(p=mark) + f" AND epc_pk IN ({listed})" + seq,
                        (pass_pk, *batch, *seq_args),
                    )
                rows.extend(cursor.fetchall())
            if rows:
                yield _decode(rows)
            else:
                yield {}, []
    finally:
        cursor.close()


def _epc_keys(connection: Connection, epcs: Sequence[str]) -> dict[int, str]:
    wanted = sorted({e.upper() for e in epcs})
    found: dict[int, str] = {}
    for start in range(0, len(wanted), _BATCH):
        batch = wanted[start : start + _BATCH]
        found.update(
            {pk: epc for epc, pk in connection.execute(select(Epc.epc, Epc.id).where(Epc.epc.in_(batch)))}
        )
    return found


def epc_names(connection: Connection, pks: list[int]) -> dict[int, str]:
    """EPC string per ``epcs.id``, in batches below SQLite's bound-parameter limit."""
    names: dict[int, str] = {}
    for start in range(0, len(pks), _BATCH):
        batch = pks[start : start + _BATCH]
        names.update(dict(connection.execute(select(Epc.id, Epc.epc).where(Epc.id.in_(batch))).all()))
    return names


def load_reads(
    engine_or_session: Engine | Session | Connection, pass_pk: int, epcs: Sequence[str] | None = None
) -> ReadTable:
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
    names = None
    if epcs is not None:
        names = _epc_keys(connection, epcs)
        if not names:
            return empty_table()
    rows = _fetch(connection, pass_pk, None if names is None else sorted(names))
    if not rows:
        return empty_table()
    raw, readers = _decode(rows)
    return _table(connection, raw, readers, names)


_FLOAT_COLUMNS = (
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
)


def _table(
    connection: Connection, raw: dict[str, np.ndarray], readers: list, names: dict[int, str] | None
) -> ReadTable:
    """The sorted ReadTable from fetched columns (``reader_code`` indexes ``readers``, -1 = unknown)."""
    epc_pk = raw["epc_pk"].astype(np.int64)
    distinct, inverse = np.unique(epc_pk, return_inverse=True)
    if names is None:
        names = epc_names(connection, distinct.tolist())
    # Codes that sort like the EPC strings, so one lexsort orders by EPC.
    by_name = sorted(range(len(distinct)), key=lambda i: names[int(distinct[i])])
    rank = np.empty(len(distinct), dtype=np.int64)
    rank[by_name] = np.arange(len(distinct))
    epc_code = rank[inverse]
    reader_code = raw["reader_code"].astype(np.int64)
    t_s = raw["t_s"].astype(np.float64)
    port = raw["antenna_port"].astype(np.int64)
    order = np.lexsort((t_s, port, reader_code, epc_code))
    epc_strings = np.asarray([names[int(pk)] for pk in distinct], dtype=object)
    reader_names = np.asarray([*readers, None], dtype=object)  # code -1 picks the last: None
    table = make_table(
        {
            "t_s": t_s[order],
            "epc": epc_strings[inverse[order]],
            "antenna_port": port[order],
            "reader_id": reader_names[reader_code[order]],
            **{
                name: raw[name][order].astype(np.float64)
                for name in _FLOAT_COLUMNS
                if name != "channel_index"
            },
            "channel_index": raw["channel_index"][order].astype(np.int64),
        }
    )
    return table
