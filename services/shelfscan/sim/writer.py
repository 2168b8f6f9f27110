"""``write_pass(sim, out_dir)``: a simulated pass as pass.mcap, pass.csv, layout.json, truth.json.

The CSV's antenna positions are the same reported poses the MCAP's transforms encode (both come
from :attr:`SimulatedPass.trajectory.reported`, interpolated linearly in time as formats.md asks
of a reader), so ingesting either file gives the same pass.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from shelfscan.formats.mcap_pass import PassMcapWriter
from shelfscan.observability.progress import ProgressBoard
from shelfscan.sim.result import SimulatedPass

CSV_HEADER = (
    "timestamp_s,epc,antenna_port,phase_rad,rssi_dbm,frequency_hz,antenna_x_m,antenna_y_m,antenna_z_m,"
    "antenna_bx,antenna_by,antenna_bz,channel_index"
)
_CSV_ROW = "%.6f,%s,%d,%.6f,%.2f,%.1f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%d"
_CHUNK = 200_000


def write_csv(sim: SimulatedPass, path: Path, progress: ProgressBoard | None = None) -> Path:
    r = sim.reads
    names = (
        "t_s",
        "epc",
        "antenna_port",
        "phase_rad",
        "rssi_dbm",
        "frequency_hz",
        "antenna_x_m",
        "antenna_y_m",
        "antenna_z_m",
        "boresight_x",
        "boresight_y",
        "boresight_z",
        "channel_index",
    )
    task = None if progress is None else progress.task(path.name, total=sim.n_reads, unit="reads")
    with open(path, "w", encoding="utf-8", newline="\n") as out:
        out.write(CSV_HEADER + "\n")
        for start in range(0, sim.n_reads, _CHUNK):
            cols = [r[name][start : start + _CHUNK].tolist() for name in names]
            out.write("\n".join(map(_CSV_ROW.__mod__, zip(*cols, strict=True))))
            out.write("\n")
            if task is not None:
                task.update(min(start + _CHUNK, sim.n_reads))
    if task is not None:
        task.finish()
    return path


def write_mcap(sim: SimulatedPass, path: Path, progress: ProgressBoard | None = None) -> Path:
    r = sim.reads
    tf_t_s = sim.t0_s + sim.trajectory.t_s
    batches = sim.dynamic_transforms()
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
        # interleave transforms and reads in time order: tf sample i goes before reads at t >= its time
        tf_before = np.searchsorted(r["t_s"], tf_t_s, side="left")
        cols = [
            r[name].tolist()
            for name in (
                "t_s",
                "epc",
                "antenna_port",
                "phase_rad",
                "rssi_dbm",
                "frequency_hz",
                "channel_index",
            )
        ]
        next_read = 0
        task = None if progress is None else progress.task(path.name, total=sim.n_reads, unit="reads")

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

        for i, batch in enumerate(batches):
            add_reads(next_read, int(tf_before[i]))
            next_read = max(next_read, int(tf_before[i]))
            writer.add_transforms(batch)
            if task is not None:
                task.update(next_read)
        add_reads(next_read, sim.n_reads)  # none: reads never outlast the transforms
        if task is not None:
            task.update(sim.n_reads)
            task.finish()
    return path


def write_json(value: dict, path: Path) -> Path:
    with open(path, "w", encoding="utf-8") as out:
        json.dump(value, out, separators=(",", ":"))
        out.write("\n")
    return path


def write_pass(
    sim: SimulatedPass,
    out_dir: str | Path,
    *,
    mcap: bool = True,
    csv: bool = True,
    progress: ProgressBoard | None = None,
) -> dict[str, Path]:
    """Write the pass's files into ``out_dir`` (created if needed); returns name -> path.

    With ``progress``, each pass file's writing is a task on that board."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "layout.json": write_json(sim.layout, out / "layout.json"),
        "truth.json": write_json(sim.truth, out / "truth.json"),
    }
    if csv:
        paths["pass.csv"] = write_csv(sim, out / "pass.csv", progress)
    if mcap:
        paths["pass.mcap"] = write_mcap(sim, out / "pass.mcap", progress)
    return paths
