"""The contract between the core and a localization plugin.

A plugin is a class with three class attributes and one method::

    class MyLocalizer:
        name = "mine"                 # unique among installed plugins
        version = "1.0.0"
        Params = MyParams             # a pydantic model; its JSON schema is served by the API

        def localize(self, data: PassData, params: MyParams,
                     progress: Progress | None = None) -> LocalizationResult: ...

It is registered by its distribution under the entry-point group ``shelfscan.localizers``.
To take part in ``auto`` a plugin also declares ``auto_order`` (an int; ``auto`` runs plugins in
ascending order, each on the tags still not located) and ``accepts(data) -> frozenset[str]``, the
EPCs of ``data`` it can locate; a plugin without ``auto_order`` runs only when asked for by name.
An optional ``auto_reason`` (a string) says in words what ``accepts`` takes; the job's result
summary shows it per plugin. The core validates ``params`` against ``Params`` before ``localize``
is called and places the items a plugin says nothing about from their located tags, so a plugin
returns item estimates only for what tags cannot give (an orientation, and the posterior over the
orientations it weighed: ``ItemEstimate.orientation_candidates``).
Optionally it names the noiseless scene the conformance suite should check it on
(``conformance_scene = "stacked" | "single" | "raster-arrays"``, default ``stacked``; see
``shelfscan.localize.conformance``).
The core hands it one pass as numpy arrays (:class:`PassData`) and stores what it returns; a plugin
never touches the database. Everything here is in the site frame ``map``, SI units.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel

ENTRY_POINT_GROUP = "shelfscan.localizers"

Quality = Literal["good", "fair", "poor"]
SweepKind = Literal["horizontal", "vertical", "oblique"]

#: ``progress(done, total)`` - called by a plugin as it works through tags or items.
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class ReadGroup:
    """All reads of one tag through one antenna of one reader, sorted by time.

    Every array has length ``n`` (``antenna_xyz_m`` and ``boresight_xyz`` are ``(n, 3)``).
    ``boresight_xyz`` rows are unit vectors, or NaN where the source had no boresight (CSV without
    ``antenna_b*``). ``channel_index`` is -1 where the reader did not report it; ``doppler_hz`` NaN.
    """

    epc: str
    antenna_port: int
    reader_id: str | None
    t_s: np.ndarray
    antenna_xyz_m: np.ndarray
    boresight_xyz: np.ndarray
    phase_rad: np.ndarray
    rssi_dbm: np.ndarray
    frequency_hz: np.ndarray
    channel_index: np.ndarray
    doppler_hz: np.ndarray

    @property
    def n(self) -> int:
        return int(self.t_s.shape[0])

    def take(self, index: np.ndarray) -> ReadGroup:
        """The reads selected by a boolean mask or integer index, as a new group."""
        return ReadGroup(
            epc=self.epc,
            antenna_port=self.antenna_port,
            reader_id=self.reader_id,
            t_s=self.t_s[index],
            antenna_xyz_m=self.antenna_xyz_m[index],
            boresight_xyz=self.boresight_xyz[index],
            phase_rad=self.phase_rad[index],
            rssi_dbm=self.rssi_dbm[index],
            frequency_hz=self.frequency_hz[index],
            channel_index=self.channel_index[index],
            doppler_hz=self.doppler_hz[index],
        )


@dataclass(frozen=True)
class Sweep:
    """A straight run of one antenna's trajectory, found by the core from the antenna positions.

    The antenna moves from ``start_m`` along the unit vector ``direction`` for ``length_m`` metres
    between ``t_start_s`` and ``t_end_s``. ``up`` is the unit vector perpendicular to ``direction``
    that is closest to map ``+z`` (for a vertical sweep: the horizontal unit vector perpendicular to
    both ``direction`` and the antenna boresight, so that ``up x direction`` points along the
    boresight side). ``boresight`` is the mean antenna boresight over the sweep, or NaN if unknown.
    ``kind`` is ``vertical`` when the direction is within 20 degrees of map z, ``horizontal`` when
    within 20 degrees of the horizontal plane, else ``oblique``.
    """

    sweep_id: int
    antenna_port: int
    reader_id: str | None
    t_start_s: float
    t_end_s: float
    start_m: np.ndarray
    direction: np.ndarray
    length_m: float
    up: np.ndarray
    boresight: np.ndarray
    kind: SweepKind
    #: RMS distance (m) of the antenna positions from the fitted line: how straight the run was.
    rms_offset_m: float

    def along_m(self, xyz_m: np.ndarray) -> np.ndarray:
        """Coordinate of each point along the sweep line, measured from ``start_m``."""
        return (np.asarray(xyz_m) - self.start_m) @ self.direction

    def contains_time(self, t_s: np.ndarray) -> np.ndarray:
        return (np.asarray(t_s) >= self.t_start_s) & (np.asarray(t_s) <= self.t_end_s)


@dataclass(frozen=True)
class TagLayout:
    """A tag's place on its item (formats.md section 3), in the item's own frame."""

    epc: str
    item_id: str
    offset_m: np.ndarray
    axis: np.ndarray | None
    array: str | None
    index: int | None


@dataclass(frozen=True)
class ItemLayout:
    item_id: str
    sku: str | None
    slot_id: str | None
    dims_m: np.ndarray | None
    tags: tuple[TagLayout, ...]

    @property
    def has_arrays(self) -> bool:
        return any(t.array is not None for t in self.tags)


@dataclass(frozen=True)
class ReferenceTag:
    epc: str
    position_m: np.ndarray


@dataclass(frozen=True)
class SlotBox:
    """A slot of the site's layout (formats.md section 3): an axis-aligned box in ``map``."""

    slot_id: str
    aisle_id: str | None
    min_m: np.ndarray
    max_m: np.ndarray

    def contains(self, xyz_m: np.ndarray) -> np.ndarray:
        p = np.asarray(xyz_m, dtype=float)
        return np.all((p >= self.min_m) & (p <= self.max_m), axis=-1)


