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

from shelfscan.formats.mcap_pass import (
    READS_TOPIC,
    TF_TOPIC,
    PassMcapWriter,
    encode_reads,
    encode_transforms,
    to_ns_array,
)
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
    """pass.mcap: the static transforms, then /tf samples and reads interleaved in time order (tf
    sample ``i`` goes before the reads at or after its time), encoded and written ``_CHUNK`` reads
    at a time."""
    r = sim.reads
    n = sim.n_reads
    tf_t_s = sim.t0_s + sim.trajectory.t_s
    tf_ns = to_ns_array(tf_t_s)
    read_ns = to_ns_array(r["t_s"])
    series = sim.dynamic_transform_series()
    tf_before = np.searchsorted(r["t_s"], tf_t_s, side="left")
    started = datetime.fromtimestamp(sim.t0_s, tz=UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    topics = (TF_TOPIC, READS_TOPIC)
    task = None if progress is None else progress.task(path.name, total=n, unit="reads")
    with PassMcapWriter(path) as writer:
        writer.add_pass_metadata(
            pass_id=sim.pass_id,
            robot_id="sim-robot",
            site_id=sim.scene.site_id,
            route_id=sim.scene.route_id,
            started_at=started,
        )
        writer.add_transforms(sim.static_transforms(), static=True)
        for lo in range(0, max(n, 1), _CHUNK):
            hi = min(lo + _CHUNK, n)
            # the tf samples that go before read lo .. hi-1 (the last slice: all that are left)
            tf_lo = int(np.searchsorted(tf_before, lo, side="left"))
            tf_hi = int(np.searchsorted(tf_before, hi, side="left")) if hi < n else tf_before.shape[0]
            sl = slice(lo, hi)
            reads = encode_reads(
                read_ns[sl],
                r["epc"][sl],
                r["antenna_port"][sl],
                r["phase_rad"][sl],
                r["rssi_dbm"][sl],
                r["frequency_hz"][sl],
                channel_index=r["channel_index"][sl],
            )
            tfs = encode_transforms(tf_ns[tf_lo:tf_hi], [s.rows(tf_lo, tf_hi) for s in series])
            # file order: by the read a message goes before (tf) or is (read); tf first on ties
            key = np.concatenate([tf_before[tf_lo:tf_hi], np.arange(lo, hi)])
            topic_index = np.repeat(np.array([0, 1]), [tf_hi - tf_lo, hi - lo])
            order = np.lexsort((topic_index, key))
            data = tfs + reads
            writer.add_encoded(
                topics,
                topic_index[order],
                np.concatenate([tf_ns[tf_lo:tf_hi], read_ns[sl]])[order],
                [data[k] for k in order.tolist()],
            )
            if task is not None:
                task.update(hi)
    if task is not None:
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
