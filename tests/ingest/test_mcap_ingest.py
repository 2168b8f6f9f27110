"""MCAP ingestion end to end: placement, rejection, idempotence, naming, --poses, reading back."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from shelfscan.errors import ConflictError, InputError
from shelfscan.formats.mcap_pass import PassMcapWriter, Transform
from shelfscan.ingest.pipeline import ingest_file
from shelfscan.passes.reads import load_reads
from shelfscan.passes.service import get_pass, list_passes
from sqlalchemy.orm import Session

from tests.ingest.passes import EPCS, T0, expected_antenna_1, read_fields, robot_transforms, write_pass


def test_reads_are_placed_by_interpolated_transforms(engine, tmp_path):
    path = write_pass(
        tmp_path / "aisle.mcap", n_reads=30, metadata={"pass_id": "P-1", "robot_id": "r7", "site_id": "demo"}
    )
    result = ingest_file(engine, path)
    assert (result.pass_id, result.reads_stored, result.reads_rejected, result.duplicate) == (
        "P-1",
        30,
        0,
        False,
    )
    table = load_reads(engine, result.pass_pk)
    assert len(table["t_s"]) == 30
    expected = np.array([expected_antenna_1(t) for t in table["t_s"]])
    got = np.stack([table["antenna_x_m"], table["antenna_y_m"], table["antenna_z_m"]], axis=1)
    np.testing.assert_allclose(got, expected, atol=1e-4)  # REAL columns: 4-byte floats
    np.testing.assert_allclose(
        np.stack([table["boresight_x"], table["boresight_y"], table["boresight_z"]], axis=1),
        np.tile([1.0, 0.0, 0.0], (30, 1)),
        atol=1e-6,
    )
    assert set(table["epc"]) == set(EPCS)  # lower-case input stored upper-case
    with Session(engine) as session:
        stored = get_pass(session, "P-1")
        assert (stored.robot_id, stored.site_id, stored.tags_seen, stored.source_format) == (
            "r7",
            "demo",
            3,
            "mcap",
        )
        assert stored.started_at.timestamp() == pytest.approx(T0 + 0.5, abs=1e-3)
        assert stored.ended_at.timestamp() == pytest.approx(T0 + 0.5 + 0.25 * 29, abs=1e-3)
        assert [p.pass_id for p in list_passes(session)] == ["P-1"]


def test_rotation_is_slerped_between_samples(engine, tmp_path):
    path = tmp_path / "turn.mcap"
    with PassMcapWriter(path) as w:
        w.add_read(t_s=T0 + 0.5, epc=EPCS[0], antenna_port=1, phase_rad=1.0, rssi_dbm=-60, frequency_hz=9.0e8)
        w.add_transforms([Transform(T0, "base_link", "rfid_ant_1", (1.0, 0.0, 0.0))], static=True)
        w.add_transforms([Transform(T0, "map", "base_link", (0.0, 0.0, 0.0), (0, 0, 0, 1))])
        w.add_transforms(
            [
                Transform(
                    T0 + 1,
                    "map",
                    "base_link",
                    (0.0, 0.0, 0.0),
                    (0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)),
                )
            ]
        )
    table = load_reads(engine, ingest_file(engine, path).pass_pk)
    c = math.cos(math.pi / 4)  # halfway through a 90 degree turn: 45 degrees
    np.testing.assert_allclose([table["antenna_x_m"][0], table["antenna_y_m"][0]], [c, c], atol=1e-6)
    np.testing.assert_allclose([table["boresight_x"][0], table["boresight_y"][0]], [c, c], atol=1e-6)


def test_unplaceable_reads_are_rejected_with_reasons(engine, tmp_path):
    extra = [
        dict(read_fields(0), t_s=T0 + 11.0),
        dict(read_fields(1), t_s=T0 - 1.0),  # outside the span
        dict(read_fields(2), antenna_port=3),
        dict(read_fields(3), antenna_port=3),
    ]  # no rfid_ant_3
    path = write_pass(tmp_path / "p.mcap", n_reads=10, extra_reads=extra)
    result = ingest_file(engine, path)
    assert (result.reads_stored, result.reads_rejected) == (10, 4)
    assert result.rejected_reasons == {
        "outside the transforms' time span": 2,
        "no transform from map to antenna frame rfid_ant_3": 2,
    }
    with Session(engine) as session:
        assert get_pass(session, result.pass_id).rejected_reasons == result.rejected_reasons


def test_antennas_metadata_maps_ports_to_frames(engine, tmp_path):
    path = tmp_path / "mapped.mcap"
    with PassMcapWriter(path) as w:
        w.add_metadata("shelfscan.antennas", {"2": "left_upper"})
        w.add_transforms([Transform(T0, "base_link", "left_upper", (0.0, 0.5, 1.5))], static=True)
        robot_transforms(w, static=False)
        w.add_read(**dict(read_fields(0), antenna_port=2))
    table = load_reads(engine, ingest_file(engine, path).pass_pk)
    t = table["t_s"][0]
    # base_link is yawed +90 degrees: its +y is map -x.
    np.testing.assert_allclose(
        [table["antenna_x_m"][0], table["antenna_y_m"][0], table["antenna_z_m"][0]],
        [0.5 * (t - T0) - 0.5, 0.0, 1.5],
        atol=1e-4,
    )


def test_robot_pose_topic_replaces_tf(engine, tmp_path):
    path = tmp_path / "pose.mcap"
    with PassMcapWriter(path) as w:
        robot_transforms(w, dynamic=False)
        for k in range(11):
            t = T0 + k
            w.add_pose(
                t_s=t,
                position_m=(0.5 * k, 0.0, 0.0),
                orientation_xyzw=(0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)),
            )
        for k in range(5):
            w.add_read(**read_fields(k))
    table = load_reads(engine, ingest_file(engine, path).pass_pk)
    expected = np.array([expected_antenna_1(t) for t in table["t_s"]])
    np.testing.assert_allclose(
        np.stack([table["antenna_x_m"], table["antenna_y_m"], table["antenna_z_m"]], axis=1),
        expected,
        atol=1e-4,
    )


def test_reads_only_mcap_with_poses_file(engine, shelfscan, tmp_path):
    reads = write_pass(tmp_path / "reads.mcap", n_reads=12, transforms=False)
    poses = tmp_path / "poses.mcap"
    with PassMcapWriter(poses) as w:
        robot_transforms(w)
    proc = shelfscan("ingest", str(reads), "--poses", str(poses), "--pass-id", "LIVE-1", "--robot-id", "r2")
    assert json.loads(proc.stdout) == {
        "pass_id": "LIVE-1",
        "reads_stored": 12,
        "reads_rejected": 0,
        "duplicate": False,
    }
    with Session(engine) as session:
        assert get_pass(session, "LIVE-1").robot_id == "r2"
        table = load_reads(session, get_pass(session, "LIVE-1").id)
    np.testing.assert_allclose(
        table["antenna_x_m"], [expected_antenna_1(t)[0] for t in table["t_s"]], atol=1e-4
    )
    # Without the poses file the same reads cannot be placed: an error, not a silent empty pass.
    with pytest.raises(InputError, match=r"reads.mcap: no transforms .* needs --poses"):
        ingest_file(engine, reads)


def test_same_file_twice_is_a_duplicate_and_a_taken_pass_id_a_conflict(engine, shelfscan, tmp_path):
    path = write_pass(tmp_path / "p.mcap", n_reads=8)
    first = ingest_file(engine, path).as_output()
    assert first["duplicate"] is False and first["reads_stored"] == 8
    assert first["pass_id"].startswith("p-")  # derived from the file name and hash
    again = json.loads(shelfscan("ingest", str(path), "--pass-id", "OTHER").stdout)
    assert again == {**first, "duplicate": True}
    other = write_pass(tmp_path / "q.mcap", n_reads=9)
    with pytest.raises(ConflictError, match=f"pass {first['pass_id']} already exists"):
        ingest_file(engine, other, pass_id=first["pass_id"])
    with Session(engine) as session:
        assert len(list_passes(session)) == 1


def test_chunks_are_stored_in_order_and_loaded_by_epc(engine, tmp_path, monkeypatch):
    from shelfscan.config import get_settings

    monkeypatch.setattr(get_settings(), "ingest_chunk_reads", 7)
    path = write_pass(tmp_path / "p.mcap", n_reads=38)  # the 39th would be past the transforms
    result = ingest_file(engine, path)
    assert result.reads_stored == 38
    table = load_reads(engine, result.pass_pk)
    keys = list(zip(table["epc"], table["antenna_port"], table["t_s"]))
    assert keys == sorted(keys)
    expected_phase = {round(read_fields(k)["t_s"], 6): read_fields(k)["phase_rad"] for k in range(38)}
    np.testing.assert_allclose(
        table["phase_rad"], [expected_phase[round(t, 6)] for t in table["t_s"]], atol=1e-6
    )
    one = load_reads(engine, result.pass_pk, epcs=[EPCS[1].lower()])
    assert set(one["epc"]) == {EPCS[1]} and len(one["t_s"]) == sum(1 for k in range(38) if k % 3 == 1)
    assert len(load_reads(engine, result.pass_pk, epcs=["E2999"])["t_s"]) == 0


def test_optional_read_fields_round_trip(engine, tmp_path):
    extra = [
        dict(read_fields(k), reader_id="r-left", channel_index=k + 1, doppler_hz=-2.5 * k) for k in range(3)
    ]
    path = write_pass(tmp_path / "opt.mcap", n_reads=2, extra_reads=extra)
    table = load_reads(engine, ingest_file(engine, path).pass_pk)
    assert set(table["reader_id"]) == {None, "r-left"}
    with_reader = table["reader_id"] == "r-left"
    assert sorted(table["channel_index"][with_reader].tolist()) == [1, 2, 3]
    assert sorted(table["doppler_hz"][with_reader].tolist()) == [-5.0, -2.5, 0.0]
    assert (table["channel_index"][~with_reader] == -1).all() and np.isnan(
        table["doppler_hz"][~with_reader]
    ).all()


def test_deleting_a_pass_deletes_its_reads(engine, tmp_path):
    # read_blocks has no foreign keys (passes/models.py); the migration's trigger keeps the cascade.
    from shelfscan.passes.models import Pass, ReadBlock
    from sqlalchemy import delete, func, select

    kept = ingest_file(engine, write_pass(tmp_path / "a.mcap", n_reads=6))
    gone = ingest_file(engine, write_pass(tmp_path / "b.mcap", n_reads=9, metadata={"pass_id": "B"}))
    with engine.begin() as conn:
        conn.execute(delete(Pass).where(Pass.id == gone.pass_pk))
    with engine.connect() as conn:
        counts = dict(
            conn.execute(
                select(ReadBlock.pass_pk, func.sum(ReadBlock.n_reads)).group_by(ReadBlock.pass_pk)
            ).all()
        )
    assert counts == {kept.pass_pk: 6}


@pytest.mark.parametrize("layout", ["no-message-indexes", "unchunked", "lz4"])
def test_other_mcap_layouts_read_the_same(engine, tmp_path, monkeypatch, layout):
    # Chunks without message indexes are walked record by record; unchunked messages are
    # top-level records; lz4 is the other compression the format allows.
    import functools

    import shelfscan.formats.mcap_pass as mcap_pass
    from mcap.writer import CompressionType, IndexType, Writer

    options = {
        "no-message-indexes": {"index_types": IndexType.CHUNK},
        "unchunked": {"use_chunking": False},
        "lz4": {"compression": CompressionType.LZ4},
    }[layout]
    reference = load_reads(engine, ingest_file(engine, write_pass(tmp_path / "ref.mcap", n_reads=25)).pass_pk)

    def writer(stream, *, library, **kwargs):  # type: ignore[no-untyped-def]
        # the mcap library's own writer in place of shelfscan's (same calls, other layouts)
        out = Writer(stream, **{**kwargs, **options})
        out.start(profile="", library=library)
        return out

    monkeypatch.setattr(mcap_pass, "McapWriter", functools.partial(writer))
    other = write_pass(tmp_path / f"{layout}.mcap", n_reads=25, metadata={"pass_id": layout})
    table = load_reads(engine, ingest_file(engine, other).pass_pk)
    for name in ("t_s", "antenna_x_m", "boresight_x", "phase_rad"):
        np.testing.assert_array_equal(table[name], reference[name])
