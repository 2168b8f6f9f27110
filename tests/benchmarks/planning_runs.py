"""Simulated passes localized with ``auto``: every located tag's signed error beside its Cramér-Rao
bound, the raw material of the scan-planning benchmark (``bench_planning.py``).

One function, :func:`auto_tag_errors`, shared by the efficiency measurement (presets other than
``aisle`` and ``warehouse``) and the check of the plan's predictions (``aisle``, ``warehouse``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from shelfscan.localize.prepare import build_pass_data
from shelfscan.localize.registry import PluginRegistry
from shelfscan.localize.runner import localize_pass_data
from shelfscan.sim import simulate
from shelfscan.sim.crlb import position_crlb_m


@dataclass(frozen=True)
class TagRun:
    """One pass: per located tag (rows), its EPC, true position, signed error and bound (map x, y, z)."""

    preset: str
    seed: int
    epcs: list[str]
    truth_m: np.ndarray  #: (n, 3)
    error_m: np.ndarray  #: (n, 3) estimate - truth
    bound_m: np.ndarray  #: (n, 3) per-axis CRLB from the pass's own reads (inf: unresolved)
    plugins: list[str]  #: the plugin of auto's chain that located each tag
    tags_read: int
    layout: dict
    truth: dict


def auto_tag_errors(preset: str, seed: int, registry: PluginRegistry, overrides: dict) -> TagRun:
    """Simulate ``preset`` at ``seed``, localize with ``auto`` as the service does, score every located tag."""
    sim = simulate(preset, seed, **overrides)
    data = build_pass_data(sim.pass_id, sim.reads, sim.layout)
    truth_tags = {k.upper(): np.asarray(v, float) for k, v in sim.truth["tags"].items()}
    outcome = localize_pass_data(data, plugin="auto", registry=registry)
    estimates = {t.epc: np.asarray(t.position_m, float) for run in outcome.runs for t in run.result.tags}
    located_by = {t.epc: run.plugin.name for run in outcome.runs for t in run.result.tags}
    epcs = sorted(e for e in estimates if e in truth_tags)
    read = [e for e in data.epcs() if e in truth_tags]
    if not epcs:
        empty = np.zeros((0, 3))
        return TagRun(preset, seed, [], empty, empty, empty, [], len(read), sim.layout, sim.truth)
    truth = np.array([truth_tags[e] for e in epcs])
    error = np.array([estimates[e] for e in epcs]) - truth
    bound = np.array([pass_bound_m(sim, e) for e in epcs]).reshape(-1, 3)
    plugins = [located_by[e] for e in epcs]
    return TagRun(preset, seed, epcs, truth, error, bound, plugins, len(read), sim.layout, sim.truth)


def pass_bound_m(sim, epc: str) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The tag's Cramér-Rao bound from the pass's reads, grouped as the plan groups them.

    ``shelfscan.sim.crlb.tag_crlb_m`` with one unknown offset per (antenna, channel), or, when the
    pass's reader has the pi ambiguity (drawn per inventory round), per (antenna, channel, round):
    the same grouping as ``shelfscan.planning.expected_crlb.leg_instants``.
    """
    r = sim.reads
    rows = r["epc"] == epc.upper()
    c = sim.config
    sigma = c.noise_rad * np.sqrt(1.0 + 10.0 ** ((c.noise_knee_dbm - r["rssi_dbm"][rows]) / 10.0))
    xyz = np.column_stack([r["antenna_x_m"][rows], r["antenna_y_m"][rows], r["antenna_z_m"][rows]])
    groups = r["antenna_port"][rows].astype(np.int64) * 10_000 + r["channel_index"][rows]
    if c.pi_ambiguity:
        rounds = np.floor((r["t_s"][rows] - sim.t0_s) / c.antenna_dwell_s).astype(np.int64)
        groups = groups + 1_000_000 * rounds
    return position_crlb_m(
        np.asarray(sim.truth["tags"][epc.upper()]), xyz, r["frequency_hz"][rows], groups, sigma
    )
