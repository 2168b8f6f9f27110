"""A stored pass as a Foxglove scene: one MCAP file that opens in Foxglove's 3D, Plot and Log panels.

``shelfscan export foxglove PASS_ID --out scene.mcap`` and ``GET /v1/passes/{id}/scene.mcap``
write it. Messages use the Foxglove schemas of the ``foxglove-schemas-protobuf`` package
(protobuf, each channel's schema a FileDescriptorSet in the file, as Foxglove reads them); the
per-tag series, which no Foxglove schema describes, are JSON with a JSON Schema.

| topic | schema | content |
|---|---|---|
| ``/tf`` | ``foxglove.FrameTransforms`` | ``map -> rfid_ant_<p>`` (``<reader>/rfid_ant_<p>`` with several readers) and ``map -> robot``, ``POSE_RATE_HZ`` a second (:mod:`shelfscan.reports.scene_poses`) |
| ``/layout/slots`` | ``foxglove.SceneUpdate`` | every slot of the pass's aisles as a translucent cube |
| ``/layout/reference_tags`` | ``foxglove.SceneUpdate`` | the surveyed reference tags, as small cubes with their EPC |
| ``/estimates/items`` | ``foxglove.SceneUpdate`` | this pass's item estimates: a sphere coloured by the item's status, its one-sigma ellipsoid, and for a misplaced item a line to its assigned slot |
| ``/estimates/tags`` | ``foxglove.SceneUpdate`` | this pass's tag estimates with their one-sigma ellipsoids |
| ``/rfid/tags/<EPC>`` | ``shelfscan.TagRead`` (JSON) | every read of that tag: ``rssi_dbm``, ``phase_rad``, ``frequency_hz``, ``antenna_port``, ... (plot ``/rfid/tags/<EPC>.rssi_dbm``) |
| ``/log`` | ``foxglove.Log`` | what the scene holds, and for a pruned pass that its raw reads are gone |

A pass whose raw reads were pruned (``shelfscan.retention``) has no antenna poses and no series:
the scene then holds the layout and the estimates alone, and says so in the ``/log`` warning and
in the ``shelfscan.scene`` metadata record (``raw_reads: pruned``).

Memory: one pass's reads are loaded (as the localizer does); the messages are built and written
``CHUNK_READS`` reads at a time, in time order, interleaved with the transforms.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import datetime
from typing import IO, Any

import numpy as np
import orjson
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.message import Message
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema
from sqlalchemy import Engine, select
from sqlalchemy.orm import Session

from shelfscan.inventory.models import ItemPosition
from shelfscan.inventory.queries import item_positions, tag_positions
from shelfscan.observability.progress import ProgressBoard
from shelfscan.passes.reads import load_reads
from shelfscan.passes.service import get_pass
from shelfscan.passes.table import ReadTable
from shelfscan.reports.scene_poses import (
    FrameTrack,
    antenna_track,
    clock_ticks,
    ellipsoid_size_m,
    robot_track,
)
from shelfscan.sites.export import layout_dict
from shelfscan.sites.models import Item

MAP_FRAME = "map"
ROBOT_FRAME = "robot"
POSE_RATE_HZ = 10.0
CHUNK_READS = 50_000
TAG_READ_SCHEMA = "shelfscan.TagRead"
#: The JSON Schema of the per-tag series; ``timestamp`` is Foxglove's ``{sec, nsec}``.
TAG_READ_JSON_SCHEMA: dict[str, Any] = {
    "title": TAG_READ_SCHEMA,
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
            "required": ["sec", "nsec"],
        },
        "epc": {"type": "string"},
        "reader_id": {"type": ["string", "null"]},
        "antenna_port": {"type": "integer"},
        "rssi_dbm": {"type": "number"},
        "phase_rad": {"type": "number"},
        "frequency_hz": {"type": "number"},
        "channel_index": {"type": "integer"},
    },
    "required": ["timestamp", "epc", "antenna_port", "rssi_dbm", "phase_rad", "frequency_hz"],
    "additionalProperties": False,
}
#: Item colours by status (RGBA); ``None``: no decision (no assigned slot, or none yet).
STATUS_RGBA: dict[str | None, tuple[float, float, float, float]] = {
    "in_place": (0.18, 0.70, 0.32, 1.0),
    "misplaced": (0.86, 0.16, 0.16, 1.0),
    "uncertain": (0.96, 0.62, 0.07, 1.0),
    None: (0.55, 0.55, 0.55, 1.0),
}
SLOT_RGBA = (0.55, 0.65, 0.80, 0.12)
TAG_RGBA = (0.20, 0.45, 0.95, 0.9)
REFERENCE_RGBA = (0.75, 0.20, 0.80, 1.0)
ITEM_MARKER_M = 0.04
TAG_MARKER_M = 0.015
REFERENCE_MARKER_M = 0.03
ELLIPSOID_ALPHA = 0.22


@dataclass
class SceneSummary:
    """What a scene holds, as ``shelfscan export foxglove`` prints it."""

    pass_id: str
    raw_reads: str  # "included" or "pruned"
    reads: int = 0
    tag_series: int = 0
    transforms: int = 0
    frames: list[str] = field(default_factory=list)
    slots: int = 0
    reference_tags: int = 0
    items: int = 0
    tags: int = 0
    messages: int = 0

    def as_json(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


def _stamp(t_s: float) -> Timestamp:
    ns = _ns(t_s)
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def _color(rgba: tuple[float, float, float, float], alpha: float | None = None) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3] if alpha is None else alpha)


def _pose(xyz: Iterable[float], quat_xyzw: Iterable[float] = (0.0, 0.0, 0.0, 1.0)) -> Pose:
    x, y, z = (float(v) for v in xyz)
    qx, qy, qz, qw = (float(v) for v in quat_xyzw)
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def _size(xyz: Iterable[float]) -> Vector3:
    x, y, z = (float(v) for v in xyz)
    return Vector3(x=x, y=y, z=z)


def _meta(**values: object) -> list[KeyValuePair]:
    return [KeyValuePair(key=k, value="" if v is None else str(v)) for k, v in values.items()]


class _SceneWriter:
    """The MCAP writer with one channel per topic, protobuf or JSON."""

    def __init__(self, out: IO[bytes]) -> None:
        self.mcap = Writer(out, compression=CompressionType.ZSTD)
        self.mcap.start(profile="", library="shelfscan")
        self._channels: dict[str, int] = {}
        self._json_schema: int | None = None
        self.messages = 0

    def protobuf(self, topic: str, t_s: float, message: Message) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            schema = register_schema(self.mcap, type(message))
            channel = self.mcap.register_channel(
                topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=schema
            )
            self._channels[topic] = channel
        ns = _ns(t_s)
        self.mcap.add_message(channel, log_time=ns, publish_time=ns, data=message.SerializeToString())
        self.messages += 1

    def json(self, topic: str, t_s: float, data: bytes) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            if self._json_schema is None:
                self._json_schema = self.mcap.register_schema(
                    name=TAG_READ_SCHEMA,
                    encoding=SchemaEncoding.JSONSchema,
                    data=orjson.dumps(TAG_READ_JSON_SCHEMA),
                )
            channel = self.mcap.register_channel(
                topic=topic, message_encoding=MessageEncoding.JSON, schema_id=self._json_schema
            )
            self._channels[topic] = channel
        ns = _ns(t_s)
        self.mcap.add_message(channel, log_time=ns, publish_time=ns, data=data)
        self.messages += 1

    def finish(self) -> None:
        self.mcap.finish()


def write_scene(
    engine: Engine, pass_id: str, out: IO[bytes], *, progress: ProgressBoard | None = None
) -> SceneSummary:
    """Write the scene of stored pass ``pass_id`` to the binary stream ``out``.

    Raises NotFoundError (404) for an unknown pass; nothing is written then.
    """
    with Session(engine) as session:
        stored = get_pass(session, pass_id)
        pass_pk, pruned_at = stored.id, stored.reads_pruned_at
        fallback_t0 = (stored.started_at or stored.created_at).timestamp()
        items = item_positions(session, pass_id=pass_id)
        tags = tag_positions(session, pass_id=pass_id)
        statuses = _statuses(session, [row["item_id"] for row in items])
    reads = load_reads(engine, pass_pk) if pruned_at is None else None
    with Session(engine) as session:
        epcs = set(reads["epc"].tolist()) if reads is not None else {t["epc"] for t in tags}
        layout = layout_dict(session, epcs=epcs) if epcs else {"slots": [], "items": [], "reference_tags": []}
    have_reads = reads is not None and reads["t_s"].size > 0
    t0 = float(reads["t_s"].min()) if have_reads else fallback_t0  # type: ignore[index]
    summary = SceneSummary(pass_id, "pruned" if pruned_at is not None else "included")
    writer = _SceneWriter(out)
    writer.mcap.add_metadata(
        "shelfscan.scene",
        {
            "pass_id": pass_id,
            "raw_reads": summary.raw_reads,
            "reads_pruned_at": pruned_at.isoformat() if pruned_at is not None else "",
            "robot_frame": f"{ROBOT_FRAME}: derived from the antennas' poses (their centroid on the floor, "
            "heading along its travel); the service keeps antenna poses, not base_link",
        },
    )
    _write_log(writer, t0, pass_id, pruned_at, reads, items, tags)
    summary.slots = _write_slots(writer, t0, layout["slots"])
    summary.reference_tags = _write_reference_tags(writer, t0, layout.get("reference_tags", []))
    summary.items = _write_items(writer, t0, items, statuses, layout)
    summary.tags = _write_tags(writer, t0, tags)
    if have_reads:
        _write_reads_and_poses(writer, reads, summary, progress)  # type: ignore[arg-type]
    writer.finish()
    summary.messages = writer.messages
    return summary


def _statuses(session: Session, item_ids: list[str]) -> dict[str, tuple[str | None, float | None]]:
    """The current decision per item: (status, P(assigned slot))."""
    out: dict[str, tuple[str | None, float | None]] = {}
    for start in range(0, len(item_ids), 5_000):
        batch = item_ids[start : start + 5_000]
        rows = session.execute(
            select(Item.item_id, ItemPosition.status, ItemPosition.p_assigned)
            .join(ItemPosition, ItemPosition.item_pk == Item.id)
            .where(Item.item_id.in_(batch))
        )
        out.update({item_id: (status, p) for item_id, status, p in rows})
    return out


def _write_log(
    writer: _SceneWriter,
    t0: float,
    pass_id: str,
    pruned_at: datetime | None,
    reads: ReadTable | None,
    items: list[dict[str, Any]],
    tags: list[dict[str, Any]],
) -> None:
    if pruned_at is not None:
        writer.protobuf(
            "/log",
            t0,
            Log(
                timestamp=_stamp(t0),
                level=Log.Level.WARNING,
                name="shelfscan.scene",
                message=f"pass {pass_id}: its raw reads were pruned on {pruned_at:%Y-%m-%d}; this scene has the "
                f"layout and the estimates alone ({len(items)} items, {len(tags)} tags): no antenna poses, "
                "no RSSI or phase series",
            ),
        )
        return
    n = 0 if reads is None else int(reads["t_s"].size)
    n_tags = 0 if reads is None else len(set(reads["epc"].tolist()))
    writer.protobuf(
        "/log",
        t0,
        Log(
            timestamp=_stamp(t0),
            level=Log.Level.INFO,
            name="shelfscan.scene",
            message=f"pass {pass_id}: {n} reads of {n_tags} tags (series on /rfid/tags/<EPC>), "
            f"{len(items)} items and {len(tags)} tags estimated; frame {ROBOT_FRAME} is derived from the antennas",
        ),
    )


def _entity(t0: float, entity_id: str, **fields: Any) -> SceneEntity:
    return SceneEntity(timestamp=_stamp(t0), frame_id=MAP_FRAME, id=entity_id, **fields)


def _write_slots(writer: _SceneWriter, t0: float, slots: list[dict[str, Any]]) -> int:
    entities = []
    for slot in slots:
        lo, hi = np.asarray(slot["min_m"], float), np.asarray(slot["max_m"], float)
        entities.append(
            _entity(
                t0,
                f"slot/{slot['slot_id']}",
                cubes=[
                    CubePrimitive(pose=_pose((lo + hi) / 2), size=_size(hi - lo), color=_color(SLOT_RGBA))
                ],
                metadata=_meta(slot_id=slot["slot_id"], aisle_id=slot.get("aisle_id")),
            )
        )
    writer.protobuf("/layout/slots", t0, SceneUpdate(entities=entities))
    return len(entities)


def _write_reference_tags(writer: _SceneWriter, t0: float, refs: list[dict[str, Any]]) -> int:
    entities = []
    for ref in refs:
        xyz = np.asarray(ref["position_m"], float)
        entities.append(
            _entity(
                t0,
                f"reference/{ref['epc']}",
                cubes=[
                    CubePrimitive(
                        pose=_pose(xyz), size=_size([REFERENCE_MARKER_M] * 3), color=_color(REFERENCE_RGBA)
                    )
                ],
                texts=[
                    TextPrimitive(
                        pose=_pose(xyz + [0.0, 0.0, 0.04]),
                        billboard=True,
                        font_size=11,
                        scale_invariant=True,
                        color=_color(REFERENCE_RGBA),
                        text=f"ref {ref['epc'][-6:]}",
                    )
                ],
                metadata=_meta(epc=ref["epc"], kind="reference tag"),
            )
        )
    writer.protobuf("/layout/reference_tags", t0, SceneUpdate(entities=entities))
    return len(entities)


def _write_items(
    writer: _SceneWriter,
    t0: float,
    items: list[dict[str, Any]],
    statuses: dict[str, tuple[str | None, float | None]],
    layout: dict[str, Any],
) -> int:
    assigned = {it["item_id"]: it.get("slot_id") for it in layout["items"]}
    centres = {
        s["slot_id"]: (np.asarray(s["min_m"], float) + np.asarray(s["max_m"], float)) / 2
        for s in layout["slots"]
    }
    entities = []
    for row in items:
        xyz = np.asarray(row["position_m"], float)
        status, p_assigned = statuses.get(row["item_id"], (None, None))
        rgba = STATUS_RGBA.get(status, STATUS_RGBA[None])
        lines = []
        slot = assigned.get(row["item_id"])
        if status == "misplaced" and slot in centres:
            lines.append(
                LinePrimitive(
                    type=LinePrimitive.Type.LINE_STRIP,
                    pose=_pose((0.0, 0.0, 0.0)),
                    thickness=2.0,
                    scale_invariant=True,
                    points=[
                        Point3(x=float(v[0]), y=float(v[1]), z=float(v[2])) for v in (xyz, centres[slot])
                    ],
                    color=_color(rgba, 0.8),
                )
            )
        texts = []
        if status in ("misplaced", "uncertain"):
            texts.append(
                TextPrimitive(
                    pose=_pose(xyz + [0.0, 0.0, 0.06]),
                    billboard=True,
                    font_size=12,
                    scale_invariant=True,
                    color=_color(rgba),
                    text=f"{row['item_id']} ({status})",
                )
            )
        entities.append(
            _entity(
                t0,
                f"item/{row['item_id']}",
                spheres=[
                    SpherePrimitive(pose=_pose(xyz), size=_size([ITEM_MARKER_M] * 3), color=_color(rgba)),
                    SpherePrimitive(  # sigma_m is per map axis, so the ellipsoid is axis-aligned in map
                        pose=_pose(xyz),
                        size=_size(ellipsoid_size_m(row["sigma_m"])),
                        color=_color(rgba, ELLIPSOID_ALPHA),
                    ),
                ],
                lines=lines,
                texts=texts,
                metadata=_meta(
                    item_id=row["item_id"],
                    status=status or "no decision",
                    p_assigned=None if p_assigned is None else f"{p_assigned:.3f}",
                    assigned_slot_id=slot,
                    slot_id=row.get("slot_id"),
                    plugin=row.get("plugin"),
                    sigma_m=" ".join(f"{v:.3f}" for v in row["sigma_m"]),
                ),
            )
        )
    writer.protobuf("/estimates/items", t0, SceneUpdate(entities=entities))
    return len(entities)


def _write_tags(writer: _SceneWriter, t0: float, tags: list[dict[str, Any]]) -> int:
    entities = []
    for row in tags:
        xyz = np.asarray(row["position_m"], float)
        entities.append(
            _entity(
                t0,
                f"tag/{row['epc']}",
                spheres=[
                    SpherePrimitive(pose=_pose(xyz), size=_size([TAG_MARKER_M] * 3), color=_color(TAG_RGBA)),
                    SpherePrimitive(
                        pose=_pose(xyz),
                        size=_size(ellipsoid_size_m(row["sigma_m"])),
                        color=_color(TAG_RGBA, ELLIPSOID_ALPHA / 2),
                    ),
                ],
                metadata=_meta(epc=row["epc"], plugin=row.get("plugin")),
            )
        )
    writer.protobuf("/estimates/tags", t0, SceneUpdate(entities=entities))
    return len(entities)


def antenna_frame_ids(reads: ReadTable) -> np.ndarray:
    """The scene frame of each read's antenna: ``rfid_ant_<port>``, prefixed ``<reader>/`` when the
    pass has several readers (formats.md names antenna frames by port)."""
    readers = sorted({r for r in reads["reader_id"].tolist() if r is not None})
    ports = reads["antenna_port"].astype(np.int64)
    if len(readers) <= 1:
        return np.array([f"rfid_ant_{p}" for p in ports.tolist()], dtype=object)
    return np.array(
        [
            f"{r or 'reader'}/rfid_ant_{p}"
            for r, p in zip(reads["reader_id"].tolist(), ports.tolist(), strict=True)
        ],
        dtype=object,
    )


def pose_tracks(reads: ReadTable, rate_hz: float = POSE_RATE_HZ) -> list[FrameTrack]:
    """The antennas' and the derived robot's tracks over the pass, on one clock."""
    t = reads["t_s"]
    ticks = clock_ticks(float(t.min()), float(t.max()), rate_hz)
    frames = antenna_frame_ids(reads)
    xyz = np.stack([reads["antenna_x_m"], reads["antenna_y_m"], reads["antenna_z_m"]], axis=1)
    bore = np.stack([reads["boresight_x"], reads["boresight_y"], reads["boresight_z"]], axis=1)
    antennas = []
    for frame in sorted(set(frames.tolist())):
        sel = frames == frame
        antennas.append(antenna_track(frame, t[sel], xyz[sel], bore[sel], ticks))
    return [robot_track(antennas, ticks, ROBOT_FRAME), *antennas]


def _transform_messages(tracks: list[FrameTrack]) -> tuple[np.ndarray, list[FrameTransforms]]:
    """One ``FrameTransforms`` per clock tick with every frame present then, in time order."""
    by_tick: dict[float, list[FrameTransform]] = {}
    for track in tracks:
        for t, p, q in zip(track.t_s.tolist(), track.xyz_m.tolist(), track.quat_xyzw.tolist(), strict=True):
            by_tick.setdefault(t, []).append(
                FrameTransform(
                    timestamp=_stamp(t),
                    parent_frame_id=MAP_FRAME,
                    child_frame_id=track.frame_id,
                    translation=Vector3(x=p[0], y=p[1], z=p[2]),
                    rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                )
            )
    times = np.array(sorted(by_tick), dtype=float)
    return times, [FrameTransforms(transforms=by_tick[t]) for t in times.tolist()]


def _write_reads_and_poses(
    writer: _SceneWriter, reads: ReadTable, summary: SceneSummary, progress: ProgressBoard | None
) -> None:
    tracks = pose_tracks(reads)
    summary.frames = [t.frame_id for t in tracks]
    tf_times, tf_messages = _transform_messages(tracks)
    order = np.argsort(reads["t_s"], kind="stable")
    n = int(order.size)
    task = None if progress is None else progress.task(f"export {summary.pass_id}", total=n, unit="reads")
    next_tf = 0
    series: set[str] = set()
    try:
        for start in range(0, n, CHUNK_READS):
            idx = order[start : start + CHUNK_READS]
            cols = {name: reads[name][idx].tolist() for name in _SERIES_COLUMNS}
            for k in range(idx.size):
                t = cols["t_s"][k]
                while next_tf < tf_times.size and tf_times[next_tf] <= t:
                    writer.protobuf("/tf", float(tf_times[next_tf]), tf_messages[next_tf])
                    next_tf += 1
                epc = cols["epc"][k]
                series.add(epc)
                writer.json(f"/rfid/tags/{epc}", t, _tag_read_json(cols, k))
            if task is not None:
                task.update(min(start + CHUNK_READS, n))
        for k in range(next_tf, tf_times.size):
            writer.protobuf("/tf", float(tf_times[k]), tf_messages[k])
    except BaseException:
        if task is not None:
            task.abandon()
        raise
    if task is not None:
        task.finish()
    summary.reads, summary.tag_series, summary.transforms = n, len(series), int(tf_times.size)


_SERIES_COLUMNS = (
    "t_s",
    "epc",
    "reader_id",
    "antenna_port",
    "rssi_dbm",
    "phase_rad",
    "frequency_hz",
    "channel_index",
)


def _tag_read_json(cols: dict[str, list[Any]], k: int) -> bytes:
    t = cols["t_s"][k]
    sec = math.floor(t)
    message: dict[str, Any] = {
        "timestamp": {"sec": sec, "nsec": min(int(round((t - sec) * 1e9)), 999_999_999)},
        "epc": cols["epc"][k],
        "reader_id": cols["reader_id"][k],
        "antenna_port": int(cols["antenna_port"][k]),
        "rssi_dbm": float(cols["rssi_dbm"][k]),
        "phase_rad": float(cols["phase_rad"][k]),
        "frequency_hz": float(cols["frequency_hz"][k]),
    }
    if cols["channel_index"][k] >= 0:
        message["channel_index"] = int(cols["channel_index"][k])
    return orjson.dumps(message)
