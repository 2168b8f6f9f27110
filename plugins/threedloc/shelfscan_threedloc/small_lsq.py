"""Bounded, damped Newton steps for small least-squares problems, from many starts at once.

Eq. 8 has three unknowns and some twenty thousand residuals; ``scipy.optimize.least_squares``
spent most of its time on it in its general trust-region machinery (an SVD a step, a numeric
Jacobian) and in Gauss-Newton's slow steps: Eq. 8's residuals stay large at the optimum (multipath
bends the profiles), where ``J^T J`` overstates the curvature along flat valleys and the steps
crawl. Here every start is one row of a batch, the problem supplies its cost ``F``, gradient ``g``,
exact Hessian ``H`` and ``J^T J`` for all starts in one numpy evaluation, and each start takes the
Levenberg-Marquardt-damped Newton step (Marquardt 1963, *J. SIAM* 11, Eq. 2.4, with the exact
Hessian in place of ``J^T J``; Nocedal and Wright, *Numerical Optimization*, 2nd ed., Sec. 10.3)

    (H + lambda diag(J^T J)) delta = -g                                              (LM1)

(``J^T J`` in place of ``H`` where ``H`` is not positive definite: the Gauss-Newton step there)
projected onto the bounds: a parameter at a bound whose descent direction leaves the box, or whose
step would cross its bound, is held at the bound and the others are solved again (the active set
of a projected method, ibid. Sec. 16.7). ``lambda`` shrinks after a step that lowers the cost and
grows after one that does not (or that is not a descent direction). After a Gauss-Newton step that
lowered the cost, longer steps along it are tried while they lower it further: along a flat valley
of large residuals ``J^T J`` overstates the curvature and the plain steps crawl.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: cost ``0.5 |r|^2`` (S,), gradient (S, P), Hessian (S, P, P) and ``J^T J`` (S, P, P) of S
#: parameter vectors (S, P)
CostDerivatives = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class BatchSolution:
    """The solution of every start: parameters, cost ``0.5 sum r^2`` and ``J^T J`` there."""

    x: np.ndarray  # (S, P)
    cost: np.ndarray  # (S,)
    jtj: np.ndarray  # (S, P, P)
    n_iterations: int


def bounded_newton(
    fun: CostDerivatives,
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    x_scale: np.ndarray,
    max_iter: int = 100,
    ftol: float = 1e-10,
    xtol: float = 1e-9,
    max_extrapolations: int = 8,
    merge_tol: float = 1e-3,
) -> BatchSolution:
    """Minimise ``F(x)`` within ``lower <= x <= upper`` from each row of ``x0`` (S, P) by (LM1).

    A start stops when an accepted step lowers its cost by less than ``ftol`` of it, or moves it by
    less than ``xtol`` (in units of ``x_scale``, the parameters' typical size, relative), or when
    ``lambda`` has grown so large that no step is left; at most ``max_iter`` steps. A start that
    comes within ``merge_tol`` (same units) of another running start at no lower cost stops there:
    it is in that start's basin, so its row keeps a cost no lower than the batch's best.
    """
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    x_scale = np.asarray(x_scale, dtype=float)
    x = np.clip(np.atleast_2d(np.asarray(x0, dtype=float)), lower, upper)
    n_starts, n_params = x.shape
    cost, g, h, jtj = fun(x)
    lam = np.full(n_starts, 1.0)
    running = np.ones(n_starts, dtype=bool)
    eye = np.eye(n_params)
    n_iterations = 0
    for _ in range(max_iter):
        if not running.any():
            break
        n_iterations += 1
        diag = np.einsum("spp->sp", jtj)
        diag = np.maximum(diag, 1e-12 * (1.0 + diag.max(axis=1, keepdims=True)))
        # Newton where the Hessian is positive definite; where it is not (far from a minimum, e.g.
        # along a poorly determined direction), Gauss-Newton's J^T J, as a trust-region method would
        convex = np.linalg.eigvalsh(h)[:, 0] > 0
        model = np.where(convex[:, None, None], h, jtj)
        delta = _projected_step(model + eye * (lam[:, None] * diag)[:, None, :], g, x, lower, upper)
        delta[~running] = 0.0
        descent = np.einsum("sp,sp->s", g, delta) < 0
        x_new = np.clip(x + delta, lower, upper)
        cost_new, g_new, h_new, jtj_new = _on_rows(fun, x_new, running, (cost, g, h, jtj))
        better = running & descent & (cost_new < cost)
        size = xtol * (1.0 + np.max(np.abs(x) / x_scale, axis=1))
        moved = np.max(np.abs(x_new - x) / x_scale, axis=1)
        converged = better & ((cost - cost_new <= ftol * cost) | (moved <= size))
        # Along a flat valley of large residuals J^T J overstates the curvature and the
        # Gauss-Newton steps crawl: after one that helped, twice, four times ... its length along
        # the same direction are tried while they help further.
        grow = better & ~converged & ~convex
        scale = 1.0
        for _ in range(max_extrapolations):
            if not grow.any():
                break
            scale *= 2.0
            x_far = np.where(grow[:, None], np.clip(x + scale * delta, lower, upper), x_new)
            cost_far, g_far, h_far, jtj_far = _on_rows(fun, x_far, grow, (cost_new, g_new, h_new, jtj_new))
            grow &= cost_far < cost_new
            x_new = np.where(grow[:, None], x_far, x_new)
            g_new = np.where(grow[:, None], g_far, g_new)
            h_new = np.where(grow[:, None, None], h_far, h_new)
            jtj_new = np.where(grow[:, None, None], jtj_far, jtj_new)
            cost_new = np.where(grow, cost_far, cost_new)
        x = np.where(better[:, None], x_new, x)
        g = np.where(better[:, None], g_new, g)
        h = np.where(better[:, None, None], h_new, h)
        jtj = np.where(better[:, None, None], jtj_new, jtj)
        cost = np.where(better, cost_new, cost)
        lam = np.where(better, np.maximum(lam * 0.3, 1e-9), lam * 4.0)
        stuck = running & ~better & ((lam > 1e12) | (moved <= size))
        running &= ~(converged | stuck)
        # a start that has come within merge_tol of another running start's point, at no lower
        # cost (ties: the later start), is in the same basin: only the other is carried on (the
        # batch's best is the same, for less work)
        for i in np.flatnonzero(running):
            near = running & (np.max(np.abs(x - x[i]) / x_scale, axis=1) <= merge_tol)
            near[i] = False
            ahead = (cost < cost[i]) | ((cost == cost[i]) & (np.arange(n_starts) < i))
            if np.any(near & ahead):
                running[i] = False
    return BatchSolution(x, cost, jtj, n_iterations)


def _on_rows(fun: CostDerivatives, x: np.ndarray, rows: np.ndarray, current: tuple) -> tuple:
    """``fun`` on the rows of ``x`` selected by ``rows`` only; the other rows keep ``current``."""
    out = tuple(np.array(v, copy=True) for v in current)
    if rows.any():
        for o, v in zip(out, fun(x[rows])):
            o[rows] = v
    return out


def _projected_step(
    damped: np.ndarray, g: np.ndarray, x: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray:
    """The step of (LM1) with the active bounds held, (S, P).

    A parameter at a bound whose descent (``-g``) leaves the box is held; a step that would cross a
    bound stops on it and the other parameters are solved again with it held (clipping the step
    alone crawls along the bound).
    """
    held = ((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0))
    fixed = np.zeros_like(x)  # the step of each held parameter: 0, or onto its bound
    delta = np.zeros_like(x)
    for _ in range(x.shape[1]):
        delta = _held_step(damped, g, held, fixed)
        out = ~held & ((x + delta < lower) | (x + delta > upper))
        if not out.any():
            break
        fixed = np.where(out, np.clip(x + delta, lower, upper) - x, fixed)
        held |= out
    return delta


def _held_step(damped: np.ndarray, g: np.ndarray, held: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """(LM1) with the ``held`` parameters' steps set to ``fixed``, solved for the others (S, P)."""
    eye = np.eye(g.shape[1], dtype=bool)
    free = ~held
    rhs = -g - np.einsum("spq,sq->sp", damped, np.where(held, fixed, 0.0))
    m = np.where(free[:, :, None] & free[:, None, :], damped, 0.0)
    m = np.where(held[:, :, None] & eye, 1.0, m)
    rhs = np.where(free, rhs, fixed)
    try:
        return np.linalg.solve(m, rhs[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        return np.where(held, fixed, 0.0)
