"""Maximum a posteriori fit of one tag under one hypothesis, its Laplace covariance and evidence.

Unknowns: the position ``x`` (map ``p = o + x A``), one phase ``beta_g`` per group of (R2), the tag
chip's frequency slope ``delta`` (metres of equivalent range) and a complex reflection
coefficient ``c_s`` per modelled surface. With ``d_0``, ``g_s`` from (P2) and ``kbar`` the mean
wavenumber, the model phase of read ``i`` is (P3) plus the slope:

    mu_i = m (k_i d_0i - 2 arg M_i + delta (k_i - kbar)) + beta_{g_i}                                (F1)

and its normalised wrapped residual ``r_i = sqrt(w_i) wrap(b_i - mu_i) / sigma``. The negative log
posterior is

    U = tau sum_i rho(r_i^2) / 2 + |delta / sigma_delta|^2 / 2 + sum_s |(c_s - c0_s) / sigma_c|^2 / 2 + U_p(p)   (F2)

with ``rho`` the soft_l1 loss ``2 f^2 (sqrt(1 + r^2 / f^2) - 1)`` (a heavy-tailed residual model
for what the image paths do not explain: uprights, fades, leftover flips), ``U_p`` the position
prior of the hypothesis (``prior``) and ``tau`` <= 1 the share of the reads that is independent
evidence (residuals along a sweep are correlated: ``evidence_fraction``). Minimised by
``scipy.optimize.least_squares`` on pseudo-residuals whose squares sum to ``2 U``; the Laplace
approximation (MacKay, *Information Theory, Inference, and Learning Algorithms*, Eq. 27.10 and 28.10)
gives the covariance ``H^-1`` (``H = J^T J`` at the optimum, Gauss-Newton) and the log evidence

    log Z = -U(theta*) + log N_p + (P/2) log 2 pi - (1/2) log det H                                  (F3)

where ``N_p`` normalises the position prior (the flat priors of ``beta`` are the same for every
hypothesis of a tag and cancel in its slot probabilities).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from shelfscan.localize.image_paths import multipath_phase_rad
from shelfscan.localize.phase import wrap_rad

from .reads import TagReads


@dataclass(frozen=True)
class PositionPrior:
    """A slot hypothesis: a soft box in ``map`` (walls of softness ``edge_sigma_m``), optionally a Gaussian height.

    Inside the box the density is flat; outside it falls as a half Gaussian. Where ``height_mean_m``
    is finite the ``z`` axis is the Gaussian ``N(height_mean_m, height_sigma_m^2)`` instead.
    """

    lower_m: np.ndarray
    upper_m: np.ndarray
    edge_sigma_m: float
    height_mean_m: float = float("nan")
    height_sigma_m: float = 1.0

    @property
    def has_height(self) -> bool:
        return bool(np.isfinite(self.height_mean_m))

    def residuals(self, p: np.ndarray) -> np.ndarray:
        below = np.maximum(self.lower_m - p, 0.0) / self.edge_sigma_m
        above = np.maximum(p - self.upper_m, 0.0) / self.edge_sigma_m
        r = below + above
        if self.has_height:
            r = r.copy()
            r[2] = (p[2] - self.height_mean_m) / self.height_sigma_m
        return r

    def log_norm(self) -> float:
        """``log N_p``: minus the log of the prior's integral over ``map``."""
        span = self.upper_m - self.lower_m + np.sqrt(2.0 * np.pi) * self.edge_sigma_m
        if self.has_height:
            span = span.copy()
            span[2] = np.sqrt(2.0 * np.pi) * self.height_sigma_m
        return -float(np.sum(np.log(span)))


@dataclass(frozen=True)
class SurfaceModel:
    """The image antennas of a tag's reads (S, n, 3), the coefficients' prior means (S,) and sigmas (S,),
    the planes' unit normals (S, 3) and the prior sigma of each plane's offset along its normal."""

    images_m: np.ndarray
    c0: np.ndarray
    c_sigma: np.ndarray
    normals: np.ndarray
    offset_sigma_m: float = 0.0

    @property
    def n(self) -> int:
        return int(self.images_m.shape[0])


