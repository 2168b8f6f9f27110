"""An even subsample of rows: for the per-pass fits that need only a few hundred, and the reads a
search uses."""

from __future__ import annotations

import numpy as np


def even_rows(n_rows: int, most: int) -> np.ndarray:
    """Indices (ascending, distinct) of at most ``most`` of ``n_rows`` rows spread evenly over
    them, the first and the last included; every row where there are no more than ``most``."""
    return np.unique(np.linspace(0, n_rows - 1, min(n_rows, most)).round().astype(np.int64))
