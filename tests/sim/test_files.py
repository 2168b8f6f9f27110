"""The written files: formats.md sections 1, 2, 3 and 5, and CSV == what the MCAP's transforms say."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from shelfscan.sim import simulate, write_pass

HEADER = "timestamp_s,epc,antenna_port,phase_rad,rssi_dbm,frequency_hz,antenna_x_m,antenna_y_m,antenna_z_m"


def _slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    dot = float(q0 @ q1)
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    omega = math.acos(dot)
    return (math.sin((1 - s) * omega) * q0 + math.sin(s * omega) * q1) / math.sin(omega)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def _resolve_from_mcap(path: Path) -> tuple[dict, list[dict], dict]:
    """An independent reader of the written MCAP: transforms by child frame, reads, metadata."""
    dynamic: dict[str, list[tuple[float, dict]]] = {}
    static: dict[str, dict] = {}
    reads = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages():
            body = json.loads(message.data)
            if channel.topic == "/rfid/reads":
                reads.append(body)
            elif channel.topic in ("/tf", "/tf_static"):
                assert schema.name == "foxglove.FrameTransforms"
                for tf in body["transforms"]:
                    t = tf["timestamp"]["sec"] + tf["timestamp"]["nsec"] * 1e-9
                    if channel.topic == "/tf_static":
                        static[tf["child_frame_id"]] = tf
                    else:
                        dynamic.setdefault(tf["child_frame_id"], []).append((t, tf))
    return {"dynamic": dynamic, "static": static}, reads, metadata


def _pose_at(frames: dict, child: str, t_s: float) -> tuple[str, np.ndarray, np.ndarray]:
    if child in frames["static"]:
        tf = frames["static"][child]
        return (
            tf["parent_frame_id"],
            np.array([tf["translation"][k] for k in "xyz"]),
            np.array([tf["rotation"][k] for k in "xyzw"]),
        )
    samples = frames["dynamic"][child]
    times = np.array([s[0] for s in samples])
    i = int(np.clip(np.searchsorted(times, t_s) - 1, 0, len(times) - 2))
    s = (t_s - times[i]) / (times[i + 1] - times[i])
    a, b = samples[i][1], samples[i + 1][1]
    ta, tb = (np.array([x["translation"][k] for k in "xyz"]) for x in (a, b))
    qa, qb = (np.array([x["rotation"][k] for k in "xyzw"]) for x in (a, b))
    return a["parent_frame_id"], ta + s * (tb - ta), _slerp(qa, qb, s)


def _antenna_in_map(frames: dict, port: int, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    frame, position, boresight = f"rfid_ant_{port}", np.zeros(3), np.array([1.0, 0.0, 0.0])
    while frame != "map":
        parent, translation, q = _pose_at(frames, frame, t_s)
        position, boresight = translation + _rotate(q, position), _rotate(q, boresight)
        frame = parent
    return position, boresight


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("aisle")
    sim = simulate("aisle", 7, n_bays=3)
    return sim, write_pass(sim, out)


@pytest.fixture(scope="module")
def written_lift(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("3dloc")
    sim = simulate("3dloc-multipath", 7)
    return sim, write_pass(sim, out)


def test_csv_header_and_rows(written) -> None:  # type: ignore[no-untyped-def]
    sim, paths = written
    with open(paths["pass.csv"], newline="") as f:
        rows = list(csv.reader(f))
    assert ",".join(rows[0]).startswith(HEADER)
    assert len(rows) - 1 == sim.n_reads
    first = dict(zip(rows[0], rows[1], strict=True))
    assert first["epc"] == sim.reads["epc"][0]
    assert 0 <= float(first["phase_rad"]) < 2 * math.pi


@pytest.mark.parametrize("fixture", ["written", "written_lift"])
def test_csv_antenna_positions_equal_the_mcap_transforms(
    fixture: str, request: pytest.FixtureRequest
) -> None:
    sim, paths = request.getfixturevalue(fixture)
    frames, reads, metadata = _resolve_from_mcap(paths["pass.mcap"])
    assert metadata["shelfscan.pass"]["pass_id"] == sim.pass_id
    assert len(reads) == sim.n_reads
    with open(paths["pass.csv"], newline="") as f:
        rows = list(csv.DictReader(f))
    for k in np.linspace(0, sim.n_reads - 1, 60).astype(int):
        row, message = rows[k], reads[k]
        t_s = message["timestamp"]["sec"] + message["timestamp"]["nsec"] * 1e-9
        assert abs(float(row["timestamp_s"]) - t_s) < 2e-6
        assert row["epc"] == message["epc"] and int(row["antenna_port"]) == message["antenna_port"]
        position, boresight = _antenna_in_map(frames, message["antenna_port"], t_s)
        csv_position = np.array([float(row[f"antenna_{a}_m"]) for a in "xyz"])
        np.testing.assert_allclose(csv_position, position, atol=2e-6)
        np.testing.assert_allclose([float(row[f"antenna_b{a}"]) for a in "xyz"], boresight, atol=2e-6)
        assert abs(float(row["phase_rad"]) - message["phase_rad"]) < 1e-6


def test_layout_and_truth_follow_formats_md(written) -> None:  # type: ignore[no-untyped-def]
    sim, paths = written
    layout = json.loads(Path(paths["layout.json"]).read_text())
    truth = json.loads(Path(paths["truth.json"]).read_text())
    assert layout == sim.layout and truth["pass_id"] == sim.pass_id
    slots = {s["slot_id"]: s for s in layout["slots"]}
    epcs = [t["epc"] for item in layout["items"] for t in item["tags"]] + [
        r["epc"] for r in layout["reference_tags"]
    ]
    assert len(epcs) == len(set(epcs)) == len(truth["tags"])
    assert set(epcs) == set(truth["tags"])
    assert len(truth["misplaced"]) == 3
    for item in layout["items"]:
        real = truth["items"][item["item_id"]]
        assert (real["slot_id"] != item["slot_id"]) == (item["item_id"] in truth["misplaced"])
        box = slots[real["slot_id"]]
        assert np.all(np.array(real["position_m"]) >= np.array(box["min_m"]) - 1e-9)
        assert np.all(np.array(real["position_m"]) <= np.array(box["max_m"]) + 1e-9)
        # formats.md 4: a tag sits at position_m + R(q) offset_m
        q = np.array(real["orientation"]["quaternion_xyzw"])
        for tag in item["tags"]:
            expected = np.array(real["position_m"]) + _rotate(q, np.array(tag.get("offset_m", [0, 0, 0])))
            np.testing.assert_allclose(truth["tags"][tag["epc"]], expected, atol=1e-5)
    for ref in layout["reference_tags"]:
        np.testing.assert_allclose(truth["tags"][ref["epc"]], ref["position_m"], atol=1e-9)
