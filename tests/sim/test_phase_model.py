"""The reported phase against the model it claims: 4*pi*d/lambda + offsets, 2*psi, quantisation, pi."""

from __future__ import annotations

import numpy as np
import pytest
from shelfscan.sim import simulate
from shelfscan.sim.patterns import polarization_angle_rad
from shelfscan.sim.reader import C_M_S


def _circular_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * (a - b)))


def _expected_free_space(sim) -> np.ndarray:  # type: ignore[no-untyped-def]
    r = sim.reads
    tag = sim.scene.tag_xyz_m[sim.tag_index]
    d = np.linalg.norm(tag - sim.true_antenna_xyz_m, axis=1)
    channel = r["channel_index"] - 1
    port_row = np.searchsorted(sim.offsets.ports, r["antenna_port"])
    return (
        4.0 * np.pi * d * r["frequency_hz"] / C_M_S
        + sim.offsets.reader_phase_rad[port_row, channel]
        + sim.offsets.tag_phase_rad[sim.tag_index, channel]
    )


@pytest.mark.parametrize("preset", ["mrl-2d", "3dloc-free", "aisle"])
def test_noiseless_free_space_phase_is_distance_plus_offsets(preset: str) -> None:
    sim = simulate(preset, 3, noiseless=True, multipath=False, polarization=False)
    assert sim.n_reads > 1000
    residual = _circular_residual(sim.reads["phase_rad"], _expected_free_space(sim))
    assert np.max(np.abs(residual)) < 1e-9
    # noiseless: the robot reports exactly where the antenna was
    reported = np.column_stack([sim.reads[f"antenna_{k}_m"] for k in "xyz"])
    np.testing.assert_allclose(reported, sim.true_antenna_xyz_m, atol=1e-12)


def test_hopping_uses_each_reads_own_wavelength() -> None:
    # FCC's 24.5 MHz span moves the phase of a tag ~1.3 m away by ~1.3 rad
    sim = simulate("3dloc-free", 4, noiseless=True, multipath=False, polarization=False, frequency_plan="fcc")
    assert np.unique(sim.reads["frequency_hz"]).size > 20
    # the same residual test fails if one wavelength were used for all reads
    r = sim.reads
    tag = sim.scene.tag_xyz_m[sim.tag_index]
    d = np.linalg.norm(tag - sim.true_antenna_xyz_m, axis=1)
    wrong = _expected_free_space(sim) - 4 * np.pi * d * (r["frequency_hz"] - 915e6) / C_M_S
    assert np.max(np.abs(_circular_residual(r["phase_rad"], wrong))) > 0.5
    assert np.max(np.abs(_circular_residual(r["phase_rad"], _expected_free_space(sim)))) < 1e-9


def test_noise_is_about_a_tenth_of_a_radian_and_grows_as_signal_weakens() -> None:
    sim = simulate(
        "mrl-2d",
        5,
        multipath=False,
        polarization=False,
        quantization=False,
        odometry_error=False,
        motion_error=False,
    )
    residual = _circular_residual(sim.reads["phase_rad"], _expected_free_space(sim))
    strong = sim.reads["rssi_dbm"] > -60
    weak = sim.reads["rssi_dbm"] < -75
    assert 0.09 < np.std(residual[strong]) < 0.12
    assert np.std(residual[weak]) > 1.3 * np.std(residual[strong])


def test_quantisation_12_bit_phase_and_half_db_rssi() -> None:
    sim = simulate("aisle", 1, n_bays=2)
    steps = sim.reads["phase_rad"] / (2 * np.pi / 4096)
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    assert np.all((sim.reads["phase_rad"] >= 0) & (sim.reads["phase_rad"] < 2 * np.pi))
    np.testing.assert_allclose(sim.reads["rssi_dbm"] * 2, np.round(sim.reads["rssi_dbm"] * 2), atol=1e-9)


def test_pi_ambiguity_adds_zero_or_pi() -> None:
    sim = simulate("mrl-2d", 2, noiseless=True, multipath=False, polarization=False, pi_ambiguity=True)
    residual = np.abs(_circular_residual(sim.reads["phase_rad"], _expected_free_space(sim)))
    flipped = np.isclose(residual, np.pi, atol=1e-9)
    assert np.all(flipped | (residual < 1e-9))
    assert 0.3 < flipped.mean() < 0.7


def test_polarisation_angle_follows_the_dipole_around_the_line_of_sight() -> None:
    u = np.array([[0.0, 1.0, 0.0]])  # looking along +y
    up = np.array([[0.0, 0.0, 1.0]])
    for beta in (0.0, 0.3, 1.2, -0.7):
        dipole = np.array([[np.sin(beta), 0.0, np.cos(beta)]])
        # rotating the dipole by beta about the propagation direction (right-handed about -y here)
        psi = polarization_angle_rad(up, dipole, u)[0]
        assert abs(abs(psi) - abs(beta)) < 1e-12
        flipped = polarization_angle_rad(up, -dipole, u)[0]
        assert abs(np.angle(np.exp(2j * (psi - flipped)))) < 1e-12  # 2*psi ignores the dipole's sign


def test_polarisation_adds_two_psi_to_the_phase() -> None:
    # 3DLoc boxes have dipoles along every axis, so psi varies; with it on, phases must differ by 2*psi
    on = simulate("3dloc-free", 6, noiseless=True, multipath=False)
    off = simulate("3dloc-free", 6, noiseless=True, multipath=False, polarization=False)
    assert on.n_reads == off.n_reads
    tag = on.scene.tag_xyz_m[on.tag_index]
    los = tag - on.true_antenna_xyz_m
    los /= np.linalg.norm(los, axis=1, keepdims=True)
    _, _, up = on.rig.antenna_pose(
        on.reads["antenna_port"],
        np.column_stack(
            [
                np.interp(on.reads["t_s"] - on.t0_s, on.trajectory.t_s, on.trajectory.true[:, k])
                for k in range(5)
            ]
        ),
    )
    psi = polarization_angle_rad(up, on.scene.dipole[on.tag_index], los)
    residual = _circular_residual(on.reads["phase_rad"] - off.reads["phase_rad"], 2 * psi)
    assert np.max(np.abs(residual)) < 1e-9
    assert np.ptp(np.mod(2 * psi, 2 * np.pi)) > 1.0
