"""Joint fit of the target array's centre and rotation angle on the horizontal sweep (3DLoc Eq. 5, 8, Fig. 6)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .small_lsq import bounded_newton

HALF_PI = 0.5 * np.pi


def rot_z(alpha_rad: float) -> np.ndarray:
    c, s = np.cos(alpha_rad), np.sin(alpha_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def tag_positions(center_xyz_m: np.ndarray, alpha_rad: float, rel_xyz_m: np.ndarray) -> np.ndarray:
    """Eq. 5 for any layout: ``p_i = c + Rz(alpha) r_i``.

    The paper writes a straight ``n``-tag array as ``x_i = x_c + p_i d cos(beta)``,
    ``y_i = y_c + q_i d sin(beta)`` with ``beta = f(alpha)`` chosen per case of Fig. 6; a rotation
    of the layout vectors ``r_i`` is the same map without the cases, for any tag offsets.

    Parameters
    ----------
    center_xyz_m : (3,) array
        Array centre ``(x_c, y_c, z_c)`` in map.
    alpha_rad : float
        Rotation about map ``z`` after the flip.
    rel_xyz_m : (n, 3) array
        Tag positions relative to the array centre after the flip, ``F_up (o_i - o_mean)``.

    Returns
    -------
    (n, 3) array
    """
    return np.asarray(center_xyz_m, dtype=float) + np.asarray(rel_xyz_m, dtype=float) @ rot_z(alpha_rad).T


def along_and_distance(
    points_m: np.ndarray, start_m: np.ndarray, direction: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Foot point ``x0`` along a sweep line and distance ``d0`` from it, per point (Theorem 1)."""
    v = np.asarray(points_m, dtype=float) - start_m
    s = v @ direction
    d = np.linalg.norm(v - s[:, None] * direction, axis=1)
    return s, d


def rotation_case(first_xy_m: np.ndarray, last_xy_m: np.ndarray) -> int:
    """Which of Fig. 6's four cases the rotation angle is in, from the first and last tag's estimates.

    Case ``k`` (0-3) means the vector from the first to the last tag points into quadrant ``k``:
    ``x^_1 < x^_n`` and ``y^_1 < y^_n`` is case 0, ``0 <= angle < pi/2`` (the paper's case 1).
    """
    dx, dy = np.asarray(last_xy_m, dtype=float) - np.asarray(first_xy_m, dtype=float)
    angle = np.arctan2(dy, dx) % (2.0 * np.pi)
    return int(angle // HALF_PI) % 4


def kabsch_alpha(measured_xy_m: np.ndarray, rel_xy_m: np.ndarray) -> float:
    """Rotation angle that best turns the layout vectors onto the measured tag positions (2D Procrustes)."""
    a = np.asarray(rel_xy_m, dtype=float) - np.mean(rel_xy_m, axis=0)
    b = np.asarray(measured_xy_m, dtype=float) - np.mean(measured_xy_m, axis=0)
    cross = np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    dot = np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])
    return float(np.arctan2(cross, dot))


@dataclass(frozen=True)
class ArrayFit:
    center_xyz_m: np.ndarray
    alpha_rad: float
    case: int
    cost: float
    sigma_xy_m: np.ndarray
    sigma_alpha_rad: float
    n_points: int


def profile_residuals(
    tag_xyz_m: np.ndarray,
    x_m: np.ndarray,
    y: np.ndarray,
    tag: np.ndarray,
    start_m: np.ndarray,
    direction: np.ndarray,
    sqrt_weight: np.ndarray | float = 1.0,
    cos_residuals: bool = False,
) -> np.ndarray:
    """How far each AoA point is from the profile Theorem 1 predicts for its tag at ``tag_xyz_m``.

    ``-(x~_ij - x_i) / y_i - cot theta~_ij`` as in Eq. 8, with ``x_i`` the tag's foot point along
    the sweep and ``y_i`` its distance from the sweep line (so a sweep that is not at the tag's height
    is handled in 3D); ``tag`` says which tag each point belongs to and ``sqrt_weight`` scales each
    residual (1 for the paper's plain sum). ``y`` is ``cot theta~``; with ``cos_residuals`` it is
    ``cos theta~`` and the same geometry is compared in ``cos``, where phase noise is additive
    (:func:`cotline.refine_in_cos`).
    """
    s, d = along_and_distance(tag_xyz_m, start_m, direction)
    if cos_residuals:
        u = s[tag] - x_m
        return (u / np.hypot(u, d[tag]) - y) * sqrt_weight
    return (-(x_m - s[tag]) / d[tag] - y) * sqrt_weight