@dataclass(frozen=True)
class Fit:
    position_m: np.ndarray
    cov_m2: np.ndarray  # (3, 3) map covariance of the position
    log_evidence: float
    neg_log_post: float
    x: np.ndarray  # position parameters (local)
    residual_rad: np.ndarray  # wrapped phase residuals (not normalised)
    coefficients: np.ndarray  # (S,) complex
    delta_m: float
    converged: bool
    #: (3, 3) cluster-robust (sandwich) covariance of the position, where clusters were given
    sandwich_m2: np.ndarray | None = None

    @property
    def reported_cov_m2(self) -> np.ndarray:
        """The Laplace covariance, or the sandwich (F4) where that is the wider (correlated residuals)."""
        if self.sandwich_m2 is None or not np.all(np.isfinite(self.sandwich_m2)):
            return self.cov_m2
        return self.sandwich_m2 if np.trace(self.sandwich_m2) > np.trace(self.cov_m2) else self.cov_m2


def _robust(r: np.ndarray, f: float) -> np.ndarray:
    """Pseudo-residuals whose squares are soft_l1's ``rho(r^2) = 2 f^2 (sqrt(1 + r^2/f^2) - 1)``.

    Written as ``r sqrt(2 / (q + 1))``, ``q = sqrt(1 + r^2/f^2)``, which does not cancel for small ``r``.
    """
    q = np.sqrt(1.0 + (r / f) ** 2)
    return r * np.sqrt(2.0 / (q + 1.0))


def _robust_slope(r: np.ndarray, f: float) -> np.ndarray:
    """``d _robust / d r = sqrt((q + 1) / 2) / q`` (from ``2 psi psi' = rho' = 2 r / q``)."""
    q = np.sqrt(1.0 + (r / f) ** 2)
    return np.sqrt(0.5 * (q + 1.0)) / q


def model_phase_rad(
    reads: TagReads,
    p: np.ndarray,
    surfaces: SurfaceModel,
    coefficients: np.ndarray,
    delta_m: float,
    plane_offset_m: np.ndarray | None = None,
) -> np.ndarray:
    """(F1) without ``beta``: ``m (k d_0 - 2 arg M + delta (k - kbar))`` per read.

    ``plane_offset_m`` (S,) moves each plane along its normal relative to the reported track,
    which moves the antenna's image by twice that: ``a' + 2 e_s n_s``.
    """
    m = reads.multiplier
    d0 = np.linalg.norm(reads.xyz_m - p, axis=1)
    mu = reads.k_rad_m * d0 + delta_m * (reads.k_rad_m - reads.k_rad_m.mean())
    if surfaces.n:
        images = surfaces.images_m
        if plane_offset_m is not None:
            images = images + 2.0 * (plane_offset_m[:, None] * surfaces.normals)[:, None, :]
        ds = np.linalg.norm(images - p, axis=2)
        g = (d0 / ds) * np.exp(-0.5j * reads.k_rad_m * (ds - d0))
        mu = mu + multipath_phase_rad(coefficients, g)[0]
    return m * mu


def group_phases(reads: TagReads, mu: np.ndarray) -> np.ndarray:
    """The maximum-likelihood ``beta_g`` given the model phases: the argument of each group's residual sum."""
    e = reads.weight * np.exp(1j * (reads.b_rad - mu))
    acc = np.bincount(reads.group, e.real, reads.n_groups) + 1j * np.bincount(
        reads.group, e.imag, reads.n_groups
    )
    return np.angle(acc)


