"""The robot's track against the reference tags: a correction for metres of odometry drift.

A robot that dead-reckons a whole night drifts: a heading error of a fraction of a milliradian a
second turns its reported track, and by the last aisle the track can be metres from the true
one, tilted by degrees. The calibration's drift (``reference_paths``, (R2)) is linear in the
displacement and holds for centimetres. Here the
reference tags, whose positions the site surveyed, measure the displacement
``u(t) = a_true(t) - a_reported(t)`` (map x, y; common to every antenna of the robot) directly:

1. **Sightings.** The reads of one reference tag at surveyed ``p`` during one leg (a straight run
   of the robot: the horizontal sweeps, merged over antennas) are one sighting. Its displacement
   is the one that makes its reads most coherent, one unknown phase per (antenna, channel) cell,
   so no calibration is needed (the hologram's grouped sum, ``phase.grouped_likelihood``)::

       u_s = argmax_u  sum_g | sum_{i in g} w_i exp(j m (phi_i - k_i |p - a_i - U(t_i) - u|)) |     (T1)

   with ``m`` the phase multiplier (2 under the pi ambiguity) and ``U`` the current track model
   (zero at first). The first round searches a box that only physics bounds: along the leg
   around where the tag was heard (the mean antenna position of its reads), across it every
   distance from ``min_range_m`` to ``max_range_m`` on the boresight's side; later rounds search
   a smaller box around the model.
2. **The drift's cause.** Dead reckoning integrates each step turned by the heading error ``h(t)``
   and stretched by the odometry's scale error ``s``; undone, the true path follows from the
   reported one::

       a_true(t) = a_rep(t0) + a0 + sum_{t_j < t} R(-h(t_j)) (a_rep(t_{j+1}) - a_rep(t_j)) / (1 + s)    (T2)

   with ``a0`` the start's offset and ``h`` linear between knots every ``track_knot_s``. So the
   displacement of an aisle is tied to the heading error on the way to it: a heading error ``h``
   shifts an aisle ``y`` metres across the site by about ``h y`` along its own direction, where
   the reference tags measure best. ``a0``, ``s`` and the knots are fitted to the sightings'
   displacements, along and across each leg with their own scatter, under Huber's loss (a
   sidelobe's sighting is an outlier, not a bend), with priors on ``a0``, ``s``, the first
   knot, the heading's rate (a gyro's bias) and its second difference. The reported path is the
   ends of the most-swept antenna's sweeps, straight between them: a turn's rotated step depends
   only on its ends while ``h`` is constant over it. The antennas of one robot share ``U``
   (stacked antennas do exactly; others to ``h`` times their spacing).
3. Rounds of 1 and 2: each round searches every sighting again in a small box around the model.

The result is ``U`` on a grid (:class:`TrackCorrection`). The calibration fits the reference
tags' offsets on the reported and on the corrected track and keeps the corrected one only where
it fits them clearly better (``calibration.reference_calibration``: the sightings' ranges are
bent by the shelf backs, so a pass that barely drifts still yields a correction of decimetres);
the core then hands every localizer the corrected antenna positions (:func:`corrected_groups`,
:func:`corrected_sweeps`). All of it is ours.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from shelfscan.localize.api import PassCalibration, PassData, ReadGroup, Sweep
from shelfscan.localize.even_rows import even_rows
from shelfscan.localize.phase import grouped_likelihood

#: Huber's tuning constant for residuals in MADs scaled to sigma (95 % efficiency at the Gaussian)
HUBER_K = 1.345


@dataclass(frozen=True)
class TrackSearch:
    """How the sightings are searched and (T2) is regularised (the calibration passes the rest)."""

    rounds: int = 3
    #: first round: half width of the along-track box around where the tag was heard
    first_along_m: float = 0.8
    #: later rounds: half widths of the box around the model
    along_m: float = 0.3
    across_m: float = 0.5
    #: grid steps along and across; the best is refined at a quarter of them
    step_m: tuple[float, float] = (0.04, 0.08)
    min_leg_m: float = 1.0
    min_reads: int = 20
    #: reads a sighting uses, spread evenly in time
    max_reads: int = 120
    #: integration step of (T2)
    grid_s: float = 0.5
    #: prior sigmas: start offset (m), scale error, first heading knot (rad), second difference (rad)
    start_sigma_m: float = 0.1
    scale_sigma: float = 0.01
    heading_sigma_rad: float = 0.02
    bend_sigma_rad: float = 0.01
    #: floors of the sightings' scatter along and across (m)
    floor_m: tuple[float, float] = (0.02, 0.05)


TRACK_SEARCH = TrackSearch()


@dataclass(frozen=True)
class TrackCorrection:
    """``U(t)``: the true antenna position minus the reported one (map x, y), linear between knots.

    ``t_s`` increases; ``U`` is ``shift_m[0]`` before the first knot and ``shift_m[-1]`` after the last.
    """

    t_s: np.ndarray  # (K,)
    shift_m: np.ndarray  # (K, 2)

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """``U(t)`` (n, 2) at the times ``t_s``."""
        t = np.asarray(t_s, dtype=np.float64)
        return np.column_stack([np.interp(t, self.t_s, self.shift_m[:, c]) for c in range(2)])

    @property
    def largest_m(self) -> float:
        return float(np.max(np.linalg.norm(self.shift_m, axis=1))) if self.t_s.size else 0.0


@dataclass(frozen=True)
class Leg:
    """A straight run of the robot: from ``t0_s`` to ``t1_s`` along the horizontal unit ``direction``."""

    t0_s: float
    t1_s: float
    direction: np.ndarray  # (2,)


def robot_legs(sweeps: Sequence[Sweep], min_length_m: float) -> list[Leg]:
    """The horizontal sweeps of at least ``min_length_m``, merged over antennas where their times
    overlap in the same direction; each leg takes the direction of its longest sweep (the
    antennas ride one robot)."""
    runs = sorted(
        (s for s in sweeps if s.kind == "horizontal" and s.length_m >= min_length_m),
        key=lambda s: (s.t_start_s, s.t_end_s),
    )
    legs: list[Leg] = []
    longest: list[float] = []
    for s in runs:
        d = np.asarray(s.direction, dtype=np.float64)[:2]
        d = d / max(float(np.linalg.norm(d)), 1e-12)
        if legs and s.t_start_s < legs[-1].t1_s and float(d @ legs[-1].direction) > 0.9:
            last = legs[-1]
            direction = d if s.length_m > longest[-1] else last.direction
            legs[-1] = Leg(last.t0_s, max(last.t1_s, s.t_end_s), direction)
            longest[-1] = max(longest[-1], s.length_m)
        else:
            legs.append(Leg(float(s.t_start_s), float(s.t_end_s), d))
            longest.append(float(s.length_m))
    return legs


@dataclass(frozen=True)
class Sighting:
    """The reads of one reference tag during one leg, as the search needs them."""

    leg: int
    tag_m: np.ndarray  # (3,) surveyed
    t_s: np.ndarray  # (n,)
    xyz_m: np.ndarray  # (n, 3) reported antenna positions
    phase_rad: np.ndarray  # (n,) times the multiplier
    k_rad_m: np.ndarray  # (n,) times the multiplier
    w: np.ndarray  # (n,)
    cell: np.ndarray  # (n,) one unknown phase per value
    #: horizontal unit across the leg toward the tag (the boresight's side)
    across: np.ndarray  # (2,)

    @property
    def t_mid_s(self) -> float:
        return float(np.mean(self.t_s))


def sightings_of(
    tag_m: np.ndarray,
    t_s: np.ndarray,
    xyz_m: np.ndarray,
    boresight: np.ndarray,
    phase_rad: np.ndarray,
    k_rad_m: np.ndarray,
    w: np.ndarray,
    cell: np.ndarray,
    legs: Sequence[Leg],
    min_reads: int,
    max_reads: int,
) -> list[Sighting]:
    """One reference tag's sightings: its reads during each leg (at least ``min_reads``), at most
    ``max_reads`` of them spread evenly in time. ``phase_rad`` and ``k_rad_m`` come multiplied."""
    out: list[Sighting] = []
    for index, leg in enumerate(legs):
        mine = np.flatnonzero((t_s >= leg.t0_s) & (t_s <= leg.t1_s))
        if mine.size < min_reads:
            continue
        mine = mine[np.argsort(t_s[mine], kind="stable")]
        mine = mine[even_rows(mine.size, max_reads)]
        across = np.array([-leg.direction[1], leg.direction[0]])
        bore = boresight[mine, :2]
        bore = bore[np.isfinite(bore).all(axis=1)]
        side = float(bore.mean(axis=0) @ across) if bore.shape[0] else 0.0
        if side == 0.0:  # no boresight: the tag's side of the reported track
            side = float((tag_m[:2] - xyz_m[mine, :2].mean(axis=0)) @ across)
        across = across if side >= 0 else -across
        out.append(
            Sighting(
                index,
                np.asarray(tag_m, dtype=np.float64),
                t_s[mine],
                xyz_m[mine],
                phase_rad[mine],
                k_rad_m[mine],
                w[mine],
                cell[mine],
                across,
            )
        )
    return out


def _grid(lower: np.ndarray, upper: np.ndarray, step_m: np.ndarray) -> np.ndarray:
    axes = [np.arange(lo, hi + 0.5 * s, s) for lo, hi, s in zip(lower, upper, step_m, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)


def best_shift(
    sighting: Sighting,
    along: np.ndarray,
    model_m: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    step_m: np.ndarray,
) -> np.ndarray:
    """(T1) on a grid of ``(along, across)`` offsets in ``[lower, upper]`` added to the model's
    displacement ``model_m`` (n, 2) of each read, then once more at a quarter of the step around the
    best; returns the best offset (along, across) in metres."""
    frame = np.vstack([along, sighting.across])  # rows: the leg's along and across units
    shifted = sighting.xyz_m.copy()
    shifted[:, :2] += model_m

    def score(offsets: np.ndarray) -> np.ndarray:
        # moving every antenna by u is moving the tag by -u
        candidates = np.repeat(sighting.tag_m[None, :], offsets.shape[0], axis=0)
        candidates[:, :2] -= offsets @ frame
        return grouped_likelihood(
            candidates, shifted, sighting.phase_rad, sighting.k_rad_m, sighting.w, sighting.cell
        )

    coarse = _grid(lower, upper, step_m)
    best = coarse[int(np.argmax(score(coarse)))]
    fine = _grid(best - step_m, best + step_m, step_m / 4.0)
    return fine[int(np.argmax(score(fine)))]


def reported_path(sweeps: Sequence[Sweep], min_length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The robot's reported path as times and map (x, y) points: the ends of the horizontal sweeps
    of its most-swept antenna, in time order (the antennas ride one robot; between sweeps the path
    is taken straight, which (T2) does not mind: a turn's rotated step depends only on its ends)."""
    runs = [s for s in sweeps if s.kind == "horizontal" and s.length_m >= min_length_m]
    if not runs:
        return np.zeros(0), np.zeros((0, 2))
    swept: dict[tuple[str, int], float] = {}
    for s in runs:
        key = (s.reader_id or "", s.antenna_port)
        swept[key] = swept.get(key, 0.0) + s.length_m
    chosen = max(sorted(swept), key=lambda k: swept[k])
    mine = sorted(
        (s for s in runs if (s.reader_id or "", s.antenna_port) == chosen), key=lambda s: s.t_start_s
    )
    t = np.array([v for s in mine for v in (s.t_start_s, s.t_end_s)], dtype=np.float64)
    xy = np.array(
        [p for s in mine for p in (s.start_m[:2], (s.start_m + s.length_m * np.asarray(s.direction))[:2])],
        dtype=np.float64,
    )
    return t, xy


