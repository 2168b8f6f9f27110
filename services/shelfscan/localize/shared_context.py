"""What every shard of a pass shares, as JSON that restores it bit for bit: the pass calibration
and the sweeps of the whole pass's trajectory.

Shards must give the estimates the unsharded pass gives, so they must not re-estimate either
from their own reads (a shard sees only the reads of its tags, hence only part of the
trajectory). Arrays are stored as their raw bytes (base64) with their dtype, floats as
``float.hex``: exact, and NaN survives PostgreSQL's JSONB, which refuses NaN numbers.
"""

from __future__ import annotations

import base64
import dataclasses
from typing import Any

import numpy as np

from shelfscan.localize.api import PassCalibration, Sweep


def _encode(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "OUS":
            return {"list": [None if v is None else str(v) for v in value.tolist()], "dtype": value.dtype.str}
        data = np.ascontiguousarray(value)
        return {
            "b64": base64.b64encode(data.tobytes()).decode(),
            "dtype": data.dtype.str,
            "shape": data.shape,
        }
    if isinstance(value, float | np.floating):
        return {"float": float(value).hex()}
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, tuple):
        return {"tuple": [_encode(v) for v in value]}
    return value


def _decode(value: Any) -> Any:
    if isinstance(value, dict):
        if "b64" in value:
            raw = base64.b64decode(value["b64"])
            return np.frombuffer(raw, dtype=np.dtype(value["dtype"])).reshape(value["shape"]).copy()
        if "list" in value:
            return np.asarray(value["list"], dtype=np.dtype(value["dtype"]))
        if "float" in value:
            return float.fromhex(value["float"])
        if "tuple" in value:
            return tuple(_decode(v) for v in value["tuple"])
    return value


def _fields(obj: Any) -> dict[str, Any]:
    return {f.name: _encode(getattr(obj, f.name)) for f in dataclasses.fields(obj)}


def encode_context(calibration: PassCalibration | None, sweeps: tuple[Sweep, ...]) -> dict[str, Any]:
    """A JSON-storable form of ``calibration`` and ``sweeps``."""
    return {
        "calibration": None if calibration is None else _fields(calibration),
        "sweeps": [_fields(s) for s in sweeps],
    }


def decode_context(stored: dict[str, Any]) -> tuple[PassCalibration | None, tuple[Sweep, ...]]:
    """The inverse of :func:`encode_context`."""
    cal = stored.get("calibration")
    calibration = None if cal is None else PassCalibration(**{k: _decode(v) for k, v in cal.items()})
    sweeps = tuple(Sweep(**{k: _decode(v) for k, v in s.items()}) for s in stored.get("sweeps", []))
    return calibration, sweeps
