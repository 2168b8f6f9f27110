"""Interpolating the robot's state on a window of the track gives what the whole track gives."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from shelfscan.sim.motion import interpolate_states


def _whole_track(grid_t_s: np.ndarray, states: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t_s, grid_t_s, states[:, k]) for k in range(states.shape[1])])


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_grid=st.integers(2, 400),
    n_query=st.integers(0, 60),
    spread=st.sampled_from([0.01, 0.3, 1.5]),
)
def test_the_window_gives_the_whole_tracks_values_bit_for_bit(
    seed: int, n_grid: int, n_query: int, spread: float
) -> None:
    rng = np.random.default_rng(seed)
    grid = np.arange(n_grid) * 0.05
    states = rng.normal(size=(n_grid, 5)) * [10, 10, 3, 1, 0.01]
    # queries in a short span anywhere, past either end too, some exactly on grid samples
    centre = rng.uniform(-0.1, 1.1) * grid[-1]
    t = centre + rng.uniform(-spread, spread, n_query) * grid[-1]
    on_grid = rng.random(n_query) < 0.3
    t[on_grid] = grid[rng.integers(0, n_grid, int(on_grid.sum()))]
    got = interpolate_states(grid, states, t)
    want = _whole_track(grid, states, t)
    assert got.shape == (n_query, 5)
    np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))