@dataclass(frozen=True)
class HeadingModel:
    """(T2)'s unknowns: the start offset ``a0`` (2), the odometry's scale error ``s`` and the heading
    error ``h`` at knots every ``knot_s`` (linear between them), packed as one vector."""

    grid_t_s: np.ndarray  # the integration grid
    grid_xy_m: np.ndarray  # the reported path on it
    knots_t_s: np.ndarray

    @property
    def n_params(self) -> int:
        return 3 + self.knots_t_s.size

    def shift(self, theta: np.ndarray) -> np.ndarray:
        """``U`` on the grid (n_grid, 2) for the parameters ``theta``::

        a_true(t) = a_rep(t0) + a0 + sum_j R(-h(t_j)) (a_rep(t_{j+1}) - a_rep(t_j)) / (1 + s)     (T2)
        U(t) = a_true(t) - a_rep(t)
        """
        a0, scale, h_knots = theta[:2], theta[2], theta[3:]
        mid = 0.5 * (self.grid_t_s[1:] + self.grid_t_s[:-1])
        h = np.interp(mid, self.knots_t_s, h_knots)
        step = np.diff(self.grid_xy_m, axis=0)
        c, s = np.cos(h), np.sin(h)
        turned = np.column_stack([c * step[:, 0] + s * step[:, 1], -s * step[:, 0] + c * step[:, 1]])
        true = self.grid_xy_m[0] + a0 + np.vstack([[0.0, 0.0], np.cumsum(turned, axis=0) / (1.0 + scale)])
        return true - self.grid_xy_m


