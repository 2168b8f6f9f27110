"""``simulate(preset, seed, **overrides)``: build the scene, drive the robot, read the tags."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from shelfscan.passes.table import COLUMNS, ReadTable
from shelfscan.sim.config import SimConfig, apply_overrides
from shelfscan.sim.motion import sample_trajectory
from shelfscan.sim.presets import get_preset
from shelfscan.sim.reader import draw_offsets, simulate_reads
from shelfscan.sim.result import SimulatedPass

#: the pass starts at 2025-12-13T00:00:00Z, whatever the seed, so files are reproducible
#: (``start_day`` days later where set)
T0_S = 1765584000.0
DAY_S = 86400.0


def preset_config(preset: str, **overrides: Any) -> SimConfig:
    """The configuration ``simulate`` would use for ``preset`` with ``overrides``."""
    return apply_overrides(get_preset(preset).defaults(SimConfig()), overrides)


def simulate(
    preset: str,
    seed: int,
    progress: Callable[[int, int], None] | None = None,
    *,
    workers: int = 1,
    **overrides: Any,
) -> SimulatedPass:
    """Simulate one pass of ``preset`` with the random stream of ``seed``.

    ``overrides`` replace :class:`~shelfscan.sim.config.SimConfig` fields by name (``noise_rad=0.2``,
    ``multipath=False``, ``n_boxes=5``, ...; ``noiseless=True`` turns every random error off).
    ``progress(done, total)`` is called as chunks of inventory rounds finish. ``workers`` > 1
    simulates the chunks in that many processes; the pass is the same, bit for bit.
    """
    config = preset_config(preset, **overrides)
    seed = int(seed)
    scene_seed = seed if config.scene_seed is None else int(config.scene_seed)
    t0_s = T0_S + DAY_S * int(config.start_day)
    scene = get_preset(preset).build(config, np.random.default_rng([scene_seed, 1]), scene_seed)
    trajectory = sample_trajectory(scene.route, config, np.random.default_rng([seed, 2]))
    offsets = draw_offsets(scene, config, np.random.default_rng([seed, 3]))
    raw = simulate_reads(scene, config, trajectory, offsets, seed, progress, workers=workers)
    n = raw.t_s.shape[0]
    reads: ReadTable = {
        "t_s": t0_s + raw.t_s,
        "epc": scene.epcs[raw.tag],
        "antenna_port": raw.antenna_port.astype(np.int64),
        "reader_id": np.full(n, None, dtype=object),
        "phase_rad": raw.phase_rad,
        "rssi_dbm": raw.rssi_dbm,
        "frequency_hz": raw.frequency_hz,
        "antenna_x_m": raw.reported_xyz_m[:, 0].copy(),
        "antenna_y_m": raw.reported_xyz_m[:, 1].copy(),
        "antenna_z_m": raw.reported_xyz_m[:, 2].copy(),
        "boresight_x": raw.reported_boresight[:, 0].copy(),
        "boresight_y": raw.reported_boresight[:, 1].copy(),
        "boresight_z": raw.reported_boresight[:, 2].copy(),
        "channel_index": raw.channel.astype(np.int64) + 1,
        "doppler_hz": np.full(n, np.nan),
    }
    reads = {name: np.asarray(reads[name], dtype=dtype) for name, dtype in COLUMNS.items()}
    pass_id = f"SIM-{preset}-{seed}"
    truth = _truth(preset, seed, pass_id, scene, trajectory, offsets, config, t0_s)
    return SimulatedPass(
        preset=preset,
        seed=seed,
        pass_id=pass_id,
        reads=reads,
        layout=scene.layout,
        truth=truth,
        config=config,
        scene=scene,
        trajectory=trajectory,
        offsets=offsets,
        tag_index=raw.tag,
        true_antenna_xyz_m=raw.true_xyz_m,
        t0_s=t0_s,
    )


def _round(values: np.ndarray, digits: int = 6) -> list:
    return np.round(np.asarray(values, dtype=float), digits).tolist()


def _truth(preset, seed, pass_id, scene, trajectory, offsets, config, t0_s) -> dict:  # type: ignore[no-untyped-def]
    """truth.json (formats.md section 5) plus: sweeps, the true antenna track, the reader offsets."""
    # the true track, thinned to at most ~20000 samples per antenna so truth.json stays small
    step = max(1, trajectory.t_s.shape[0] // 20000)
    idx = np.arange(0, trajectory.t_s.shape[0], step)
    antennas = {}
    for m in scene.rig.mounts:
        xyz, bore, _ = scene.rig.antenna_pose(np.full(idx.shape[0], m.port), trajectory.true[idx])
        antennas[str(m.port)] = {
            "t_s": _round(t0_s + trajectory.t_s[idx], 3),
            "position_m": _round(xyz, 5),
            "boresight": _round(bore, 5),
        }
    sweeps = [
        {"kind": kind, "t_start_s": round(t0_s + t0, 3), "t_end_s": round(t0_s + t1, 3)}
        for t0, t1, kind, reading in scene.route.segments
        if reading and kind in ("horizontal", "vertical")
    ]
    return {
        "preset": preset,
        "seed": seed,
        "pass_id": pass_id,
        "tags": {str(epc): _round(xyz) for epc, xyz in zip(scene.epcs, scene.tag_xyz_m, strict=True)},
        "items": scene.truth_items,
        "misplaced": list(scene.misplaced),
        "sweeps": sweeps,
        "antennas": antennas,
        "reader": {
            "channels_hz": _round(offsets.channels_hz, 1),
            "cable_delay_s": {
                str(p): float(d) for p, d in zip(offsets.ports, offsets.cable_delay_s, strict=True)
            },
            "phase_offset_rad": {
                str(p): _round(np.mod(row, 2 * np.pi))
                for p, row in zip(offsets.ports, offsets.reader_phase_rad, strict=True)
            },
        },
        "config": {k: v for k, v in dataclasses.asdict(config).items() if k != "extra"},
        **({"notes": dict(scene.config_notes)} if scene.config_notes else {}),
    }
