"""The hologram plugin end to end on small free-space passes from our own generator."""

import dataclasses

import numpy as np
import pytest
from pydantic import ValidationError
from shelfscan.localize.api import NotLocated, PassCalibration, ReadGroup, Surface, TagEstimate
from shelfscan.localize.calibration import known_offsets
from shelfscan.localize.phase import round_trip_k_rad_m
from shelfscan.localize.registry import PluginRegistry
from shelfscan.localize.runner import localize_pass_data
from shelfscan.testing.groups import pass_of, read_group, straight_track
from shelfscan_hologram.locate import locate_tag
from shelfscan_hologram.params import HologramParams
from shelfscan_hologram.plugin import HologramLocalizer, phase_multiplier, usable_calibration

# a small search box keeps the suite fast; tag_time_budget_s is generous so no result depends on timing
FAST = {"max_range_m": 1.5, "along_margin_m": 0.3, "cross_margin_m": 0.3, "tag_time_budget_s": 1e6}


def _track(z=0.9, n=240, y=0.0):
    return straight_track([0, y, z], [1.2, y, z], n)


def test_recovers_a_tag_in_2d_from_one_straight_sweep():
    tag = np.array([0.37, 0.82, 0.9])
    est = locate_tag("A", [read_group("A", tag, _track())], HologramParams(**FAST))
    assert isinstance(est, TagEstimate)
    assert np.all(np.abs(est.position_m[:2] - tag[:2]) < 0.003)
    # the height is not observable from one horizontal sweep: the estimate stays in the antenna's
    # plane and says so through its sigma
    assert est.position_m[2] == pytest.approx(0.9)
    assert est.sigma_m[2] == pytest.approx(HologramParams().unresolved_sigma_m, rel=1e-6)
    assert est.quality == "good"


def test_recovers_a_tag_in_3d_from_two_stacked_antennas():
    tag = np.array([0.61, 0.7, 0.75])
    rng = np.random.default_rng(3)
    groups = [
        read_group("B", tag, _track(0.5), port=1, rng=rng),
        read_group("B", tag, _track(1.2), port=2, rng=rng),
    ]
    est = locate_tag("B", groups, HologramParams(**FAST))
    assert isinstance(est, TagEstimate)
    assert np.linalg.norm(est.position_m - tag) < 0.005
    assert np.all(est.sigma_m < 0.01)


def test_boresight_picks_the_side_of_the_track():
    tag = np.array([0.5, -0.9, 0.9])
    est = locate_tag("C", [read_group("C", tag, _track(), boresight=(0, -1, 0))], HologramParams(**FAST))
    assert np.all(np.abs(est.position_m[:2] - tag[:2]) < 0.003)


def test_shifting_antennas_and_tag_together_shifts_the_estimate():
    tag = np.array([0.52, 0.66, 0.9])
    base = locate_tag("D", [read_group("D", tag, _track())], HologramParams(**FAST))
    for shift in ([5.0, -3.0, 0.2], [-40.0, 12.5, 1.0]):
        shift = np.array(shift)
        moved = locate_tag("D", [read_group("D", tag + shift, _track() + shift)], HologramParams(**FAST))
        np.testing.assert_allclose(moved.position_m, base.position_m + shift, atol=1e-3)


def test_reordering_reads_changes_nothing():
    tag = np.array([0.52, 0.66, 0.9])
    g = read_group("E", tag, _track(), phase_noise_rad=0.1)
    perm = np.random.default_rng(4).permutation(g.n)
    a = locate_tag("E", [g], HologramParams(**FAST))
    b = locate_tag("E", [g.take(perm)], HologramParams(**FAST))
    np.testing.assert_allclose(a.position_m, b.position_m, atol=1e-9)
    np.testing.assert_allclose(a.sigma_m, b.sigma_m, rtol=1e-6)