def heading_model(path_t_s: np.ndarray, path_xy_m: np.ndarray, grid_s: float, knot_s: float) -> HeadingModel:
    """(T2) on a grid every ``grid_s`` over the reported path, heading knots every ``knot_s``."""
    t0, t1 = float(path_t_s[0]), float(path_t_s[-1])
    grid = np.unique(np.concatenate([np.arange(t0, t1, grid_s), path_t_s, [t1]]))
    xy = np.column_stack([np.interp(grid, path_t_s, path_xy_m[:, c]) for c in range(2)])
    n_knots = max(2, int(np.ceil((t1 - t0) / knot_s)) + 1)
    return HeadingModel(grid, xy, t0 + knot_s * np.arange(n_knots))


def fit_heading(
    model: HeadingModel,
    t_s: np.ndarray,
    observed_m: np.ndarray,
    along: np.ndarray,
    across: np.ndarray,
    sigma_m: tuple[float, float],
    prior: tuple[float, float, float, float, float],
    theta0: np.ndarray,
) -> np.ndarray:
    """The parameters of (T2) that fit the sightings' displacements ``observed_m`` (n, 2) at ``t_s``,
    each compared along and across its leg (``along``, ``across``: (n, 2) units) with sigmas
    ``sigma_m``, under Huber's loss (a sidelobe's sighting is an outlier, not a bend), and the priors'
    sigmas ``(a0 in m, s, h at the first knot in rad, h's rate in rad/s, h's second difference in
    rad)``; by ``scipy.optimize.least_squares``."""
    sig_a0, sig_s, sig_h0, sig_rate, sig_bend = prior
    knot_s = float(model.knots_t_s[1] - model.knots_t_s[0])

    def residuals(theta: np.ndarray) -> np.ndarray:
        miss = TrackCorrection(model.grid_t_s, model.shift(theta)).at(t_s) - observed_m
        h = theta[3:]
        return np.concatenate(
            [
                np.einsum("ij,ij->i", miss, along) / sigma_m[0],
                np.einsum("ij,ij->i", miss, across) / sigma_m[1],
                theta[:2] / sig_a0,
                [theta[2] / sig_s, h[0] / sig_h0],
                np.diff(h) / (sig_rate * knot_s),
                np.diff(h, 2) / sig_bend,
            ]
        )

    n_obs = 2 * t_s.size

    def loss(z: np.ndarray) -> np.ndarray:
        # Huber on the sightings' terms, plain squares on the priors'
        rho = np.empty((3, z.size))
        rho[0], rho[1], rho[2] = z, np.ones(z.size), np.zeros(z.size)
        k2 = HUBER_K**2
        big = np.flatnonzero(z[:n_obs] > k2)
        if big.size:
            r = np.sqrt(z[big])
            rho[0, big] = 2.0 * HUBER_K * r - k2
            rho[1, big] = HUBER_K / r
            rho[2, big] = -HUBER_K / (2.0 * z[big] * r)
        return rho

    return least_squares(residuals, theta0, loss=loss, method="trf").x


