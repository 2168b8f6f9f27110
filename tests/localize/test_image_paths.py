"""The image-path model (P1)-(P3) against a direct complex sum of the paths."""

import numpy as np
from shelfscan.localize.api import Surface
from shelfscan.localize.image_paths import front_side, mirrored, multipath_phase_rad, path_gains, unoccluded
from shelfscan.localize.phase import SPEED_OF_LIGHT_M_S, wrap_rad


def test_image_path_phase_matches_the_direct_complex_sum():
    rng = np.random.default_rng(3)
    antennas = np.column_stack([np.linspace(-1, 1, 40), np.zeros(40), np.full(40, 0.75)])
    tag = np.array([0.2, 1.1, 0.5])
    q = np.array([[0.0, 1.4, 0.0], [0.0, 0.0, 0.0]])  # shelf back, floor
    n = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    c = np.array([-0.9 * np.exp(0.4j), -0.4 + 0.1j])
    f = rng.uniform(902e6, 928e6, 40)
    k1 = 2 * np.pi * f / SPEED_OF_LIGHT_M_S
    images = mirrored(antennas, q, n)
    d0, ds, g = path_gains(tag, antennas, images, k1)
    mp, _ = multipath_phase_rad(c, g)
    # the one-way channel summed path by path, then the round trip h^2
    h = np.exp(-1j * k1 * d0) / d0 + sum(c[s] * np.exp(-1j * k1 * ds[s]) / ds[s] for s in range(2))
    expected = -np.angle(h**2)
    model = 2 * k1 * d0 + mp
    assert np.max(np.abs(wrap_rad(model - expected))) < 1e-9
    # the images are true mirror images: same distance to any point of the plane
    on_plane = np.array([0.3, 1.4, 0.9])
    assert np.allclose(
        np.linalg.norm(images[0] - on_plane, axis=1), np.linalg.norm(antennas - on_plane, axis=1)
    )
    assert front_side(antennas, q, n).all()
    assert not front_side(np.array([[0.0, 1.6, 0.5]]), q, n)[0, 0]


def test_no_surfaces_adds_no_phase():
    mp, m = multipath_phase_rad(np.zeros(0, complex), np.zeros((0, 5), complex))
    assert np.all(mp == 0) and np.all(m == 1)


def _plane(surface_id: str, kind: str, y_m: float, normal_y: float, x_max_m: float = 12.0) -> Surface:
    return Surface(
        surface_id,
        kind,
        np.array([0.0, y_m, 0.0]),
        np.array([0.0, normal_y, 0.0]),
        np.array([0.0, y_m, 0.0]),
        np.array([x_max_m, y_m, 2.4]),
        -0.9,
    )


# two aisles 3 m apart, each with racks on both sides: fronts at +-0.9 m, backs at +-1.4 m
BACKS = (
    _plane("A01-back-L", "shelf_back", 1.4, -1.0),
    _plane("A01-back-R", "shelf_back", -1.4, 1.0),
    _plane("A02-back-L", "shelf_back", 4.4, -1.0),
    _plane("A02-back-R", "shelf_back", 1.6, 1.0),
)
FRONTS = (
    _plane("A01-front-L", "other", 0.9, -1.0),
    _plane("A01-front-R", "other", -0.9, 1.0),
    _plane("A02-front-L", "other", 3.9, -1.0),
    _plane("A02-front-R", "other", 2.1, 1.0),
)


def test_a_tag_sees_its_own_rack_back_and_not_those_behind_other_surfaces():
    tags = np.array(
        [
            [2.0, 1.1, 0.5],  # in A01's left rack
            [2.0, 0.895, 0.5],  # on the front of that rack (a reference tag)
            [2.0, -1.1, 0.5],  # in A01's right rack
            [2.0, 4.1, 0.5],  # in A02's left rack
        ]
    )
    seen = unoccluded(tags, BACKS, BACKS + FRONTS)
    assert seen.tolist() == [
        [True, False, False, False],
        [True, False, False, False],
        [False, True, False, False],
        [False, False, True, False],
    ]
    # with nothing in between, every plane the tag is in front of counts, as in the simulator:
    # A01's right back and A02's left back too
    assert unoccluded(tags, BACKS, ())[0].tolist() == [True, True, True, False]


def test_a_surface_hides_a_plane_only_within_its_extent():
    tag = np.array([[14.0, 1.1, 0.5]])  # beyond the end of A01's left rack back (x up to 12 m)
    short_back = _plane("A01-back-L", "shelf_back", 1.4, -1.0)
    far_back = _plane("A02-back-L", "shelf_back", 4.4, -1.0, x_max_m=20.0)
    assert unoccluded(tag, (far_back,), (short_back, far_back)).tolist() == [[True]]
    assert unoccluded(tag - [[4.0, 0.0, 0.0]], (far_back,), (short_back, far_back)).tolist() == [[False]]
