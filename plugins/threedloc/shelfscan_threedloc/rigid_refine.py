"""Rigid-array phase refinement of a box pose (our extension; not in the 3DLoc paper).

After Eq. 8 the pose of a box is known to a few centimetres and degrees. This stage refines it by
asking one question of *all* raw phase reads of *all* the box's array tags at once: which rigid pose
makes every tag's phases agree with its distance from the antenna? The layout ties the tags
together, so twelve per-tag position problems become one problem in four to six pose parameters.

A pose ``theta = (d, psi, tau_x, tau_y)`` moves the tags rigidly about a pivot ``c`` (the centre of
the fitted tags under the starting pose); ``r_i`` is tag ``i``'s offset from the pivot in map under
the starting rotation ``R0``:

    R(theta) = Rz(psi) Rx(tau_x) Ry(tau_y) R0                                          (R1)
    p_i(theta) = c + d + Rz(psi) Rx(tau_x) Ry(tau_y) r_i                               (R2)

A read ``n`` of tag ``t(n)`` through an antenna at ``a_n`` on carrier ``f_n`` reports
``phi_n = (4 pi f_n |p - a_n| / c_light + theta_g) mod 2 pi`` with an offset ``theta_g`` shared by
one *group* ``g``: one tag, one reader antenna, one channel (the hologram's (H1), per tag). The
offset is profiled out by summing the back-rotated phasors coherently within the group, and the
groups add incoherently:

    L(theta) = (1/N) sum_g | sum_{n in g} exp(j (phi_n - k_n |p_{t(g)}(theta) - a_n|)) |,
    k_n = 4 pi f_n / c_light                                                           (R3)

``L`` lies in ``[0, 1]``; it is the hologram's (H3) with the candidate points tied by (R2). For
phase noise of variance ``sigma^2`` on independent reads, ``N (L - 1) / sigma^2`` is the log
likelihood up to a constant (``cos r ~ 1 - r^2/2``), and ``sigma^2 ~ 2 (1 - L_max)``:

    Cov(theta) ~ sigma^2 / N * (-grad^2 L(theta_hat))^-1                               (R4)

Multipath bends the phases of neighbouring reads alike (a ripple ~1 m long), so the reads are not
independent; with ``rho`` the lag-1 correlation of the residual phases of consecutive reads within
groups, the AR(1) variance inflation

    Cov(theta) <- Cov(theta) * (1 + rho) / (1 - rho)                                   (R6)

turns (R4) into the reported covariance (ours; in free space ``rho ~ 0`` and (R4) stands).

A wall behind the box puts coherent images of it deeper than the box (a reflected path is longer),
and under multipath an image's lobe of (R3) can beat the box's own by a few hundredths; the
nearest-lobe rule (R7) of :func:`nearest_lobe` takes the lobe nearest the track among those within
a tolerance of the best (ours).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import sparse
from scipy.optimize import minimize
from shelfscan.localize.api import PassCalibration
from shelfscan.localize.phase import (
    channel_keys,
    coherence_groups,
    group_starts,
    grouped_coherence,
    round_trip_k_rad_m,
)


@dataclass(frozen=True)
class RigidReads:
    """Every read of the fitted tags, sorted by group (tag, antenna, channel).

    ``tag_index`` refers to rows of the ``r_i`` array handed to :func:`rigid_likelihood`.
    """

    antenna_xyz_m: np.ndarray  # (n, 3)
    wavenumber_rad_m: np.ndarray  # (n,) k_n of (R3)
    phasor: np.ndarray  # (n,) exp(j phi_n)
    tag_index: np.ndarray  # (n,) int
    group_of: np.ndarray  # (n,) int, 0..G-1, non-decreasing
    #: (n, 3) the antenna's up axis per read, the reference of the polarisation angle (R5)
    reference_up: np.ndarray | None = None
    #: (n,) read time, and (n,) one id per (tag, antenna): the series the residuals correlate along (O1)
    t_s: np.ndarray | None = None
    series: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.phasor.shape[0])

    @cached_property
    def minus_phase_rad(self) -> np.ndarray:
        """``-phi_n``: the measured phase joins the predicted one in the argument (``|z_n| = 1``)."""
        return -np.angle(self.phasor)

    @cached_property
    def starts(self) -> np.ndarray:
        """First read of each group."""
        return group_starts(self.group_of)

    @cached_property
    def group_counts(self) -> np.ndarray:
        """Reads in each group (groups are contiguous runs)."""
        return np.diff(np.r_[self.starts, self.n])

    @cached_property
    def _tag_runs(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The tags read and the first read of each, if the reads come in runs of one tag."""
        if np.any(np.diff(self.tag_index) < 0):
            return None
        return _runs(self.tag_index)

    @cached_property
    def group_sum_matrix(self) -> sparse.csr_matrix:
        """``(G, n)`` float32 indicator of each read's group: ``M @ X`` sums ``X``'s rows per group."""
        return sparse.csr_matrix(
            (np.ones(self.n, dtype=np.float32), (self.group_of, np.arange(self.n))),
            shape=(self.n_groups, self.n),
        )

    @cached_property
    def antenna_rows_m(self) -> np.ndarray:
        """``antenna_xyz_m`` as (3, n) rows: one contiguous array per coordinate."""
        return np.ascontiguousarray(self.antenna_xyz_m.T)

    def per_read(self, per_tag: np.ndarray) -> np.ndarray:
        """Each read's row of a per-tag array (T, 3), as (3, n) rows."""
        runs = self._tag_runs
        if runs is None:
            return np.ascontiguousarray(per_tag[self.tag_index].T)
        counts = np.diff(np.r_[runs[1], self.n])
        return np.repeat(per_tag[runs[0]].T, counts, axis=1)

    def sum_per_tag(self, rows: np.ndarray, n_tags: int) -> np.ndarray:
        """``sum_{n of tag t} rows[:, n]`` for each tag, shape ``(n_tags, 3)`` for ``rows`` (3, n)."""
        runs = self._tag_runs
        out = np.zeros((n_tags, rows.shape[0]))
        if runs is None:
            for k in range(rows.shape[0]):
                out[:, k] = np.bincount(self.tag_index, rows[k], minlength=n_tags)
        else:
            out[runs[0]] = np.add.reduceat(rows, runs[1], axis=1).T
        return out

    @property
    def n_groups(self) -> int:
        return int(self.group_of[-1]) + 1 if self.n else 0

    def every(self, step: int) -> RigidReads:
        """Every ``step``-th read (a cheaper likelihood for a coarse grid); groups keep their ids."""
        s = slice(None, None, max(1, int(step)))
        return RigidReads(
            self.antenna_xyz_m[s],
            self.wavenumber_rad_m[s],
            self.phasor[s],
            self.tag_index[s],
            self.group_of[s],
            None if self.reference_up is None else self.reference_up[s],
            None if self.t_s is None else self.t_s[s],
            None if self.series is None else self.series[s],
        )


