"""shelfml on noiseless hopping passes with a known calibration: recovery, invariances, slot probabilities,
degenerate input, and the core's conformance suite."""

import dataclasses

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shelfml_synth import hopping_pass, slot
from shelfscan.localize.api import NotLocated, empty_group
from shelfscan.localize.conformance import check_localizer
from shelfscan_shelfml.params import ShelfmlParams
from shelfscan_shelfml.plugin import ShelfmlLocalizer

TAG = np.array([0.4, 1.1, 1.0])
FREE = ShelfmlParams(pi_ambiguity="off", use_slots=False)


def _located(result):
    return {t.epc: t for t in result.tags}


def test_noiseless_recovery_with_a_known_calibration():
    data = hopping_pass({"T1": TAG, "T2": np.array([1.2, 1.3, 0.5])})
    result = ShelfmlLocalizer().localize(data, FREE)
    got = _located(result)
    assert set(got) == {"T1", "T2"}
    assert np.linalg.norm(got["T1"].position_m - TAG) < 0.01
    assert np.linalg.norm(got["T2"].position_m - [1.2, 1.3, 0.5]) < 0.01
    assert got["T1"].covariance_m2.shape == (3, 3)
    assert np.all(got["T1"].sigma_m > 0)


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.floats(-5.0, 5.0),
    st.floats(-5.0, 5.0),
    st.floats(-0.5, 0.5),
    st.integers(0, 2**16),
)
def test_shifting_everything_shifts_the_estimate_and_read_order_does_not_matter(sx, sy, sz, perm_seed):
    shift = np.array([sx, sy, sz])
    slots = (slot("S1", [0.0, 0.9, 0.6], [1.0, 1.4, 1.05]),)
    base = ShelfmlLocalizer().localize(
        hopping_pass({"T1": TAG}, slots=slots), ShelfmlParams(pi_ambiguity="off")
    )
    moved_data = hopping_pass(
        {"T1": TAG}, shift_m=shift, slots=(slot("S1", [0.0, 0.9, 0.6], [1.0, 1.4, 1.05], shift),)
    )
    moved = ShelfmlLocalizer().localize(moved_data, ShelfmlParams(pi_ambiguity="off"))
    assert (
        np.linalg.norm(_located(moved)["T1"].position_m - (_located(base)["T1"].position_m + shift)) < 0.005
    )
    rng = np.random.default_rng(perm_seed)
    shuffled = dataclasses.replace(
        moved_data, groups=tuple(moved_data.groups[i] for i in rng.permutation(len(moved_data.groups)))
    )
    again = ShelfmlLocalizer().localize(shuffled, ShelfmlParams(pi_ambiguity="off"))
    assert np.allclose(_located(again)["T1"].position_m, _located(moved)["T1"].position_m, atol=1e-6)


def _tag_probabilities(data):
    from shelfscan.localize.image_paths import surface_arrays
    from shelfscan_shelfml.locate import NONE_KEY, locate_tag
    from shelfscan_shelfml.reads import tag_reads

    params = ShelfmlParams(pi_ambiguity="off")
    groups = [g for g in data.groups if g.epc == "T1"]
    reads = tag_reads("T1", groups, {("", 1): 0, ("", 2): 1}, data.calibration, 1, params.rssi_knee_dbm)
    loc = locate_tag(reads, data.slots, None, surface_arrays(()), params)
    keys = list(loc.log_evidence)
    lz = np.array([loc.log_evidence[k] for k in keys])
    p = np.exp(lz - lz.max())
    p /= p.sum()
    return {k: v for k, v in zip(keys, p) if k != NONE_KEY}


def test_a_tag_deep_in_a_slot_gets_it_with_probability_near_one():
    slots = (
        slot("L1", [0.0, 0.9, 0.15], [1.0, 1.4, 0.6]),
        slot("L2", [0.0, 0.9, 0.6], [1.0, 1.4, 1.05]),
        slot("L3", [0.0, 0.9, 1.05], [1.0, 1.4, 1.5]),
    )
    p = _tag_probabilities(hopping_pass({"T1": np.array([0.5, 1.15, 0.83])}, slots=slots))
    assert set(p) == {"L1", "L2", "L3"}
    assert p["L2"] > 0.95


def test_a_tag_on_the_boundary_between_two_levels_splits():
    slots = (
        slot("L1", [0.0, 0.9, 0.15], [1.0, 1.4, 0.6]),
        slot("L2", [0.0, 0.9, 0.6], [1.0, 1.4, 1.05]),
    )
    p = _tag_probabilities(hopping_pass({"T1": np.array([0.5, 1.15, 0.6])}, slots=slots))
    assert set(p) == {"L1", "L2"}
    assert 0.2 < p["L1"] < 0.8 and 0.2 < p["L2"] < 0.8


def test_degenerate_input_is_not_located_with_a_reason():
    data = hopping_pass({"T1": TAG})
    few = dataclasses.replace(
        data, groups=tuple(g.take(np.arange(3)) for g in data.groups) + (empty_group("T9"),)
    )
    result = ShelfmlLocalizer().localize(few, FREE)
    assert result.tags == []
    reasons = {n.key: n.reason for n in result.not_located if isinstance(n, NotLocated)}
    assert set(reasons) == {"T1", "T9"}
    assert "too few reads" in reasons["T1"]


def test_accepts_the_hopping_tags():
    data = hopping_pass({"T1": TAG, "T2": np.array([1.2, 1.3, 0.5])})
    assert ShelfmlLocalizer().accepts(data) == frozenset({"T1", "T2"})


def test_shelfml_passes_the_conformance_suite():
    passed = check_localizer(ShelfmlLocalizer)
    assert passed == [
        "contract",
        "noiseless recovery",
        "translation invariance",
        "read order invariance",
        "input untouched",
        "degenerate input",
    ]
