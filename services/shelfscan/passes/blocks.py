"""The codec of ``read_blocks``: one tag's reads of one pass as a compressed column block.

A block holds ``n`` reads of one EPC in one pass, in file order (``seq`` ascending). Its payload is
one format byte, then ``n`` fixed-width records "shuffled" into byte planes (byte ``j`` of every
record, then byte ``j + 1``, ...), compressed with zlib:

====================  =========  =====================================================
field                 type       stored as
====================  =========  =====================================================
``seq``               ``<u4``    ``seq[i] - seq[i - 1]`` (0 for the first: the row's ``first_seq``)
``t_s``               ``<i8``    the IEEE bits, ``bits[i] - bits[i - 1]`` (the first: its bits)
``antenna_port``      ``<i2``    as is
``reader_code``       ``<i2``    index into the row's ``readers`` list, -1 = unknown
``phase_rad`` ...     float      ``rssi_dbm``, ``antenna_*_m``, ``boresight_*``, ``doppler_hz``:
                                 IEEE bits as is (NaN = unknown)
``frequency_hz``      ``<i4``    as is (whole hertz)
``channel_index``     ``<i2``    as is, -1 = unknown
====================  =========  =====================================================

Shuffling is what makes zlib work on numbers: the high bytes of a column (exponents, the top of
a slowly changing time) become long runs, while the noisy low bytes stay where they cannot spoil
them (the blosc "shuffle" filter, Alted 2010). Differences of the bit patterns are exact integer
arithmetic (wrapping in 64 bits), so decoding gives back every bit. The measured floats are 4 bytes
on PostgreSQL (``REAL`` before blocks) and 8 bytes on SQLite (whose ``REAL`` is always a double),
so each database keeps exactly the precision it kept row by row; the format byte says which.
Differencing the antenna positions too was measured and left out: on the ``aisle`` preset it made
the blocks 0.2 B/read *larger* (odometry noise dominates their low bytes).
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence

import numpy as np

#: format byte -> width of the measured floats in bytes.
FLOAT_BYTES = {1: 4, 2: 8}
FORMAT_OF_FLOAT_BYTES = {v: k for k, v in FLOAT_BYTES.items()}

#: Measured float columns, in record order.
FLOAT_FIELDS = (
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
#: Every column a block gives back (``reader_code`` indexes the block's reader list).
FIELDS = ("seq", "t_s", "antenna_port", "reader_code", *FLOAT_FIELDS, "frequency_hz", "channel_index")

_ZLIB_LEVEL = 6  # level 9 saved 0.1 B/read on the aisle preset at 1.6x the encoding time


def record_dtype(float_bytes: int) -> np.dtype:
    """The unshuffled record of one read (the table in the module docstring)."""
    f = f"<u{float_bytes}"
    return np.dtype(
        [
            ("seq", "<u4"),
            ("t_s", "<i8"),
            ("antenna_port", "<i2"),
            ("reader_code", "<i2"),
            *((name, f) for name in FLOAT_FIELDS),
            ("frequency_hz", "<i4"),
            ("channel_index", "<i2"),
        ]
    )


def _float_view(values: np.ndarray, float_bytes: int) -> np.ndarray:
    dtype = np.float32 if float_bytes == 4 else np.float64
    return np.ascontiguousarray(np.asarray(values, dtype=np.float64).astype(dtype)).view(f"<u{float_bytes}")


def encode_blocks(columns: Mapping[str, np.ndarray], starts: np.ndarray, float_bytes: int) -> list[bytes]:
    """Payloads of consecutive blocks: block ``k`` is rows ``starts[k]:starts[k + 1]`` of ``columns``.

    ``columns`` holds :data:`FIELDS` (``seq`` ascending inside each block; ``t_s`` float64, the
    measured floats float64 or narrower, NaN = unknown) with rows already grouped by block.
    """
    n = len(columns["seq"])
    record = np.empty(n, dtype=record_dtype(float_bytes))
    seq = np.asarray(columns["seq"], dtype=np.int64)
    t_bits = np.ascontiguousarray(np.asarray(columns["t_s"], dtype=np.float64)).view(np.int64)
    first = np.zeros(n, dtype=bool)
    first[starts] = True
    # x[i] - x[i-1] inside a block; the first of a block keeps 0 (seq) or its full value (t_s)
    seq_delta = np.diff(seq, prepend=seq[:1])
    seq_delta[first] = 0
    if np.any(seq_delta < 0):
        raise ValueError("reads of a block must be in seq order")
    record["seq"] = seq_delta
    t_delta = t_bits.copy()
    t_delta[1:] -= t_bits[:-1]
    t_delta[first] = t_bits[first]
    record["t_s"] = t_delta
    record["antenna_port"] = columns["antenna_port"]
    record["reader_code"] = columns["reader_code"]
    for name in FLOAT_FIELDS:
        record[name] = _float_view(columns[name], float_bytes)
    record["frequency_hz"] = columns["frequency_hz"]
    record["channel_index"] = columns["channel_index"]
    width = record.dtype.itemsize
    raw = record.view(np.uint8).reshape(n, width)
    head = bytes([FORMAT_OF_FLOAT_BYTES[float_bytes]])
    bounds = [*np.asarray(starts).tolist(), n]
    return [
        zlib.compress(head + raw[a:b].T.tobytes(), _ZLIB_LEVEL)
        for a, b in zip(bounds[:-1], bounds[1:], strict=False)
    ]


def decode_blocks(
    payloads: Sequence[bytes], n_reads: Sequence[int], first_seqs: Sequence[int]
) -> dict[str, np.ndarray]:
    """The concatenated reads of the blocks, in block order: :data:`FIELDS` as int64 / float64.

    ``seq`` is absolute (``first_seqs`` plus the stored differences); floats are widened exactly.
    """
    counts = np.asarray(n_reads, dtype=np.int64)
    total = int(counts.sum())
    # Blocks of one database share one format; a mixed set is decoded per format and merged.
    raws = [zlib.decompress(p) for p in payloads]
    block_format = np.fromiter((r[0] for r in raws), dtype=np.int64, count=len(raws))
    out: dict[str, np.ndarray] = {}
    ends = np.cumsum(counts)
    starts = ends - counts
    for fmt in np.unique(block_format).tolist():
        if fmt not in FLOAT_BYTES:
            raise ValueError(f"read block format {fmt} is unknown (a newer shelfscan wrote it)")
        mine = np.flatnonzero(block_format == fmt)
        dtype = record_dtype(FLOAT_BYTES[fmt])
        width = dtype.itemsize
        m = int(counts[mine].sum())
        raw = np.empty((m, width), dtype=np.uint8)
        at = 0
        for k in mine.tolist():
            c = int(counts[k])
            planes = np.frombuffer(raws[k], dtype=np.uint8, offset=1)
            if planes.size != c * width:
                raise ValueError(f"read block of {c} reads has {planes.size} bytes, expected {c * width}")
            raw[at : at + c] = planes.reshape(width, c).T
            at += c
        record = raw.view(dtype).reshape(m)
        rows = (
            np.concatenate([np.arange(starts[k], ends[k]) for k in mine.tolist()])
            if len(mine) < len(raws)
            else None
        )
        _unpack(
            record,
            counts[mine],
            np.asarray(first_seqs, dtype=np.int64)[mine],
            FLOAT_BYTES[fmt],
            out,
            rows,
            total,
        )
    if not out:
        out = {
            name: np.zeros(0, dtype=np.float64 if name in FLOAT_FIELDS or name == "t_s" else np.int64)
            for name in FIELDS
        }
    return out


def _unpack(
    record: np.ndarray,
    counts: np.ndarray,
    first_seqs: np.ndarray,
    float_bytes: int,
    out: dict[str, np.ndarray],
    rows: np.ndarray | None,
    total: int,
) -> None:
    """Undo the differences of one format's records and write them to ``out`` (at ``rows``)."""
    ends = np.cumsum(counts)
    block = np.repeat(np.arange(len(counts)), counts)

    def segmented_cumsum(delta: np.ndarray) -> np.ndarray:
        # cumsum over all blocks, minus the running total before each block (int64 wraps alike)
        total_sum = np.cumsum(delta)
        before = np.concatenate([[0], total_sum[ends[:-1] - 1]]) if len(counts) else np.zeros(0, np.int64)
        return total_sum - before[block]

    values = {
        "seq": segmented_cumsum(record["seq"].astype(np.int64)) + first_seqs[block],
        "t_s": segmented_cumsum(record["t_s"].astype(np.int64)).view(np.float64),
        "antenna_port": record["antenna_port"].astype(np.int64),
        "reader_code": record["reader_code"].astype(np.int64),
        "frequency_hz": record["frequency_hz"].astype(np.float64),
        "channel_index": record["channel_index"].astype(np.int64),
    }
    float_type = np.float32 if float_bytes == 4 else np.float64
    for name in FLOAT_FIELDS:
        values[name] = np.ascontiguousarray(record[name]).view(float_type).astype(np.float64)
    for name, v in values.items():
        if rows is None:
            out[name] = v
        else:
            if name not in out:
                out[name] = np.empty(total, dtype=v.dtype)
            out[name][rows] = v
