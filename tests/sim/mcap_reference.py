"""The simulator's former pass.mcap writer, kept as the oracle of the bulk one and as its baseline.

:func:`write_mcap_one_by_one` is what ``shelfscan.sim.writer.write_mcap`` did before the bulk
encoders: one ``add_read`` per read and one ``add_transforms`` per tf sample, interleaved in time.
Inside :func:`mcap_library_writer`, ``PassMcapWriter`` writes through ``mcap.writer.Writer`` as it
did then, so the pair is the former writer exactly (``tests/sim/test_mcap_bytes.py`` compares the
files; ``tests/benchmarks/bench_simulator.py --baseline`` times it).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import shelfscan.formats.mcap_pass as mcap_pass
from mcap.writer import Writer
from shelfscan.formats.mcap_pass import PassMcapWriter, Transform
from shelfscan.sim.result import MAP_FRAME, SimulatedPass
from shelfscan.sim.rig import BASE_FRAME, LIFT_FRAME
from shelfscan.sim.rotation import yaw_quaternion


@contextlib.contextmanager
def mcap_library_writer() -> Iterator[None]:
    """``PassMcapWriter`` on ``mcap.writer.Writer`` (same calls) while the block runs."""

    def library(stream, *, library: str, **options):  # type: ignore[no-untyped-def]
        writer = Writer(stream, **options)
        writer.start(profile="", library=library)
        return writer

    saved = mcap_pass.McapWriter
    mcap_pass.McapWriter = library  # type: ignore[assignment,misc]
    try:
        yield
    finally:
        mcap_pass.McapWriter = saved  # type: ignore[misc]


def write_mcap_one_by_one(sim: SimulatedPass, path: Path) -> Path:
    r = sim.reads
    tf_t_s = sim.t0_s + sim.trajectory.t_s
    reported = sim.trajectory.reported
    q = yaw_quaternion(reported[:, 2])
    lift_xy = sim.rig.lift_xy_m
    started = datetime.fromtimestamp(sim.t0_s, tz=UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    cols = [
        r[name].tolist()
        for name in ("t_s", "epc", "antenna_port", "phase_rad", "rssi_dbm", "frequency_hz", "channel_index")
    ]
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
                    t_s=cols[0][k],
                    epc=cols[1][k],
                    antenna_port=cols[2][k],
                    phase_rad=cols[3][k],
                    rssi_dbm=cols[4][k],
                    frequency_hz=cols[5][k],
                    channel_index=cols[6][k],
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
        add_reads(next_read, sim.n_reads)  # none: reads never outlast the transforms
    return path
