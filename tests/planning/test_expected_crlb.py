"""The expected bound: the simulator's Fisher information of the expected reads, and how it moves
with the rig (slower, more reads: smaller; an antenna that cannot see a level: not read)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _site import layout, rig
from shelfscan.planning.expected_crlb import (
    Mount,
    Radio,
    dipole_axes,
    expected_information,
    leg_instants,
    leg_rounds,
    link_budget_dbm,
    powered,
)
from shelfscan.planning.inputs import scan_from_rig, site_from_layout
from shelfscan.planning.predict import expected_bounds
from shelfscan.planning.rig import parse_rig
from shelfscan.sim.crlb import axis_sigma_m, fisher_information, position_crlb_m
from shelfscan.sites.layout import parse_layout

RADIO = Radio(400.0, 0.2, 30.0, 1.0, 18.0, -84.0, -18.0, 0.1, -70.0)
MOUNTS = (Mount(1, (0.0, 0.25, 0.75), (0.0, 1.0, 0.0), 8.5, 70.0, 20.0),)


def _bounds(layout_doc: dict, rig_doc: dict) -> np.ndarray:
    return expected_bounds(
        site_from_layout(parse_layout(layout_doc)), scan_from_rig(parse_rig(rig_doc))
    ).slot_bound_m()


def test_the_expected_information_is_the_fisher_information_of_the_expected_reads() -> None:
    """One group (one antenna, one carrier): the Schur complement of crlb.fisher_information with
    each instant weighted by its expected reads, times the Poisson factor (M - 1 + e^-M) / M."""
    channels_hz = np.array([915e6])
    n = leg_rounds(8.0, 0.3, 0.2)
    inst = leg_instants(
        np.array([-4.0, 0.0]), np.array([4.0, 0.0]), 0.3, MOUNTS, np.zeros(n, int), channels_hz, 0.2, 4
    )
    point = np.array([[0.3, 1.0, 0.9]])
    dip = dipole_axes(np.array([[1.0, 0.0, 0.0]]), 2)
    forward, rssi, u = link_budget_dbm(point, dip, inst, MOUNTS, RADIO)
    on = powered(forward, rssi, RADIO)
    assert on.any() and not on.all()  # the beam's edge is within the leg: both cases are exercised
    tags = np.full(n, 5.0)
    j, reads = expected_information(on, rssi, u, inst, tags, RADIO, 4)
    for d in range(2):
        mu = on[0, d] * 400.0 * 0.2 / (4 * 5.0)
        sigma = 0.1 * np.sqrt(1.0 + 10.0 ** ((-70.0 - rssi[0, d]) / 10.0))
        keep = mu > 0
        ref = fisher_information(
            point[0],
            inst.xyz_m[keep],
            inst.frequency_hz[keep],
            inst.group[keep],
            sigma[keep] / np.sqrt(mu[keep]),
        )
        m = mu.sum()
        np.testing.assert_allclose(
            j[0, d], (m - 1 + np.exp(-m)) / m * ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max()
        )
        assert reads[0, d] == pytest.approx(m)


def test_batched_axis_sigma_agrees_with_the_bound_of_one_tag() -> None:
    rng = np.random.default_rng(4)
    antennas = np.column_stack([np.linspace(-1, 1, 80), np.zeros(80), np.repeat([0.7, 1.4], 40)])
    tags = np.column_stack([rng.uniform(-0.5, 0.5, 5), rng.uniform(0.8, 1.3, 5), rng.uniform(0.3, 1.6, 5)])
    groups = np.repeat([0, 1], 40)
    js = np.array([fisher_information(t, antennas, np.full(80, 915e6), groups, 0.1) for t in tags])
    single = np.array([position_crlb_m(t, antennas, np.full(80, 915e6), groups, 0.1) for t in tags])
    np.testing.assert_allclose(axis_sigma_m(js), single)
    flat = np.zeros((2, 3, 3))
    flat[1, 0, 0] = 1.0  # only x observed
    out = axis_sigma_m(flat)
    assert np.all(np.isinf(out[0])) and out[1, 0] == pytest.approx(1.0) and np.all(np.isinf(out[1, 1:]))


def test_sigma_falls_as_the_read_rate_rises() -> None:
    site = layout()
    rates = (100.0, 200.0, 400.0, 800.0)
    bounds = [_bounds(site, rig(reader={"read_rate_hz": r})) for r in rates]
    for slower, faster in zip(bounds, bounds[1:], strict=False):
        assert np.all(np.isfinite(faster)) and np.all(faster < slower)


def test_sigma_falls_as_the_robot_slows() -> None:
    """Slower: more rounds see each tag on the same carrier, one offset per antenna: the reads only
    add up. (Under a hopping plan with the pi ambiguity each round stands alone and a round's
    aperture shrinks with the speed: there slower is not better, docs/planning.md.)"""
    site = layout()
    speeds = (0.6, 0.3, 0.15)
    bounds = [_bounds(site, rig(robot={"speed_m_s": v})) for v in speeds]
    for fast, slow in zip(bounds, bounds[1:], strict=False):
        assert np.all(slow < fast)


def test_the_pi_ambiguity_leaves_less_information() -> None:
    """A leg longer than one hop cycle (50 channels x 0.4 s) revisits channels: without the pi
    ambiguity those rounds share an offset; with it each round stands alone."""
    site = layout(n_bays=8)
    plain = _bounds(site, rig(n_bays=8, frequency_plan={"plan": "fcc"}))
    flipped = _bounds(site, rig(n_bays=8, frequency_plan={"plan": "fcc"}, reader={"pi_ambiguity": True}))
    assert np.all(flipped >= plain * (1 - 1e-6)) and np.any(flipped > 1.5 * plain)


def test_a_level_the_antennas_cannot_reach_is_not_read() -> None:
    site = layout(n_levels=4)
    narrow = {"boresight": [0.0, 1.0, 0.0], "beamwidth_deg": 20.0, "front_to_back_db": 40.0}
    blind = rig(
        antennas=[
            {"port": 1, "offset_m": [0.0, 0.25, 0.3], **narrow},
            {"port": 2, "offset_m": [0.0, 0.25, 0.6], **narrow},
        ]
    )
    b = expected_bounds(site_from_layout(parse_layout(site)), scan_from_rig(parse_rig(blind)))
    level = np.array([int(s[-1]) for s in site_from_layout(parse_layout(site)).slot_id])
    assert np.all(np.isinf(b.slot_bound_m()[level == 4])) and np.all(b.read_share()[level == 4] == 0)
    assert np.all(np.isfinite(b.slot_bound_m()[level == 1]))
    assert np.all(np.isfinite(_bounds(site, rig())))
