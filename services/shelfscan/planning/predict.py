"""Per-slot predicted sigma of a rig over a site's slots: the expected bound, scaled by the efficiency.

For every leg of the route, the slots it passes (its ``aisle_id``, or all) stand for their tags
with the points of :mod:`shelfscan.planning.slots`, each at ``D`` dipole orientations; the
reference tags count toward the tags that share the reader's rounds. The information a leg gives a
point is :func:`shelfscan.planning.expected_crlb.expected_information`, over seeded hop
orders (each order's variance, the mean of those: an RMS over many passes) and summed over legs (each leg's offsets taken as its own: a conservative choice, since a
pass keeps one offset per antenna and channel throughout). A point whose expected reads fall below
``MIN_READS`` is taken as unread; a slot's predicted sigma per axis is

.. math:: \\hat\\sigma_k = \\eta\\,\\sqrt{\\overline{(J^{-1})_{kk}}},

the mean over its read points and orientations (what an RMS over its tags measures), ``eta`` the
efficiency factor (``shelfscan.planning.efficiency``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shelfscan.planning.expected_crlb import (
    Instants,
    Mount,
    Radio,
    dipole_axes,
    expected_information,
    leg_instants,
    leg_rounds,
    link_budget_dbm,
    powered,
    powered_per_round,
    round_channels,
)
from shelfscan.planning.slots import leg_frames, slot_points
from shelfscan.sim.crlb import axis_sigma_m
from shelfscan.sim.frequency import channel_table_hz
from shelfscan.sim.patterns import DIPOLE_PEAK_GAIN, dipole_gain

#: fewer expected reads than this and a tag is taken as unread: no method locates a tag from a
#: read or two (the hologram needs two reads sharing an antenna and channel)
MIN_READS = 3.0
DIPOLE_ORIENTATIONS = 4
SUBSTEPS = 4
#: hop orders averaged for a hopping plan (one for a fixed frequency)
HOP_DRAWS = 8
#: points per block of the information's vectorized sums (bounds their memory)
POINT_BLOCK = 48


@dataclass(frozen=True)
class Leg:
    start_xy_m: tuple[float, float]
    end_xy_m: tuple[float, float]
    aisle_id: str | None


@dataclass(frozen=True)
class Scan:
    """What a plan needs of a rig, as numbers."""

    mounts: tuple[Mount, ...]
    radio: Radio
    plan: str
    channel_dwell_s: float | None
    fixed_frequency_hz: float
    speed_m_s: float
    legs: tuple[Leg, ...]
    #: the reader reports theta or theta + pi per round: rounds are coherent only within themselves
    pi_ambiguity: bool = False


@dataclass(frozen=True)
class Site:
    """What a plan needs of a layout: slot boxes, aisles, tags per slot, reference tag positions."""

    slot_id: tuple[str, ...]
    aisle_id: tuple[str | None, ...]
    min_m: np.ndarray
    max_m: np.ndarray
    tags_per_slot: np.ndarray
    reference_xyz_m: np.ndarray


@dataclass(frozen=True)
class SlotBounds:
    """Per slot: its tag points ``(S, K, 3)``, per-point bound ``(S, K, 3)`` (RMS over dipole
    orientations that are read; inf: unread or unresolved), expected reads per tag ``(S, K)``."""

    points_m: np.ndarray
    bound_m: np.ndarray
    reads: np.ndarray

    def slot_bound_m(self) -> np.ndarray:
        """``(S, 3)`` RMS of the read points' bounds per axis; inf where a slot has no read point."""
        b2 = np.square(self.bound_m)
        finite = np.isfinite(b2).all(axis=2)
        n = finite.sum(axis=1)
        with np.errstate(invalid="ignore"):
            mean = np.where(finite[..., None], b2, 0.0).sum(axis=1) / np.maximum(n, 1)[:, None]
        return np.where(n[:, None] > 0, np.sqrt(mean), np.inf)

    def read_share(self) -> np.ndarray:
        """``(S,)`` share of a slot's points a pass is expected to read and resolve."""
        return np.isfinite(self.bound_m).all(axis=2).mean(axis=1)


