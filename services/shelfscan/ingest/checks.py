"""Value checks every ingested read passes, whatever file it came from (vectorized over a chunk).

A source hands a chunk's columns and a ``where(i)`` that names row ``i`` in its file
(``pass.csv line 1042``, ``pass.mcap: /rfid/reads message 17``); the first bad row in file order
becomes one InputError such as ``pass.csv line 1042: phase_rad 7.9 is outside [0, 2*pi)``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from shelfscan.errors import InputError
from shelfscan.sites.layout import MAX_EPC_CHARS

TWO_PI = 2.0 * math.pi
#: Storage limits of a stored read (2-byte ports and channels, 4-byte hertz in ``read_blocks``; 64-character reader ids).
MAX_SMALLINT = 32767
MAX_FREQUENCY_HZ = 2**31 - 1
MAX_READER_ID_CHARS = 64
#: A boresight must be a unit vector to within this; it is then normalized exactly.
BORESIGHT_NORM_TOLERANCE = 0.01

_HEX = re.compile(r"[0-9A-Fa-f]+")

Where = Callable[[int], str]


def fmt(value: object) -> str:
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.10g}"
    return str(value)


class _FirstProblem:
    """Collects the earliest bad row over several checks."""

    def __init__(self) -> None:
        self.row: int | None = None
        self.message = ""

    def check(self, bad: np.ndarray, message: Callable[[int], str]) -> None:
        hits = np.flatnonzero(bad)
        if hits.size and (self.row is None or hits[0] < self.row):
            self.row = int(hits[0])
            self.message = message(self.row)

    def raise_if_any(self, where: Where) -> None:
        if self.row is not None:
            raise InputError(f"{where(self.row)}: {self.message}")


def epc_problem(epc: object) -> str | None:
    if not isinstance(epc, str):
        return f"epc {fmt(epc)!r} is not a string"
    if not epc or len(epc) > MAX_EPC_CHARS or not _HEX.fullmatch(epc):
        return f"epc {epc!r} is not a hex EPC of 1 to {MAX_EPC_CHARS} characters"
    return None


def normalize_epcs(epcs: Sequence[object], where: Where) -> tuple[list[str], np.ndarray]:
    """Distinct upper-cased EPCs and each row's index into them; checks each distinct value once."""
    try:
        distinct_raw = list(dict.fromkeys(epcs))
    except TypeError:  # an unhashable value (a JSON list or object)
        distinct_raw = []
        for row, epc in enumerate(epcs):
            if not isinstance(epc, str):
                raise InputError(f"{where(row)}: {epc_problem(epc)}") from None
    bad = [epc for epc in distinct_raw if epc_problem(epc) is not None]
    if bad:
        rows = [list(epcs).index(epc) for epc in bad]
        row = min(rows)
        raise InputError(f"{where(row)}: {epc_problem(epcs[row])}")
    upper = [e.upper() for e in distinct_raw]  # type: ignore[union-attr]
    distinct = list(dict.fromkeys(upper))
    position = {epc: i for i, epc in enumerate(distinct)}
    code_of = {raw: position[up] for raw, up in zip(distinct_raw, upper)}
    return distinct, np.fromiter(map(code_of.__getitem__, epcs), dtype=np.int64, count=len(epcs))


def check_reads(
    columns: Mapping[str, np.ndarray], where: Where, given: Mapping[str, np.ndarray] | None = None
) -> None:
    """Raise InputError for the first row with a value no read can have.

    ``columns`` holds the numeric read-table columns of a chunk; optional float columns hold NaN
    where the file gave no value, and ``given`` marks where it did give one (a given NaN is an error).
    """
    given = given or {}
    p = _FirstProblem()
    t = columns["t_s"]
    p.check(~np.isfinite(t), lambda i: f"timestamp {fmt(t[i])} is not a finite number")
    p.check(np.isfinite(t) & (t < 0), lambda i: f"timestamp {fmt(t[i])} is before 1970")
    port = columns["antenna_port"]
    p.check(
        (port < 1) | (port > MAX_SMALLINT), lambda i: f"antenna_port {port[i]} is outside [1, {MAX_SMALLINT}]"
    )
    phase = columns["phase_rad"]
    p.check(~np.isfinite(phase), lambda i: f"phase_rad {fmt(phase[i])} is not a finite number")
    p.check(
        np.isfinite(phase) & ((phase < 0) | (phase >= TWO_PI)),
        lambda i: f"phase_rad {fmt(phase[i])} is outside [0, 2*pi)",
    )
    rssi = columns["rssi_dbm"]
    p.check(~np.isfinite(rssi), lambda i: f"rssi_dbm {fmt(rssi[i])} is not a finite number")
    f = columns["frequency_hz"]
    p.check(~np.isfinite(f), lambda i: f"frequency_hz {fmt(f[i])} is not a finite number")
    p.check(np.isfinite(f) & (f <= 0), lambda i: f"frequency_hz {fmt(f[i])} is not positive")
    p.check(
        np.isfinite(f) & (f > MAX_FREQUENCY_HZ),
        lambda i: f"frequency_hz {fmt(f[i])} is above {MAX_FREQUENCY_HZ}",
    )
    for name in ("antenna_x_m", "antenna_y_m", "antenna_z_m"):
        if name in columns:
            v = columns[name]
            p.check(~np.isfinite(v), lambda i, v=v, name=name: f"{name} {fmt(v[i])} is not a finite number")
    if "channel_index" in columns:
        ch = columns["channel_index"]
        p.check(
            (ch != -1) & ((ch < 1) | (ch > MAX_SMALLINT)),
            lambda i: f"channel_index {ch[i]} is outside [1, {MAX_SMALLINT}]",
        )
    for name in ("doppler_hz", "antenna_bx", "antenna_by", "antenna_bz"):
        if name in given:
            v, mask = columns[name], given[name]
            p.check(
                mask & ~np.isfinite(v), lambda i, v=v, name=name: f"{name} {fmt(v[i])} is not a finite number"
            )
    p.raise_if_any(where)


def check_boresight(b: np.ndarray, given: np.ndarray, where: Where) -> np.ndarray:
    """Boresights ``(n, 3)`` given as unit vectors, normalized exactly; rows not given stay NaN."""
    p = _FirstProblem()
    norm = np.linalg.norm(np.where(given[:, None], b, 0.0), axis=1)
    p.check(
        given & (np.abs(norm - 1.0) > BORESIGHT_NORM_TOLERANCE),
        lambda i: (
            f"antenna boresight ({', '.join(fmt(x) for x in b[i])}) is not a unit vector (length {fmt(norm[i])})"
        ),
    )
    p.raise_if_any(where)
    out = np.full_like(b, np.nan)
    out[given] = b[given] / norm[given, None]
    return out


def check_reader_ids(reader_ids: Sequence[object], where: Where) -> None:
    def bad(value: object) -> bool:
        return value is not None and (
            not isinstance(value, str) or len(value) > MAX_READER_ID_CHARS or "\x00" in value
        )

    try:
        distinct = set(reader_ids)
    except TypeError:  # an unhashable value is bad anyway
        distinct = {None, object()}
    if not any(bad(v) for v in distinct):
        return
    row = next(i for i, v in enumerate(reader_ids) if bad(v))
    raise InputError(
        f"{where(row)}: reader_id {fmt(reader_ids[row])!r} is not a string of at most "
        f"{MAX_READER_ID_CHARS} characters without NUL bytes"
    )