def start_coefficients(
    reads: TagReads,
    p: np.ndarray,
    surfaces: SurfaceModel,
    sigma_rad: float,
    robust_scale: float,
    n_grid: int = 13,
) -> np.ndarray:
    """Starting coefficients for (F2): a grid over each ``c_s`` in turn (strongest prior first), the others held.

    The phase ``-2 arg M`` of a strong reflection (``|c_s g_s|`` near 1, a metal back) is far from
    linear in ``c_s``, so least squares from ``c = 0`` stops in a local minimum; on a grid over the
    disc of radius ``2.5 sigma_c`` around the prior mean, with ``beta`` profiled (its maximum-likelihood
    value in closed form, ``group_phases``), the best start is cheap to find.
    """
    c = surfaces.c0.astype(complex).copy()
    if not surfaces.n:
        return c
    m = reads.multiplier
    d0 = np.linalg.norm(reads.xyz_m - p, axis=1)
    ds = np.linalg.norm(surfaces.images_m - p, axis=2)
    g = (d0 / ds) * np.exp(-0.5j * reads.k_rad_m * (ds - d0))
    base = reads.k_rad_m * d0
    sw = np.sqrt(reads.weight) / sigma_rad
    axis = np.linspace(-1.0, 1.0, n_grid)
    disc = (axis[:, None] + 1j * axis[None, :]).reshape(-1)
    disc = disc[np.abs(disc) <= 1.0 + 1e-9]
    onehot = np.zeros((reads.n, reads.n_groups))
    onehot[np.arange(reads.n), reads.group] = reads.weight
    for s_idx in np.argsort(-surfaces.c_sigma, kind="stable"):
        cand = c[s_idx] + 2.5 * surfaces.c_sigma[s_idx] * disc  # (Q,)
        rest = 1.0 + c @ g - c[s_idx] * g[s_idx]
        M = rest[None, :] + cand[:, None] * g[s_idx][None, :]  # (Q, n)
        mu = m * (base[None, :] - 2.0 * np.angle(M))
        e = np.exp(1j * (reads.b_rad[None, :] - mu))
        beta = np.angle(e @ onehot)  # (Q, G)
        r = sw[None, :] * wrap_rad(reads.b_rad[None, :] - mu - beta[:, reads.group])
        cost = np.sum(2.0 * robust_scale**2 * (np.sqrt(1.0 + (r / robust_scale) ** 2) - 1.0), axis=1)
        cost += np.abs((cand - surfaces.c0[s_idx]) / surfaces.c_sigma[s_idx]) ** 2
        c[s_idx] = cand[int(np.argmin(cost))]
    return c