def test_sigma_grows_with_phase_noise():
    tag = np.array([0.45, 0.75, 0.9])
    sig = []
    for noise in (0.1, 0.8):
        est = locate_tag(
            "F",
            [read_group("F", tag, _track(n=600), phase_noise_rad=noise, rng=np.random.default_rng(5))],
            HologramParams(**FAST),
        )
        assert np.all(np.abs(est.position_m[:2] - tag[:2]) < 5 * est.sigma_m[:2] + 0.002)
        sig.append(est.sigma_m[:2])
    # 8 times the noise; the grid's own resolution (fine_step_m) is a floor under the small sigma
    assert np.all(sig[1] > 2.5 * sig[0])


def test_zero_time_budget_still_answers_from_the_coarse_grid():
    tag = np.array([0.41, 0.77, 0.9])
    params = HologramParams(**{**FAST, "tag_time_budget_s": 0.0})
    est = locate_tag("G", [read_group("G", tag, _track())], params)
    # the coarse argmax is at most one grid step from the peak
    assert np.all(np.abs(est.position_m[:2] - tag[:2]) <= params.coarse_step_m + 1e-9)
    assert est.quality != "good"


def test_degenerate_inputs_are_not_located_with_a_reason():
    tag = np.array([0.5, 0.8, 0.9])
    params = HologramParams(**FAST)
    few = locate_tag("H", [read_group("H", tag, _track(n=5))], params)
    assert isinstance(few, NotLocated) and "only 5 reads" in few.reason
    still = locate_tag("H", [read_group("H", tag, np.tile([0.3, 0, 0.9], (100, 1)))], params)
    assert isinstance(still, NotLocated) and "moved only" in still.reason
    hop = np.linspace(902e6, 928e6, 50)  # every read on its own channel
    lone = locate_tag("H", [read_group("H", tag, _track(n=50), channels_hz=hop)], params)
    assert isinstance(lone, NotLocated) and "share an antenna and channel" in lone.reason
    assert isinstance(locate_tag("H", [], params), NotLocated)


def _through_the_core(data, progress=None):
    """The plugin run as the service runs it: the core places the items from the located tags."""
    registry = PluginRegistry.from_classes([HologramLocalizer])
    [run] = localize_pass_data(data, "hologram", FAST, registry=registry, progress=progress).runs
    return run.result


def test_the_plugin_returns_tags_and_leaves_items_to_the_core():
    tag = np.array([0.5, 0.8, 0.9])
    data = pass_of([read_group("T1", tag, _track())], {"BOX": [("T1", (0.2, 0.0, 0.0))]})
    result = HologramLocalizer().localize(data, HologramParams(**FAST))
    assert [t.epc for t in result.tags] == ["T1"] and result.items == []
    np.testing.assert_allclose(np.sqrt(np.diag(result.tags[0].covariance_m2)), result.tags[0].sigma_m)


def test_plugin_locates_tags_and_single_and_multi_tag_items():
    rng = np.random.default_rng(6)
    t1, t2, t3 = np.array([0.3, 0.7, 0.9]), np.array([0.8, 0.95, 0.9]), np.array([0.9, 0.75, 0.9])
    groups = [read_group(e, t, _track(), rng=rng) for e, t in (("T1", t1), ("T2", t2), ("T3", t3))]
    groups.append(read_group("T4", t1, _track(n=4), rng=rng))  # too few reads
    items = {
        "SOLO": [("T1", (0, 0, 0))],
        "PAIR": [("T2", (-0.05, 0.1, 0)), ("T3", (0.05, -0.1, 0))],
        "LOPSIDED": [("T4", (0, 0, 0)), ("T3", (0.0, 0.0, 0.0))],
    }
    # T3 belongs to two items only for the sake of the test; real layouts give an EPC one item
    data = pass_of(groups, items)
    calls = []
    result = _through_the_core(data, progress=lambda d, t: calls.append((d, t)))
    assert calls[-1] == (4, 4)
    assert {t.epc for t in result.tags} == {"T1", "T2", "T3"}
    assert [n.key for n in result.not_located] == ["T4"]
    by_id = {i.item_id: i for i in result.items}
    assert set(by_id) == {"SOLO", "PAIR", "LOPSIDED"}
    np.testing.assert_allclose(by_id["SOLO"].position_m[:2], t1[:2], atol=0.003)
    # offsets that average to zero: the tags' mean is the centroid
    np.testing.assert_allclose(by_id["PAIR"].position_m[:2], ((t2 + t3) / 2)[:2], atol=0.003)
    assert by_id["PAIR"].orientation is None
    # only one of two tags located: placed at it
    np.testing.assert_allclose(by_id["LOPSIDED"].position_m[:2], t3[:2], atol=0.003)


