"""Fusing an item's estimates from several passes into its current position.

The rule (documented in docs/service.md):

1. Per pass keep one estimate: the one with the smallest total variance (several plugins run on
   the same reads are not independent measurements, so they are never averaged together).
2. Order passes newest first. The newest estimate always counts. An older one counts only if it is
   no older than ``window_s`` before the newest and agrees with the newest on every axis within
   ``k * sqrt(sigma_new^2 + sigma_old^2)``; one that disagrees means the item was moved, so it and
   everything older are dropped.
3. The position is the inverse-variance weighted mean per axis; orientation comes from the
   newest estimate that has one. Its sigma is the weighted mean's standard deviation when the
   estimates share ``rho`` of their errors (equicorrelated; passes over the same shelves repeat
   their reflections, ``slot_fusion`` F1), per axis, with ``W = sum 1 / sigma_i^2``::

       sigma^2 = (1 - rho) / W + rho * (sum_i 1 / sigma_i)^2 / W^2                    (P1)

   ``rho`` 0 gives ``1 / sqrt(W)`` (independent estimates); 1 a weighted mean of the sigmas,
   which no number of agreeing passes shrinks below the sharpest one's.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Iterable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")
K = TypeVar("K", bound=Hashable)


def variance_m2(estimate: Any) -> float:
    """Total variance ``sx^2 + sy^2 + sz^2`` of a stored estimate: how it ranks against others."""
    return float(estimate.sigma_x_m**2 + estimate.sigma_y_m**2 + estimate.sigma_z_m**2)


def best_per_key(rows: Iterable[T], *, key: Callable[[T], K], rank: Callable[[T], Any]) -> dict[K, T]:
    """For every key, the row of highest ``rank`` (the first seen among equals)."""
    best: dict[K, tuple[Any, T]] = {}
    for row in rows:
        k, r = key(row), rank(row)
        if k not in best or r > best[k][0]:
            best[k] = (r, row)
    return {k: row for k, (_, row) in best.items()}


@dataclass(frozen=True)
class Fused:
    position_m: np.ndarray
    sigma_m: np.ndarray
    #: Index (into the inputs) of the newest estimate kept, and of all those kept.
    newest: int
    used: tuple[int, ...]


def fuse(
    position_m: np.ndarray,
    sigma_m: np.ndarray,
    t_s: np.ndarray,
    *,
    window_s: float,
    k: float,
    correlation: float = 0.0,
) -> Fused:
    """Fuse ``n`` per-pass estimates (``position_m``, ``sigma_m``: ``(n, 3)``; ``t_s``: ``(n,)``).

    Estimates must be one per pass. ``t_s`` is the observation time in seconds (any epoch);
    ``correlation`` is ``rho`` of (P1).
    """
    position_m = np.asarray(position_m, dtype=float).reshape(-1, 3)
    sigma_m = np.maximum(np.asarray(sigma_m, dtype=float).reshape(-1, 3), 1e-6)
    t_s = np.asarray(t_s, dtype=float).reshape(-1)
    if position_m.shape[0] == 0:
        raise ValueError("nothing to fuse")
    order = np.argsort(-t_s, kind="stable")
    newest = int(order[0])
    used = [newest]
    for i in order[1:]:
        if t_s[newest] - t_s[i] > window_s:
            break
        # Agreement with the newest estimate: |x_new - x_old| <= k * sqrt(s_new^2 + s_old^2) per axis.
        limit = k * np.hypot(sigma_m[newest], sigma_m[i])
        if np.any(np.abs(position_m[i] - position_m[newest]) > limit):
            break
        used.append(int(i))
    w = 1.0 / sigma_m[used] ** 2
    total = w.sum(axis=0)
    mean = (w * position_m[used]).sum(axis=0) / total
    rho = float(correlation)
    sigma = np.sqrt((1.0 - rho) / total + rho * ((1.0 / sigma_m[used]).sum(axis=0) / total) ** 2)  # (P1)
    return Fused(position_m=mean, sigma_m=sigma, newest=newest, used=tuple(used))