def _runs(sorted_keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct values of a sorted key array and the first index of each."""
    first = group_starts(sorted_keys)
    return sorted_keys[first], first


def rigid_reads(
    tag_index: np.ndarray,
    antenna_key: np.ndarray,
    antenna_xyz_m: np.ndarray,
    frequency_hz: np.ndarray,
    phase_rad: np.ndarray,
    reference_up: np.ndarray | None = None,
    min_group_reads: int = 2,
    t_s: np.ndarray | None = None,
    offset_rad: np.ndarray | None = None,
) -> RigidReads:
    """Group raw reads for (R3): one group per (tag, antenna, channel); singleton groups dropped.

    A group of one read has no phase difference to compare: its term in (R3) is 1 for every pose.
    ``reference_up`` (n, 3): the antenna's up axis at each read, for (R5). ``offset_rad`` (n,): the
    pass calibration's reader offset ``theta_R`` of each read's (antenna, channel), NaN where it has
    none; a calibrated read is corrected by it and its tag's calibrated reads through one antenna
    share one unknown phase across every channel (one group per (tag, antenna)), as in
    ``PassCalibration``'s model.
    """
    tag_index = np.asarray(tag_index, dtype=np.int64)
    xyz = np.asarray(antenna_xyz_m, dtype=float).reshape(-1, 3)
    f = np.asarray(frequency_hz, dtype=float)
    phase = np.asarray(phase_rad, dtype=float)
    if tag_index.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return RigidReads(np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=complex), empty, empty)
    # ingest guarantees finite phases, positions and positive carriers (PassData): no filter here
    channel = channel_keys(f)
    if offset_rad is not None:
        offset_rad = np.asarray(offset_rad, dtype=float)
        calibrated = np.isfinite(offset_rad)
        phase = np.where(calibrated, phase - np.where(calibrated, offset_rad, 0.0), phase)
        channel = np.where(calibrated, -1, channel)  # one key for every calibrated channel
    antenna_key = np.asarray(antenna_key, dtype=np.int64)
    group, counts = coherence_groups(tag_index, antenna_key, channel)
    series, _ = coherence_groups(tag_index, antenna_key)
    keep = counts[group] >= min_group_reads
    _, group = np.unique(group[keep], return_inverse=True)
    order = np.argsort(group, kind="stable")
    idx = np.flatnonzero(keep)[order]
    up = None if reference_up is None else np.asarray(reference_up, dtype=float).reshape(-1, 3)[idx]
    return RigidReads(
        xyz[idx],
        round_trip_k_rad_m(f[idx]),
        np.exp(1j * phase[idx]),
        tag_index[idx],
        group.reshape(-1)[order],
        up,
        None if t_s is None else np.asarray(t_s, dtype=float)[idx],
        series[idx],
    )


def small_rotation(yaw_rad: np.ndarray, tilt_x_rad: np.ndarray, tilt_y_rad: np.ndarray) -> np.ndarray:
    """``Rz(psi) Rx(tau_x) Ry(tau_y)`` of (R1) for K poses at once, shape ``(K, 3, 3)``."""
    cz, sz = np.cos(yaw_rad), np.sin(yaw_rad)
    cx, sx = np.cos(tilt_x_rad), np.sin(tilt_x_rad)
    cy, sy = np.cos(tilt_y_rad), np.sin(tilt_y_rad)
    one, zero = np.ones_like(cz), np.zeros_like(cz)
    rz = np.stack(
        [np.stack([cz, -sz, zero], -1), np.stack([sz, cz, zero], -1), np.stack([zero, zero, one], -1)], -2
    )
    rx = np.stack(
        [np.stack([one, zero, zero], -1), np.stack([zero, cx, -sx], -1), np.stack([zero, sx, cx], -1)], -2
    )
    ry = np.stack(
        [np.stack([cy, zero, sy], -1), np.stack([zero, one, zero], -1), np.stack([-sy, zero, cy], -1)], -2
    )
    return rz @ rx @ ry


def pose_tag_xyz_m(theta: np.ndarray, pivot_m: np.ndarray, rel_m: np.ndarray) -> np.ndarray:
    """(R2) for K poses: ``p_i = c + d + Rz Rx Ry r_i``, shape ``(K, T, 3)``.

    Parameters
    ----------
    theta : (K, P) array, P in 3..6
        ``(dx, dy, dz[, psi[, tau_x, tau_y]])`` in m and rad; missing angles are 0.
    pivot_m : (3,) array
    rel_m : (T, 3) array
        ``r_i``: tag offsets from the pivot in map under the starting rotation.
    """
    translation, rot = pose_parts(theta)
    return pivot_m + translation[:, None, :] + np.einsum("kab,tb->kta", rot, np.asarray(rel_m, dtype=float))


def pose_tag_jacobian(theta: np.ndarray, rel_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R2) about the pivot for one pose ``theta`` (P,), P in 3..6, and its exact Jacobian.

    ``p_i = d + Rz(psi) Rx(tau_x) Ry(tau_y) r_i``, so ``dp_i/dd = I`` and each angle's column is
    the rotation with that factor differentiated (``Rz' Rx Ry r_i`` etc.).

    Returns the tag positions (T, 3) and ``dp_i/dtheta`` (P, T, 3).
    """
    theta = np.asarray(theta, dtype=float).reshape(-1)
    p = theta.shape[0]
    full = np.zeros(6)
    full[:p] = theta
    cz, sz = np.cos(full[3]), np.sin(full[3])
    cx, sx = np.cos(full[4]), np.sin(full[4])
    cy, sy = np.cos(full[5]), np.sin(full[5])
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rel_m = np.asarray(rel_m, dtype=float)
    tags = full[:3] + rel_m @ (rz @ rx @ ry).T
    jac = np.zeros((p, rel_m.shape[0], 3))
    jac[0, :, 0] = jac[1, :, 1] = jac[2, :, 2] = 1.0
    if p > 3:
        drz = np.array([[-sz, -cz, 0.0], [cz, -sz, 0.0], [0.0, 0.0, 0.0]])
        jac[3] = rel_m @ (drz @ rx @ ry).T
    if p > 4:
        drx = np.array([[0.0, 0.0, 0.0], [0.0, -sx, -cx], [0.0, cx, -sx]])
        jac[4] = rel_m @ (rz @ drx @ ry).T
    if p > 5:
        dry = np.array([[-sy, 0.0, cy], [0.0, 0.0, 0.0], [-cy, 0.0, -sy]])
        jac[5] = rel_m @ (rz @ rx @ dry).T
    return tags, jac


def pose_parts(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``d`` (K, 3) and ``Rz(psi) Rx(tau_x) Ry(tau_y)`` (K, 3, 3) of K poses ``theta`` (K, P), P in 3..6."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    full = np.zeros((theta.shape[0], 6))
    full[:, : theta.shape[1]] = theta
    return full[:, :3], small_rotation(full[:, 3], full[:, 4], full[:, 5])


def polarization_phase_rad(
    theta: np.ndarray,
    pivot_m: np.ndarray,
    rel_m: np.ndarray,
    dipole_rel: np.ndarray,
    reads: RigidReads,
    polarization_sign: float,
) -> np.ndarray:
    """Round-trip polarisation phase ``2 s psi_n`` of every read under one pose (ours, (R5)).

    A linear tag under a circularly polarised antenna picks up the angle ``psi`` of its dipole
    around the line of sight, measured from the antenna's up axis, each way (docs/simulator.md):

        phi_n = k_n |p - a_n| + 2 s psi_n + theta_g,
        psi_n = atan2(det[r_n, D, u_n], r_n.D - (r_n.u_n)(D.u_n))                       (R5)

    with ``D = R(theta) R0 axis`` the tag's dipole, ``u_n = (p - a_n)/|p - a_n|`` and ``r_n`` the
    antenna's up axis; ``s = +-1`` is the antenna's handedness. Tags without an axis (zero rows of
    ``dipole_rel``) get 0. ``psi`` turns with the directions, not on the wavelength's scale, so
    the refinement holds it fixed over each local search.
    """
    if reads.n == 0 or reads.reference_up is None or polarization_sign == 0:
        return np.zeros(reads.n)
    translation, rot = pose_parts(np.asarray(theta, dtype=float)[None, :])
    tags = pivot_m + translation[0] + np.asarray(rel_m, dtype=float) @ rot[0].T
    dipoles = np.asarray(dipole_rel, dtype=float) @ rot[0].T
    p = tags[reads.tag_index]
    d = dipoles[reads.tag_index]
    r = reads.reference_up
    u = p - reads.antenna_xyz_m
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    c = np.einsum("na,na->n", r, d) - np.einsum("na,na->n", r, u) * np.einsum("na,na->n", d, u)
    sn = np.einsum("na,na->n", np.cross(r, d), u)
    has_axis = np.any(d != 0, axis=1)
    return np.where(has_axis, 2.0 * polarization_sign * np.arctan2(sn, c), 0.0)


def rigid_likelihood(
    theta: np.ndarray,
    pivot_m: np.ndarray,
    rel_m: np.ndarray,
    reads: RigidReads,
    read_phase_rad: np.ndarray | None = None,
    max_elements: int = 2_000_000,
    single_precision: bool = False,
) -> np.ndarray:
    """``L(theta)`` of (R3) for K poses, shape ``(K,)``, each in ``[0, 1]``.

    ``read_phase_rad`` (n,): a known phase added to each read's prediction, e.g. (R5)'s ``2 s psi_n``.

    All reads of all tags at once: each read's tag position under a chunk of poses is gathered
    (``(k, n)`` per coordinate), its distance taken, and the groups summed by the core's
    :func:`~shelfscan.localize.phase.grouped_coherence`. ``single_precision`` evaluates distances
    and phasors in float32 (phase errors ~1e-5 rad at 2 m; several times faster: numpy's float64
    cos has no SIMD path). Distances are taken about the pivot, so float32 loses nothing.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    out = np.zeros(theta.shape[0])
    if reads.n == 0:
        return out
    real = np.float32 if single_precision else np.float64
    pivot_m = np.asarray(pivot_m, dtype=float)
    a = (reads.antenna_xyz_m - pivot_m).astype(real)
    wavenumber = reads.wavenumber_rad_m.astype(real)
    # |S_g| is unchanged by conjugation: sum exp(+j (k d + extra)) conj(exp(j phi)) instead.
    z = np.conj(reads.phasor)
    if read_phase_rad is not None:
        z = z * np.exp(1j * np.asarray(read_phase_rad, dtype=float))
    starts = group_starts(reads.group_of)
    tag_index = reads.tag_index
    chunk = max(1, int(max_elements) // reads.n)
    rel_m = np.asarray(rel_m, dtype=float)
    for lo in range(0, theta.shape[0], chunk):
        translation, rot = pose_parts(theta[lo : lo + chunk])
        tags = (translation[:, None, :] + np.einsum("kab,tb->kta", rot, rel_m)).astype(real)  # (R2)
        d2 = np.zeros((tags.shape[0], reads.n), dtype=real)
        for c in range(3):
            diff = tags[:, tag_index, c]
            diff -= a[None, :, c]
            diff *= diff
            d2 += diff
        np.sqrt(d2, out=d2)  # |p_t(theta) - a_n|
        d2 *= wavenumber[None, :]
        out[lo : lo + chunk] = grouped_coherence(d2, z, starts, single_precision=single_precision)
    return out / reads.n


def rigid_likelihood_and_gradient(
    theta: np.ndarray,
    pivot_m: np.ndarray,
    rel_m: np.ndarray,
    reads: RigidReads,
    read_phase_rad: np.ndarray | None = None,
) -> tuple[float, np.ndarray]:
    """``L(theta)`` of (R3) at one pose ``theta`` (P,) and its exact gradient (P,), in float64.

    With ``e_n = exp(j (k_n d_n + extra_n)) conj(z_n)`` and ``S_g = sum_{n in g} e_n``:

        dL/dtheta = (1/N) sum_n Re( conj(S_g(n)) / |S_g(n)| * j k_n e_n ) * u_n . dp_t(n)/dtheta   (R3')

    ``u_n`` the unit vector from the antenna to the tag; ``dp_t/dtheta`` of (R2) in closed form
    (:func:`pose_tag_jacobian`). One pass over the reads instead of the ``2P + 1`` a numerical
    gradient needs; the sums over a tag's reads are taken before the Jacobian (T rows, not N).
    """
    return RigidGradient(pivot_m, rel_m, reads, read_phase_rad)(theta)


class RigidGradient:
    """:func:`rigid_likelihood_and_gradient` for many poses of one problem: what does not depend on
    the pose (antennas about the pivot, each read's fixed phase) is computed once."""

    def __init__(
        self,
        pivot_m: np.ndarray,
        rel_m: np.ndarray,
        reads: RigidReads,
        read_phase_rad: np.ndarray | None = None,
    ) -> None:
        self.rel_m = np.asarray(rel_m, dtype=float)
        self.reads = reads
        self.antenna_rows_m = reads.antenna_rows_m - np.asarray(pivot_m, dtype=float)[:, None]
        # the measured phase joins the predicted one in the argument (|z_n| = 1)
        self.fixed_phase_rad = reads.minus_phase_rad.copy()
        if read_phase_rad is not None:
            self.fixed_phase_rad += np.asarray(read_phase_rad, dtype=float)

    def __call__(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        theta = np.asarray(theta, dtype=float).reshape(-1)
        reads = self.reads
        if reads.n == 0:
            return 0.0, np.zeros(theta.shape[0])
        tags, jac = pose_tag_jacobian(theta, self.rel_m)  # about the pivot
        diff = reads.per_read(tags)  # (3, n): tag minus antenna, about the pivot
        diff -= self.antenna_rows_m
        d = np.sqrt(diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2])
        phase = reads.wavenumber_rad_m * d
        phase += self.fixed_phase_rad
        # float64 trig (float32 would be ten times cheaper, but its 1e-8 noise in L stalls
        # L-BFGS-B's line searches at ftol 1e-10 and doubles the evaluations: measured)
        c, s = np.cos(phase), np.sin(phase)
        re, im = np.add.reduceat(c, reads.starts), np.add.reduceat(s, reads.starts)
        mag = np.hypot(re, im)
        inv = np.where(mag > 0, 1.0 / np.maximum(mag, 1e-300), 0.0)
        counts = reads.group_counts
        ur, ui = np.repeat(re * inv, counts), np.repeat(im * inv, counts)
        # Re(conj(S)/|S| * j k e) = k (ui c - ur s): the weight of each read's distance change, and
        # with u_n = diff_n / d_n the per-read vector w_n u_n, summed per tag
        w = ui * c
        w -= ur * s
        w *= reads.wavenumber_rad_m
        w /= np.maximum(d, 1e-12)
        diff *= w
        per_tag = reads.sum_per_tag(diff, self.rel_m.shape[0])
        grad = np.einsum("ta,pta->p", per_tag, jac)
        return float(mag.sum() / reads.n), grad / reads.n


def pose_grid(half_width: np.ndarray, step: np.ndarray) -> np.ndarray:
    """All grid points ``theta`` within ``+-half_width`` at ``step`` per parameter, shape ``(K, P)``."""
    axes = [np.arange(-h, h + 0.5 * s, s) if h > 0 else np.zeros(1) for h, s in zip(half_width, step)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(axes))


#: float32 elements of one block of :func:`grid_likelihood` (64 k: 256 kB an array, within L2)
_GRID_BLOCK_ELEMENTS = 65_536


def grid_likelihood(
    half_width: np.ndarray, step: np.ndarray, pivot_m: np.ndarray, rel_m: np.ndarray, reads: RigidReads
) -> np.ndarray:
    """(R3) in float32 on every point of :func:`pose_grid` (same order), exploiting its structure.

    The grid is every translation ``d`` times every rotation ``Q``. For one ``Q`` the distance of
    read ``n`` is ``|d + v_n|`` with ``v_n = Q r_t(n) - a_n`` (about the pivot), so

        |d + v_n|^2 = |d|^2 + 2 d . v_n + |v_n|^2                                         (R3g)

    is one ``(translations, 3) @ (3, n)`` product per rotation, and the measured phase joins the
    predicted one in the argument (``|z_n| = 1``): ``Re, Im sum_g exp(j (k_n d_n - phi_n))`` from
    one cosine and one sine per element, summed per group in real arithmetic.
    """
    half_width = np.asarray(half_width, dtype=float)
    step = np.asarray(step, dtype=float)
    axes = [np.arange(-h, h + 0.5 * s, s) if h > 0 else np.zeros(1) for h, s in zip(half_width, step)]
    translations = np.stack(np.meshgrid(*axes[:3], indexing="ij"), -1).reshape(-1, 3)
    angles = np.stack(np.meshgrid(*axes[3:], indexing="ij"), -1).reshape(-1, len(axes) - 3)
    out = np.zeros((translations.shape[0], angles.shape[0]))
    if reads.n == 0:
        return out.reshape(-1)
    full = np.zeros((angles.shape[0], 3))
    full[:, : angles.shape[1]] = angles
    rotations = small_rotation(full[:, 0], full[:, 1], full[:, 2])
    a = reads.antenna_xyz_m - np.asarray(pivot_m, dtype=float)
    # reads along rows, translations along columns: each group's sum adds whole contiguous rows
    t32 = translations.astype(np.float32).T.copy()  # (3, K)
    t2 = np.einsum("ak,ak->k", t32, t32)[None, :]
    k32 = reads.wavenumber_rad_m.astype(np.float32)[:, None]
    minus_phase = reads.minus_phase_rad.astype(np.float32)[:, None]
    # each group's sum of its (contiguous) rows as a sparse product: ten times faster than
    # np.add.reduceat along axis 0 with groups of a few reads (measured), the same sums to float32
    # rounding
    group_sum = reads.group_sum_matrix
    rel_m = np.asarray(rel_m, dtype=float)
    # blocks of translations small enough that a block's (n, k) arrays stay in the CPU cache
    # (whole rows of 225 translations at ~1,000 reads made every pass go out to memory)
    block = max(8, _GRID_BLOCK_ELEMENTS // max(reads.n, 1))
    phase = np.empty((reads.n, min(block, t32.shape[1])), dtype=np.float32)
    cos, sin = np.empty_like(phase), np.empty_like(phase)
    # (R3g) as one product: [2 v_n, 1] . [d, |d|^2] = 2 d . v_n + |d|^2
    t_aug = np.vstack([t32, t2]).astype(np.float32)  # (4, K)
    v_aug = np.ones((reads.n, 4), dtype=np.float32)
    max_shift2 = float(np.max(t2))
    for j, q in enumerate(rotations):
        v = ((rel_m @ q.T)[reads.tag_index] - a).astype(np.float32)  # (n, 3)
        v2 = np.einsum("na,na->n", v, v)[:, None]
        np.multiply(v, 2.0, out=v_aug[:, :3])
        # |d + v_n| >= |v_n| - |d| > 0 when every antenna is farther than twice the largest shift,
        # as on any pass: then rounding cannot make (R3g) negative and the clamp is skipped
        clamp = float(np.min(v2)) <= 4.0 * max_shift2
        for lo in range(0, t32.shape[1], block):
            hi = min(lo + block, t32.shape[1])
            d = phase[:, : hi - lo]
            np.matmul(v_aug, t_aug[:, lo:hi], out=d)
            d += v2
            if clamp:
                np.maximum(d, 0.0, out=d)
            np.sqrt(d, out=d)
            d *= k32
            d += minus_phase
            re = group_sum @ np.cos(d, out=cos[:, : hi - lo])
            im = group_sum @ np.sin(d, out=sin[:, : hi - lo])
            re *= re
            im *= im
            re += im
            out[lo:hi, j] = np.sqrt(re).sum(axis=0)
    return out.reshape(-1) / reads.n


def grid_peaks(
    pivot_m: np.ndarray,
    rel_m: np.ndarray,
    reads: RigidReads,
    half_width: np.ndarray,
    step: np.ndarray,
    coarse_read_step: int = 8,
    n_peaks: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """The best ``n_peaks`` distinct points of (R3) on the grid (every ``coarse_read_step``-th read).

    Without (R5): the grid only has to land in the right lobe, and (R5) moves the peak by a few cm.
    Returns the points ``(S, P)`` and their likelihoods ``(S,)``.
    """
    half_width = np.asarray(half_width, dtype=float)
    step = np.asarray(step, dtype=float)
    grid = pose_grid(half_width, step)
    coarse = grid_likelihood(half_width, step, pivot_m, rel_m, reads.every(coarse_read_step))
    picked: list[int] = []
    for k in np.argsort(coarse)[::-1]:
        if len(picked) >= n_peaks:
            break
        if any(np.all(np.abs(grid[k] - grid[j]) <= 1.5 * step) for j in picked):
            continue  # a neighbour of a point already picked: the same peak
        picked.append(int(k))
    return grid[picked], coarse[picked]


@dataclass(frozen=True)
class RigidFit:
    """The refined pose: ``theta`` of (R1, R2), its likelihood and covariance (R4)."""

    theta: np.ndarray  # (P,)
    likelihood: float  # L(theta_hat), (R3)
    start_likelihood: float  # L(0): the starting pose
    covariance: np.ndarray  # (P, P), (R4) with (R6); NaN where the curvature is not negative definite
    phase_sigma_rad: float  # sqrt(2 (1 - L_max)), the per-read phase scatter of (R4)
    rho: float = 0.0  # (R6)'s lag-1 correlation of the residual phases at theta_hat
    n_reads: int = 0  # N of (R3)
    n_effective: float = 0.0  # N / tau of (O3) at theta_hat
    #: L of every distinct local optimum the searches found (lobes), theta_hat's first
    lobe_likelihoods: tuple[float, ...] = ()

    def rotation_delta(self) -> np.ndarray:
        """``Rz(psi) Rx(tau_x) Ry(tau_y)``: the rotation the refinement applies on top of ``R0``."""
        full = np.zeros(6)
        full[: self.theta.shape[0]] = self.theta
        return small_rotation(full[3:4], full[4:5], full[5:6])[0]

    def translation_m(self) -> np.ndarray:
        return np.asarray(self.theta[:3], dtype=float)


def residual_correlation(
    theta: np.ndarray,
    pivot_m: np.ndarray,
    rel_m: np.ndarray,
    reads: RigidReads,
    read_phase_rad: np.ndarray | None = None,
) -> float:
    """``rho`` of (R6): lag-1 correlation of the residual phases of consecutive reads within groups.

    The residual of read ``n`` in group ``g`` is ``arg(exp(j(k_n d_n - phi_n)) conj(S_g))``, its
    phase against the group's profiled-out offset. Reads keep their time order within a group.
    """
    if reads.n < 3:
        return 0.0
    translation, rot = pose_parts(np.asarray(theta, dtype=float)[None, :])
    tags = pivot_m + translation[0] + np.asarray(rel_m, dtype=float) @ rot[0].T
    d = np.linalg.norm(tags[reads.tag_index] - reads.antenna_xyz_m, axis=1)
    e = np.exp(1j * reads.wavenumber_rad_m * d) * np.conj(reads.phasor)
    if read_phase_rad is not None:
        e = e * np.exp(1j * np.asarray(read_phase_rad, dtype=float))
    starts = np.flatnonzero(np.r_[True, np.diff(reads.group_of) != 0])
    sums = np.add.reduceat(e, starts)
    res = np.angle(e * np.conj(sums[reads.group_of]))
    same = reads.group_of[1:] == reads.group_of[:-1]
    if same.sum() < 2:
        return 0.0
    x, y = res[:-1][same], res[1:][same]
    rho = float(np.sum(x * y) / np.sqrt(np.sum(x * x) * np.sum(y * y)))
    return float(np.clip(rho, 0.0, 0.99)) if np.isfinite(rho) else 0.0


def residual_phases_rad(
    theta: np.ndarray,
    pivot_m: np.ndarray,
    rel_m: np.ndarray,
    reads: RigidReads,
    read_phase_rad: np.ndarray | None = None,
) -> np.ndarray:
    """Each read's residual phase against its group's profiled-out offset, ``arg(e_n conj(S_g))``, (n,)."""
    translation, rot = pose_parts(np.asarray(theta, dtype=float)[None, :])
    tags = pivot_m + translation[0] + np.asarray(rel_m, dtype=float) @ rot[0].T
    d = np.linalg.norm(tags[reads.tag_index] - reads.antenna_xyz_m, axis=1)
    e = np.exp(1j * reads.wavenumber_rad_m * d) * np.conj(reads.phasor)
    if read_phase_rad is not None:
        e = e * np.exp(1j * np.asarray(read_phase_rad, dtype=float))
    sums = np.add.reduceat(e, group_starts(reads.group_of))
    return np.angle(e * np.conj(sums[reads.group_of]))


def effective_read_count(residual_rad: np.ndarray, reads: RigidReads, max_lag: int = 400) -> float:
    """How many independent reads' worth of evidence the residuals hold: ``N / tau`` (ours, for (O1)).

    The residuals of one tag through one antenna (``reads.series``), in time order across every
    channel, are one series: multipath bends the phases of neighbouring reads alike on all the
    nearby carriers, so reads close in time are not independent. With ``rho_k`` the pooled
    autocorrelation at lag ``k`` over the series, the integrated autocorrelation time is

        tau = -1 + 2 sum_{m=0}^{M} (rho_{2m} + rho_{2m+1})                             (O3)

    truncated at the first pair sum that is not positive (Geyer's initial positive sequence
    estimator; Geyer 1992, *Practical Markov chain Monte Carlo*, Statist. Sci. 7, Sec. 3.3).
    """
    n = reads.n
    if n < 3 or reads.series is None:
        return float(n)
    r = np.asarray(residual_rad, dtype=float)
    t = np.arange(n, dtype=float) if reads.t_s is None else reads.t_s
    order = np.lexsort((t, reads.series))
    x, s = r[order], reads.series[order]
    bounds = np.flatnonzero(np.r_[True, s[1:] != s[:-1], True])
    lags = min(max_lag, int(np.max(np.diff(bounds))) - 1)
    if lags < 2:
        return float(n)
    num = np.zeros(lags + 1)
    pairs = np.zeros(lags + 1)
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        seg = x[lo:hi] - x[lo:hi].mean()
        m = seg.size
        size = 1 << int(np.ceil(np.log2(2 * m)))
        f = np.fft.rfft(seg, size)
        acf = np.fft.irfft(f * np.conj(f), size)[: min(lags, m - 1) + 1]
        num[: acf.size] += acf
        pairs[: acf.size] += m - np.arange(acf.size)
    ok = pairs > 0
    cov = np.where(ok, num / np.maximum(pairs, 1), 0.0)
    if cov[0] <= 0:
        return float(n)
    rho = cov / cov[0]
    pair_sums = rho[0:-1:2] + rho[1::2]
    stop = np.flatnonzero(pair_sums <= 0)
    m_end = int(stop[0]) if stop.size else pair_sums.size
    tau = max(1.0, -1.0 + 2.0 * float(np.sum(pair_sums[:m_end])))
    return n / tau


def gradient_hessian(grad, theta: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Hessian by central differences of the exact gradient (R3'): ``2P`` gradient calls, symmetrised."""
    p = theta.shape[0]
    h = np.zeros((p, p))
    for i in range(p):
        e = np.zeros(p)
        e[i] = step[i]
        h[:, i] = (grad(theta + e) - grad(theta - e)) / (2.0 * step[i])
    return 0.5 * (h + h.T)


def _local_max(value_and_grad, t0: np.ndarray, lower: np.ndarray, upper: np.ndarray, max_iter: int = 40):
    """L-BFGS-B on ``-L`` within bounds, with the exact gradient (R3')."""

    def neg(t: np.ndarray):
        v, g = value_and_grad(t)
        return -v, -g

    res = minimize(
        neg,
        np.clip(t0, lower, upper),
        jac=True,
        method="L-BFGS-B",
        bounds=list(zip(lower, upper)),
        options={"maxiter": max_iter, "ftol": 1e-10, "gtol": 1e-7},
    )
    return np.asarray(res.x, dtype=float), -float(res.fun)


def refine_rigid_pose(
    pivot_m: np.ndarray,
    rel_m: np.ndarray,
    reads: RigidReads,
    half_width: np.ndarray,
    step: np.ndarray,
    coarse_read_step: int = 8,
    n_starts: int = 2,
    dipole_rel: np.ndarray | None = None,
    polarization_sign: float = 0.0,
    starts: np.ndarray | None = None,
    bound_width: np.ndarray | None = None,
) -> RigidFit:
    """Maximise (R3) over ``theta`` near the starting pose: a grid, then L-BFGS-B from its best points.

    Parameters
    ----------
    pivot_m, rel_m : (3,), (T, 3) arrays
        The starting pose as in (R2).
    reads : RigidReads
    half_width, step : (P,) arrays
        Grid half-width and spacing per parameter (m for ``d``, rad for the angles). The spacing
        must be below about ``lambda/8`` in translation: (R3) has side lobes every ``lambda/2`` in
        range.
    coarse_read_step : int
        The grid uses every this-many-th read; the local search uses all of them.
    n_starts : int
        Local searches start from this many of the best grid points (distinct optima only).
    dipole_rel, polarization_sign
        The polarisation term (R5), see :func:`polarization_phase_rad`.
    starts : (S, P) array, optional
        Starting points of the local searches (default: :func:`grid_peaks`).
    bound_width : (P,) array, optional
        The local searches stay within ``+-bound_width`` (default: the grid and half a step).
    """
    half_width = np.asarray(half_width, dtype=float)
    step = np.asarray(step, dtype=float)
    p = half_width.shape[0]

    pol = np.zeros(reads.n)
    use_pol = polarization_sign != 0 and dipole_rel is not None and reads.reference_up is not None

    fine = RigidGradient(pivot_m, rel_m, reads, pol)

    if starts is None:
        starts, _ = grid_peaks(pivot_m, rel_m, reads, half_width, step, coarse_read_step, n_starts)
    # Bounded to the grid (and half a step past it): beyond, (R3) finds multipath's coherent images.
    upper = half_width + 0.5 * step if bound_width is None else np.asarray(bound_width, dtype=float)
    lower = -upper
    if use_pol:
        pol = polarization_phase_rad(np.zeros(p), pivot_m, rel_m, dipole_rel, reads, polarization_sign)
        fine = RigidGradient(pivot_m, rel_m, reads, pol)
    start_value = fine(np.zeros(p))[0]
    best_theta, best_value, best_pol = np.zeros(p), start_value, pol
    lobes: list[tuple[np.ndarray, float]] = []
    for t0 in starts:
        if use_pol:
            pol = polarization_phase_rad(t0, pivot_m, rel_m, dipole_rel, reads, polarization_sign)
            fine = RigidGradient(pivot_m, rel_m, reads, pol)
        theta, value = _local_max(fine, t0, lower, upper)
        if use_pol:
            # (R5) at the local optimum, then once more: psi moves little within a lobe.
            pol = polarization_phase_rad(theta, pivot_m, rel_m, dipole_rel, reads, polarization_sign)
            fine = RigidGradient(pivot_m, rel_m, reads, pol)
            theta, value = _local_max(fine, theta, lower, upper, max_iter=15)
        if not any(_same_lobe(theta, other, step) for other, _ in lobes):
            lobes.append((theta, value))
        else:  # two starts ran into one optimum: it counts once, at its best value
            lobes = [(t, max(v, value)) if _same_lobe(theta, t, step) else (t, v) for t, v in lobes]
        if value > best_value:
            best_theta, best_value, best_pol = theta, value, pol
    pol = best_pol
    sigma_phase = float(np.sqrt(max(2.0 * (1.0 - best_value), 1e-6)))
    # Curvature well inside the main lobe: 4 mm in translation is lambda/80 of range.
    lever_m = max(float(np.max(np.linalg.norm(rel_m, axis=1))), 0.05)
    h_step = np.where(np.arange(p) < 3, 0.004, 0.004 / lever_m)
    at_best = RigidGradient(pivot_m, rel_m, reads, pol)
    hess = gradient_hessian(lambda t: at_best(t)[1], best_theta, h_step)
    cov = np.full((p, p), np.nan)
    info = -hess * reads.n / sigma_phase**2  # (R4)
    rho = residual_correlation(best_theta, pivot_m, rel_m, reads, pol)
    if np.all(np.isfinite(info)) and np.all(np.linalg.eigvalsh(info) > 0):
        cov = np.linalg.inv(info) * (1.0 + rho) / (1.0 - rho)  # (R6)
    others = tuple(v for t, v in lobes if not _same_lobe(t, best_theta, step))
    n_eff = effective_read_count(residual_phases_rad(best_theta, pivot_m, rel_m, reads, pol), reads)
    return RigidFit(
        best_theta, best_value, start_value, cov, sigma_phase, rho, reads.n, n_eff, (best_value, *others)
    )


def _same_lobe(a: np.ndarray, b: np.ndarray, step: np.ndarray) -> bool:
    """Two local optima within one grid step of each other in every parameter are one lobe."""
    d = np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))
    if d.shape[0] > 3:
        d[3] = abs((d[3] + np.pi) % (2.0 * np.pi) - np.pi)  # yaw wraps
    return bool(np.all(d <= np.maximum(step, 1e-9)))


@dataclass(frozen=True)
class RefinedPose:
    """An item pose after the refinement, in the plugin's terms."""

    centroid_m: np.ndarray  # (3,)
    rotation: np.ndarray  # (3, 3) item to map
    likelihood: float  # L of (R3) at the refined pose
    centroid_cov_m2: np.ndarray  # (3, 3), NaN if the curvature was not usable
    fit: RigidFit


@dataclass(frozen=True)
class PoseFrame:
    """A starting item pose ``(o, R0)`` in the terms of (R2): pivot, offsets from it, dipoles."""

    pivot_m: np.ndarray  # (3,) c: centre of the fitted tags
    rel_m: np.ndarray  # (T, 3) r_i = R0 (o_i - o_c)
    dipole_rel: np.ndarray | None  # (T, 3) R0 axis_i, zero rows unknown
    pivot_offset_m: np.ndarray  # (3,) o_c, item frame
    rotation: np.ndarray  # (3, 3) R0

    def centroid_m(self, theta: np.ndarray) -> np.ndarray:
        """Eq. 9's step after (R2): ``o = c + d - R(theta) o_c``."""
        translation, rot = pose_parts(theta)
        return self.pivot_m + translation[0] - rot[0] @ self.rotation @ self.pivot_offset_m


def pose_frame(
    centroid_m: np.ndarray, rotation: np.ndarray, offsets_m: np.ndarray, axes: np.ndarray | None = None
) -> PoseFrame:
    """The frame of (R2) for tags at ``o + R0 o_i`` (``offsets_m`` and dipole ``axes`` in the item frame).

    The pivot is the centre of the fitted tags, so yaw and translation stay nearly uncorrelated.
    """
    offsets_m = np.asarray(offsets_m, dtype=float)
    pivot_offset = offsets_m.mean(axis=0)
    pivot = np.asarray(centroid_m, dtype=float) + rotation @ pivot_offset
    rel = (offsets_m - pivot_offset) @ rotation.T
    dipole_rel = None if axes is None else np.asarray(axes, dtype=float) @ rotation.T
    return PoseFrame(pivot, rel, dipole_rel, pivot_offset, np.asarray(rotation, dtype=float))


def refine_item_pose(
    frame: PoseFrame,
    reads: RigidReads,
    half_width: np.ndarray,
    step: np.ndarray,
    polarization_sign: float = 0.0,
    starts: np.ndarray | None = None,
    coarse_read_step: int = 8,
    bound_width: np.ndarray | None = None,
) -> RefinedPose:
    """Refine an item pose by (R3) (and (R5) with ``polarization_sign``); see :func:`refine_rigid_pose`.

    The centroid's covariance is ``J Cov(theta) J^T``, ``J`` the centroid's Jacobian in ``theta``
    by central differences.
    """
    fit = refine_rigid_pose(
        frame.pivot_m,
        frame.rel_m,
        reads,
        half_width,
        step,
        coarse_read_step,
        dipole_rel=frame.dipole_rel,
        polarization_sign=polarization_sign,
        starts=starts,
        bound_width=bound_width,
    )
    p = fit.theta.shape[0]
    jac = np.zeros((3, p))
    for i in range(p):
        e = np.zeros(p)
        e[i] = 1e-4
        jac[:, i] = (frame.centroid_m(fit.theta + e) - frame.centroid_m(fit.theta - e)) / 2e-4
    return RefinedPose(
        frame.centroid_m(fit.theta),
        fit.rotation_delta() @ frame.rotation,
        fit.likelihood,
        jac @ fit.covariance @ jac.T,
        fit,
    )


def antenna_up(boresight_xyz: np.ndarray) -> np.ndarray:
    """Each read's antenna up axis: map ``z`` made perpendicular to the boresight (map ``z`` if unknown).

    The reads carry the boresight, not the antenna's roll; an antenna mounted upright is assumed.
    A circularly polarised antenna turned about its boresight shifts every phase by the same
    angle, which the group offset of (R3) absorbs.
    """
    b = np.asarray(boresight_xyz, dtype=float).reshape(-1, 3)
    z = np.array([0.0, 0.0, 1.0])
    b = np.where(np.isfinite(b).all(axis=1, keepdims=True), b, 0.0)
    up = z - (b @ z)[:, None] * b
    norm = np.linalg.norm(up, axis=1, keepdims=True)
    return np.where(norm > 1e-6, up / np.maximum(norm, 1e-12), z)


def item_rigid_reads(groups, tag_epcs: list[str], calibration: PassCalibration | None = None) -> RigidReads:
    """The reads of ``tag_epcs`` (in that order: ``tag_index``) from the pass's read groups, for (R3).

    With ``calibration`` (the pass's, modulo ``2 pi``) each read's reader offset is removed where
    it has one, and a tag's calibrated reads through one antenna form one group across channels.
    """
    index = {e: k for k, e in enumerate(tag_epcs)}
    mine = [g for g in groups if g.epc in index and g.n]
    if not mine:
        return rigid_reads(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    antennas = {key: k for k, key in enumerate(sorted({(g.antenna_port, str(g.reader_id)) for g in mine}))}
    offsets = None
    if (
        calibration is not None
        and calibration.source != "none"
        and np.isclose(calibration.modulus_rad, 2 * np.pi)
    ):
        offsets = np.concatenate([calibration.offsets_for(g)[0] for g in mine])
    return rigid_reads(
        np.concatenate([np.full(g.n, index[g.epc]) for g in mine]),
        np.concatenate([np.full(g.n, antennas[(g.antenna_port, str(g.reader_id))]) for g in mine]),
        np.concatenate([g.antenna_xyz_m for g in mine]),
        np.concatenate([g.frequency_hz for g in mine]),
        np.concatenate([g.phase_rad for g in mine]),
        antenna_up(np.concatenate([g.boresight_xyz for g in mine])),
        t_s=np.concatenate([g.t_s for g in mine]),
        offset_rad=offsets,
    )


def track_direction_xy(pivot_m: np.ndarray, antenna_xyz_m: np.ndarray) -> np.ndarray:
    """Unit horizontal vector from ``pivot_m`` towards the nearest antenna position, shape ``(3,)`` (ours).

    The depth axis of the nearest-lobe rule (R7): a box's distance from the track is its position
    along minus this vector. Zero when no antenna is horizontally apart from the pivot.
    """
    a = np.asarray(antenna_xyz_m, dtype=float).reshape(-1, 3)
    v = a - np.asarray(pivot_m, dtype=float)
    v[:, 2] = 0.0
    if v.shape[0] == 0:
        return np.zeros(3)
    nearest = v[int(np.argmin(np.linalg.norm(v, axis=1)))]
    norm = float(np.linalg.norm(nearest))
    return nearest / norm if norm > 1e-9 else np.zeros(3)


def nearest_lobe(depth_m: np.ndarray, likelihood: np.ndarray, tolerance: float) -> int:
    """Index of the lobe nearest the track among those within ``tolerance`` of the best likelihood (ours).

    A wall behind the box adds coherent images of it *farther* from the track: a reflected path is
    longer than the direct one, so an image lies deeper than the box, never nearer. Among the
    local maxima ``k`` of (R3) with ``L_k >= max L - tolerance`` the shallowest one is taken:

        k_hat = argmin_k { depth_k : L_k >= max_j L_j - tolerance }                    (R7)

    ``depth_m`` (K,): each lobe's distance from the track; ``likelihood`` (K,): its ``L`` of (R3).
    """
    depth_m = np.asarray(depth_m, dtype=float)
    likelihood = np.asarray(likelihood, dtype=float)
    ok = likelihood >= np.max(likelihood) - float(tolerance)
    candidates = np.flatnonzero(ok)
    return int(candidates[np.argmin(depth_m[candidates])])