def fit_hypothesis(
    reads: TagReads,
    surfaces: SurfaceModel,
    origin_m: np.ndarray,
    axes: np.ndarray,
    x0: np.ndarray,
    prior: PositionPrior | None,
    *,
    sigma_rad: float,
    tau: float,
    robust_scale: float,
    delta_sigma_m: float,
    log_prior_norm: float = 0.0,
    max_nfev: int = 40,
    clusters: np.ndarray | None = None,
) -> Fit:
    """Minimise (F2) from ``x0`` and return the fit with (F3) (and (F4) where ``clusters`` are given)."""
    d = axes.shape[0]
    S = surfaces.n
    G = reads.n_groups
    use_delta = delta_sigma_m > 0
    use_offsets = S > 0 and surfaces.offset_sigma_m > 0
    n_off = S if use_offsets else 0
    sw = np.sqrt(reads.weight) / sigma_rad
    s_tau = np.sqrt(tau)
    c_sig = np.concatenate([surfaces.c_sigma, surfaces.c_sigma]) if S else np.zeros(0)
    c_mean = np.concatenate([surfaces.c0.real, surfaces.c0.imag]) if S else np.zeros(0)

    def unpack(theta: np.ndarray):
        x = theta[:d]
        beta = theta[d : d + G]
        k = d + G
        delta = theta[k] if use_delta else 0.0
        k += int(use_delta)
        c = theta[k : k + S] + 1j * theta[k + S : k + 2 * S]
        e = theta[k + 2 * S : k + 2 * S + n_off] if use_offsets else None
        return x, beta, delta, c, e

    def fun(theta: np.ndarray) -> np.ndarray:
        x, beta, delta, c, e = unpack(theta)
        p = origin_m + x @ axes
        mu = model_phase_rad(reads, p, surfaces, c, delta, e)
        r = sw * wrap_rad(reads.b_rad - mu - beta[reads.group])
        parts = [s_tau * _robust(r, robust_scale)]
        if use_delta:
            parts.append(np.array([delta / delta_sigma_m]))
        if S:
            k0 = d + G + int(use_delta)
            parts.append((theta[k0 : k0 + 2 * S] - c_mean) / c_sig)
        if use_offsets:
            parts.append(e / surfaces.offset_sigma_m)
        if prior is not None:
            parts.append(prior.residuals(p))
        return np.concatenate(parts)

    n_par = d + G + int(use_delta) + 2 * S + n_off
    k0 = d + G + int(use_delta)
    kbar = reads.k_rad_m.mean()
    m = reads.multiplier
    rows = np.arange(reads.n)

    def jac(theta: np.ndarray) -> np.ndarray:
        """The analytic Jacobian of ``fun`` (F1, P2): ``d(-2 arg M) = -2 Im(dM / M)``."""
        x, beta, delta, c, e = unpack(theta)
        p = origin_m + x @ axes
        diff0 = p - reads.xyz_m
        d0 = np.linalg.norm(diff0, axis=1)
        u0 = diff0 / d0[:, None]
        dmu_dp = reads.k_rad_m[:, None] * u0  # before m
        cols_c = cols_e = None
        if S:
            images = surfaces.images_m
            if e is not None:
                images = images + 2.0 * (e[:, None] * surfaces.normals)[:, None, :]
            diffs = p - images  # (S, n, 3)
            ds = np.linalg.norm(diffs, axis=2)
            us = diffs / ds[..., None]
            k1 = 0.5 * reads.k_rad_m
            g = (d0 / ds) * np.exp(-1j * k1 * (ds - d0))
            M = 1.0 + c @ g
            # dg/dp = g (u0/d0 - us/ds - j k1 (us - u0))
            dg_dp = g[..., None] * (u0 / d0[:, None] - us / ds[..., None] - 1j * k1[:, None] * (us - u0))
            dM_dp = np.einsum("s,snk->nk", c, dg_dp)
            dmu_dp = dmu_dp - 2.0 * np.imag(dM_dp / M[:, None])
            cols_c = np.concatenate([-2.0 * np.imag(g / M), -2.0 * np.imag(1j * g / M)], axis=0).T  # (n, 2S)
            if use_offsets:
                # the image moves by 2 e n: d ds / d e = -2 (us . n)
                dds_de = -2.0 * np.einsum("snk,sk->sn", us, surfaces.normals)
                dg_de = g * (-dds_de / ds - 1j * k1 * dds_de)
                cols_e = (-2.0 * np.imag(c[:, None] * dg_de / M[None, :])).T  # (n, S)
        mu = model_phase_rad(reads, p, surfaces, c, delta, e)
        r = sw * wrap_rad(reads.b_rad - mu - beta[reads.group])
        dpsi = _robust_slope(r, robust_scale)
        scale_i = -s_tau * dpsi * sw  # d pseudo / d mu
        J = np.zeros((reads.n, n_par))
        J[:, :d] = (scale_i * m)[:, None] * (dmu_dp @ axes.T)
        J[rows, d + reads.group] = scale_i
        if use_delta:
            J[:, d + G] = scale_i * m * (reads.k_rad_m - kbar)
        if S:
            J[:, k0 : k0 + 2 * S] = (scale_i * m)[:, None] * cols_c
        if use_offsets:
            J[:, k0 + 2 * S :] = (scale_i * m)[:, None] * cols_e
        blocks = [J]
        if use_delta:
            row = np.zeros((1, n_par))
            row[0, d + G] = 1.0 / delta_sigma_m
            blocks.append(row)
        if S:
            rc = np.zeros((2 * S, n_par))
            rc[np.arange(2 * S), k0 + np.arange(2 * S)] = 1.0 / c_sig
            blocks.append(rc)
        if use_offsets:
            ro = np.zeros((S, n_par))
            ro[np.arange(S), k0 + 2 * S + np.arange(S)] = 1.0 / surfaces.offset_sigma_m
            blocks.append(ro)
        if prior is not None:
            dr = np.zeros((3, 3))
            below = prior.lower_m - p > 0
            above = p - prior.upper_m > 0
            dr[np.arange(3), np.arange(3)] = (
                np.where(below, -1.0, np.where(above, 1.0, 0.0)) / prior.edge_sigma_m
            )
            if prior.has_height:
                dr[2, 2] = 1.0 / prior.height_sigma_m
            rp = np.zeros((3, n_par))
            rp[:, :d] = dr @ axes.T
            blocks.append(rp)
        return np.vstack(blocks)

    p0 = origin_m + x0 @ axes
    c_start = start_coefficients(reads, p0, surfaces, sigma_rad, robust_scale)
    beta0 = group_phases(reads, model_phase_rad(reads, p0, surfaces, c_start, 0.0))
    theta0 = np.concatenate(
        [x0, beta0, [0.0] if use_delta else [], c_start.real, c_start.imag, np.zeros(n_off)]
    )
    scale = np.concatenate(
        [
            np.full(d, 0.01),
            np.full(G, 0.1),
            [0.01] if use_delta else [],
            np.full(2 * S, 0.1),
            np.full(n_off, 0.01),
        ]
    )
    sol = least_squares(fun, theta0, jac=jac, x_scale=scale, max_nfev=max_nfev, method="trf")
    theta = sol.x
    x, beta, delta, c, e = unpack(theta)
    p = origin_m + x @ axes
    J = sol.jac
    H = J.T @ J
    sign, logdet = np.linalg.slogdet(H)
    if sign <= 0:
        cov_all = np.full((n_par, n_par), np.inf)
        logdet = np.inf
    else:
        cov_all = np.linalg.inv(H)
    cov_x = cov_all[:d, :d]
    cov_map = axes.T @ cov_x @ axes
    U = float(sol.cost)
    log_z = -U + log_prior_norm + 0.5 * n_par * np.log(2.0 * np.pi) - 0.5 * logdet
    mu = model_phase_rad(reads, p, surfaces, c, delta, e)
    resid = wrap_rad(reads.b_rad - mu - beta[reads.group])
    sandwich = None
    if clusters is not None and np.all(np.isfinite(cov_all)):
        sandwich = axes.T @ sandwich_covariance(J, sol.fun, reads.n, clusters, cov_all)[:d, :d] @ axes
    return Fit(p, cov_map, float(log_z), U, x, resid, c, float(delta), bool(sol.success), sandwich)


def sandwich_covariance(
    J: np.ndarray, f: np.ndarray, n_data: int, clusters: np.ndarray, h_inv: np.ndarray
) -> np.ndarray:
    """The cluster-robust covariance of the MAP estimate (F4).

    With the pseudo-residuals ``f`` and their Jacobian ``J`` (data rows first, then the priors'),
    the score of cluster ``c`` is ``s_c = sum_{i in c} J_i^T f_i`` and

        V = H^-1 (sum_c s_c s_c^T + J_prior^T J_prior) H^-1,   H = J^T J                            (F4)

    (the sandwich of Huber 1967 with cluster scores, Liang & Zeger 1986, Eq. 2.4): reads whose
    errors are correlated (one stretch of the sweep under one multipath or wobble state) count
    together, whatever their number.
    """
    scores = J[:n_data] * f[:n_data, None]
    _, cid = np.unique(clusters, return_inverse=True)
    s_c = np.zeros((int(cid.max()) + 1, J.shape[1]))
    np.add.at(s_c, cid, scores)
    jp = J[n_data:]
    meat = s_c.T @ s_c + jp.T @ jp
    return h_inv @ meat @ h_inv
