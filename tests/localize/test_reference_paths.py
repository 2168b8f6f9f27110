"""The reference tags' path model (R1): the surveyed planes' image paths and the track's drift."""

import numpy as np
from shelfscan.localize.api import Surface
from shelfscan.localize.calibration import CalibrationParams, reference_calibration
from shelfscan.localize.image_paths import mirrored, path_gains
from shelfscan.localize.phase import round_trip_k_rad_m
from shelfscan.localize.prepare import build_pass_data
from shelfscan.localize.reference_paths import drift_basis, fit_drift, fit_reflections, image_gains
from shelfscan.sim import simulate

BACK = Surface(
    "back",
    "shelf_back",
    np.array([0.0, 1.4, 0.0]),
    np.array([0.0, -1.0, 0.0]),
    np.full(3, np.nan),
    np.full(3, np.nan),
    -0.9,
)


def _track(n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    x = np.linspace(-1.0, 3.0, n)
    antennas = np.column_stack([x, np.full(n, 0.25), np.full(n, 0.75)])
    k = round_trip_k_rad_m(np.random.default_rng(1).uniform(902e6, 928e6, n))
    return antennas, k


def test_image_gains_are_the_image_path_model_and_vanish_behind_the_plane():
    antennas, k = _track()
    tag = np.array([1.0, 0.9, 0.4])
    g = image_gains(antennas, np.tile(tag, (antennas.shape[0], 1)), k, (BACK,))
    images = mirrored(antennas, BACK.point_m[None], BACK.normal_xyz[None])
    _, _, expected = path_gains(tag, antennas, images, 0.5 * k)
    assert np.allclose(g, expected)
    behind = np.array([1.0, 1.6, 0.4])  # past the shelf back: no path through it
    assert np.all(image_gains(antennas, np.tile(behind, (antennas.shape[0], 1)), k, (BACK,)) == 0)


def test_a_tag_reflection_is_recovered_from_its_phases():
    antennas, k = _track()
    tag = np.tile([1.0, 0.9, 0.4], (antennas.shape[0], 1))
    g = image_gains(antennas, tag, k, (BACK,))
    true_c = np.array([-0.7 + 0.2j])
    z = -2.0 * 2 * np.angle(1.0 + true_c @ g)  # doubled phases (m = 2), offsets already removed
    tag_of = np.zeros(z.size, dtype=np.int64)
    c = fit_reflections(
        z, np.ones(z.size), g, tag_of, 2, np.array([-0.9 + 0j]), 0.3, np.array([[-0.9 + 0j]])
    )[0]
    assert abs(c[0] - true_c[0]) < 0.02


def test_each_tag_gets_its_own_reflections_from_interleaved_reads():
    # two tags read in turn, each seeing the shelf back and the floor its own way
    antennas, k = _track(800)
    floor = Surface(
        "floor", "floor", np.zeros(3), np.array([0.0, 0.0, 1.0]), np.full(3, np.nan), np.full(3, np.nan), -0.5
    )
    tag_of = np.arange(antennas.shape[0]) % 2
    tags = np.array([[1.0, 0.9, 0.4], [2.0, 1.1, 0.3]])[tag_of]
    g = image_gains(antennas, tags, k, (BACK, floor))
    true_c = np.array([[-0.7 + 0.2j, -0.3 + 0.0j], [-0.5 - 0.1j, -0.6 + 0.1j]])
    z = -2.0 * 2 * np.angle(1.0 + np.einsum("il,li->i", true_c[tag_of], g))
    prior = np.array([-0.9 + 0j, -0.5 + 0j])
    c = fit_reflections(z, np.ones(z.size), g, tag_of, 2, prior, 0.3, np.tile(prior, (2, 1)))
    assert np.abs(c - true_c).max() < 0.05
    # and the fit of one tag's reads alone is the same as in company
    alone = fit_reflections(
        z[tag_of == 1],
        np.ones(400),
        g[:, tag_of == 1],
        np.zeros(400, dtype=np.int64),
        2,
        prior,
        0.3,
        prior[None],
    )
    assert np.allclose(alone[0], c[1], atol=1e-9)


def test_a_smooth_drift_is_recovered_from_the_residuals_it_leaves():
    antennas, k = _track(600)
    t_s = np.linspace(0.0, 13.0, antennas.shape[0])
    rng = np.random.default_rng(4)
    tags = np.column_stack(
        [rng.uniform(-0.5, 2.5, t_s.size), np.full(t_s.size, 0.9), rng.choice([0.2, 1.6], t_s.size)]
    )
    toward = (tags - antennas) / np.linalg.norm(tags - antennas, axis=1)[:, None]
    slope = 2 * k[:, None] * toward[:, :2]
    basis = drift_basis(t_s, 3.0)
    true_knots = np.column_stack([0.004 * np.arange(basis.n_knots), -0.01 * np.arange(basis.n_knots)])
    residual = -np.einsum("ij,ij->i", slope, basis.at(true_knots))  # the model at zero drift
    knots = fit_drift(residual, np.ones(t_s.size), slope, basis, np.zeros_like(true_knots), 0.1, 0.02)
    assert np.abs(true_knots).max() > 0.03
    assert np.abs(knots - true_knots).max() < 0.003


def test_the_drift_step_is_the_dense_least_squares_solution():
    # the banded solve against the normal equations written out in full, on a small random problem
    rng = np.random.default_rng(7)
    t_s = np.sort(rng.uniform(0.0, 20.0, 300))
    basis = drift_basis(t_s, 3.0)
    slope = rng.normal(0.0, 40.0, (t_s.size, 2))
    residual = rng.normal(0.0, 0.5, t_s.size)
    w = rng.uniform(0.5, 1.5, t_s.size)
    knots = rng.normal(0.0, 0.02, (basis.n_knots, 2))
    size, bend = 0.1, 0.02
    design = np.zeros((t_s.size, basis.n_knots * 2))
    for d in range(2):
        design[np.arange(t_s.size), basis.j * 2 + d] = (1.0 - basis.f) * slope[:, d]
        design[np.arange(t_s.size), (basis.j + 1) * 2 + d] = basis.f * slope[:, d]
    second = np.zeros(((basis.n_knots - 2) * 2, basis.n_knots * 2))
    for q in range(basis.n_knots - 2):
        for d in range(2):
            second[q * 2 + d, [q * 2 + d, (q + 1) * 2 + d, (q + 2) * 2 + d]] = [1.0, -2.0, 1.0]
    rw = w / np.sqrt(1.0 + residual**2)
    x = knots.reshape(-1)
    normal = design.T @ (rw[:, None] * design) + np.eye(x.size) / size**2 + second.T @ second / bend**2
    rhs = -design.T @ (rw * residual) - x / size**2 - second.T @ (second @ x) / bend**2
    expected = (x + np.linalg.solve(normal, rhs)).reshape(-1, 2)
    got = fit_drift(residual, w, slope, basis, knots, size, bend)
    assert np.allclose(got, expected, rtol=1e-9, atol=1e-12)


def _errors(sim, params: CalibrationParams) -> np.ndarray:
    reader = sim.truth["reader"]
    channels_hz = np.asarray(reader["channels_hz"], dtype=float)
    truth = {int(p): np.asarray(v, dtype=float) for p, v in reader["phase_offset_rad"].items()}
    cal = reference_calibration(build_pass_data(sim.pass_id, sim.reads, sim.layout), params)
    errors = []
    for port, true_rad in truth.items():
        rows = np.flatnonzero(cal.antenna_port == port)
        scale = 2 * np.pi / cal.modulus_rad
        delta = scale * (
            cal.offset_rad[rows] - true_rad[np.searchsorted(channels_hz, cal.frequency_hz[rows])]
        )
        gauge = np.angle(np.sum(np.exp(1j * delta)))
        errors.append(np.abs(np.angle(np.exp(1j * (delta - gauge)))) / scale)
    return np.concatenate(errors)


# each test isolates one part of the fit; smoothing over frequency, which helps both, stays off
PLAIN = CalibrationParams(model_surfaces=(), solve_drift=False, smooth_over_frequency=False)
SURFACES = CalibrationParams(solve_drift=False, smooth_over_frequency=False)


def test_modelling_the_shelf_back_cuts_the_reference_calibration_error():
    sim = simulate("aisle", 1, noiseless=True)  # multipath on, no noise, no track error
    plain, modelled = _errors(sim, PLAIN), _errors(sim, SURFACES)
    assert np.median(modelled) < 0.15
    assert np.median(modelled) < 0.5 * np.median(plain)


def test_solving_the_track_drift_cuts_the_reference_calibration_tail():
    sim = simulate("aisle", 1, noiseless=True, odometry_error=True)
    fixed = _errors(sim, SURFACES)
    solved = _errors(sim, CalibrationParams(smooth_over_frequency=False))
    assert np.percentile(solved, 90) < 0.6 * np.percentile(fixed, 90)
