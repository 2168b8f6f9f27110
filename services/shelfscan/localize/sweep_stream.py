"""The sweeps of a whole pass from its reads streamed a window at a time: what
:func:`shelfscan.localize.prepare.antenna_sweeps` finds from the whole read table, bit for bit, in
memory bounded by a window of reads, the thinned trajectory and the longest run.

``antenna_sweeps`` sorts each antenna's reads by time (equal times in the read table's order: by
EPC, then file order) and cuts that sequence (:func:`shelfscan.localize.sweeps.find_sweeps`). Here
the reads come in windows of the pass, in about time order:

1. :func:`time_ordered` merges the windows into each antenna's exact sequence: a read is released
   once no later window can hold an earlier one (each window's earliest time per antenna is known
   beforehand, from a first scan of the pass), so nothing is ever reordered after release;
2. first pass: the path thinning of ``thin_by_path``, carried from chunk to chunk (the running path
   length is continued with the same sequential sums, so the same points are kept);
3. :func:`~shelfscan.localize.sweeps.straight_runs` on the thinned points (about one read in ten);
4. second pass: each run's raw reads are gathered and fitted by
   :func:`~shelfscan.localize.sweeps.sweep_of_run`, the function ``find_sweeps`` fits them with.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from shelfscan.localize.api import Sweep
from shelfscan.localize.sweeps import straight_runs, sweep_of_run

#: (reader id, "" when none; antenna port)
Antenna = tuple[str, int]


@dataclass(frozen=True)
class ReadWindow:
    """Some reads of a pass, any order: per read its antenna, time, order among equal times
    (``tie``: ascending as the read table orders them), antenna position and boresight."""

    reader: np.ndarray  # (n,) str, "" when unknown
    port: np.ndarray  # (n,) int
    t_s: np.ndarray  # (n,)
    tie: np.ndarray  # (n,) int64
    xyz_m: np.ndarray  # (n, 3)
    boresight: np.ndarray  # (n, 3)

    def antennas(self) -> list[Antenna]:
        if self.t_s.size == 0:
            return []
        pairs = {(str(r), int(p)) for r, p in zip(self.reader.tolist(), self.port.tolist(), strict=True)}
        return sorted(pairs)

    def of(self, antenna: Antenna) -> np.ndarray:
        return np.flatnonzero((self.reader == antenna[0]) & (self.port == antenna[1]))


def earliest_times(windows: Iterable[ReadWindow]) -> dict[Antenna, np.ndarray]:
    """Per antenna, the earliest read time of each window (inf where it has none)."""
    found: dict[Antenna, dict[int, float]] = {}
    count = 0
    for w, window in enumerate(windows):
        count = w + 1
        for antenna in window.antennas():
            found.setdefault(antenna, {})[w] = float(window.t_s[window.of(antenna)].min())
    out = {}
    for antenna, per_window in found.items():
        times = np.full(count, np.inf)
        times[list(per_window)] = list(per_window.values())
        out[antenna] = times
    return out


def time_ordered(
    windows: Iterable[ReadWindow], earliest: Mapping[Antenna, np.ndarray]
) -> Iterator[tuple[Antenna, np.ndarray, np.ndarray, np.ndarray]]:
    """Each antenna's reads as chunks ``(antenna, t_s, xyz_m, boresight)``, sorted by (time, tie);
    every chunk's times are below every later chunk's of that antenna. ``earliest`` is
    :func:`earliest_times` of the same windows."""
    later = {
        a: np.append(np.minimum.accumulate(e[::-1])[::-1][1:], np.inf) for a, e in earliest.items()
    }  # the earliest time of any window after w
    held: dict[Antenna, list[tuple[np.ndarray, ...]]] = {}

    def release(
        antenna: Antenna, below: float
    ) -> Iterator[tuple[Antenna, np.ndarray, np.ndarray, np.ndarray]]:
        parts = held.pop(antenna, [])
        if not parts:
            return
        t, tie, xyz, bore = (np.concatenate([p[k] for p in parts]) for k in range(4))
        order = np.lexsort((tie, t))
        t, tie, xyz, bore = t[order], tie[order], xyz[order], bore[order]
        cut = int(np.searchsorted(t, below, side="left"))
        if cut < t.size:
            held[antenna] = [(t[cut:], tie[cut:], xyz[cut:], bore[cut:])]
        if cut > 0:
            yield antenna, t[:cut], xyz[:cut], bore[:cut]

    for w, window in enumerate(windows):
        for antenna in window.antennas():
            mine = window.of(antenna)
            held.setdefault(antenna, []).append(
                (window.t_s[mine], window.tie[mine], window.xyz_m[mine], window.boresight[mine])
            )
        for antenna in sorted(held):
            yield from release(antenna, float(later[antenna][w]) if antenna in later else np.inf)
    for antenna in sorted(held):
        yield from release(antenna, np.inf)


@dataclass
class _Thinning:
    """``thin_by_path`` over consecutive chunks of one antenna's time-ordered positions."""

    resolution_m: float
    n: int = 0
    path_m: float = 0.0
    bin: int = -1
    last_t: float = 0.0
    last_xyz: np.ndarray | None = None
    last_kept: bool = False
    kept_t: list[np.ndarray] = field(default_factory=list)
    kept_xyz: list[np.ndarray] = field(default_factory=list)

    def add(self, t_s: np.ndarray, xyz_m: np.ndarray) -> None:
        if self.last_xyz is None:
            step = np.linalg.norm(np.diff(xyz_m, axis=0), axis=1)
            path = np.concatenate([[0.0], np.cumsum(step)])
        else:
            step = np.linalg.norm(np.diff(np.vstack([self.last_xyz[None, :], xyz_m]), axis=0), axis=1)
            # the running sum continued term by term, as one cumsum over the whole sequence adds
            path = np.cumsum(np.concatenate([[self.path_m], step]))[1:]
        bins = np.floor(path / self.resolution_m).astype(np.int64)
        keep = np.flatnonzero(np.diff(bins, prepend=self.bin) != 0)
        self.kept_t.append(t_s[keep])
        self.kept_xyz.append(xyz_m[keep])
        self.n += t_s.size
        self.path_m, self.bin = float(path[-1]), int(bins[-1])
        self.last_t, self.last_xyz = float(t_s[-1]), xyz_m[-1].copy()
        self.last_kept = bool(keep.size and keep[-1] == t_s.size - 1)

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        t = np.concatenate(self.kept_t) if self.kept_t else np.zeros(0)
        xyz = np.vstack(self.kept_xyz) if self.kept_xyz else np.zeros((0, 3))
        if self.n and not self.last_kept:  # the last point is always kept
            t, xyz = np.append(t, self.last_t), np.vstack([xyz, self.last_xyz[None, :]])
        return t, xyz


