"""The path phase of reference-tag reads: direct path, the surveyed planes' image paths, the track's drift.

The calibration (:mod:`shelfscan.localize.calibration`, Eq. 2) removes each read's path phase
``k d`` before solving for the reader's offsets. A reference tag on the front of a rack with a
metal back half a metre behind it does not see the direct path alone: the image path through
the back arrives at about a third of its amplitude, and its phase turns with the antenna's
position and the carrier, so it bends ``z_i`` by up to a radian on doubled phases. The robot's
reported track also drifts from the true one by centimetres over a pass (odometry), which bends
``k d`` as much. Here both are modelled, with :mod:`shelfscan.localize.image_paths`'s (P1)-(P3):

    path_i = k_i |p_s - a_i - u(t_i)| - 2 arg M_i,   M_i = 1 + sum_l c_{s,l} g_{l,i}                (R1)

with ``c_{s,l}`` the complex reflection that tag ``s`` sees through plane ``l`` (its prior mean the
surveyed coefficient: polarisation and patterns change it per tag) and ``u(t)`` the displacement
of the true antenna from the reported one, linear between knots ``U_j`` every ``knot_s`` seconds
and common to every antenna of the robot (a translation of its base: the heading error of a
pass's length is milliradians). To first order in ``u``,

    |p - a - u| = |p - a| - h . u,   h = (p - a) / |p - a|                                         (R2)

so given the offsets the drift is a linear least-squares problem in ``U`` (:func:`fit_drift`),
regularised by a prior on its size and on its second differences (a smooth drift); each tag's
reflections are a small robust fit of its own (:func:`fit_reflections`). Both are ours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solveh_banded

from shelfscan.localize.api import Surface
from shelfscan.localize.image_paths import surface_arrays, unoccluded
from shelfscan.localize.phase import wrap_rad


@dataclass(frozen=True)
class DriftBasis:
    """Hat functions of ``u(t)``: read ``i`` lies between knot ``j_i`` and ``j_i + 1`` at fraction ``f_i``."""

    j: np.ndarray
    f: np.ndarray
    n_knots: int

    def at(self, knots_m: np.ndarray) -> np.ndarray:
        """``u(t_i)`` (n, D) from the knot values (n_knots, D)."""
        return (1.0 - self.f)[:, None] * knots_m[self.j] + self.f[:, None] * knots_m[self.j + 1]


def drift_basis(t_s: np.ndarray, knot_s: float) -> DriftBasis:
    """Knots every ``knot_s`` from the first read to past the last (at least two)."""
    t = np.asarray(t_s, dtype=np.float64)
    rel = t - (t.min() if t.size else 0.0)
    n_knots = max(2, int(np.floor(rel.max() / knot_s)) + 2) if t.size else 2
    j = np.minimum(np.floor(rel / knot_s).astype(np.int64), n_knots - 2)
    return DriftBasis(j, rel / knot_s - j, n_knots)


def surveyed_planes(surfaces: tuple[Surface, ...], kinds: tuple[str, ...]) -> tuple[Surface, ...]:
    """The surfaces of ``kinds`` with a surveyed reflection (an unknown one gives the fit no start)."""
    return tuple(s for s in surfaces if s.kind in kinds and np.isfinite(s.reflection))


def tag_planes(
    tag_xyz_m: np.ndarray, planes: tuple[Surface, ...], occluders: tuple[Surface, ...]
) -> np.ndarray:
    """Per tag, the planes (indices into ``planes``) that can reflect to it, -1 padded: (T, P).

    ``P`` is the most any tag has (``image_paths.unoccluded``); a warehouse's layout surveys
    every rack's back, and a tag sees its own.
    """
    visible = unoccluded(tag_xyz_m, planes, occluders)
    width = int(visible.sum(axis=1).max()) if visible.size else 0
    out = np.full((visible.shape[0], width), -1, dtype=np.int64)
    for t, row in enumerate(visible):
        idx = np.flatnonzero(row)
        out[t, : idx.size] = idx
    return out


def image_gains(
    antenna_xyz_m: np.ndarray,
    tag_xyz_m: np.ndarray,
    k_rad_m: np.ndarray,
    surfaces: tuple[Surface, ...],
    plane_of: np.ndarray | None = None,
) -> np.ndarray:
    """``g_l`` of (P2) per plane and read (L, n), 0 where antenna or tag is behind the plane.

    ``k_rad_m`` is the round-trip wavenumber ``4 pi f / c`` (the one-way one is half of it).
    With ``plane_of`` (P, n), the index into ``surfaces`` of each read's ``P`` planes (-1: none,
    gain 0), the gains are (P, n) for those planes only: a read's own tag's planes
    (:func:`tag_planes`), not every plane of the site.
    """
    a = np.asarray(antenna_xyz_m, dtype=np.float64)
    p = np.asarray(tag_xyz_m, dtype=np.float64)
    if not surfaces:
        return np.zeros((0 if plane_of is None else plane_of.shape[0], a.shape[0]), complex)
    q, n, _ = surface_arrays(surfaces)
    if plane_of is None:
        plane_of = np.broadcast_to(np.arange(len(surfaces))[:, None], (len(surfaces), a.shape[0]))
    used = plane_of >= 0
    q_i, n_i = q[np.maximum(plane_of, 0)], n[np.maximum(plane_of, 0)]  # (P, n, 3)
    height_a = ((a[None] - q_i) * n_i).sum(axis=-1)
    height_p = ((p[None] - q_i) * n_i).sum(axis=-1)
    images = a[None] - 2.0 * height_a[..., None] * n_i  # the antenna mirrored in each plane
    d0 = np.linalg.norm(p - a, axis=1)
    ds = np.linalg.norm(p[None] - images, axis=2)
    both = used & (height_a > 0) & (height_p > 0)
    g = (d0 / ds) * np.exp(-0.5j * np.asarray(k_rad_m)[None] * (ds - d0))
    return np.where(both, g, 0.0)


def multipath_rad(coefficients: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """``-2 arg M_i`` of (R1) per read, for per-read coefficients (n, L) and gains (L, n)."""
    if gains.shape[0] == 0:
        return np.zeros(gains.shape[1])
    return -2.0 * np.angle(1.0 + np.einsum("il,li->i", coefficients, gains))


def fit_reflections(
    z_rad: np.ndarray,
    w: np.ndarray,
    gains: np.ndarray,
    tag_of: np.ndarray,
    multiplier: int,
    prior: np.ndarray,
    prior_sigma: float,
    start: np.ndarray,
    iterations: int = 8,
) -> np.ndarray:
    """Every tag's reflections ``c_{s,l}`` (T, L) given its reads' residual phases without multipath.

    ``z_rad`` is ``m phi - m k d - psi - beta`` per read (the fitted offsets removed), so the model
    is ``z = -2 m arg M(c)`` (R1) and the residual ``e = wrap(z + 2 m arg M)``. With
    ``d arg M / d Re c_l = Im(g_l / M)`` and ``d arg M / d Im c_l = Re(g_l / M)``, damped
    Gauss-Newton steps on ``sum rho(e^2) + |c - prior|^2 / sigma^2`` (soft-L1 ``rho`` with scale
    1 rad, by reweighting ``1 / sqrt(1 + e^2)``) run for all tags at once: each tag's normal
    equations are its own ``2L x 2L`` block.

    ``gains`` (L, n) are each read's through its tag's ``L`` planes, the same slots for every
    read of one tag (a slot no plane fills has gain 0 and stays at its prior); ``prior`` is (L,)
    or per tag (T, L).
    """
    n_l = gains.shape[0]
    c = np.array(start, dtype=complex, copy=True)
    if n_l == 0 or z_rad.size == 0:
        return c
    n_t = c.shape[0]
    mean = np.concatenate([prior.real, prior.imag], axis=-1)
    eye = np.eye(2 * n_l) / prior_sigma**2
    tags = ReadsByTag(tag_of, n_t)
    for _ in range(iterations):
        m_model = 1.0 + np.einsum("il,li->i", c[tag_of], gains)
        e = wrap_rad(z_rad + 2.0 * multiplier * np.angle(m_model))
        q = gains / m_model[None, :]
        jac = 2.0 * multiplier * np.concatenate([q.imag, q.real]).T  # (n, 2L)
        rw = w / np.sqrt(1.0 + e**2)
        x = np.concatenate([c.real, c.imag], axis=1)  # (T, 2L)
        normal = tags.gram(jac, rw)
        grad = tags.sum((rw * e)[:, None] * jac)
        damping = 0.1 * np.einsum("tii->ti", normal)[:, :, None] * np.eye(2 * n_l)
        step = np.linalg.solve(normal + damping + eye, -(grad + (x - mean) / prior_sigma**2)[..., None])[
            ..., 0
        ]
        x = x + step
        c = x[:, :n_l] + 1j * x[:, n_l:]
    return c


class ReadsByTag:
    """The reads of each tag as one slice of the reads sorted by tag, found once.

    For per-tag sums: a tag's normal equations in :func:`fit_reflections` are ``J_t^T W_t J_t``
    over its own reads, one matrix product per tag, where a scattered sum (``np.add.at``) of every
    read's ``2L x 2L`` outer product holds all of them in memory at once and runs many times
    slower. And for a tag's reads themselves (:meth:`reads_of`), where comparing every read's tag
    per tag would grow with tags x reads.
    """

    def __init__(self, tag_of: np.ndarray, n_tags: int) -> None:
        self.order = np.argsort(tag_of, kind="stable")
        self.bounds = np.searchsorted(tag_of[self.order], np.arange(n_tags + 1))
        self.slices = [
            (t, slice(self.bounds[t], self.bounds[t + 1]))
            for t in range(n_tags)
            if self.bounds[t + 1] > self.bounds[t]
        ]
        self.n_tags = n_tags

    def reads_of(self, tag: int) -> np.ndarray:
        """The indices of tag ``tag``'s reads, ascending."""
        return self.order[self.bounds[tag] : self.bounds[tag + 1]]

    def gram(self, jac: np.ndarray, weight: np.ndarray) -> np.ndarray:
        """``sum_i w_i J_i J_i^T`` per tag: (T, P, P) for ``jac`` (n, P)."""
        j = jac[self.order]
        wj = weight[self.order, None] * j
        out = np.zeros((self.n_tags, j.shape[1], j.shape[1]))
        for t, rows in self.slices:
            out[t] = j[rows].T @ wj[rows]
        return out

    def sum(self, values: np.ndarray) -> np.ndarray:
        """``sum_i v_i`` per tag: (T, P) for ``values`` (n, P)."""
        v = values[self.order]
        out = np.zeros((self.n_tags, v.shape[1]))
        for t, rows in self.slices:
            out[t] = v[rows].sum(axis=0)
        return out


