"""Image sources and scatterers against hand-worked geometry."""

from __future__ import annotations

import numpy as np
from shelfscan.sim.propagation import (
    CP_TO_LINEAR_AMPLITUDE,
    PatternSwitches,
    Rig,
    TagRows,
    image_source,
    line_stationary_point,
    one_way_channel,
)

WAVELENGTH_M = 0.325
ISOTROPIC = PatternSwitches(
    antenna_pattern=False,
    tag_pattern=False,
    polarization=False,
    box_loss=False,
    peak_gain_dbi=0.0,
    beamwidth_deg=70.0,
    front_to_back_db=20.0,
    box_loss_db=6.0,
)


def _tags(xyz, planes=(), lines=()) -> TagRows:  # type: ignore[no-untyped-def]
    n = 1
    nan3 = np.full((n, 3), np.nan)
    p = np.array([[pl[0] for pl in planes]]).reshape(n, len(planes), 3)
    nv = np.array([[pl[1] for pl in planes]]).reshape(n, len(planes), 3)
    g = np.array([[pl[2] for pl in planes]]).reshape(n, len(planes))
    lxy = np.array([[ln[0] for ln in lines]]).reshape(n, len(lines), 2)
    lz = np.array([[ln[1] for ln in lines]]).reshape(n, len(lines), 2)
    rho = np.array([[ln[2] for ln in lines]]).reshape(n, len(lines))
    return TagRows(
        np.array([xyz], dtype=float), np.array([[0.0, 0.0, 1.0]]), nan3, nan3, nan3, p, nv, g, lxy, lz, rho
    )


def _rig(xyz) -> Rig:  # type: ignore[no-untyped-def]
    return Rig(np.array([xyz], dtype=float), np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]]))


def _path(length_m: float, amplitude: float) -> complex:
    gain = np.sqrt(1.643) * CP_TO_LINEAR_AMPLITUDE  # isotropic antenna at 0 dBi, dipole peak gain
    return amplitude * gain * np.exp(-2j * np.pi * length_m / WAVELENGTH_M)


def test_image_of_antenna_in_floor_and_wall() -> None:
    a = np.array([[1.0, 2.0, 1.5]])
    np.testing.assert_allclose(
        image_source(a, np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]])), [[1.0, 2.0, -1.5]]
    )
    np.testing.assert_allclose(
        image_source(a, np.array([[0.0, 3.0, 0.0]]), np.array([[0.0, -1.0, 0.0]])), [[1.0, 4.0, 1.5]]
    )


def test_floor_bounce_adds_the_hand_worked_path() -> None:
    # antenna (0,0,1), tag (2,0,1), floor z=0: image (0,0,-1), bounce path sqrt(2^2 + 2^2) = 2.828 m
    direct = one_way_channel(_rig((0, 0, 1)), _tags((2, 0, 1)), np.array([WAVELENGTH_M]), ISOTROPIC, False)[0]
    gamma = -0.4
    both = one_way_channel(
        _rig((0, 0, 1)),
        _tags((2, 0, 1), planes=[((0, 0, 0), (0, 0, 1), gamma)]),
        np.array([WAVELENGTH_M]),
        ISOTROPIC,
        True,
    )[0]
    assert abs(direct - _path(2.0, WAVELENGTH_M / (4 * np.pi * 2.0))) < 1e-12
    bounce = 2.0 * np.sqrt(2.0)
    assert abs((both - direct) - gamma * _path(bounce, WAVELENGTH_M / (4 * np.pi * bounce))) < 1e-12
    # the round trip is the square of the one-way channel: the bounce moves the phase
    assert abs(np.angle(both**2) - np.angle(direct**2)) > 1e-3


def test_reflector_behind_the_tag_or_antenna_does_not_count() -> None:
    direct = one_way_channel(_rig((0, 0, 1)), _tags((2, 0, 1)), np.array([WAVELENGTH_M]), ISOTROPIC, False)
    # a wall at x = 1 facing -x: the tag (x = 2) is behind it
    walled = one_way_channel(
        _rig((0, 0, 1)),
        _tags((2, 0, 1), planes=[((1, 0, 0), (-1, 0, 0), -0.9)]),
        np.array([WAVELENGTH_M]),
        ISOTROPIC,
        True,
    )
    np.testing.assert_allclose(walled, direct)


def test_line_scatterer_uses_the_equal_angle_point() -> None:
    # antenna (0,0,0), tag (2,0,2), upright at (1,1): equal horizontal distances sqrt(2) -> z = 1
    s = line_stationary_point(
        np.zeros((1, 3)), np.array([[2.0, 0.0, 2.0]]), np.array([[1.0, 1.0]]), np.array([[0.0, 3.0]])
    )
    np.testing.assert_allclose(s, [[1.0, 1.0, 1.0]])
    rho = 0.1
    direct = one_way_channel(_rig((0, 0, 0)), _tags((2, 0, 2)), np.array([WAVELENGTH_M]), ISOTROPIC, False)[0]
    both = one_way_channel(
        _rig((0, 0, 0)),
        _tags((2, 0, 2), lines=[((1, 1), (0, 3), rho)]),
        np.array([WAVELENGTH_M]),
        ISOTROPIC,
        True,
    )[0]
    leg = np.sqrt(3.0)
    expected = _path(2 * leg, WAVELENGTH_M * rho / (4 * np.pi * leg * leg))
    assert abs((both - direct) - expected) < 1e-12


def test_metal_back_panel_blocks_an_antenna_behind_it() -> None:
    tags = _tags((2, 0, 1))
    blocked = TagRows(
        tags.xyz_m,
        tags.dipole,
        tags.face_normal,
        np.array([[0.0, 0.5, 0.0]]),
        np.array([[0.0, -1.0, 0.0]]),
        tags.plane_point,
        tags.plane_normal,
        tags.plane_gamma,
        tags.line_xy_m,
        tags.line_z_m,
        tags.line_rho_m,
    )
    assert one_way_channel(_rig((0, 0, 1)), blocked, np.array([WAVELENGTH_M]), ISOTROPIC, True)[0] != 0
    assert one_way_channel(_rig((0, 1, 1)), blocked, np.array([WAVELENGTH_M]), ISOTROPIC, True)[0] == 0
