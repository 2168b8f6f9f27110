"""3D from two parallel sweep lines (paper Sec. 3.2).

Each line gives, from its own phase profile, the tag's along-line coordinate ``x_k`` and its
distance ``rho_k`` from the line (the paper's ``y_hat_k``). In the plane perpendicular to the
lines, put line 1 at the origin and line 2 at distance ``h`` along a unit vector ``e_h``; the tag
is at ``z`` along ``e_h`` and ``y`` along the perpendicular ``e_side``:

    sqrt(y^2 + z^2)       = rho_1
    sqrt(y^2 + (z - h)^2) = rho_2

so ``z = (rho_1^2 - rho_2^2 + h^2) / (2 h)`` and ``y = sqrt(rho_1^2 - z^2)``. (The extracted
text of the paper prints ``y = sqrt(rho_1^2 - (rho_1^2 - rho_2^2 + h^2) / (2h))``, missing the
square on the second term; it is derived again here.) The paper stacks the antennas vertically,
so ``e_h`` is +Z; here ``e_h`` is whatever separates the two lines.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Stacked(NamedTuple):
    side_m: np.ndarray  # y, along e_side
    height_m: np.ndarray  # z, along e_h from line 1
    clipped: np.ndarray  # rho_1^2 < z^2: the two distances are inconsistent, y set to 0


def stack_two_lines(rho_1_m: np.ndarray, rho_2_m: np.ndarray, separation_m: float) -> Stacked:
    """Position in the plane perpendicular to two parallel lines ``separation_m`` apart (Sec. 3.2)."""
    rho_1_m = np.asarray(rho_1_m, dtype=float)
    rho_2_m = np.asarray(rho_2_m, dtype=float)
    height_m = (rho_1_m**2 - rho_2_m**2 + separation_m**2) / (2.0 * separation_m)
    side_sq_m2 = rho_1_m**2 - height_m**2
    clipped = side_sq_m2 < 0.0
    return Stacked(np.sqrt(np.maximum(side_sq_m2, 0.0)), height_m, clipped)


def stack_jacobian(rho_1_m: float, rho_2_m: float, separation_m: float) -> np.ndarray:
    """``d(y, z) / d(rho_1, rho_2)`` of :func:`stack_two_lines`, for propagating variances.

        dz/drho_1 = rho_1 / h          dz/drho_2 = -rho_2 / h
        dy/drho_k = (rho_1 drho_1/drho_k - z dz/drho_k) / y

    ``y`` near zero (the tag in the plane of the two lines) makes ``y`` ill-determined; the
    derivative is then large, as it should be. At ``y = 0`` exactly it is evaluated at a floor of
    1 mm rather than divided by zero.
    """
    stacked = stack_two_lines(rho_1_m, rho_2_m, separation_m)
    y_m = max(float(stacked.side_m), 1e-3)
    z_m = float(stacked.height_m)
    dz = np.array([rho_1_m / separation_m, -rho_2_m / separation_m])
    dy = (np.array([rho_1_m, 0.0]) - z_m * dz) / y_m
    return np.stack([dy, dz])
