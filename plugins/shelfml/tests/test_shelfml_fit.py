"""The fit's analytic Jacobian (F1 through P2, the priors) against central differences of its residuals."""

import numpy as np
import shelfscan_shelfml.fit as fit_module
from shelfml_synth import hopping_pass
from shelfscan.localize.image_paths import mirrored
from shelfscan_shelfml.fit import PositionPrior, SurfaceModel, fit_hypothesis
from shelfscan_shelfml.reads import tag_reads


def test_analytic_jacobian_matches_central_differences(monkeypatch):
    data = hopping_pass({"T1": np.array([0.4, 1.1, 1.0])})
    reads = tag_reads("T1", list(data.groups), {("", 1): 0, ("", 2): 1}, data.calibration, 2, -70.0)
    q = np.array([[0.0, 1.4, 0.0], [0.0, 0.0, 0.0]])
    n = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    surfaces = SurfaceModel(mirrored(reads.xyz_m, q, n), np.zeros(2, complex), np.array([0.6, 0.3]), n, 0.03)
    captured = {}
    real = fit_module.least_squares

    def spy(fun, x0, jac, **kw):
        captured.update(fun=fun, jac=jac, x0=x0)
        return real(fun, x0, jac=jac, **kw)

    monkeypatch.setattr(fit_module, "least_squares", spy)
    prior = PositionPrior(np.array([0.0, 0.9, 0.6]), np.array([1.0, 1.4, 1.05]), 0.02, 1.03, 0.03)
    fit_hypothesis(
        reads,
        surfaces,
        np.zeros(3),
        np.eye(3),
        np.array([0.41, 1.12, 0.98]),
        prior,
        sigma_rad=0.2,
        tau=0.5,
        robust_scale=2.0,
        delta_sigma_m=0.03,
        max_nfev=1,
    )
    theta = captured["x0"] + np.random.default_rng(0).normal(0, 0.01, captured["x0"].size)
    theta[:3] = [0.41, 1.45, 1.2]  # outside the slot box and off the height: every prior row is active
    analytic = captured["jac"](theta)
    eps = 1e-7
    eye = np.eye(theta.size)
    numeric = np.array(
        [
            (captured["fun"](theta + eps * eye[i]) - captured["fun"](theta - eps * eye[i])) / (2 * eps)
            for i in range(theta.size)
        ]
    ).T
    assert analytic.shape == numeric.shape == (reads.n + 1 + 4 + 2 + 3, theta.size)
    assert np.max(np.abs(analytic - numeric)) < 1e-5 * np.max(np.abs(numeric))