SurfaceKind = Literal["shelf_back", "floor", "wall", "ceiling", "other"]


@dataclass(frozen=True)
class Surface:
    """A reflecting plane the site surveyed (layout.json ``surfaces``): a shelf back, the floor.

    The plane holds ``point_m`` and has unit ``normal_xyz`` pointing toward the aisle (the side
    the antennas are on). ``min_m``/``max_m`` bound its extent in ``map`` where the layout gives
    them (NaN where unbounded). ``reflection`` is the surveyed amplitude reflection coefficient
    where known (e.g. -0.9 for bare steel), else NaN: a plugin fits it.
    """

    surface_id: str
    kind: SurfaceKind
    point_m: np.ndarray
    normal_xyz: np.ndarray
    min_m: np.ndarray
    max_m: np.ndarray
    reflection: float = float("nan")

    def image_of(self, xyz_m: np.ndarray) -> np.ndarray:
        """The mirror image of points in the plane: ``p - 2 ((p - q) . n) n``."""
        p = np.asarray(xyz_m, dtype=float)
        return p - 2.0 * ((p - self.point_m) @ self.normal_xyz)[..., None] * self.normal_xyz


CalibrationSource = Literal["reference_tags", "self", "prior", "none"]


@dataclass(frozen=True)
class PassCalibration:
    """The reader's phase offset per (reader, antenna, channel) for one pass, as the core estimated it.

    A read's phase is modelled as (formats.md section 1; sim: docs/simulator.md)::

        phase_rad = (4 pi f d / c + theta_R(reader, antenna, channel) + theta_T(tag) + n) mod 2 pi

    (mod pi where the reader reports a pi ambiguity). Row ``i`` gives ``theta_R`` as
    ``offset_rad[i]`` with one-sigma ``sigma_rad[i]`` for ``reader_id[i]`` (``""`` for none),
    ``antenna_port[i]`` and carrier ``frequency_hz[i]``. Offsets are defined up to one constant per
    (reader, antenna): a plugin must keep one unknown phase per tag and antenna. ``source`` says where
    they came from; ``source == "none"`` means no usable calibration (arrays empty). Made by
    :func:`shelfscan.localize.calibration.calibrate`.
    """

    reader_id: np.ndarray
    antenna_port: np.ndarray
    frequency_hz: np.ndarray
    offset_rad: np.ndarray
    sigma_rad: np.ndarray
    source: CalibrationSource = "none"
    #: reference tags left out as outliers (moved since the survey)
    outlier_reference_epcs: tuple[str, ...] = ()
    #: the offsets are known modulo this: ``2 pi``, or ``pi`` where the pass has the pi ambiguity
    #: (the core then solved on doubled phases; a plugin must double its phases to use them)
    modulus_rad: float = 2.0 * np.pi
    #: per row: RMS wrapped residual (rad) of the calibrating tags' reads on that cell, NaN if none
    residual_rad: np.ndarray | None = None
    #: per row: where that row came from ("reference_tags", "self" or "prior")
    row_source: np.ndarray | None = None
    #: what a user should know (an antenna whose offsets jumped since the prior pass)
    warnings: tuple[str, ...] = ()
    #: the pass these offsets were estimated on, where known (a prior loaded from storage)
    pass_id: str | None = None
    #: largest drift of the reported track from the true one that the reference-tag fit solved (m)
    track_drift_m: float | None = None
    #: the core's correction of the reported track, metres of odometry drift measured on the
    #: reference tags (``shelfscan.localize.track_correction``): ``U(t)`` (map x, y) at the knot
    #: times ``track_t_s``, linear between them; None when the track was taken as reported. The
    #: core has already moved every antenna position a plugin sees by it.
    track_t_s: np.ndarray | None = None
    track_shift_m: np.ndarray | None = None

    def offsets_for(self, group: ReadGroup) -> tuple[np.ndarray, np.ndarray]:
        """``(offset_rad, sigma_rad)`` per read of ``group``; NaN where this calibration has no row."""
        out = np.full(group.n, np.nan)
        sig = np.full(group.n, np.nan)
        rows = np.flatnonzero(
            (self.reader_id == (group.reader_id or "")) & (self.antenna_port == group.antenna_port)
        )
        if rows.size == 0 or group.n == 0:
            return out, sig
        f_khz = np.rint(self.frequency_hz[rows] / 1e3)
        order = np.argsort(f_khz)
        f_sorted = f_khz[order]
        want = np.rint(group.frequency_hz / 1e3)
        pos = np.clip(np.searchsorted(f_sorted, want), 0, f_sorted.size - 1)
        hit = f_sorted[pos] == want
        out[hit] = self.offset_rad[rows[order[pos[hit]]]]
        sig[hit] = self.sigma_rad[rows[order[pos[hit]]]]
        return out, sig


