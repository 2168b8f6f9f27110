"""The linear relation of ``cot theta`` and antenna position (3DLoc Theorem 1, Eq. 4, 6)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares


@dataclass(frozen=True)
class CotLine:
    """A fitted ``cot theta = slope * x + intercept`` line and the tag geometry it implies (Eq. 4).

    ``foot_m`` is ``x0``, the tag's foot point along the sweep, and ``distance_m`` is ``d0``, its
    distance from the sweep line; both are NaN when the fit is unusable (fewer than three points or
    a slope that is not negative, since ``slope = -1 / d0`` with ``d0 > 0``).
    """

    slope_per_m: float
    intercept: float
    foot_m: float
    distance_m: float
    sigma_foot_m: float
    sigma_distance_m: float
    rms_residual: float
    n_points: int

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.foot_m) and np.isfinite(self.distance_m))


def line_lstsq(
    x: np.ndarray, y: np.ndarray, w: np.ndarray | None = None
) -> tuple[float, float, np.ndarray, float]:
    """Least squares ``y = a x + b``, weighted by ``w`` if given (ordinary least squares otherwise).

    Returns
    -------
    a, b : float
    cov : (2, 2) array
        Covariance of ``(a, b)`` from the residual variance (points treated as independent).
    rms : float
        RMS residual.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = x.shape[0]
    if n < 2:
        return np.nan, np.nan, np.full((2, 2), np.nan), np.nan
    w = np.ones(n) if w is None else np.asarray(w, dtype=float)
    sw = w.sum()
    xm, ym = (w @ x) / sw, (w @ y) / sw
    sxx = w @ (x - xm) ** 2
    if not sxx > 0:
        return np.nan, np.nan, np.full((2, 2), np.nan), np.nan
    a = float(w @ ((x - xm) * (y - ym)) / sxx)
    b = float(ym - a * xm)
    r = y - (a * x + b)
    rms = float(np.sqrt(np.mean(r * r)))
    # Weights are relative, so the unit-weight variance comes from the weighted residuals.
    s2 = float((w @ (r * r)) / sw * n / max(n - 2, 1))
    var_a = s2 / sxx * sw / n
    var_b = s2 * (1.0 / n + xm * xm / sxx * sw / n)
    cov_ab = -xm * s2 / sxx * sw / n
    return a, b, np.array([[var_a, cov_ab], [cov_ab, var_b]]), rms


