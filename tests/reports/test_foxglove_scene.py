"""``shelfscan export foxglove`` and ``GET /v1/passes/{id}/scene.mcap`` on a real ingested, localized pass.

The scene is read back with the ``mcap`` library, every message decoded with the schema its
channel declares (protobuf from the file's FileDescriptorSets, JSON validated against its JSON
Schema), and compared with what the database holds: the reads, the layout and the estimates.
"""

from __future__ import annotations

import json
import sys
from collections import Counter, defaultdict
from pathlib import Path

import httpx
import jsonschema
import numpy as np
import pytest
from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from scipy.spatial.transform import Rotation
from shelfscan.db.engine import create
from shelfscan.passes.reads import load_reads
from shelfscan.passes.service import get_pass
from shelfscan.reports.foxglove_scene import STATUS_RGBA
from sqlalchemy.orm import Session

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "api"))
from api_server import make_tokens, start_server, stop_server

PASS_ID = "SIM-aisle-2"


class JsonSchemaDecoderFactory(DecoderFactory):
    """JSON messages, each validated against its channel's JSON Schema."""

    def decoder_for(self, message_encoding, schema):  # type: ignore[no-untyped-def]
        if message_encoding != "json" or schema is None or schema.encoding != "jsonschema":
            return None
        validator = jsonschema.Draft202012Validator(json.loads(schema.data))

        def decode(data: bytes):  # type: ignore[no-untyped-def]
            value = json.loads(data)
            validator.validate(value)
            return value

        return decode


