"""pass.mcap written in bulk is the file the message-at-a-time writer wrote before, byte for byte.

The reference below is the simulator's former writer: one ``add_read`` per read and one
``add_transforms`` per tf sample, interleaved in time. ``tests/formats`` shows that those calls
write what the ``mcap`` library writes, so the bulk file is also the library's file.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from shelfscan.formats.mcap_pass import PassMcapWriter, Transform
from shelfscan.sim import simulate
from shelfscan.sim.result import MAP_FRAME
from shelfscan.sim.rig import BASE_FRAME, LIFT_FRAME
from shelfscan.sim.rotation import yaw_quaternion
from shelfscan.sim.writer import write_mcap


def _reference(sim, path: Path) -> Path:  # type: ignore[no-untyped-def]
    r = sim.reads
    tf_t_s = sim.t0_s + sim.trajectory.t_s
    reported = sim.trajectory.reported
    q = yaw_quaternion(reported[:, 2])
    lift_xy = sim.rig.lift_xy_m
    started = datetime.fromtimestamp(sim.t0_s, tz=UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    with PassMcapWriter(path) as writer:
        writer.add_pass_metadata(
            pass_id=sim.pass_id,
            robot_id="sim-robot",
            site_id=sim.scene.site_id,
            route_id=sim.scene.route_id,
            started_at=started,
        )
        writer.add_transforms(sim.static_transforms(), static=True)
        tf_before = np.searchsorted(r["t_s"], tf_t_s, side="left")
        next_read = 0

        def add_reads(lo: int, hi: int) -> None:
            for k in range(lo, hi):
                writer.add_read(
                    t_s=float(r["t_s"][k]),
                    epc=r["epc"][k],
                    antenna_port=int(r["antenna_port"][k]),
                    phase_rad=float(r["phase_rad"][k]),
                    rssi_dbm=float(r["rssi_dbm"][k]),
                    frequency_hz=float(r["frequency_hz"][k]),
                    channel_index=int(r["channel_index"][k]),
                )

        for i in range(tf_t_s.shape[0]):
            add_reads(next_read, int(tf_before[i]))
            next_read = max(next_read, int(tf_before[i]))
            t = float(tf_t_s[i])
            batch = [
                Transform(
                    t,
                    MAP_FRAME,
                    BASE_FRAME,
                    (float(reported[i, 0]), float(reported[i, 1]), float(reported[i, 4])),
                    tuple(float(v) for v in q[i]),
                )
            ]
            if lift_xy is not None:
                batch.append(
                    Transform(
                        t,
                        BASE_FRAME,
                        LIFT_FRAME,
                        (float(lift_xy[0]), float(lift_xy[1]), float(reported[i, 3])),
                    )
                )
            writer.add_transforms(batch)
        add_reads(next_read, sim.n_reads)
    return path


@pytest.mark.parametrize(
    ("preset", "overrides"),
    [("aisle", {"n_bays": 4}), ("3dloc-free", {}), ("warehouse", {"n_aisles": 1, "n_bays": 3})],
)
def test_bulk_pass_mcap_is_the_message_at_a_time_file(preset: str, overrides: dict, tmp_path: Path) -> None:
    sim = simulate(preset, 3, **overrides)
    assert sim.n_reads > 1000
    bulk = write_mcap(sim, tmp_path / "bulk.mcap").read_bytes()
    assert bulk == _reference(sim, tmp_path / "reference.mcap").read_bytes()
