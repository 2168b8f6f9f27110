"""The conventions the localization plugins rely on, and realistic magnitudes."""

from __future__ import annotations

import numpy as np
import pytest
from shelfscan.sim import simulate


def test_mrl_2d_tags_in_the_antenna_plane_on_the_boresight_side() -> None:
    sim = simulate("mrl-2d", 1)
    z_antenna = np.unique(np.round(sim.true_antenna_xyz_m[:, 2], 2))
    tags = np.array(list(sim.truth["tags"].values()))
    assert set(np.unique(sim.reads["antenna_port"])) == {1}
    np.testing.assert_allclose(tags[:, 2], 0.8)
    assert np.all(np.abs(z_antenna - 0.8) < 0.02)
    boresight = np.array([sim.reads[f"boresight_{k}"] for k in "xyz"]).T.mean(axis=0)
    assert boresight[1] > 0.99 and np.all((tags[:, 1] >= 0.6) & (tags[:, 1] <= 1.6))
    assert np.all(sim.reads["frequency_hz"] == 920.625e6)
    speed = np.diff(sim.trajectory.true[:, 0]) / np.diff(sim.trajectory.t_s)
    assert abs(np.median(speed) - 0.1) < 0.005


def test_mrl_3d_two_stacked_antennas_0_7_m_apart() -> None:
    sim = simulate("mrl-3d", 1, noiseless=True)
    z = {p: sim.reads["antenna_z_m"][sim.reads["antenna_port"] == p] for p in (1, 2)}
    assert abs(np.median(z[2]) - np.median(z[1]) - 0.7) < 1e-9
    tags = np.array(list(sim.truth["tags"].values()))
    assert np.all((tags[:, 2] > np.median(z[1]) + 0.34) & (tags[:, 2] < np.median(z[2]) + 1e-9))


@pytest.mark.parametrize("preset", ["3dloc-free", "3dloc-multipath", "3dloc-metal-wall"])
def test_3dloc_box_arrays_and_sweeps(preset: str) -> None:
    sim = simulate(preset, 2, n_boxes=3)
    items = sim.layout["items"]
    assert len(items) == 3
    for item in items:
        assert item["dims_m"] == [0.45, 0.40, 0.30]
        by_array: dict[str, list[dict]] = {}
        for tag in item["tags"]:
            by_array.setdefault(tag["array"], []).append(tag)
        assert sorted(by_array) == ["A", "B", "C"]
        directions = []
        for tags in by_array.values():
            tags.sort(key=lambda t: t["index"])
            offsets = np.array([t["offset_m"] for t in tags])
            step = np.diff(offsets, axis=0)
            np.testing.assert_allclose(np.linalg.norm(step, axis=1), 0.09, atol=1e-9)
            directions.append(np.abs(step[0]) / 0.09)
            axes = np.array([t["axis"] for t in tags])
            np.testing.assert_array_equal(axes[1:], -axes[:-1])  # adjacent tags opposite
        np.testing.assert_allclose(
            np.abs(np.array(directions) @ np.array(directions).T), np.eye(3), atol=1e-9
        )
        orientation = sim.truth["items"][item["item_id"]]["orientation"]
        assert orientation["up_axis"] in {"+x", "-x", "+y", "-y", "+z", "-z"}
    kinds = [s["kind"] for s in sim.truth["sweeps"]]
    assert kinds == ["vertical", "horizontal"]
    vertical = sim.truth["sweeps"][0]
    during = (sim.reads["t_s"] >= vertical["t_start_s"]) & (sim.reads["t_s"] <= vertical["t_end_s"])
    assert np.ptp(sim.reads["antenna_z_m"][during]) > 0.9 and np.ptp(sim.reads["antenna_x_m"][during]) < 0.01
    assert set(np.unique(sim.reads["channel_index"])) <= set(range(1, 17))
    assert np.all((sim.reads["frequency_hz"] >= 920.625e6) & (sim.reads["frequency_hz"] <= 924.375e6))


def test_aisle_site_items_misplaced_and_reference_tags() -> None:
    sim = simulate("aisle", 1)
    assert sim.layout["slots"][0]["slot_id"] == "A01-B01-L1"
    assert len(sim.truth["misplaced"]) == 3
    assert any(t.get("array") for item in sim.layout["items"] for t in item["tags"])
    assert len(sim.layout["reference_tags"]) >= 6
    assert set(np.unique(sim.reads["antenna_port"])) == {1, 2}
    assert np.unique(sim.reads["frequency_hz"]).size > 30  # FCC hopping
    read = set(sim.reads["epc"])
    assert len(read) / len(sim.truth["tags"]) > 0.9