def _mad_sigma(r: np.ndarray, floor: float) -> float:
    return max(1.4826 * float(np.median(np.abs(r - np.median(r)))) if r.size else floor, floor)


def fit_track(
    sightings: Sequence[Sighting],
    legs: Sequence[Leg],
    sweeps: Sequence[Sweep],
    search: TrackSearch,
    *,
    min_range_m: float,
    max_range_m: float,
    knot_s: float,
    rate_sigma_rad_s: float,
) -> TrackCorrection:
    """Steps 1-3 of the module docstring: rounds of (T1) per sighting and the fit of (T2)."""
    path_t, path_xy = reported_path(sweeps, search.min_leg_m)
    if not sightings or path_t.size < 2:
        return TrackCorrection(np.zeros(0), np.zeros((0, 2)))
    model = heading_model(path_t, path_xy, search.grid_s, knot_s)
    prior = (
        search.start_sigma_m,
        search.scale_sigma,
        search.heading_sigma_rad,
        rate_sigma_rad_s,
        search.bend_sigma_rad,
    )
    floor_m = search.floor_m
    t_mid = np.array([s.t_mid_s for s in sightings])
    along = np.array([legs[s.leg].direction for s in sightings])
    across = np.array([s.across for s in sightings])
    theta = np.zeros(model.n_params)
    correction = TrackCorrection(np.zeros(0), np.zeros((0, 2)))
    observed = np.zeros((len(sightings), 2))
    # the first round's sightings come from the wide box: five floors until their scatter is known
    sigma = (5.0 * floor_m[0], 5.0 * floor_m[1])
    for round_ in range(search.rounds):
        for i, s in enumerate(sightings):
            u_model = correction.at(s.t_s) if correction.t_s.size else np.zeros((s.t_s.size, 2))
            if round_ == 0:
                heard = s.xyz_m[:, :2].mean(axis=0)
                along0 = float((s.tag_m[:2] - heard) @ along[i])
                reported_m = float((s.tag_m[:2] - heard) @ across[i])
                lower = np.array([along0 - search.first_along_m, reported_m - max_range_m])
                upper = np.array([along0 + search.first_along_m, reported_m - min_range_m])
            else:
                lower = np.array([-search.along_m, -search.across_m])
                upper = -lower
            offset = best_shift(s, along[i], u_model, lower, upper, np.asarray(search.step_m))
            observed[i] = u_model.mean(axis=0) + offset[0] * along[i] + offset[1] * across[i]
        theta = fit_heading(model, t_mid, observed, along, across, sigma, prior, theta)
        correction = TrackCorrection(model.grid_t_s, model.shift(theta))
        miss = correction.at(t_mid) - observed
        sigma = (
            _mad_sigma(np.einsum("ij,ij->i", miss, along), floor_m[0]),
            _mad_sigma(np.einsum("ij,ij->i", miss, across), floor_m[1]),
        )
    return correction