def test_item_sigma_carries_the_unknown_rotation_of_offset_tags():
    tag = np.array([0.5, 0.8, 0.9])
    data = pass_of([read_group("T1", tag, _track())], {"BOX": [("T1", (0.2, 0.0, 0.0))]})
    result = _through_the_core(data)
    (item,) = result.items
    assert np.all(item.sigma_m >= 0.2) and item.quality == "poor"


def test_params_are_validated():
    with pytest.raises(ValidationError):
        HologramParams(min_range_m=2.0, max_range_m=1.0)
    with pytest.raises(ValidationError):
        HologramParams(coarse_step_m=0.01, fine_step_m=0.05)
    with pytest.raises(ValidationError):
        HologramParams(grid_step=0.1)
    assert HologramLocalizer.Params.model_json_schema()["properties"]["tag_time_budget_s"]["type"] == "number"


def _with_pi_flips(group, seed=5):
    flips = np.random.default_rng(seed).integers(0, 2, group.n) * np.pi
    return dataclasses.replace(group, phase_rad=np.mod(group.phase_rad + flips, 2 * np.pi))


def test_doubled_phases_see_through_the_readers_pi_ambiguity():
    tag = np.array([0.61, 0.7, 0.75])
    rng = np.random.default_rng(3)
    groups = [
        _with_pi_flips(read_group("P", tag, _track(0.5), port=1, rng=rng, phase_noise_rad=0.05)),
        _with_pi_flips(read_group("P", tag, _track(1.2), port=2, rng=rng, phase_noise_rad=0.05), 6),
    ]
    single = locate_tag("P", groups, HologramParams(**FAST))
    doubled = locate_tag("P", groups, HologramParams(**FAST), multiplier=2)
    assert isinstance(doubled, TagEstimate)
    assert np.linalg.norm(doubled.position_m - tag) < 0.01
    assert isinstance(single, NotLocated) or np.linalg.norm(single.position_m - tag) > 0.05


def test_auto_doubles_the_phases_where_the_pass_calibration_is_mod_pi():
    data = pass_of([read_group("Q", np.array([0.5, 0.8, 0.9]), _track())])
    mod_pi = PassCalibration(
        np.array([""], dtype=object),
        np.array([1]),
        np.array([902.75e6]),
        np.zeros(1),
        np.zeros(1),
        source="reference_tags",
        modulus_rad=np.pi,
    )
    mod_two_pi = dataclasses.replace(mod_pi, modulus_rad=2 * np.pi)
    auto = HologramParams()
    assert phase_multiplier(data, auto) == 1  # no calibration: nothing says the reader has it
    assert phase_multiplier(dataclasses.replace(data, calibration=mod_pi), auto) == 2
    assert phase_multiplier(dataclasses.replace(data, calibration=mod_two_pi), auto) == 1
    off = HologramParams(pi_ambiguity="off")
    assert phase_multiplier(dataclasses.replace(data, calibration=mod_pi), off) == 1
    assert phase_multiplier(data, HologramParams(pi_ambiguity="on")) == 2