@pytest.mark.parametrize("preset", ["mrl-2d", "3dloc-multipath", "aisle"])
def test_realistic_rssi_and_read_rate(preset: str) -> None:
    sim = simulate(preset, 1)
    rssi = sim.reads["rssi_dbm"]
    assert -75 < np.median(rssi) < -40
    assert rssi.max() < -10 and rssi.min() >= -84
    duration_s = sum(t1 - t0 for t0, t1, _k, on in sim.scene.route.segments if on)
    rate = sim.n_reads / duration_s
    assert 100 < rate < 500


def test_odometry_drifts_from_the_true_motion() -> None:
    sim = simulate("aisle", 3, n_bays=6)
    reported = np.column_stack([sim.reads[f"antenna_{k}_m"] for k in "xyz"])
    error_m = np.linalg.norm(reported - sim.true_antenna_xyz_m, axis=1)
    assert 0.001 < np.median(error_m) < 0.2
    clean = simulate("aisle", 3, n_bays=6, odometry_error=False, motion_error=False)
    reported = np.column_stack([clean.reads[f"antenna_{k}_m"] for k in "xyz"])
    np.testing.assert_allclose(reported, clean.true_antenna_xyz_m, atol=1e-12)


def test_multipath_distorts_phase_and_rssi_together() -> None:
    a = simulate("3dloc-multipath", 4, noiseless=True)
    b = simulate("3dloc-multipath", 4, noiseless=True, multipath=False)
    # same rounds; reads may differ where a fade drops one, so compare the common prefix of one tag
    epc = sorted(a.truth["tags"])[0]
    ra, rb = a.reads["epc"] == epc, b.reads["epc"] == epc
    ta, tb = a.reads["t_s"][ra], b.reads["t_s"][rb]
    common, ia, ib = np.intersect1d(ta, tb, return_indices=True)
    assert common.size > 50
    dphase = np.angle(np.exp(1j * (a.reads["phase_rad"][ra][ia] - b.reads["phase_rad"][rb][ib])))
    drssi = a.reads["rssi_dbm"][ra][ia] - b.reads["rssi_dbm"][rb][ib]
    assert np.std(dphase) > 0.05 and np.std(drssi) > 0.5


def test_3dloc_rooms_share_the_boxes_and_differ_in_their_reflectors() -> None:
    a, b = simulate("3dloc-multipath", 3), simulate("3dloc-metal-wall", 3)
    assert [i["position_m"] for i in a.truth["items"].values()] == [
        i["position_m"] for i in b.truth["items"].values()
    ]

    # the harsh room's wall and pole stand nearer the boxes: the reflections reach the tags stronger
    def phase_spread(preset: str) -> float:
        sim, clean = simulate(preset, 3, noiseless=True), simulate(preset, 3, noiseless=True, multipath=False)
        # the same rounds, but fades drop different reads: compare each tag's reads at common times
        d = []
        for epc in sim.truth["tags"]:
            ra, rb = sim.reads["epc"] == epc, clean.reads["epc"] == epc
            _, ia, ib = np.intersect1d(sim.reads["t_s"][ra], clean.reads["t_s"][rb], return_indices=True)
            d.append(
                np.angle(np.exp(1j * (sim.reads["phase_rad"][ra][ia] - clean.reads["phase_rad"][rb][ib])))
            )
        return float(np.std(np.concatenate(d)))

    assert phase_spread("3dloc-metal-wall") > phase_spread("3dloc-multipath") > 0.05


def test_a_shortened_track_stops_the_robot_where_it_is_told_and_a_bad_one_is_refused() -> None:
    from shelfscan.errors import InputError

    full = simulate("aisle", 2, n_bays=3)
    short = simulate("aisle", 2, n_bays=3, track_end_x_m=1.0)
    assert full.trajectory.commanded[:, 0].max() == pytest.approx(4.5)
    assert short.trajectory.commanded[:, 0].max() == pytest.approx(1.0)
    assert short.true_antenna_xyz_m[:, 0].max() < 1.2 < full.true_antenna_xyz_m[:, 0].max()
    assert short.layout["slots"] == full.layout["slots"]  # the same aisle, a shorter drive
    with pytest.raises(InputError, match="track_end_x_m"):
        simulate("aisle", 2, n_bays=3, track_end_x_m=-2.0)
