"""Sweeps from a pass streamed in windows equal those of the whole read table, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from shelfscan.localize.prepare import antenna_sweeps
from shelfscan.localize.sweep_stream import ReadWindow, earliest_times, stream_sweeps, time_ordered
from shelfscan.sim import simulate


@pytest.fixture(scope="module")
def reads():  # type: ignore[no-untyped-def]
    return simulate("warehouse", 3, n_aisles=2, n_bays=1, n_levels=2).reads


def _windows(reads, bounds: list[np.ndarray]) -> list[ReadWindow]:  # type: ignore[no-untyped-def]
    """The table's rows ``bounds[k]`` as window k; a row's tie is its place in the table."""
    xyz = np.column_stack([reads["antenna_x_m"], reads["antenna_y_m"], reads["antenna_z_m"]])
    bore = np.column_stack([reads["boresight_x"], reads["boresight_y"], reads["boresight_z"]])
    reader = np.array(["" if r is None else str(r) for r in reads["reader_id"]], dtype=object)
    return [
        ReadWindow(
            reader[rows],
            reads["antenna_port"][rows],
            reads["t_s"][rows],
            rows.astype(np.int64),
            xyz[rows],
            bore[rows],
        )
        for rows in bounds
    ]


def _same(a, b) -> bool:  # type: ignore[no-untyped-def]
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        for name, value in x.__dict__.items():
            other = y.__dict__[name]
            if isinstance(value, np.ndarray):
                if not np.array_equal(value, other, equal_nan=True):
                    return False
            elif value != other:
                return False
    return True


@pytest.mark.parametrize("n_windows", [1, 7, 60])
def test_streamed_sweeps_equal_the_whole_tables(reads, n_windows: int) -> None:  # type: ignore[no-untyped-def]
    whole = antenna_sweeps(reads)
    assert len(whole) > 10
    # windows in about time order, with a jitter that puts reads of later times in earlier windows
    rng = np.random.default_rng(n_windows)
    jittered = reads["t_s"] + rng.normal(0.0, 2.0, reads["t_s"].size)
    order = np.argsort(jittered, kind="stable")
    windows = _windows(reads, np.array_split(order, n_windows))
    streamed = stream_sweeps(lambda: iter(windows), earliest_times(windows))
    assert _same(streamed, whole)


def test_released_chunks_are_in_time_order_and_complete(reads) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(1)
    windows = _windows(reads, np.array_split(rng.permutation(reads["t_s"].size), 9))  # no order at all
    seen: dict = {}
    for antenna, t, _, _ in time_ordered(iter(windows), earliest_times(windows)):
        if antenna in seen:
            assert t[0] > seen[antenna][-1][-1]  # strictly after everything released before
        seen.setdefault(antenna, []).append(t)
    assert sum(t.size for chunks in seen.values() for t in chunks) == reads["t_s"].size
    for chunks in seen.values():
        t = np.concatenate(chunks)
        assert np.all(np.diff(t) >= 0)