def eq8_residuals(params: np.ndarray, z_c_m: float, rel_xyz_m: np.ndarray, *profile_args) -> np.ndarray:
    """Eq. 8's residuals as a function of ``params = (x_c, y_c, alpha)``, tags placed by Eq. 5."""
    x_c, y_c, alpha = params
    return profile_residuals(tag_positions(np.array([x_c, y_c, z_c_m]), alpha, rel_xyz_m), *profile_args)


def eq8_tag_geometry(
    params: np.ndarray, z_c_m: float, rel_xyz_m: np.ndarray, start_m: np.ndarray, direction: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each tag's foot point ``s_t`` and distance ``d_t`` (Theorem 1) under S poses (S, 3), with derivatives.

    With ``p_t = c + Rz(alpha) r_t`` (Eq. 5), ``v_t = p_t - start``, ``w_t = v_t - s_t e`` (``e``
    the sweep direction, ``P = I - e e^T``) and ``n_t = w_t / d_t``:

        ds_t/dtheta_i = e . dv_i,   dd_t/dtheta_i = n_t . dv_i,
        d2s_t/dtheta_i dtheta_j = e . dv_ij,
        d2d_t/dtheta_i dtheta_j = ((P dv_i) . (P dv_j) - (n_t . dv_i)(n_t . dv_j)) / d_t + n_t . dv_ij

    with ``dv_x = e_x``, ``dv_y = e_y``, ``dv_alpha = Rz'(alpha) r_t`` and the only second
    derivative ``dv_alpha,alpha = -Rz(alpha) r_t`` (in x-y).

    Returns ``s_t``, ``d_t`` (S, T), their gradients (S, T, 3) and Hessians (S, T, 3, 3) in
    ``(x_c, y_c, alpha)``.
    """
    theta = np.atleast_2d(np.asarray(params, dtype=float))
    rel = np.asarray(rel_xyz_m, dtype=float)
    c, s_alpha = np.cos(theta[:, 2]), np.sin(theta[:, 2])
    # Eq. 5 for every pose: (S, T) coordinates of Rz(alpha) r_t
    rx = c[:, None] * rel[None, :, 0] - s_alpha[:, None] * rel[None, :, 1]
    ry = s_alpha[:, None] * rel[None, :, 0] + c[:, None] * rel[None, :, 1]
    zero = np.zeros_like(rx)
    v = np.stack([theta[:, 0:1] + rx, theta[:, 1:2] + ry, z_c_m + rel[None, :, 2] + zero], -1)
    v -= np.asarray(start_m, dtype=float)
    e = np.asarray(direction, dtype=float)
    s_t = v @ e
    w = v - s_t[..., None] * e
    d_t = np.linalg.norm(w, axis=-1)
    n_hat = w / d_t[..., None]
    # dv/dtheta (S, T, 3 params, 3 coordinates) and the one second derivative dv_alpha,alpha
    dv = np.zeros((*rx.shape, 3, 3))
    dv[..., 0, 0] = 1.0
    dv[..., 1, 1] = 1.0
    dv[..., 2, :] = np.stack([-ry, rx, zero], -1)
    dv_aa = np.stack([-rx, -ry, zero], -1)
    grad_s = dv @ e
    grad_d = np.einsum("stia,sta->sti", dv, n_hat)
    perp = dv - (dv @ e)[..., None] * e  # P dv_i
    hess_d = (np.einsum("stia,stja->stij", perp, perp) - grad_d[..., :, None] * grad_d[..., None, :]) / d_t[
        ..., None, None
    ]
    hess_d[..., 2, 2] += np.einsum("sta,sta->st", n_hat, dv_aa)
    hess_s = np.zeros_like(hess_d)
    hess_s[..., 2, 2] = dv_aa @ e
    return s_t, d_t, grad_s, grad_d, hess_s, hess_d


def _point_partials(
    s_p: np.ndarray, d_p: np.ndarray, x_m: np.ndarray, y: np.ndarray, cos_residuals: bool
) -> tuple[np.ndarray, ...]:
    """Each point's unweighted residual and its first and second partials in its tag's ``s_t``, ``d_t``.

    With ``u = s_t - x~`` and ``h = sqrt(u^2 + d_t^2)``, in ``cot``: ``r = u/d - y``, ``r_s = 1/d``,
    ``r_d = -u/d^2``, ``r_ss = 0``, ``r_sd = -1/d^2``, ``r_dd = 2u/d^3``; in ``cos``: ``r = u/h - y``,
    ``r_s = d^2/h^3``, ``r_d = -u d/h^3``, ``r_ss = -3 u d^2/h^5``, ``r_sd = d (2u^2 - d^2)/h^5``,
    ``r_dd = -u (u^2 - 2 d^2)/h^5``. Returns ``(r, r_s, r_d, r_ss, r_sd, r_dd)``.
    """
    u = s_p - x_m
    if cos_residuals:
        u2, d2 = u * u, d_p * d_p
        inv_h = 1.0 / np.sqrt(u2 + d2)
        inv_h3 = inv_h * inv_h * inv_h
        inv_h5 = inv_h3 * inv_h * inv_h
        return (
            u * inv_h - y,
            d2 * inv_h3,
            -u * d_p * inv_h3,
            -3.0 * u * d2 * inv_h5,
            d_p * (2.0 * u2 - d2) * inv_h5,
            -u * (u2 - 2.0 * d2) * inv_h5,
        )
    inv_d = 1.0 / d_p
    inv_d2 = inv_d * inv_d
    return u * inv_d - y, inv_d, -u * inv_d2, np.zeros_like(u), -inv_d2, 2.0 * u * inv_d2 * inv_d


def eq8_residuals_and_jacobian(
    params: np.ndarray,
    z_c_m: float,
    rel_xyz_m: np.ndarray,
    x_m: np.ndarray,
    y: np.ndarray,
    tag: np.ndarray,
    start_m: np.ndarray,
    direction: np.ndarray,
    sqrt_weight: np.ndarray | float = 1.0,
    cos_residuals: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 8's residuals (S, m) and their exact Jacobian (S, m, 3) for S parameter vectors (S, 3).

    A residual depends on the pose only through its tag's ``s_t`` and ``d_t``
    (:func:`eq8_tag_geometry`), so ``dr/dtheta = dr/ds ds_t/dtheta + dr/dd dd_t/dtheta``
    (:func:`_point_partials`), times the point's ``sqrt_weight``.
    """
    s_t, d_t, grad_s, grad_d, _, _ = eq8_tag_geometry(params, z_c_m, rel_xyz_m, start_m, direction)
    r, dr_ds, dr_dd = _point_partials(s_t[:, tag], d_t[:, tag], x_m, y, cos_residuals)[:3]
    sw = np.asarray(sqrt_weight, dtype=float)
    jac = (dr_ds * sw)[..., None] * grad_s[:, tag] + (dr_dd * sw)[..., None] * grad_d[:, tag]
    return r * sw, jac


def eq8_cost_derivatives(
    params: np.ndarray,
    z_c_m: float,
    rel_xyz_m: np.ndarray,
    x_m: np.ndarray,
    y: np.ndarray,
    tag: np.ndarray,
    start_m: np.ndarray,
    direction: np.ndarray,
    weight: np.ndarray | float = 1.0,
    cos_residuals: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 8's cost ``F = 0.5 sum w r^2`` (S,), gradient (S, 3), exact Hessian and ``J^T J`` (S, 3, 3).

    A point of tag ``t`` depends on the pose only through ``s_t`` and ``d_t``
    (:func:`eq8_tag_geometry`), so everything is summed per tag first: with
    ``G_t = [grad s_t; grad d_t]`` (2 x 3), ``M_t = sum_i w_i [r_s r_d]^T [r_s r_d]`` and
    ``C_t = sum_i w_i r_i [[r_ss, r_sd], [r_sd, r_dd]]`` (:func:`_point_partials`),

        grad F = sum_t G_t^T sum_i w_i r_i [r_s r_d]^T
        J^T J = sum_t G_t^T M_t G_t
        hess F = J^T J + sum_t (G_t^T C_t G_t + (sum_i w_i r_i r_s) hess s_t + (sum_i w_i r_i r_d) hess d_t)

    ``tag`` must be sorted (non-decreasing).
    """
    present, starts = np.unique(tag, return_index=True)
    s_t, d_t, gs, gd, hs, hd = eq8_tag_geometry(params, z_c_m, rel_xyz_m, start_m, direction)
    counts = np.diff(np.r_[starts, tag.shape[0]])
    s_p = np.repeat(s_t[:, present], counts, axis=1)
    d_p = np.repeat(d_t[:, present], counts, axis=1)
    r, r_s, r_d, r_ss, r_sd, r_dd = _point_partials(s_p, d_p, x_m, y, cos_residuals)
    w = np.broadcast_to(np.asarray(weight, dtype=float), x_m.shape)
    wr = w * r
    wrs = w * r_s

    def per_tag(values: np.ndarray) -> np.ndarray:
        return np.add.reduceat(values, starts, axis=1)

    rr, ss, sd, dd = per_tag(wr * r), per_tag(wrs * r_s), per_tag(wrs * r_d), per_tag(w * r_d * r_d)
    g_s, g_d = per_tag(wr * r_s), per_tag(wr * r_d)
    c_ss, c_sd, c_dd = per_tag(wr * r_ss), per_tag(wr * r_sd), per_tag(wr * r_dd)
    gs, gd, hs, hd = gs[:, present], gd[:, present], hs[:, present], hd[:, present]

    def quad(k: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.einsum("st,stp,stq->spq", k, a, b)

    grad = np.einsum("st,stp->sp", g_s, gs) + np.einsum("st,stp->sp", g_d, gd)
    cross = quad(sd, gs, gd)
    jtj = quad(ss, gs, gs) + cross + cross.transpose(0, 2, 1) + quad(dd, gd, gd)
    curv = quad(c_sd, gs, gd)
    hess = (
        jtj
        + quad(c_ss, gs, gs)
        + curv
        + curv.transpose(0, 2, 1)
        + quad(c_dd, gd, gd)
        + np.einsum("st,stpq->spq", g_s, hs)
        + np.einsum("st,stpq->spq", g_d, hd)
    )
    return 0.5 * rr.sum(axis=1), grad, hess, jtj


def fit_array(
    x_m: np.ndarray,
    y: np.ndarray,
    tag: np.ndarray,
    rel_xyz_m: np.ndarray,
    z_c_m: float,
    per_tag_xy_m: np.ndarray,
    start_m: np.ndarray,
    direction: np.ndarray,
    first: int,
    last: int,
    case_margin_rad: float = 0.35,
    search_radius_m: float = 0.25,
    n_starts: int = 3,
    weight: np.ndarray | None = None,
    cos_residuals: bool = False,
    loss: str = "linear",
    f_scale: float = 1.0,
) -> ArrayFit:
    """Solve Eq. 8 for the target array's centre ``(x_c, y_c)`` and rotation angle ``alpha``.

    The search range is reduced as the paper does: Fig. 6's case, read off the per-tag estimates
    of the first and last tag (:func:`rotation_case`), bounds ``alpha`` to one quadrant (widened
    by ``case_margin_rad`` either side, since the case itself comes from noisy estimates), and
    ``(x_c, y_c)`` is bounded to ``search_radius_m`` around the centre the per-tag estimates imply.

    Parameters
    ----------
    x_m, y : (m,) arrays
        All target-array tags' point sets ``P_i`` concatenated (after suppression): ``cot theta~``,
        or ``cos theta~`` with ``cos_residuals``.
    tag : (m,) int array
        Index into ``rel_xyz_m`` of each point.
    rel_xyz_m : (n, 3) array
        Flipped layout vectors of the array's tags from its centre.
    z_c_m : float
        The array centre's height (Eq. 7).
    per_tag_xy_m : (n, 2) array
        Each tag's own estimate from its fitted line; NaN rows for tags without one.
    start_m, direction : (3,) arrays
        The horizontal sweep's line.
    first, last : int
        Indices of the array's first and last tag (by layout ``index``) for the case analysis; equal
        indices skip it (a set of tags that is not one straight array), searching all of ``alpha``.
    weight : (m,) array, optional
        Point weights (as in :func:`cotline.fit_cot_line`); ``None`` is Eq. 8's plain sum.
    cos_residuals : bool
        Compare in ``cos theta`` rather than ``cot theta`` (see :func:`profile_residuals`).
    loss, f_scale
        ``scipy.optimize.least_squares`` loss; ``"linear"`` is Eq. 8's sum of squares, a robust loss
        (``"soft_l1"``, ``"huber"``) limits points that multipath moved far off every profile.

    Returns
    -------
    ArrayFit
    """
    rel_xyz_m = np.asarray(rel_xyz_m, dtype=float)
    ok = np.all(np.isfinite(per_tag_xy_m), axis=1)
    alpha0 = kabsch_alpha(per_tag_xy_m[ok], rel_xyz_m[ok, :2])
    if first != last and ok[first] and ok[last]:
        case = rotation_case(per_tag_xy_m[first], per_tag_xy_m[last])
        d_rel = rel_xyz_m[last, :2] - rel_xyz_m[first, :2]
        layout_angle = np.arctan2(d_rel[1], d_rel[0])
        lo = case * HALF_PI - layout_angle - case_margin_rad
        hi = (case + 1) * HALF_PI - layout_angle + case_margin_rad
        # Put the Procrustes start inside the case's range (same angle, shifted by full turns).
        alpha0 = lo + (alpha0 - lo) % (2.0 * np.pi)
        if alpha0 > hi:
            alpha0 = lo + 0.5 * (hi - lo)
    else:
        case = -1
        lo, hi = alpha0 - np.pi, alpha0 + np.pi
    center0 = np.mean(per_tag_xy_m[ok] - (rel_xyz_m[ok] @ rot_z(alpha0).T)[:, :2], axis=0)
    lower = np.array([center0[0] - search_radius_m, center0[1] - search_radius_m, lo])
    upper = np.array([center0[0] + search_radius_m, center0[1] + search_radius_m, hi])
    sqrt_w = 1.0 if weight is None else np.sqrt(np.asarray(weight, dtype=float))
    args = (z_c_m, rel_xyz_m, x_m, y, tag, start_m, direction, sqrt_w, cos_residuals)
    starts = [alpha0] + list(np.linspace(lo, hi, n_starts + 2)[1:-1])
    x0 = np.array([[center0[0], center0[1], np.clip(a0, lo, hi)] for a0 in starts])
    x_scale = np.array([0.1, 0.1, 0.3])
    if loss == "linear":
        # Eq. 8's plain sum of squares: every start at once (small_lsq), exact per-tag normal equations
        order = np.argsort(tag, kind="stable")
        w = np.ones(x_m.shape[0]) if weight is None else np.asarray(weight, dtype=float)[order]
        sorted_args = (
            z_c_m,
            rel_xyz_m,
            x_m[order],
            y[order],
            tag[order],
            start_m,
            direction,
            w,
            cos_residuals,
        )
        sol = bounded_newton(lambda t: eq8_cost_derivatives(t, *sorted_args), x0, lower, upper, x_scale)
        k = int(np.argmin(sol.cost))
        x_best, cost, jtj = sol.x[k], float(sol.cost[k]), sol.jtj[k]
    else:
        best = None
        for x_start in x0:
            sol = least_squares(
                eq8_residuals,
                x_start,
                jac=lambda t, *a: eq8_residuals_and_jacobian(t, *a)[1][0],
                bounds=(lower, upper),
                args=args,
                x_scale=x_scale,
                loss=loss,
                f_scale=f_scale,
            )
            if best is None or sol.cost < best.cost:
                best = sol
        x_best, cost, jtj = best.x, float(best.cost), best.jac.T @ best.jac
    m = x_m.shape[0]
    s2 = 2.0 * cost / max(m - 3, 1)
    try:
        cov = np.linalg.inv(jtj) * s2
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        sig = np.full(3, np.nan)
    x_c, y_c, alpha = x_best
    return ArrayFit(
        center_xyz_m=np.array([x_c, y_c, z_c_m]),
        alpha_rad=float(alpha % (2.0 * np.pi)),
        case=case,
        cost=cost,
        sigma_xy_m=sig[:2],
        sigma_alpha_rad=float(sig[2]),
        n_points=int(m),
    )