def window_slopes(
    x: np.ndarray,
    y: np.ndarray,
    window: np.ndarray,
    n_windows: int,
    min_points: int = 3,
    w: np.ndarray | None = None,
):
    """Least-squares slope of ``y`` on ``x`` within each window, vectorized over windows.

    Parameters
    ----------
    x, y : (n,) arrays
    w : (n,) array, optional
        Point weights (as in :func:`fit_cot_line`).
    window : (n,) int array
        Window index of each point, in ``[0, n_windows)``.
    n_windows : int
    min_points : int
        Windows with fewer points (or no spread in ``x``) get a NaN slope.

    Returns
    -------
    slopes : (n_windows,) array
    counts : (n_windows,) int array
    stderr : (n_windows,) array
        Standard error of each slope from its window's weighted residuals.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    w = np.ones(x.shape[0]) if w is None else np.asarray(w, dtype=float)
    counts = np.bincount(window, minlength=n_windows)
    sw = np.bincount(window, w, n_windows)
    sx = np.bincount(window, w * x, n_windows)
    sy = np.bincount(window, w * y, n_windows)
    with np.errstate(invalid="ignore", divide="ignore"):
        xm = sx / sw
        ym = sy / sw
        dx = x - xm[window]
        sxx = np.bincount(window, w * dx * dx, n_windows)
        sxy = np.bincount(window, w * dx * (y - ym[window]), n_windows)
        slopes = sxy / sxx
        r = y - ym[window] - slopes[window] * dx
        s2 = np.bincount(window, w * r * r, n_windows) / np.maximum(counts - 2, 1)
        stderr = np.sqrt(s2 / sxx)
    bad = (counts < min_points) | ~(sxx > 0)
    slopes[bad] = np.nan
    stderr[bad] = np.nan
    return slopes, counts, stderr


def fit_cot_line(x_m: np.ndarray, cot_theta: np.ndarray, weight: np.ndarray | None = None) -> CotLine:
    """Fit Theorem 1's line to the point set ``P = {(x~_i, cot theta~_i)}`` (Eq. 6).

    Eq. 6 minimises ``sum |-(x~_i - x0) / d0 - cot theta~_i|^2`` over ``(d0, x0)``; with
    ``a = -1 / d0`` and ``b = x0 / d0`` this is linear least squares in ``(a, b)``, so it is solved in
    closed form and mapped back: ``d0 = -1 / a``, ``x0 = -b / a`` (Eq. 4). With ``weight`` (an
    extension: pairs a few millimetres apart otherwise swamp the fit with noise) each term is weighted
    by the inverse variance of its ``cot theta~``: the given ``var(cos)`` weight times
    ``(d cos / d cot)^2 = (1 + cot^2)^-3``, with ``cot`` from a first fit, then the line is refitted.
    Taking that factor from each noisy point instead would favour points whose noise shrank
    ``|cot|`` and bias ``d0`` upwards. Uncertainties follow from
    the covariance of ``(a, b)`` by the delta method; reads of one sweep are correlated through
    shared reads in the pairs, so they are a lower bound.

    Parameters
    ----------
    x_m : (n,) array
        Pair midpoints along the sweep (Eq. 3).
    cot_theta : (n,) array
    weight : (n,) array, optional
        Relative weights; ``None`` is the paper's plain least squares.

    Returns
    -------
    CotLine
    """
    n = int(np.asarray(x_m).shape[0])
    a, b, cov, rms = line_lstsq(x_m, cot_theta, weight) if n >= 3 else (np.nan, np.nan, None, np.nan)
    if weight is not None and np.isfinite(a):
        cot_fit = a * np.asarray(x_m) + b
        a, b, cov, rms = line_lstsq(x_m, cot_theta, weight * (1.0 + cot_fit * cot_fit) ** -3)
    if not (np.isfinite(a) and a < 0):
        return CotLine(a, b, np.nan, np.nan, np.nan, np.nan, rms, n)
    d0 = -1.0 / a
    x0 = -b / a
    # Gradients of x0 = -b/a and d0 = -1/a with respect to (a, b).
    g_x0 = np.array([b / (a * a), -1.0 / a])
    g_d0 = np.array([1.0 / (a * a), 0.0])
    sigma_x0 = float(np.sqrt(max(g_x0 @ cov @ g_x0, 0.0)))
    sigma_d0 = float(np.sqrt(max(g_d0 @ cov @ g_d0, 0.0)))
    return CotLine(a, b, float(x0), float(d0), sigma_x0, sigma_d0, rms, n)


def refine_in_cos(
    x_m: np.ndarray, cos_theta: np.ndarray, weight: np.ndarray | None, start: CotLine
) -> CotLine:
    """Refit Theorem 1 where the noise is additive: ``cos theta = (x0 - x) / sqrt((x0 - x)^2 + d0^2)``.

    Eq. 3 makes ``cos theta~`` linear in the phase difference, so phase noise adds zero-mean noise
    to it; ``cot = cos / sqrt(1 - cos^2)`` is convex in ``cos``, so the same noise inflates ``|cot|``
    at the ends of a sweep, steepens Eq. 6's line and shrinks ``d0`` (by 10-20 cm at 1.4 m in the
    simulator). This extension starts from Eq. 6's solution and minimises the weighted squared
    ``cos`` residuals of Eq. 4's geometry over ``(x0, d0)`` instead.

    Parameters
    ----------
    x_m, cos_theta : (n,) arrays
        All pairs' ``cos theta~`` as Eq. 3 gives them, including those past +-1.
    weight : (n,) array or None
        Inverse-variance weights of ``cos theta~`` (``dx^2``, :func:`aoa.aoa_from_pairs`).
    start : CotLine
        Eq. 6's fit; returned unchanged if it is not usable.
    """
    if not start.ok:
        return start
    x = np.asarray(x_m, dtype=float)
    c = np.asarray(cos_theta, dtype=float)
    sw = np.ones_like(x) if weight is None else np.sqrt(np.asarray(weight, dtype=float))

    def residuals(p: np.ndarray) -> np.ndarray:
        u = p[0] - x
        return (u / np.hypot(u, p[1]) - c) * sw

    def jacobian(p: np.ndarray) -> np.ndarray:
        # d(u/h)/dx0 = d0^2/h^3, d(u/h)/dd0 = -u d0/h^3 with u = x0 - x, h = sqrt(u^2 + d0^2)
        u = p[0] - x
        h = np.hypot(u, p[1])
        scale = sw / (h * h * h)
        return np.column_stack([p[1] * p[1] * scale, -u * p[1] * scale])

    sol = least_squares(
        residuals,
        [start.foot_m, start.distance_m],
        jac=jacobian,
        bounds=([-np.inf, 1e-3], [np.inf, np.inf]),
        x_scale=[0.1, 0.1],
    )
    x0, d0 = sol.x
    n = x.shape[0]
    s2 = 2.0 * sol.cost / max(n - 2, 1)
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * s2
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        sig = np.array([start.sigma_foot_m, start.sigma_distance_m])
    return CotLine(
        -1.0 / d0, x0 / d0, float(x0), float(d0), float(sig[0]), float(sig[1]), start.rms_residual, n
    )