def read_scene(path: Path) -> dict:
    """Every message of the file, decoded, by topic; the metadata; and the log times in file order."""
    by_topic: dict[str, list] = defaultdict(list)
    times: list[int] = []
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[ProtobufDecoderFactory(), JsonSchemaDecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            if schema.encoding == "protobuf":
                assert type(decoded).DESCRIPTOR.full_name == schema.name  # the declared type, not a guess
            by_topic[channel.topic].append((message.log_time, decoded))
            times.append(message.log_time)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return {"topics": by_topic, "metadata": metadata, "times": times}


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small aisle (2 bays, 2 levels, 4 reference tags, one item misplaced)."""
    from tests.conftest import run_shelfscan

    out = tmp_path_factory.mktemp("aisle")
    run_shelfscan(
        "simulate", "aisle", "--seed", "2", "--out", str(out), "--no-csv",
        "--set", "n_bays=2", "--set", "n_levels=2", "--set", "n_misplaced=2",
        db_url="sqlite://",
    )  # fmt: skip
    return out


def _load(shelfscan, sim_dir: Path, *, localize: bool) -> int:  # type: ignore[no-untyped-def]
    """Import, ingest (and localize) the pass through the CLI; returns the reads stored."""
    shelfscan("layout", "import", str(sim_dir / "layout.json"))
    stored = json.loads(shelfscan("ingest", str(sim_dir / "pass.mcap")).stdout)["reads_stored"]
    if localize:
        shelfscan("localize", PASS_ID)
    return stored


def test_the_scene_holds_poses_layout_estimates_and_series_and_the_pruned_one_says_so(
    shelfscan, sim_dir: Path, db_url: str, tmp_path: Path
):
    _load(shelfscan, sim_dir, localize=True)
    out = tmp_path / "scene.mcap"
    printed = json.loads(shelfscan("export", "foxglove", PASS_ID, "--out", str(out)).stdout)
    scene = read_scene(out)
    topics = scene["topics"]
    layout = json.loads((sim_dir / "layout.json").read_text())
    positions = {
        r["item_id"]: r
        for r in json.loads(shelfscan("positions", "--pass-id", PASS_ID, "--format", "json").stdout)
    }
    decisions = {
        r["item_id"]: r["status"] for r in json.loads(shelfscan("positions", "--format", "json").stdout)
    }

    # time order: the layout and estimates at the start, then transforms and reads as they happened
    assert scene["times"] == sorted(scene["times"])
    assert scene["metadata"]["shelfscan.scene"]["raw_reads"] == "included"
    assert printed["messages"] == len(scene["times"]) and printed["raw_reads"] == "included"

    # every read is a point of its tag's series, with the stored values
    engine = create(db_url)
    with Session(engine) as session:
        reads = load_reads(engine, get_pass(session, PASS_ID).id)
    engine.dispose()
    series = {
        t.removeprefix("/rfid/tags/"): msgs for t, msgs in topics.items() if t.startswith("/rfid/tags/")
    }
    assert Counter({e: len(m) for e, m in series.items()}) == Counter(reads["epc"].tolist())
    epc = reads["epc"][0]
    mine = reads["epc"] == epc
    got = sorted(
        (m["timestamp"]["sec"] + m["timestamp"]["nsec"] * 1e-9, m["rssi_dbm"], m["phase_rad"])
        for _, m in series[epc]
    )
    want = sorted(
        zip(
            reads["t_s"][mine].tolist(),
            reads["rssi_dbm"][mine].tolist(),
            reads["phase_rad"][mine].tolist(),
            strict=True,
        )
    )
    np.testing.assert_allclose(np.array(got), np.array(want), atol=2e-9 * max(abs(want[0][0]), 1.0))

    # the antennas' frames follow the stored antenna poses; the robot frame is there too
    transforms = [tf for _, msg in topics["/tf"] for tf in msg.transforms]
    frames = Counter(tf.child_frame_id for tf in transforms)
    ports = sorted(set(reads["antenna_port"].tolist()))
    assert set(frames) == {"robot", *(f"rfid_ant_{p}" for p in ports)}
    assert all(tf.parent_frame_id == "map" for tf in transforms)
    for port in ports:
        sel = reads["antenna_port"] == port
        t_read, xyz = reads["t_s"][sel], np.stack([reads[f"antenna_{a}_m"][sel] for a in "xyz"], axis=1)
        bore = np.stack([reads[f"boresight_{a}"][sel] for a in "xyz"], axis=1)
        for tf in (tf for tf in transforms if tf.child_frame_id == f"rfid_ant_{port}"):
            t = tf.timestamp.seconds + tf.timestamp.nanos * 1e-9
            k = int(np.argmin(np.abs(t_read - t)))
            assert abs(t_read[k] - t) <= 1.0
            here = np.array([tf.translation.x, tf.translation.y, tf.translation.z])
            assert np.linalg.norm(here - xyz[k]) < 0.05 + 0.5 * abs(
                t_read[k] - t
            )  # the robot drives < 0.5 m/s
            q = tf.rotation
            x_axis = Rotation.from_quat([q.x, q.y, q.z, q.w]).apply([1.0, 0.0, 0.0])
            assert x_axis @ bore[k] > 0.99  # +x is the boresight, as in the robot's own files

    # the slots and the reference tags of the layout
    ((_, slots),) = topics["/layout/slots"]
    assert {e.id for e in slots.entities} == {f"slot/{s['slot_id']}" for s in layout["slots"]}
    first = layout["slots"][0]
    cube = next(e for e in slots.entities if e.id == f"slot/{first['slot_id']}").cubes[0]
    np.testing.assert_allclose(
        [cube.size.x, cube.size.y, cube.size.z], np.subtract(first["max_m"], first["min_m"]), atol=1e-9
    )
    ((_, refs),) = topics["/layout/reference_tags"]
    assert len(refs.entities) == len(layout["reference_tags"]) == 4
    for ref in layout["reference_tags"]:
        p = next(e for e in refs.entities if e.id == f"reference/{ref['epc']}").cubes[0].pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], ref["position_m"], atol=1e-9)

    # every item estimate of the pass: coloured by the item's decision, its sigma as the ellipsoid
    ((_, items),) = topics["/estimates/items"]
    assert {e.id for e in items.entities} == {f"item/{i}" for i in positions}
    assert "misplaced" in decisions.values()
    for entity in items.entities:
        item_id = entity.id.removeprefix("item/")
        marker, ellipsoid = entity.spheres
        c = marker.color
        assert (c.r, c.g, c.b) == pytest.approx(STATUS_RGBA[decisions[item_id]][:3])
        np.testing.assert_allclose(
            [marker.pose.position.x, marker.pose.position.y, marker.pose.position.z],
            positions[item_id]["position_m"],
        )
        np.testing.assert_allclose(
            [ellipsoid.size.x, ellipsoid.size.y, ellipsoid.size.z],
            2 * np.array(positions[item_id]["sigma_m"]),
        )
        assert ellipsoid.pose.orientation.w == 1.0  # sigma_m is per map axis
        assert bool(entity.lines) == (decisions[item_id] == "misplaced")  # a line to the assigned slot
    ((_, tags),) = topics["/estimates/tags"]
    assert len(tags.entities) == printed["tags"] > 0
    ((_, log),) = topics["/log"]
    assert f"{reads['t_s'].size} reads" in log.message

    # the same pass after its raw reads were pruned: the estimates alone, said so
    shelfscan("prune", "--older-than", "1d")
    pruned_out = tmp_path / "pruned.mcap"
    printed = json.loads(shelfscan("export", "foxglove", PASS_ID, "--out", str(pruned_out)).stdout)
    pruned = read_scene(pruned_out)
    assert printed["raw_reads"] == "pruned" and printed["reads"] == 0
    assert pruned["metadata"]["shelfscan.scene"]["raw_reads"] == "pruned"
    assert not [t for t in pruned["topics"] if t == "/tf" or t.startswith("/rfid/")]
    ((_, warning),) = pruned["topics"]["/log"]
    assert (
        warning.level == 3 and "pruned" in warning.message and "estimates alone" in warning.message
    )  # WARNING
    ((_, items_after),) = pruned["topics"]["/estimates/items"]
    assert {e.id for e in items_after.entities} == {e.id for e in items.entities}
    ((_, slots_after),) = pruned["topics"]["/layout/slots"]
    assert len(slots_after.entities) == len(slots.entities)


def test_export_of_an_unknown_pass_fails_cleanly_and_writes_nothing(shelfscan, tmp_path: Path):
    folder = tmp_path / "out"
    folder.mkdir()
    proc = shelfscan("export", "foxglove", "NO-SUCH-PASS", "--out", str(folder / "x.mcap"), check=False)
    assert proc.returncode != 0 and proc.stdout == ""
    assert proc.stderr.strip().splitlines() == ["shelfscan: error: pass NO-SUCH-PASS not found"]
    assert list(folder.iterdir()) == []  # not even the temporary file
    missing = shelfscan("export", "foxglove", "X", "--out", str(tmp_path / "no" / "x.mcap"), check=False)
    assert (
        missing.returncode != 0 and "does not exist" in missing.stderr and "Traceback" not in missing.stderr
    )


def test_the_api_serves_the_scene_to_a_read_token_and_404s_an_unknown_pass(
    shelfscan, sim_dir: Path, db_url: str, tmp_path: Path
):
    stored = _load(shelfscan, sim_dir, localize=False)
    server = start_server(db_url, tmp_path / "serve.log", env={"SHELFSCAN_SERVE_WORKER": "false"})
    try:
        server.tokens = make_tokens(db_url)
        with server.client("read") as client:
            answer = client.get(f"/v1/passes/{PASS_ID}/scene.mcap")
            assert answer.status_code == 200, answer.text
            assert answer.headers["content-type"] == "application/octet-stream"
            (tmp_path / "api.mcap").write_bytes(answer.content)
            scene = read_scene(tmp_path / "api.mcap")
            assert sum(len(m) for t, m in scene["topics"].items() if t.startswith("/rfid/tags/")) == stored
            ((_, items),) = scene["topics"]["/estimates/items"]
            assert len(items.entities) == 0  # not localized: no estimates, the reads and poses all the same
            unknown = client.get("/v1/passes/NO-SUCH-PASS/scene.mcap")
            assert unknown.status_code == 404 and "NO-SUCH-PASS" in unknown.text
        assert httpx.get(f"{server.base_url}/v1/passes/{PASS_ID}/scene.mcap").status_code == 401
        with server.client("ingest") as client:
            assert client.get(f"/v1/passes/{PASS_ID}/scene.mcap").status_code == 403
    finally:
        stop_server(server)
