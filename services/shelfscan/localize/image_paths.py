"""First-order image paths through the layout's reflecting planes, and the phase they add.

A plane with point ``q`` and unit normal ``n`` mirrors the antenna to ``a' = a - 2((a - q).n) n``
(docs/simulator.md, "Planar reflectors"). With ``d_0 = |t - a|`` and ``d_s = |t - a'_s|``, the
one-way channel of the direct path plus the image paths is, up to the common gain,

    h = exp(-j k1 d_0) / d_0 + sum_s c_s exp(-j k1 d_s) / d_s,   k1 = 2 pi f / c                     (P1)

with ``c_s`` the complex reflection coefficient the tag sees through plane ``s``: the plane's
amplitude coefficient times what the pattern, the box and the polarisation do to that path
relative to the direct one (the circular polarisation changes handedness on reflection, so the
dipole's angle sets the phase of ``c_s``; ours). Factoring the direct path out,

    h = exp(-j k1 d_0) / d_0 * M,   M = 1 + sum_s c_s g_s,   g_s = (d_0 / d_s) exp(-j k1 (d_s - d_0))    (P2)

and the backscatter round trip is ``h^2`` (reciprocity), so the reported phase ``-arg(h^2)`` is

    -arg(h^2) = k d_0 - 2 arg M,   k = 2 k1 = 4 pi f / c                                             (P3)

A plane counts only where the antenna and the tag are both on its front side (as the simulator),
and, for a site's layout, only where no other surveyed surface stands between the tag and it
(:func:`unoccluded`): the back panel of the next aisle's rack is on the front side of many tags
but reaches them only through their own rack.
"""

from __future__ import annotations

import numpy as np

from shelfscan.localize.api import Surface

#: a surveyed extent is taken this much larger on every side: survey error, and a panel's edge
EXTENT_TOLERANCE_M = 0.01
#: a tag this close to a surface sits on it: the surface does not stand between it and a plane
ON_SURFACE_M = 0.05


def mirrored(xyz_m: np.ndarray, point_m: np.ndarray, normal_xyz: np.ndarray) -> np.ndarray:
    """Mirror images of ``xyz_m`` (..., 3) in each plane: (S, ..., 3) for ``point_m``/``normal_xyz`` (S, 3)."""
    p = np.asarray(xyz_m, dtype=np.float64)
    q = np.asarray(point_m, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normal_xyz, dtype=np.float64).reshape(-1, 3)
    flat = p.reshape(-1, 3)
    height = (flat[None, :, :] - q[:, None, :]) @ n[:, :, None]  # (S, N, 1)
    return (flat[None] - 2.0 * height * n[:, None, :]).reshape((q.shape[0], *p.shape))


def front_side(xyz_m: np.ndarray, point_m: np.ndarray, normal_xyz: np.ndarray) -> np.ndarray:
    """Whether each of ``xyz_m`` (N, 3) is on the front side of each plane: (S, N) bool."""
    q = np.asarray(point_m, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normal_xyz, dtype=np.float64).reshape(-1, 3)
    return ((np.asarray(xyz_m, dtype=np.float64)[None] - q[:, None, :]) * n[:, None, :]).sum(axis=-1) > 0


def path_gains(
    tag_xyz_m: np.ndarray, antenna_xyz_m: np.ndarray, image_xyz_m: np.ndarray, k1_rad_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``d_0`` (n,), ``d_s`` (S, n) and ``g_s`` (S, n) of (P2) for one tag position (3,)."""
    t = np.asarray(tag_xyz_m, dtype=np.float64)
    d0 = np.linalg.norm(antenna_xyz_m - t, axis=1)
    ds = np.linalg.norm(image_xyz_m - t, axis=2)
    g = (d0 / ds) * np.exp(-1j * k1_rad_m * (ds - d0))
    return d0, ds, g


def multipath_phase_rad(c: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``-2 arg M`` of (P3) (n,) and ``M`` (n,) for coefficients ``c`` (S,) and gains ``g`` (S, n)."""
    m = 1.0 + np.asarray(c) @ g if g.shape[0] else np.ones(g.shape[1], dtype=complex)
    return -2.0 * np.angle(m), m


def surface_arrays(surfaces: tuple[Surface, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (S, 3), unit normals (S, 3) and surveyed reflections (S,) (NaN where the layout gives none)."""
    if not surfaces:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    q = np.array([s.point_m for s in surfaces], dtype=np.float64)
    n = np.array([s.normal_xyz for s in surfaces], dtype=np.float64)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    r = np.array([s.reflection for s in surfaces], dtype=np.float64)
    return q, n, r


def unoccluded(
    tag_xyz_m: np.ndarray, planes: tuple[Surface, ...], occluders: tuple[Surface, ...]
) -> np.ndarray:
    """Whether each plane can reflect to each tag: (T, L) bool for tags (T, 3).

    The tag must be on the plane's front side, and the segment from the tag to its foot on the
    plane (where the plane reflects it back) must not cross any other of ``occluders`` within that
    surface's surveyed extent (``Surface.min_m``/``max_m``; an axis without one is unbounded). A
    tag less than :data:`ON_SURFACE_M` from a surface sits on it and is not hidden by it. The test
    is per tag, not per read: what stands between a tag and a plane stands between them for every
    antenna position of an aisle.
    """
    t = np.asarray(tag_xyz_m, dtype=np.float64).reshape(-1, 3)
    if not planes:
        return np.zeros((t.shape[0], 0), dtype=bool)
    q, n, _ = surface_arrays(planes)
    height = ((t[None] - q[:, None, :]) * n[:, None, :]).sum(axis=-1)  # (L, T)
    visible = (height > 0).T
    # the (tag, plane) pairs still visible, tested against one occluder after another. A rack
    # face hides everything behind it, so in a shuffled order (the result does not depend on it)
    # the first few surfaces, wherever they stand, cut most pairs of a site with hundreds: in the
    # layout's order, aisle after aisle, each would cut only the pairs that span it
    tag_i, plane_i = np.nonzero(visible)
    ids = [p.surface_id for p in planes]
    for k in np.random.default_rng(0).permutation(len(occluders)):
        o = occluders[k]
        if tag_i.size == 0:
            break
        q_o = np.asarray(o.point_m, dtype=np.float64)
        n_o = np.asarray(o.normal_xyz, dtype=np.float64)
        n_o = n_o / np.linalg.norm(n_o)
        tp = t[tag_i]
        foot = tp - height[plane_i, tag_i][:, None] * n[plane_i]
        s0 = (tp - q_o) @ n_o
        s1 = (foot - q_o) @ n_o
        # a tag on a surface's face (a reference tag on a rack's front) is not hidden by it
        crosses = (s0 * s1 < 0) & (np.abs(s0) > ON_SURFACE_M)
        with np.errstate(divide="ignore", invalid="ignore"):
            at = tp + (s0 / (s0 - s1))[:, None] * (foot - tp)
        lo = np.where(np.isfinite(o.min_m), o.min_m, -np.inf) - EXTENT_TOLERANCE_M
        hi = np.where(np.isfinite(o.max_m), o.max_m, np.inf) + EXTENT_TOLERANCE_M
        inside = np.all((at >= lo) & (at <= hi), axis=-1)
        same = np.array([i == o.surface_id for i in ids])[plane_i]
        keep = ~(crosses & inside & ~same)
        tag_i, plane_i = tag_i[keep], plane_i[keep]
    visible = np.zeros_like(visible)
    visible[tag_i, plane_i] = True
    return visible
