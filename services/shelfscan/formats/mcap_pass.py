"""The robot-pass MCAP format (formats.md section 1): topic names, schemas, and a writer.

Everything that writes a pass MCAP (the simulator, the LLRP collector, tests) goes through
:class:`PassMcapWriter`, so the schemas live in exactly one place. Reading is in
``shelfscan.ingest.mcap``.

Messages are added one at a time (``add_read``, ``add_transforms``) or, for a whole simulated
pass, encoded from columns in bulk (:func:`encode_reads`, :func:`encode_transforms`) and added with
:meth:`PassMcapWriter.add_encoded`. Both give the same bytes: the bulk encoders fill a template
whose numbers are formatted as ``json.dumps`` formats them (``repr`` of the float, ``%d`` of the
int), in the same key order.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType

from shelfscan.formats.mcap_writer import McapWriter

READS_TOPIC = "/rfid/reads"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
POSE_TOPIC = "/robot/pose"

READ_SCHEMA_NAME = "shelfscan.RfidRead"
TF_SCHEMA_NAME = "foxglove.FrameTransforms"
POSE_SCHEMA_NAME = "foxglove.PoseInFrame"

PASS_METADATA = "shelfscan.pass"
ANTENNAS_METADATA = "shelfscan.antennas"

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}

READ_SCHEMA: dict[str, Any] = {
    "title": READ_SCHEMA_NAME,
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "epc": {"type": "string"},
        "antenna_port": {"type": "integer", "minimum": 1},
        "phase_rad": {"type": "number"},
        "rssi_dbm": {"type": "number"},
        "frequency_hz": {"type": "number"},
        "reader_id": {"type": "string"},
        "channel_index": {"type": "integer"},
        "doppler_hz": {"type": "number"},
    },
    "required": ["timestamp", "epc", "antenna_port", "phase_rad", "rssi_dbm", "frequency_hz"],
}

_FRAME_TRANSFORM = {
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _VEC3,
        "rotation": _QUAT,
    },
}
TF_SCHEMA: dict[str, Any] = {
    "title": TF_SCHEMA_NAME,
    "type": "object",
    "properties": {"transforms": {"type": "array", "items": _FRAME_TRANSFORM}},
}
POSE_SCHEMA: dict[str, Any] = {
    "title": POSE_SCHEMA_NAME,
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "pose": {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}},
    },
}


def antenna_frame(port: int) -> str:
    """The default frame id of reader antenna ``port`` (formats.md section 1)."""
    return f"rfid_ant_{port}"


def to_stamp(t_s: float) -> dict[str, int]:
    """Seconds since the epoch as a Foxglove ``{sec, nsec}`` time."""
    sec = math.floor(t_s)
    nsec = int(round((t_s - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return {"sec": int(sec), "nsec": nsec}


def to_ns(t_s: float) -> int:
    stamp = to_stamp(t_s)
    return stamp["sec"] * 1_000_000_000 + stamp["nsec"]


def to_ns_array(t_s: np.ndarray) -> np.ndarray:
    """:func:`to_ns` of every element (int64 ns): the same floor, the same round half to even."""
    t = np.asarray(t_s, dtype=np.float64)
    if not np.isfinite(t).all():
        raise ValueError("a time is not finite")
    sec = np.floor(t)
    nsec = np.round((t - sec) * 1e9)
    return sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)


def _float_texts(values: np.ndarray, field: str) -> list[str]:
    """``json.dumps`` of each float (its ``repr``), formatting each distinct value once.

    Reads repeat few values (phase in 4096 steps, RSSI in 0.5 dB, 50 channels), and ``repr`` of a
    float is the costly part of encoding a read; values are told apart by their bits, so ``-0.0``
    keeps its sign.
    """
    v = np.ascontiguousarray(values, dtype=np.float64)
    if not np.isfinite(v).all():
        raise ValueError(f"{field}: a value is not finite (JSON has no NaN or infinity)")
    bits, inverse = np.unique(v.view(np.int64), return_inverse=True)
    if bits.shape[0] * 4 > v.shape[0]:  # mostly distinct values: formatting them all is cheaper
        return list(map(float.__repr__, v.tolist()))
    texts = list(map(float.__repr__, bits.view(np.float64).tolist()))
    return [texts[i] for i in inverse.reshape(-1).tolist()]


def _string_texts(values: Sequence[str] | np.ndarray, field: str) -> list[str]:
    """``json.dumps`` of each string (quotes, escapes): plain ASCII text needs only its quotes."""
    items = values.tolist() if isinstance(values, np.ndarray) else list(values)
    try:
        joined = "".join(items)
    except TypeError:
        raise ValueError(f"{field}: a value is not a string") from None
    if joined.isascii() and joined.isprintable() and '"' not in joined and "\\" not in joined:
        return [f'"{v}"' for v in items]
    cache: dict[str, str] = {}
    texts = []
    for v in items:
        text = cache.get(v)
        if text is None:
            text = cache[v] = json.dumps(v)
        texts.append(text)
    return texts


def _int_column(values: np.ndarray, field: str, n: int) -> list[int]:
    v = np.asarray(values)
    if v.shape != (n,):
        raise ValueError(f"{field}: {v.shape[0] if v.ndim else 1} values for {n} reads")
    if not np.issubdtype(v.dtype, np.integer):
        if not (np.isfinite(v).all() and (v == np.round(v)).all()):
            raise ValueError(f"{field}: a value is not an integer")
        v = v.astype(np.int64)
    return v.tolist()


def encode_reads(
    t_ns: np.ndarray,
    epc: Sequence[str] | np.ndarray,
    antenna_port: np.ndarray,
    phase_rad: np.ndarray,
    rssi_dbm: np.ndarray,
    frequency_hz: np.ndarray,
    *,
    reader_id: Sequence[str] | np.ndarray | None = None,
    channel_index: np.ndarray | None = None,
    doppler_hz: np.ndarray | None = None,
) -> list[bytes]:
    """The ``shelfscan.RfidRead`` JSON of each read: what :meth:`PassMcapWriter.add_read` writes
    for it, byte for byte (an optional field is given for every read or for none)."""
    ns = np.asarray(t_ns, dtype=np.int64)
    n = ns.shape[0]
    fields: list[tuple[str, str, list[Any]]] = [
        ("epc", "%s", _string_texts(epc, "epc")),
        ("antenna_port", "%d", _int_column(antenna_port, "antenna_port", n)),
        ("phase_rad", "%s", _float_texts(phase_rad, "phase_rad")),
        ("rssi_dbm", "%s", _float_texts(rssi_dbm, "rssi_dbm")),
        ("frequency_hz", "%s", _float_texts(frequency_hz, "frequency_hz")),
    ]
    if reader_id is not None:
        fields.append(("reader_id", "%s", _string_texts(reader_id, "reader_id")))
    if channel_index is not None:
        fields.append(("channel_index", "%d", _int_column(channel_index, "channel_index", n)))
    if doppler_hz is not None:
        fields.append(("doppler_hz", "%s", _float_texts(doppler_hz, "doppler_hz")))
    for name, _, column in fields:
        if len(column) != n:
            raise ValueError(f"{name}: {len(column)} values for {n} reads")
    template = (
        '{"timestamp":{"sec":%d,"nsec":%d}' + "".join(f',"{name}":{fmt}' for name, fmt, _ in fields) + "}"
    )
    columns = [(ns // 1_000_000_000).tolist(), (ns % 1_000_000_000).tolist()] + [c for _, _, c in fields]
    return [text.encode() for text in map(template.__mod__, zip(*columns, strict=True))]


@dataclass(frozen=True)
class TransformSeries:
    """``parent -> child`` sampled at a series of times: translations (n, 3) in m, rotations (n, 4)
    as quaternions (x, y, z, w)."""

    parent: str
    child: str
    translation_m: np.ndarray
    rotation_xyzw: np.ndarray

    def rows(self, lo: int, hi: int) -> TransformSeries:
        """Samples ``lo`` to ``hi - 1``."""
        return TransformSeries(self.parent, self.child, self.translation_m[lo:hi], self.rotation_xyzw[lo:hi])


def encode_transforms(t_ns: np.ndarray, series: Sequence[TransformSeries]) -> list[bytes]:
    """One ``foxglove.FrameTransforms`` JSON per time, holding sample ``i`` of every series: what
    :meth:`PassMcapWriter.add_transforms` writes for the same :class:`Transform` batches."""
    ns = np.asarray(t_ns, dtype=np.int64)
    n = ns.shape[0]
    sec, nsec = (ns // 1_000_000_000).tolist(), (ns % 1_000_000_000).tolist()
    columns: list[list[Any]] = []
    parts = []
    for s in series:
        xyz = np.asarray(s.translation_m, dtype=np.float64)
        q = np.asarray(s.rotation_xyzw, dtype=np.float64)
        if xyz.shape != (n, 3) or q.shape != (n, 4):
            raise ValueError(
                f"{s.parent} -> {s.child}: translations {xyz.shape} and rotations {q.shape} for {n} times"
            )
        columns += [sec, nsec]
        columns += [_float_texts(xyz[:, k], f"{s.child} translation") for k in range(3)]
        columns += [_float_texts(q[:, k], f"{s.child} rotation") for k in range(4)]
        parts.append(
            '{"timestamp":{"sec":%d,"nsec":%d},'
            f'"parent_frame_id":{_json_text(s.parent)},"child_frame_id":{_json_text(s.child)},'
            '"translation":{"x":%s,"y":%s,"z":%s},"rotation":{"x":%s,"y":%s,"z":%s,"w":%s}}'
        )
    template = '{"transforms":[' + ",".join(parts) + "]}"
    return [text.encode() for text in map(template.__mod__, zip(*columns, strict=True))]


def _json_text(value: str) -> str:
    return json.dumps(value).replace("%", "%%")  # it goes into a %-template


@dataclass(frozen=True)
class Transform:
    """``parent -> child`` at time ``t_s``: translation (m) and rotation quaternion (x, y, z, w)."""

    t_s: float
    parent: str
    child: str
    translation_m: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    def as_message(self) -> dict[str, Any]:
        tx, ty, tz = (float(v) for v in self.translation_m)
        qx, qy, qz, qw = (float(v) for v in self.rotation_xyzw)
        return {
            "timestamp": to_stamp(self.t_s),
            "parent_frame_id": self.parent,
            "child_frame_id": self.child,
            "translation": {"x": tx, "y": ty, "z": tz},
            "rotation": {"x": qx, "y": qy, "z": qz, "w": qw},
        }


class PassMcapWriter:
    """Writes one pass MCAP: reads, transforms, optional poses and metadata.

    Use as a context manager. ``flush()`` closes the current chunk and flushes the file, so a crash
    after it loses nothing written before it (the LLRP collector calls it every second).
    """

    def __init__(
        self,
        output: str | Path | IO[bytes],
        *,
        compression: CompressionType = CompressionType.ZSTD,
        chunk_size: int = 1 << 20,
    ) -> None:
        self._own = isinstance(output, (str, Path))
        self._stream: IO[bytes] = open(output, "wb") if self._own else output  # type: ignore[assignment]
        self._writer = McapWriter(
            self._stream, compression=compression, chunk_size=chunk_size, library="shelfscan"
        )
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self._closed = False

    def _channel(self, topic: str) -> int:
        if topic not in self._channels:
            name, schema = {
                READS_TOPIC: (READ_SCHEMA_NAME, READ_SCHEMA),
                TF_TOPIC: (TF_SCHEMA_NAME, TF_SCHEMA),
                TF_STATIC_TOPIC: (TF_SCHEMA_NAME, TF_SCHEMA),
                POSE_TOPIC: (POSE_SCHEMA_NAME, POSE_SCHEMA),
            }[topic]
            schema_id = self._writer.register_schema(
                name=name, encoding="jsonschema", data=json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )
        return self._channels[topic]

    def _add(
        self,
        topic: str,
        message: Mapping[str, Any],
        t_s: float,
        log_t_s: float | None,
        t_ns: int | None = None,
    ) -> None:
        self._sequence += 1
        publish_ns = to_ns(t_s) if t_ns is None else t_ns
        self._writer.add_message(
            channel_id=self._channel(topic),
            log_time=publish_ns if log_t_s is None else to_ns(log_t_s),
            publish_time=publish_ns,
            data=json.dumps(message, separators=(",", ":")).encode(),
            sequence=self._sequence,
        )

    def add_encoded(
        self, topics: Sequence[str], topic_index: np.ndarray, t_ns: np.ndarray, data: Sequence[bytes]
    ) -> None:
        """Messages already encoded (:func:`encode_reads`, :func:`encode_transforms`), in file
        order: ``data[i]`` on topic ``topics[topic_index[i]]`` at ``t_ns[i]`` (publish and log time).

        The file is what adding them one by one would write (a topic's schema and channel records
        go in just before its first message, sequence numbers count on).
        """
        n = len(data)
        topic_index = np.asarray(topic_index, dtype=np.int64)
        t_ns = np.asarray(t_ns, dtype=np.int64)
        if topic_index.shape != (n,) or t_ns.shape != (n,):
            raise ValueError("add_encoded: topic_index, t_ns and data differ in length")
        channel_of = np.zeros(len(topics), dtype=np.int64)
        lo = 0
        while lo < n:
            # up to the first message of a topic without a channel yet
            known = np.array([t in self._channels for t in topics], dtype=bool)
            new = np.flatnonzero(~known[topic_index[lo:]])
            hi = lo + int(new[0]) if new.size else n
            if hi == lo:
                self._channel(topics[int(topic_index[lo])])
                continue
            for k, topic in enumerate(topics):
                if known[k]:
                    channel_of[k] = self._channels[topic]
            self._writer.add_messages(
                channel_of[topic_index[lo:hi]],
                t_ns[lo:hi],
                t_ns[lo:hi],
                self._sequence + 1 + np.arange(hi - lo),
                data[lo:hi],
            )
            self._sequence += hi - lo
            lo = hi

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def add_pass_metadata(self, **fields: str | None) -> None:
        """The ``shelfscan.pass`` record: pass_id, robot_id, site_id, route_id, started_at."""
        self.add_metadata(PASS_METADATA, {k: v for k, v in fields.items() if v is not None})

    def add_read(
        self,
        *,
        t_s: float,
        epc: str,
        antenna_port: int,
        phase_rad: float,
        rssi_dbm: float,
        frequency_hz: float,
        reader_id: str | None = None,
        channel_index: int | None = None,
        doppler_hz: float | None = None,
        log_t_s: float | None = None,
        t_ns: int | None = None,
    ) -> None:
        """One read; ``t_ns`` (integer nanoseconds since the epoch), when given, is the exact time
        and ``t_s`` only its float view, so a reader's integer clock reaches the file unrounded."""
        message: dict[str, Any] = {
            "timestamp": to_stamp(t_s) if t_ns is None else {"sec": t_ns // 10**9, "nsec": t_ns % 10**9},
            "epc": epc,
            "antenna_port": int(antenna_port),
            "phase_rad": float(phase_rad),
            "rssi_dbm": float(rssi_dbm),
            "frequency_hz": float(frequency_hz),
        }
        if reader_id is not None:
            message["reader_id"] = reader_id
        if channel_index is not None:
            message["channel_index"] = int(channel_index)
        if doppler_hz is not None:
            message["doppler_hz"] = float(doppler_hz)
        self._add(READS_TOPIC, message, t_s, log_t_s, t_ns)

    def add_transforms(self, transforms: Iterable[Transform], *, static: bool = False) -> None:
        """One ``foxglove.FrameTransforms`` message holding ``transforms`` (all at one time)."""
        batch = list(transforms)
        if not batch:
            return
        self._add(
            TF_STATIC_TOPIC if static else TF_TOPIC,
            {"transforms": [tf.as_message() for tf in batch]},
            batch[0].t_s,
            None,
        )

    def add_pose(
        self,
        *,
        t_s: float,
        position_m: tuple[float, float, float],
        orientation_xyzw: tuple[float, float, float, float],
        frame_id: str = "map",
    ) -> None:
        x, y, z = (float(v) for v in position_m)
        qx, qy, qz, qw = (float(v) for v in orientation_xyzw)
        message = {
            "timestamp": to_stamp(t_s),
            "frame_id": frame_id,
            "pose": {
                "position": {"x": x, "y": y, "z": z},
                "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
            },
        }
        self._add(POSE_TOPIC, message, t_s, None)

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        if self._own:
            self._stream.close()

    def __enter__(self) -> PassMcapWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
