"""Reading a robot pass from MCAP (formats.md section 1): transforms first, then reads in chunks.

Messages need not be sorted by log time, and reads may come before the transforms that place
them, so the file is read twice: once for the transforms (``/tf``, ``/tf_static``,
``/robot/pose``; far fewer than reads, held in memory) and once for the reads, decoded and placed a
chunk at a time. With ``--poses`` the transforms come from a second MCAP as well.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from shelfscan.errors import InputError
from shelfscan.formats.mcap_pass import (
    ANTENNAS_METADATA,
    PASS_METADATA,
    POSE_TOPIC,
    READS_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    antenna_frame,
)
from shelfscan.ingest.batch import Batch
from shelfscan.ingest.checks import check_reader_ids, check_reads, normalize_epcs
from shelfscan.ingest.limits import InputLimits
from shelfscan.ingest.mcap_records import McapFormatError, McapRecordReader, MessageBatch
from shelfscan.ingest.ros2 import CdrDecoder
from shelfscan.ingest.transforms import TransformTree, quat_rotate

TRANSFORM_TOPICS = {TF_TOPIC, TF_STATIC_TOPIC, POSE_TOPIC}
ROBOT_FRAME = "base_link"
REJECT_OUTSIDE_SPAN = "outside the transforms' time span"
_BORESIGHT_IN_ANTENNA = np.array([1.0, 0.0, 0.0])  # +x of the antenna frame (formats.md)


def reject_unknown_frame(frame: str) -> str:
    return f"no transform from map to antenna frame {frame}"


@dataclass
class McapTransforms:
    tree: TransformTree
    pass_metadata: dict[str, str]
    antenna_frames: dict[int, str]


def _messages(reader: McapRecordReader, name: str) -> Iterator[MessageBatch]:
    """The wanted messages chunk by chunk as JSON, with format errors named after the file.

    CDR-encoded messages (a ROS 2 bag) are decoded and given in their JSON form
    (:mod:`shelfscan.ingest.ros2`), so every reader below takes one encoding.
    """
    cdr = CdrDecoder()
    try:
        for batch in reader:
            encodings = {cid: reader.channels[cid] for cid in np.unique(batch.channel_ids).tolist()}
            for info in encodings.values():
                if info.message_encoding not in ("json", "cdr"):
                    raise InputError(
                        f"{name}: channel {info.topic} has message encoding {info.message_encoding!r}; "
                        "shelfscan reads 'json' and ROS 2 'cdr'"
                    )
            if any(info.message_encoding == "cdr" for info in encodings.values()):
                batch = _as_json(batch, reader, cdr, name)
            yield batch
    except McapFormatError as exc:
        raise InputError(f"{name}: {exc}") from exc


def _as_json(batch: MessageBatch, reader: McapRecordReader, cdr: CdrDecoder, name: str) -> MessageBatch:
    data = []
    for k, (cid, raw) in enumerate(zip(batch.channel_ids.tolist(), batch.data, strict=True)):
        info = reader.channels[cid]
        if info.message_encoding == "json":
            data.append(raw)
            continue
        try:
            decode = cdr.for_schema(reader.schemas.get(info.schema_id), info.topic)
            data.append(orjson.dumps(decode(raw)))
        except ValueError as exc:
            raise InputError(f"{name}: {exc}") from exc
        except Exception as exc:  # a CDR payload that does not match its definition
            raise InputError(
                f"{name}: {info.topic} message {k + 1} of its chunk is not valid CDR for its schema: {exc}"
            ) from exc
    return MessageBatch(batch.channel_ids, data)


def _decode(data: list[bytes], where: Callable[[int], str], raw: bytes | None = None) -> list[Any]:
    try:
        return orjson.loads(raw if raw is not None else b"[" + b",".join(data) + b"]")
    except orjson.JSONDecodeError:
        for i, raw in enumerate(data):
            try:
                orjson.loads(raw)
            except orjson.JSONDecodeError as exc:
                raise InputError(f"{where(i)}: not valid JSON: {exc}") from exc
        raise


def _stamp_s(stamp: Any) -> float:
    return int(stamp["sec"]) + int(stamp["nsec"]) * 1e-9


def _vec(obj: Any, keys: str) -> tuple[float, ...]:
    return tuple(float(obj[k]) for k in keys)


def _collect_transforms(
    path: Path,
    name: str,
    tree: TransformTree,
    poses: list[tuple[str, float, tuple, tuple]],
    limits: InputLimits | None = None,
) -> McapRecordReader:
    reader = McapRecordReader(path, TRANSFORM_TOPICS, limits=limits)
    counts: Counter[str] = Counter()
    for batch in _messages(reader, name):
        topics = [reader.channels[cid].topic for cid in batch.channel_ids.tolist()]
        numbers = []
        for topic in topics:
            counts[topic] += 1
            numbers.append(counts[topic])
        messages = _decode(
            batch.data, lambda i, topics=topics, numbers=numbers: f"{name}: {topics[i]} message {numbers[i]}"
        )
        for topic, number, message in zip(topics, numbers, messages):
            try:
                if topic == POSE_TOPIC:
                    pose = message["pose"]
                    poses.append(
                        (
                            str(message["frame_id"]),
                            _stamp_s(message["timestamp"]),
                            _vec(pose["position"], "xyz"),
                            _vec(pose["orientation"], "xyzw"),
                        )
                    )
                    continue
                for tf in message["transforms"]:
                    tree.add(
                        str(tf["parent_frame_id"]),
                        str(tf["child_frame_id"]),
                        _stamp_s(tf["timestamp"]),
                        _vec(tf["translation"], "xyz"),
                        _vec(tf["rotation"], "xyzw"),
                        static=topic == TF_STATIC_TOPIC,
                    )
            except (KeyError, TypeError, ValueError) as exc:
                what = "foxglove.PoseInFrame" if topic == POSE_TOPIC else "foxglove.FrameTransforms"
                detail = f"missing field {exc}" if isinstance(exc, KeyError) else str(exc)
                raise InputError(f"{name}: {topic} message {number}: not a valid {what}: {detail}") from exc
    return reader


def read_transforms(
    path: Path,
    name: str,
    poses_path: Path | None = None,
    poses_name: str | None = None,
    limits: InputLimits | None = None,
) -> McapTransforms:
    """Every transform of the pass (and of the poses file), its ``shelfscan.pass`` metadata and antenna frames."""
    tree = TransformTree()
    poses: list[tuple[str, float, tuple, tuple]] = []
    reader = _collect_transforms(path, name, tree, poses, limits)
    metadata = reader.metadata
    if poses_path is not None:
        poses_reader = _collect_transforms(poses_path, poses_name or poses_path.name, tree, poses, limits)
        metadata = {**poses_reader.metadata, **metadata}
    if poses and not tree.has_child(ROBOT_FRAME):
        # /robot/pose is the alternative to map -> base_link on /tf (formats.md), never both.
        for parent, t_s, xyz, q in poses:
            tree.add(parent, ROBOT_FRAME, t_s, xyz, q, static=False)
    if len(tree) == 0:
        hint = "" if poses_path is not None else " (a reads-only MCAP needs --poses POSES.mcap)"
        raise InputError(f"{name}: no transforms on {TF_TOPIC}, {TF_STATIC_TOPIC} or {POSE_TOPIC}{hint}")
    antennas: dict[int, str] = {}
    for port, frame in metadata.get(ANTENNAS_METADATA, {}).items():
        try:
            antennas[int(port)] = str(frame)
        except ValueError as exc:
            raise InputError(
                f"{name}: metadata {ANTENNAS_METADATA}: port {port!r} is not an integer"
            ) from exc
    try:
        tree.chain(ROBOT_FRAME)  # surfaces cycles and multiple parents now, naming the file
    except InputError as exc:
        raise InputError(f"{name}: {exc}") from exc
    return McapTransforms(tree, dict(metadata.get(PASS_METADATA, {})), antennas)


_NUMBER = (int, float)
_OPTIONAL_FIELDS = ("reader_id", "channel_index", "doppler_hz")


def _message_problem(m: Any) -> str | None:
    """What is wrong with one ``shelfscan.RfidRead`` message (the slow path, for the error)."""
    if not isinstance(m, dict):
        return "not a JSON object"
    for key in ("timestamp", "epc", "antenna_port", "phase_rad", "rssi_dbm", "frequency_hz"):
        if key not in m:
            return f"missing field {key}"
    stamp = m["timestamp"]
    if not isinstance(stamp, dict) or not all(
        isinstance(stamp.get(k), int) and not isinstance(stamp.get(k), bool) for k in ("sec", "nsec")
    ):
        return f"timestamp {orjson.dumps(stamp).decode()} is not {{sec, nsec}} integers"
    if not 0 <= stamp["nsec"] < 1_000_000_000:
        return f"timestamp nsec {stamp['nsec']} is outside [0, 10^9)"
    for key in ("antenna_port", "channel_index"):
        if (m.get(key) is not None or key == "antenna_port") and (type(m[key]) is not int):
            return f"{key} {orjson.dumps(m[key]).decode()} is not an integer"
    for key in ("phase_rad", "rssi_dbm", "frequency_hz", "doppler_hz"):
        if (m.get(key) is not None or key != "doppler_hz") and type(m[key]) not in _NUMBER:
            return f"{key} {orjson.dumps(m[key]).decode()} is not a number"
    return None


def _typed(values: list[Any], allowed: tuple[type, ...]) -> bool:
    return set(map(type, values)) <= set(allowed)


def _columns(
    messages: list[Any], where: Callable[[int], str], present: set[str]
) -> tuple[dict[str, np.ndarray], list[Any], dict[str, np.ndarray]]:
    """Read-table columns of decoded messages: one list comprehension per field, then numpy.

    ``present`` names the optional fields that occur in the chunk at all (a substring test on the
    raw JSON), so absent ones cost nothing per message.
    """
    n = len(messages)
    nothing = [None] * n
    try:
        stamps = [m["timestamp"] for m in messages]
        sec = [s["sec"] for s in stamps]
        nsec = [s["nsec"] for s in stamps]
        epc = [m["epc"] for m in messages]
        port = [m["antenna_port"] for m in messages]
        phase = [m["phase_rad"] for m in messages]
        rssi = [m["rssi_dbm"] for m in messages]
        freq = [m["frequency_hz"] for m in messages]
        reader = [m.get("reader_id") for m in messages] if "reader_id" in present else nothing
        channel = [m.get("channel_index") for m in messages] if "channel_index" in present else nothing
        doppler = [m.get("doppler_hz") for m in messages] if "doppler_hz" in present else nothing
        ok = (
            _typed(sec, (int,))
            and _typed(nsec, (int,))
            and _typed(port, (int,))
            and _typed(phase, _NUMBER)
            and _typed(rssi, _NUMBER)
            and _typed(freq, _NUMBER)
            and _typed(channel, (int, type(None)))
            and _typed(doppler, (*_NUMBER, type(None)))
        )
        sec_a = np.asarray(sec, dtype=np.int64) if ok else None
        nsec_a = np.asarray(nsec, dtype=np.int64) if ok else None
        if ok and (sec_a.min() < 0 or nsec_a.min() < 0 or nsec_a.max() >= 1_000_000_000):  # type: ignore[union-attr]
            ok = False
    except (KeyError, TypeError, AttributeError, OverflowError):
        ok = False
    if not ok:
        for i, m in enumerate(messages):
            problem = _message_problem(m)
            if problem is not None:
                raise InputError(f"{where(i)}: {problem}")
        raise InputError(f"{where(0)}: malformed shelfscan.RfidRead message")
    if "doppler_hz" in present:
        given_doppler = np.fromiter((d is not None for d in doppler), dtype=bool, count=n)
    else:
        given_doppler = np.zeros(n, dtype=bool)
    columns = {
        "t_s": sec_a.astype(np.float64) + nsec_a * 1e-9,  # type: ignore[union-attr]
        "antenna_port": np.asarray(port, dtype=np.int64),
        "phase_rad": np.asarray(phase, dtype=np.float64),
        "rssi_dbm": np.asarray(rssi, dtype=np.float64),
        "frequency_hz": np.asarray(freq, dtype=np.float64),
        "channel_index": (
            np.asarray([-1 if c is None else c for c in channel], dtype=np.int64)
            if "channel_index" in present
            else np.full(n, -1, dtype=np.int64)
        ),
        # numpy turns None (absent) into NaN
        "doppler_hz": np.asarray(doppler, dtype=np.float64)
        if "doppler_hz" in present
        else np.full(n, np.nan),
        "reader_id": np.asarray(reader, dtype=object),
    }
    return columns, epc, {"doppler_hz": given_doppler}


def place(
    transforms: McapTransforms, t_s: np.ndarray, ports: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Counter[str]]:
    """Antenna position and boresight in ``map`` for each read: ``(xyz (n,3), boresight (n,3), placed (n,), reasons)``."""
    n = len(t_s)
    xyz = np.full((n, 3), np.nan)
    boresight = np.full((n, 3), np.nan)
    placed = np.zeros(n, dtype=bool)
    reasons: Counter[str] = Counter()
    for port in np.unique(ports).tolist():
        rows = np.flatnonzero(ports == port)
        frame = transforms.antenna_frames.get(port, antenna_frame(port))
        pose = transforms.tree.lookup(frame, t_s[rows])
        if pose is None:
            reasons[reject_unknown_frame(frame)] += len(rows)
            continue
        p_xyz, p_q, inside = pose
        xyz[rows] = p_xyz
        boresight[rows] = quat_rotate(p_q, _BORESIGHT_IN_ANTENNA)
        placed[rows] = inside
        if not inside.all():
            reasons[REJECT_OUTSIDE_SPAN] += int((~inside).sum())
    return xyz, boresight, placed, reasons


def reads_in_summary(path: Path) -> int | None:
    """How many ``/rfid/reads`` messages the file's summary counts, or None without a usable summary.

    Only for progress (the ETA of ``shelfscan ingest``): the reads themselves are counted and
    checked as they are parsed, so a summary that lies or fails to parse changes nothing else.
    """
    from mcap.reader import make_reader

    try:
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # noqa: BLE001 - a broken summary is the parser's to report, not the ETA's
        return None
    if summary is None or summary.statistics is None:
        return None
    counts = summary.statistics.channel_message_counts
    found = [counts.get(cid, 0) for cid, ch in summary.channels.items() if ch.topic == READS_TOPIC]
    return sum(found) if found else None


def iter_batches(
    path: Path, name: str, transforms: McapTransforms, chunk_reads: int, limits: InputLimits | None = None
) -> Iterator[Batch]:
    """The pass's reads, decoded, checked and placed, ``chunk_reads`` (or one MCAP chunk more) at a time."""
    reader = McapRecordReader(path, {READS_TOPIC}, limits=limits)
    pending: list[bytes] = []
    first_number = 1  # 1-based number of the first pending read message, for error messages
    total = 0
    for batch in _messages(reader, name):
        pending.extend(batch.data)
        if len(pending) >= chunk_reads:
            yield _batch(pending, first_number, name, transforms)
            first_number += len(pending)
            total += len(pending)
            pending = []
    if pending:
        total += len(pending)
        yield _batch(pending, first_number, name, transforms)
    if total == 0:
        raise InputError(f"{name}: no messages on {READS_TOPIC}: not a shelfscan pass")


def _batch(data: list[bytes], first_number: int, name: str, transforms: McapTransforms) -> Batch:
    def where(i: int) -> str:
        return f"{name}: {READS_TOPIC} message {first_number + i}"

    raw = b"[" + b",".join(data) + b"]"
    present = {key for key in _OPTIONAL_FIELDS if b'"' + key.encode() + b'"' in raw}
    columns, epc, given = _columns(_decode(data, where, raw), where, present)
    check_reads(columns, where, given)
    check_reader_ids(columns["reader_id"], where)
    epcs, epc_index = normalize_epcs(epc, where)
    t_s = columns["t_s"]
    xyz, boresight, placed, reasons = place(transforms, t_s, columns["antenna_port"])
    columns.update(
        antenna_x_m=xyz[:, 0],
        antenna_y_m=xyz[:, 1],
        antenna_z_m=xyz[:, 2],
        boresight_x=boresight[:, 0],
        boresight_y=boresight[:, 1],
        boresight_z=boresight[:, 2],
    )
    t_min, t_max = float(t_s.min()), float(t_s.max())
    if not placed.all():
        columns = {k: v[placed] for k, v in columns.items()}
        epc_index = epc_index[placed]
    return Batch(columns, epcs, epc_index, reasons, t_min, t_max)
