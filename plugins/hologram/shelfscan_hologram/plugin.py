"""The ``hologram`` localizer: the holographic grid-search baseline, as a shelfscan plugin."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from shelfscan.localize.api import LocalizationResult, NotLocated, PassCalibration, PassData, Progress

from . import __version__
from .locate import locate_tag
from .params import HologramParams


def phase_multiplier(data: PassData, params: HologramParams) -> int:
    """2 (doubled phases) where the pass has the reader's pi ambiguity, else 1 (``pi_ambiguity``).

    ``auto`` follows the core's pass calibration, which decides it for the whole pass from the
    reads' pi jumps and the reference tags' coherence (``shelfscan.localize.calibration``): its
    offsets are then known mod pi. One tag's reads are too few to decide it.
    """
    if params.pi_ambiguity != "auto":
        return 2 if params.pi_ambiguity == "on" else 1
    cal = data.calibration
    return 2 if cal is not None and cal.modulus_rad < 1.5 * np.pi else 1


def usable_calibration(data: PassData, params: HologramParams, multiplier: int) -> PassCalibration | None:
    """The pass calibration where ``use_calibration``, the reader hops and the phases know its modulus.

    Offsets known mod pi serve doubled phases only (``2 (theta + pi) = 2 theta mod 2 pi``). On one
    carrier the offsets are all gauge and a channel's group already spans the whole pass, so the
    calibration has nothing to add there.
    """
    cal = data.calibration
    if not params.use_calibration or cal is None or cal.source == "none" or cal.offset_rad.size == 0:
        return None
    if np.unique(np.rint(cal.frequency_hz / 1e3)).size < 2:
        return None
    return cal if multiplier * cal.modulus_rad > 1.5 * np.pi else None


class HologramLocalizer:
    """Per tag, the maximum of the coherent per-(antenna, channel) hologram over a search box.

    Where the core calibrated the pass, the reads of the cells it calibrated are summed coherently
    across channels instead (``use_calibration``; ``gather_reads``), on doubled phases where the
    reader has the pi ambiguity (``pi_ambiguity``). Both off: the plain Tagoram-style baseline.

    Tags are located independently (reference tags are not located); the core places items from
    their tags, without orientation. See ``likelihood`` for the model and ``shelfscan.localize.search_region`` for what
    is 2D and 3D.
    """

    name: ClassVar[str] = "hologram"
    version: ClassVar[str] = __version__
    Params: ClassVar[type[HologramParams]] = HologramParams
    #: the conformance scene it is checked on by default; on ``raster-arrays`` it locates every tag
    #: but, having no orientation, cannot put a box's centroid within tolerance from its faces' tags
    conformance_scene: ClassVar[str] = "stacked"
    #: last in auto: it takes any tag, and its sigma says how well it did
    auto_order: ClassVar[int] = 90
    auto_reason: ClassVar[str] = "any tag not yet located (the coherent hologram needs no unwrapping)"

    def accepts(self, data: PassData) -> frozenset[str]:
        """Every tag of the pass (reference tags excluded)."""
        return frozenset(data.epcs())

    def localize(
        self, data: PassData, params: HologramParams | None = None, progress: Progress | None = None
    ) -> LocalizationResult:
        params = params if params is not None else HologramParams()  # the core validated it
        result = LocalizationResult()
        epcs = data.epcs()
        by_epc: dict[str, list] = {epc: [] for epc in epcs}
        for group in data.groups:
            if group.epc in by_epc:
                by_epc[group.epc].append(group)
        multiplier = phase_multiplier(data, params)
        calibration = usable_calibration(data, params, multiplier)
        backs = () if params.behind_shelf_backs else tuple(s for s in data.surfaces if s.kind == "shelf_back")
        for done, epc in enumerate(epcs, start=1):
            outcome = locate_tag(
                epc,
                by_epc[epc],
                params,
                data.sweeps,
                multiplier=multiplier,
                calibration=calibration,
                shelf_backs=backs,
            )
            if isinstance(outcome, NotLocated):
                result.not_located.append(outcome)
            else:
                result.tags.append(outcome)
            if progress is not None:
                progress(done, len(epcs))
        return result  # the core places the items from their tags