def _slot_legs(site: Site, scan: Scan) -> np.ndarray:
    """Index of the leg each slot is planned from (nearest line among the legs that pass it; -1: none)."""
    starts = np.array([leg.start_xy_m for leg in scan.legs], float)
    ends = np.array([leg.end_xy_m for leg in scan.legs], float)
    direction, left = leg_frames(starts, ends)
    centre = 0.5 * (site.min_m + site.max_m)
    rel = centre[:, None, :2] - starts[None, :, :]
    lateral = np.abs(np.einsum("slj,lj->sl", rel, left[:, :2]))
    allowed = np.array(
        [[leg.aisle_id is None or leg.aisle_id == aisle for leg in scan.legs] for aisle in site.aisle_id],
        dtype=bool,
    ).reshape(len(site.slot_id), len(scan.legs))
    lateral = np.where(allowed, lateral, np.inf)
    best = np.argmin(lateral, axis=1) if scan.legs else np.zeros(len(site.slot_id), dtype=np.int64)
    return np.where(np.isfinite(lateral[np.arange(len(best)), best]), best, -1)


def _reach(points: np.ndarray, instants: Instants, n_rounds: int, scan: Scan) -> np.ndarray:
    """``(P, rounds)``: the round could power the point at all (its centre, the best dipole gain,
    the tag's threshold alone): an upper bound that spares the full link budget of hopeless pairs."""
    per_round = np.bincount(instants.round_index, minlength=n_rounds)
    centre = (
        np.column_stack(
            [
                np.bincount(instants.round_index, weights=instants.xyz_m[:, k], minlength=n_rounds)
                for k in range(3)
            ]
        )
        / np.maximum(per_round, 1)[:, None]
    )
    first = np.unique(instants.round_index, return_index=True)[1]
    rounds = Instants(
        xyz_m=centre,
        boresight=instants.boresight[first],
        mount=instants.mount[first],
        round_index=np.arange(n_rounds),
        frequency_hz=instants.frequency_hz[first],
        group=np.arange(n_rounds),
    )
    best = np.broadcast_to(np.array([1.0, 0.0, 0.0]), (points.shape[0], 1, 3))
    forward, _, u = link_budget_dbm(points, best, rounds, scan.mounts, scan.radio)
    # the dipole's peak gain instead of the one toward the antenna: 10 log10(1.643 / 2) at most
    head_room_db = 10.0 * np.log10(DIPOLE_PEAK_GAIN / 2.0) - 10.0 * np.log10(
        np.maximum(dipole_gain(np.broadcast_to(best, u.shape).reshape(-1, 3), u.reshape(-1, 3)), 1e-12) / 2.0
    ).reshape(u.shape[:2])
    return forward[:, 0, :] + head_room_db >= scan.radio.tag_sensitivity_dbm