@dataclass(frozen=True)
class PassData:
    """One pass, ready for a localizer.

    ``groups`` holds every (tag, reader, antenna) read group of the pass that the plugin is asked
    to locate, plus those of reference tags. ``items`` holds the layout of the items whose tags
    were read; ``tag_items`` maps each such EPC to its item id. EPCs that are not in the layout
    appear in ``groups`` but not in ``tag_items``: a plugin may locate them as bare tags.

    Site geometry: ``slots`` are the layout's slots near the pass (for priors and slot
    probabilities), ``surfaces`` the reflecting planes the layout surveys (empty where it has none).
    ``calibration`` is the core's per-pass reader phase calibration, or None where none was made.
    ``robot_id`` is the pass's robot, which with a read's reader id identifies a reader.

    Ingest guarantees every read's ``phase_rad`` is finite in ``[0, 2 pi)``, ``frequency_hz`` is
    finite and positive and the antenna position is finite: a plugin needs no NaN filter of its own.
    """

    pass_id: str
    groups: tuple[ReadGroup, ...]
    sweeps: tuple[Sweep, ...]
    items: Mapping[str, ItemLayout]
    tag_items: Mapping[str, str]
    reference_tags: tuple[ReferenceTag, ...] = ()
    slots: tuple[SlotBox, ...] = ()
    surfaces: tuple[Surface, ...] = ()
    calibration: PassCalibration | None = None
    robot_id: str | None = None

    def epcs(self) -> list[str]:
        """EPCs with reads, sorted, reference tags excluded."""
        ref = {r.epc for r in self.reference_tags}
        return sorted({g.epc for g in self.groups} - ref)

    def groups_of(self, epc: str) -> list[ReadGroup]:
        return [g for g in self.groups if g.epc == epc]

    def sweeps_of(self, antenna_port: int, reader_id: str | None = None) -> list[Sweep]:
        return [s for s in self.sweeps if s.antenna_port == antenna_port and s.reader_id == reader_id]