def fit_drift(
    residual_rad: np.ndarray,
    w: np.ndarray,
    slope_rad_m: np.ndarray,
    basis: DriftBasis,
    knots_m: np.ndarray,
    size_sigma_m: float,
    bend_sigma_m: float,
) -> np.ndarray:
    """One Gauss-Newton step of the drift knots (n_knots, D) given the reads' wrapped residuals.

    ``residual_rad`` is the model's residual at the current knots and ``slope_rad_m`` (n, D) its
    derivative along each drift component, ``m k h`` by (R2); the step minimises
    ``sum w (r + slope . du)^2 / rho`` (a Cauchy-like reweighting ``rho = sqrt(1 + r^2)`` of large
    residuals) ``+ |U|^2 / size^2 + |D2 U|^2 / bend^2``, ``D2`` the second differences. Each read
    touches two knots, so the normal equations are accumulated read by read (memory grows with
    the knots, not with the reads), and they are banded.
    """
    n, dim = slope_rad_m.shape
    n_knots = basis.n_knots
    n_par = n_knots * dim
    x = knots_m.reshape(-1)
    rw = w / np.sqrt(1.0 + residual_rad**2)
    # each read's row of the design: (1 - f) slope at knot j, f slope at knot j + 1
    cols = np.concatenate(
        [basis.j[:, None] * dim + np.arange(dim), (basis.j + 1)[:, None] * dim + np.arange(dim)], axis=1
    )
    vals = np.concatenate([(1.0 - basis.f)[:, None] * slope_rad_m, basis.f[:, None] * slope_rad_m], axis=1)
    # The normal matrix is banded: a read couples parameters of two neighbouring knots, the
    # second differences three. It is accumulated and solved in banded form (``ab[u + i - j, j]
    # = A[i, j]``, i <= j), in memory and time linear in the knots: a night's drive of hours has
    # thousands of knots, whose dense matrix would not fit.
    u = 2 * dim
    ab = np.zeros((u + 1, n_par))
    row, col = np.broadcast_arrays(cols[:, :, None], cols[:, None, :])
    upper = row <= col
    outer = (rw[:, None, None] * vals[:, :, None] * vals[:, None, :])[upper]
    ab += np.bincount(
        ((u - (col - row)) * n_par + col)[upper], weights=outer, minlength=(u + 1) * n_par
    ).reshape(u + 1, n_par)
    rhs = np.bincount(cols.ravel(), weights=(-(rw * residual_rad)[:, None] * vals).ravel(), minlength=n_par)
    ab[u] += 1.0 / size_sigma_m**2
    if n_knots > 2:
        # D2^T D2 / bend^2 per component: the stencil (1, -2, 1) on knots q, q + 1, q + 2
        stencil = np.array([1.0, -2.0, 1.0])
        for a in range(3):
            for b in range(a, 3):
                knot = np.arange(n_knots - 2)[:, None] + b
                j = (knot * dim + np.arange(dim)).ravel()
                ab[u - (b - a) * dim] += np.bincount(
                    j, weights=np.full(j.size, stencil[a] * stencil[b] / bend_sigma_m**2), minlength=n_par
                )
        bend = np.diff(knots_m, n=2, axis=0)  # D2 U
        back = np.zeros_like(knots_m)  # D2^T D2 U
        back[:-2] += bend
        back[1:-1] -= 2.0 * bend
        back[2:] += bend
        rhs -= back.reshape(-1) / bend_sigma_m**2
    rhs -= x / size_sigma_m**2
    step = solveh_banded(ab, rhs)
    return (x + step).reshape(basis.n_knots, dim)