def _leg_information(
    points: np.ndarray,
    dipoles: np.ndarray,
    counts: np.ndarray,
    instants: Instants,
    n_rounds: int,
    scan: Scan,
    along: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Information ``(P, D, 3, 3)`` and expected reads ``(P, D)`` of one leg's instants.

    Points are taken in blocks along the track (``along``: their coordinate along the leg), each
    block with only the rounds that could power one of its points, and one round either side
    (the reach is judged at a round's centre): a leg many times the beam's footprint costs about
    what its footprint does.
    """
    order = np.argsort(along, kind="stable")
    reach = _reach(points, instants, n_rounds, scan)
    blocks = []
    for b in range(0, points.shape[0], POINT_BLOCK):
        idx = order[b : b + POINT_BLOCK]
        hit = np.flatnonzero(reach[idx].any(axis=0))
        if hit.size == 0:
            continue
        keep = (instants.round_index >= hit[0] - 1) & (instants.round_index <= hit[-1] + 1)
        sub = Instants(*(getattr(instants, f)[keep] for f in Instants.__dataclass_fields__))
        forward, rssi, u = link_budget_dbm(points[idx], dipoles[idx], sub, scan.mounts, scan.radio)
        blocks.append((idx, sub, powered(forward, rssi, scan.radio), rssi, u))
    tags = np.zeros(n_rounds)
    for idx, sub, on, _, _ in blocks:
        tags += powered_per_round(on, counts[idx], sub.round_index, n_rounds, SUBSTEPS)
    info = np.zeros(points.shape[:1] + (dipoles.shape[1], 3, 3))
    reads = np.zeros(points.shape[:1] + (dipoles.shape[1],))
    for idx, sub, on, rssi, u in blocks:
        info[idx], reads[idx] = expected_information(on, rssi, u, sub, tags, scan.radio, SUBSTEPS)
    return info, reads


def expected_bounds(site: Site, scan: Scan, seed: int = 0) -> SlotBounds:
    """The expected Cramér-Rao bound at every slot's tag points (module docstring)."""
    n_slots = len(site.slot_id)
    slot_leg = _slot_legs(site, scan)
    starts = np.array([leg.start_xy_m for leg in scan.legs], float)
    ends = np.array([leg.end_xy_m for leg in scan.legs], float)
    direction, left = leg_frames(starts, ends)
    start3 = np.column_stack([starts, np.zeros(len(scan.legs))])
    use = np.maximum(slot_leg, 0)
    points, along = slot_points(site.min_m, site.max_m, start3[use], direction[use], left[use])
    k = points.shape[1]
    channels_hz = channel_table_hz(scan.plan, scan.fixed_frequency_hz)
    draws = 1 if channels_hz.shape[0] == 1 else HOP_DRAWS
    rng = np.random.default_rng([seed, 17])
    legs = [_leg_setup(li, leg, site, points, along, direction, k) for li, leg in enumerate(scan.legs)]
    variance = np.zeros((n_slots, k, DIPOLE_ORIENTATIONS, 3))
    reads = np.zeros((n_slots, k, DIPOLE_ORIENTATIONS))
    for _ in range(draws):
        info = np.zeros((n_slots, k, DIPOLE_ORIENTATIONS, 3, 3))
        for li, setup in enumerate(legs):
            if setup is None:
                continue
            seen, pts, dip, counts = setup
            length = float(np.linalg.norm(ends[li] - starts[li]))
            n_rounds = leg_rounds(length, scan.speed_m_s, scan.radio.antenna_dwell_s)
            channel = round_channels(
                n_rounds, scan.radio.antenna_dwell_s, scan.plan, scan.channel_dwell_s, rng
            )
            instants = leg_instants(
                starts[li],
                ends[li],
                scan.speed_m_s,
                scan.mounts,
                channel,
                channels_hz,
                scan.radio.antenna_dwell_s,
                SUBSTEPS,
                scan.pi_ambiguity,
            )
            j, r = _leg_information(
                pts, dip, counts, instants, n_rounds, scan, (pts[:, :2] - starts[li]) @ direction[li, :2]
            )
            n_own = seen.size * k
            info[seen] += j[:n_own].reshape(seen.size, k, DIPOLE_ORIENTATIONS, 3, 3)
            reads[seen] += r[:n_own].reshape(seen.size, k, DIPOLE_ORIENTATIONS) / draws
        # the error over many passes is the mean of each pass's variance, not the inverse of the mean information
        variance += np.square(axis_sigma_m(info)) / draws
    sigma = np.sqrt(variance)  # (S, K, D, 3)
    sigma = np.where((reads >= MIN_READS)[..., None], sigma, np.inf)
    # RMS over the orientations that are read; a point is unread when most of them are not
    read = np.isfinite(sigma).all(axis=-1)
    n_read = read.sum(axis=2)
    with np.errstate(invalid="ignore"):
        mean2 = (
            np.where(read[..., None], np.square(sigma), 0.0).sum(axis=2) / np.maximum(n_read, 1)[..., None]
        )
    bound = np.where((2 * n_read > DIPOLE_ORIENTATIONS)[..., None], np.sqrt(mean2), np.inf)
    return SlotBounds(points_m=points, bound_m=bound, reads=reads.mean(axis=2))


def _leg_setup(
    li: int, leg: Leg, site: Site, points: np.ndarray, along: np.ndarray, direction: np.ndarray, k: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The slots a leg passes, and the points it computes on: theirs, then the reference tags among them."""
    seen = np.flatnonzero(
        np.array([leg.aisle_id is None or a == leg.aisle_id for a in site.aisle_id], dtype=bool)
    )
    if seen.size == 0:
        return None
    pts = points[seen].reshape(-1, 3)
    dip = dipole_axes(np.repeat(along[seen], k, axis=0), DIPOLE_ORIENTATIONS)
    counts = np.repeat(site.tags_per_slot[seen] / k, k)
    if site.reference_xyz_m.shape[0]:
        lo = site.min_m[seen].min(axis=0) - 0.1
        hi = site.max_m[seen].max(axis=0) + 0.1
        ref = site.reference_xyz_m[
            np.all((site.reference_xyz_m >= lo) & (site.reference_xyz_m <= hi), axis=1)
        ]
        pts = np.vstack([pts, ref])
        dip = np.concatenate(
            [dip, dipole_axes(np.broadcast_to(direction[li], ref.shape), DIPOLE_ORIENTATIONS)]
        )
        counts = np.concatenate([counts, np.ones(ref.shape[0])])
    return seen, pts, dip, counts