def _hopping_group(tag, track, port, offsets_rad, channels_hz, dwell, rng):
    """Reads that dwell ``dwell`` reads on each channel in turn, one visit per channel."""
    n = track.shape[0]
    channel = (np.arange(n) // dwell) % channels_hz.size
    d_m = np.linalg.norm(track - tag, axis=1)
    phase = np.mod(
        round_trip_k_rad_m(channels_hz[channel]) * d_m + offsets_rad[channel] + rng.normal(0, 0.05, n),
        2 * np.pi,
    )
    return ReadGroup(
        epc="H",
        antenna_port=port,
        reader_id=None,
        t_s=np.arange(n) * 0.01,
        antenna_xyz_m=track,
        boresight_xyz=np.tile([0.0, 1.0, 0.0], (n, 1)),
        phase_rad=phase,
        rssi_dbm=np.full(n, -55.0),
        frequency_hz=channels_hz[channel],
        channel_index=channel + 1,
        doppler_hz=np.full(n, np.nan),
    )


def test_a_calibrated_hopping_pass_is_summed_across_channels():
    """One short dwell per channel: per-channel groups see 5 reads over 2.5 cm, the calibrated sum the track."""
    rng = np.random.default_rng(8)
    channels_hz = 902.75e6 + 0.5e6 * np.arange(48)
    offsets = {p: rng.uniform(0, 2 * np.pi, channels_hz.size) for p in (1, 2)}
    tag = np.array([0.63, 0.72, 0.8])
    groups = [
        _hopping_group(tag, _track(0.5), 1, offsets[1], channels_hz, 5, rng),
        _hopping_group(tag, _track(1.2), 2, offsets[2], channels_hz, 5, rng),
    ]
    cal = known_offsets(channels_hz, offsets)
    plain = locate_tag("H", groups, HologramParams(**FAST))
    calibrated = locate_tag("H", groups, HologramParams(**FAST), calibration=cal)
    assert isinstance(calibrated, TagEstimate)
    err_cal = np.linalg.norm(calibrated.position_m - tag)
    assert err_cal < 0.02
    assert isinstance(plain, NotLocated) or np.linalg.norm(plain.position_m - tag) > 3 * err_cal


def test_the_calibration_is_used_only_where_the_phases_know_its_modulus():
    data = pass_of([read_group("Q", np.array([0.5, 0.8, 0.9]), _track())])
    mod_pi = PassCalibration(
        np.array(["", ""], dtype=object),
        np.array([1, 1]),
        np.array([902.75e6, 903.25e6]),
        np.zeros(2),
        np.zeros(2),
        source="reference_tags",
        modulus_rad=np.pi,
    )
    with_cal = dataclasses.replace(data, calibration=mod_pi)
    assert usable_calibration(with_cal, HologramParams(), 2) is mod_pi
    assert usable_calibration(with_cal, HologramParams(), 1) is None  # offsets mod pi, single phases
    assert usable_calibration(with_cal, HologramParams(use_calibration=False), 2) is None
    assert usable_calibration(data, HologramParams(), 2) is None
    one_carrier = dataclasses.replace(mod_pi, frequency_hz=np.full(2, 902.75e6))  # all gauge
    assert usable_calibration(dataclasses.replace(data, calibration=one_carrier), HologramParams(), 2) is None


def _shelf_back(y_m):
    nan3 = np.full(3, np.nan)
    return Surface(
        "back", "shelf_back", np.array([0.0, y_m, 0.0]), np.array([0.0, -1.0, 0.0]), nan3, nan3, -0.9
    )


@pytest.mark.parametrize("behind", [False, True])
def test_the_search_stops_at_the_layouts_shelf_back_unless_told_otherwise(behind):
    """Reads that put the tag 1.2 m deep, behind a back panel at 1.0 m (what the tag's mirror
    image in the panel looks like): no tag stands there, so by default the answer stays in front."""
    tag = np.array([0.5, 1.2, 0.9])
    data = dataclasses.replace(pass_of([read_group("T1", tag, _track())]), surfaces=(_shelf_back(1.0),))
    params = HologramParams(**FAST, behind_shelf_backs=behind, back_margin_m=0.05)
    [est] = HologramLocalizer().localize(data, params).tags
    if behind:
        assert abs(est.position_m[1] - 1.2) < 0.003
    else:
        # the coarse grid covers its box, so its last row may lie up to one depth step beyond it
        depth_step_m = params.coarse_step_m * params.cross_step_factor
        assert est.position_m[1] <= 1.05 + depth_step_m + 1e-9
        assert est.position_m[1] < 1.15