@dataclass(frozen=True)
class Orientation:
    """Item orientation as in formats.md section 4; the quaternion is authoritative."""

    quaternion_xyzw: np.ndarray
    yaw_rad: float
    up_axis: str


@dataclass(frozen=True)
class OrientationCandidate:
    """One orientation a method weighed for an item, with its posterior probability given the pass."""

    orientation: Orientation
    probability: float


@dataclass(frozen=True)
class TagEstimate:
    epc: str
    position_m: np.ndarray
    sigma_m: np.ndarray
    quality: Quality
    reads_used: int = 0
    #: full 3x3 position covariance in ``map`` (m^2) where the method has one; ``sigma_m`` is its
    #: diagonal's square root
    covariance_m2: np.ndarray | None = None


@dataclass(frozen=True)
class ItemEstimate:
    item_id: str
    position_m: np.ndarray
    sigma_m: np.ndarray
    quality: Quality
    orientation: Orientation | None = None
    #: P(item stands in slot | this pass's reads) for each candidate slot id, computed with a
    #: uniform prior over the candidates (the core applies the site's misplacement prior and fuses
    #: passes); the remainder ``1 - sum`` is the probability it stands in none of them. None: the
    #: core derives it from the position and covariance (or sigma).
    slot_probabilities: Mapping[str, float] | None = None
    covariance_m2: np.ndarray | None = None
    #: The orientations the method compared (e.g. 3dloc's flip states), most probable first, with
    #: P(orientation | this pass's reads); they sum to at most 1. Where the most probable is not
    #: sure enough for the method, ``orientation`` is None and these say what it could be: the
    #: orientation is ambiguous. Empty: the method gives no such posterior.
    orientation_candidates: tuple[OrientationCandidate, ...] = ()


@dataclass(frozen=True)
class NotLocated:
    """An honest "could not locate": which tag or item, and why, in words a user can act on."""

    key: str
    reason: str
    kind: Literal["tag", "item"] = "tag"


@dataclass
class LocalizationResult:
    tags: list[TagEstimate] = field(default_factory=list)
    items: list[ItemEstimate] = field(default_factory=list)
    not_located: list[NotLocated] = field(default_factory=list)


@runtime_checkable
class Localizer(Protocol):
    name: ClassVar[str]
    version: ClassVar[str]
    Params: ClassVar[type[BaseModel]]

    def localize(
        self, data: PassData, params: BaseModel, progress: Progress | None = None
    ) -> LocalizationResult: ...


@runtime_checkable
class AutoLocalizer(Localizer, Protocol):
    """A localizer that takes part in ``auto``: it says where in the chain and which tags it takes."""

    auto_order: ClassVar[int]

    def accepts(self, data: PassData) -> frozenset[str]: ...


def empty_group(epc: str, antenna_port: int = 1) -> ReadGroup:
    """A group with no reads, for tests of degenerate input."""
    z = np.zeros(0)
    return ReadGroup(
        epc=epc,
        antenna_port=antenna_port,
        reader_id=None,
        t_s=z,
        antenna_xyz_m=np.zeros((0, 3)),
        boresight_xyz=np.zeros((0, 3)),
        phase_rad=z,
        rssi_dbm=z,
        frequency_hz=z,
        channel_index=np.zeros(0, dtype=np.int64),
        doppler_hz=z,
    )


def as_groups(groups: Sequence[ReadGroup]) -> tuple[ReadGroup, ...]:
    return tuple(sorted(groups, key=lambda g: (g.epc, g.reader_id or "", g.antenna_port)))