def corrected_groups(groups: Sequence[ReadGroup], correction: TrackCorrection) -> list[ReadGroup]:
    """``groups`` with every antenna position moved by ``U(t)`` of its read (boresights as they are)."""
    out = []
    for g in groups:
        if g.n == 0 or correction.t_s.size == 0:
            out.append(g)
            continue
        xyz = np.array(g.antenna_xyz_m, dtype=np.float64, copy=True)
        xyz[:, :2] += correction.at(g.t_s)
        out.append(replace(g, antenna_xyz_m=xyz))
    return out


def corrected_sweeps(sweeps: Sequence[Sweep], correction: TrackCorrection) -> tuple[Sweep, ...]:
    """Each sweep's ends moved by ``U`` at its start and end time (its direction and length follow)."""
    if correction.t_s.size == 0:
        return tuple(sweeps)
    out = []
    for s in sweeps:
        ends = np.array([s.start_m, s.start_m + s.length_m * np.asarray(s.direction)], dtype=np.float64)
        ends[:, :2] += correction.at(np.array([s.t_start_s, s.t_end_s]))
        span = ends[1] - ends[0]
        length = float(np.linalg.norm(span))
        direction = span / length if length > 0 else np.asarray(s.direction)
        out.append(replace(s, start_m=ends[0], direction=direction, length_m=length))
    return tuple(out)


def calibration_track(calibration: PassCalibration | None) -> TrackCorrection | None:
    """The track correction a pass calibration carries, or None."""
    if calibration is None or calibration.track_t_s is None or calibration.track_shift_m is None:
        return None
    return TrackCorrection(np.asarray(calibration.track_t_s), np.asarray(calibration.track_shift_m))


def corrected_pass(data: PassData) -> PassData:
    """``data`` with its groups and sweeps moved by its calibration's track correction, if any."""
    track = calibration_track(data.calibration)
    if track is None:
        return data
    return replace(
        data, groups=tuple(corrected_groups(data.groups, track)), sweeps=corrected_sweeps(data.sweeps, track)
    )