@dataclass
class _Gathering:
    """The raw reads of each run, from one antenna's time-ordered chunks."""

    runs: list[tuple[float, float]]
    done: int = 0
    parts: dict[int, list[tuple[np.ndarray, np.ndarray]]] = field(default_factory=dict)
    finished: list[tuple[int, np.ndarray, np.ndarray]] = field(default_factory=list)

    def add(self, t_s: np.ndarray, xyz_m: np.ndarray, boresight: np.ndarray) -> None:
        k = self.done
        while k < len(self.runs) and self.runs[k][0] <= t_s[-1]:
            t0, t1 = self.runs[k]
            lo = int(np.searchsorted(t_s, t0, side="left"))
            hi = int(np.searchsorted(t_s, t1, side="right"))
            if hi > lo:
                self.parts.setdefault(k, []).append((xyz_m[lo:hi], boresight[lo:hi]))
            k += 1
        # later chunks hold only later times: a run that ends by this chunk's last read is whole
        while self.done < len(self.runs) and self.runs[self.done][1] <= t_s[-1]:
            self._finish(self.done)

    def close(self) -> None:
        while self.done < len(self.runs):
            self._finish(self.done)

    def _finish(self, k: int) -> None:
        parts = self.parts.pop(k, [])
        xyz = np.vstack([p[0] for p in parts]) if parts else np.zeros((0, 3))
        bore = np.vstack([p[1] for p in parts]) if parts else np.zeros((0, 3))
        self.finished.append((k, xyz, bore))
        self.done = k + 1


def stream_sweeps(
    windows: Callable[[], Iterable[ReadWindow]],
    earliest: Mapping[Antenna, np.ndarray],
    *,
    resolution_m: float = 0.01,
    tolerance_m: float = 0.03,
    min_length_m: float = 0.10,
) -> tuple[Sweep, ...]:
    """``antenna_sweeps`` of the reads ``windows()`` yields (called twice: two passes), given
    their :func:`earliest_times`; numbered in time order as it numbers them."""
    thinning: dict[Antenna, _Thinning] = {}
    for antenna, t, xyz, _ in time_ordered(windows(), earliest):
        thinning.setdefault(antenna, _Thinning(resolution_m)).add(t, xyz)
    gathering: dict[Antenna, _Gathering] = {}
    for antenna, thin in thinning.items():
        t_kept, xyz_kept = thin.points()
        if thin.n < 2 or t_kept.size < 2:
            continue
        gathering[antenna] = _Gathering(straight_runs(t_kept, xyz_kept, tolerance_m))
    found: list[Sweep] = []
    fitted: dict[Antenna, list[Sweep]] = {}

    def fit(antenna: Antenna, gather: _Gathering) -> None:
        for k, xyz, bore in gather.finished:
            t0, t1 = gather.runs[k]
            sweep = sweep_of_run(
                t0,
                t1,
                xyz,
                bore,
                antenna_port=antenna[1],
                reader_id=antenna[0] or None,
                sweep_id=0,
                min_length_m=min_length_m,
            )
            if sweep is not None:
                fitted.setdefault(antenna, []).append(sweep)
        gather.finished.clear()  # fitted runs' reads are let go at once

    for antenna, t, xyz, bore in time_ordered(windows(), earliest):
        gather = gathering.get(antenna)
        if gather is not None:
            gather.add(t, xyz, bore)
            fit(antenna, gather)
    for antenna, gather in gathering.items():
        gather.close()
        fit(antenna, gather)
    for antenna in sorted(fitted):  # antenna_sweeps' order before its sort: reader, then port
        found.extend(fitted[antenna])
    found.sort(key=lambda s: (s.t_start_s, s.reader_id or "", s.antenna_port))
    return tuple(Sweep(**{**s.__dict__, "sweep_id": i}) for i, s in enumerate(found))
