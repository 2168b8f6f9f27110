"""``shelfscan plan``: per slot, the sigma a rig can expect and whether a misplacement would be caught,
and the speed or extra antenna height that would make every slot decidable.

Service functions on validated specs (``shelfscan.planning.rig``, ``shelfscan.sites.layout``);
they read no database and print nothing. The CLI renders what :func:`plan_site` returns.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from shelfscan.planning.decide import DETECT_AT, detection_probability, site_volume_m3, standard_draws
from shelfscan.planning.efficiency import Efficiency, efficiency_for
from shelfscan.planning.inputs import scan_from_rig, site_from_layout
from shelfscan.planning.predict import Scan, Site, expected_bounds
from shelfscan.planning.rig import AntennaSpec, RigSpec
from shelfscan.planning.slots import neighbours
from shelfscan.sites.layout import LayoutSpec

#: speeds tried, as multiples of the rig's: slower first (more reads), then faster (under the pi
#: ambiguity each round is its own group and a faster round sweeps a longer aperture)
SPEED_FACTORS = (0.75, 0.5, 0.35, 0.25, 1.5, 2.0)
#: heights (m) tried for one added antenna, a copy of the highest mount at another height
HEIGHT_GRID_M = tuple(round(0.3 + 0.3 * i, 2) for i in range(8))
#: an added antenna this close to an existing one's height is no new height
MIN_HEIGHT_STEP_M = 0.15


@dataclass(frozen=True)
class SlotPlan:
    slot_id: str
    aisle_id: str | None
    sigma_m: tuple[float, float, float]  #: predicted, efficiency included (inf: not read)
    bound_m: tuple[float, float, float]  #: the expected Cramér-Rao bound alone
    reads_per_tag: float
    read_share: float
    #: (neighbour slot_id, chance a misplacement there of an item assigned here is flagged)
    neighbours: tuple[tuple[str, float], ...]
    #: chance an item standing in its own slot is flagged all the same
    false_flag: float
    decidable: bool


@dataclass(frozen=True)
class SitePlan:
    slots: tuple[SlotPlan, ...]
    efficiency: Efficiency

    @property
    def undecidable(self) -> list[str]:
        return [s.slot_id for s in self.slots if not s.decidable]


def _plan(site: Site, scan: Scan, eta: float) -> tuple[list[SlotPlan], np.ndarray]:
    bounds = expected_bounds(site, scan)
    slot_bound = bounds.slot_bound_m()
    share = bounds.read_share()
    point_sigma = eta * bounds.bound_m  # (S, K, 3)
    groups = np.array([a or "" for a in site.aisle_id], dtype=object)
    near = neighbours(site.min_m, site.max_m, groups)
    volume = site_volume_m3(site.min_m, site.max_m) if len(site.slot_id) else 0.0
    z = standard_draws()
    # detect[n][s]: an item assigned to s standing in n is flagged
    detect: dict[tuple[int, int], float] = {}
    false_flag = np.ones(len(site.slot_id))
    for n in range(len(site.slot_id)):
        aisle = np.flatnonzero(groups == groups[n])
        p = detection_probability(
            bounds.points_m[n], point_sigma[n], site.min_m[aisle], site.max_m[aisle], volume, z
        )
        where = {int(a): i for i, a in enumerate(aisle)}
        false_flag[n] = float(p[where[n]])
        for s in near[n]:
            detect[(n, int(s))] = float(p[where[int(s)]])
    out = []
    decidable = np.zeros(len(site.slot_id), dtype=bool)
    for s in range(len(site.slot_id)):
        checks = tuple((site.slot_id[int(n)], detect[(int(n), s)]) for n in near[s])
        seen = bool(share[s] > 0.5)
        decidable[s] = seen and false_flag[s] <= 1.0 - DETECT_AT and all(p >= DETECT_AT for _, p in checks)
        out.append(
            SlotPlan(
                slot_id=site.slot_id[s],
                aisle_id=site.aisle_id[s],
                sigma_m=tuple(float(v) for v in eta * slot_bound[s]),  # type: ignore[arg-type]
                bound_m=tuple(float(v) for v in slot_bound[s]),  # type: ignore[arg-type]
                reads_per_tag=float(bounds.reads[s].mean()),
                read_share=float(share[s]),
                neighbours=checks,
                false_flag=float(false_flag[s]),
                decidable=bool(decidable[s]),
            )
        )
    return out, decidable


def plan_site(layout: LayoutSpec, rig: RigSpec, efficiency: float | None = None) -> SitePlan:
    """Predicted sigma and decidability of every slot of ``layout`` under ``rig``."""
    eff = efficiency_for(rig.frequency_plan.plan, efficiency)
    slots, _ = _plan(site_from_layout(layout), scan_from_rig(rig), eff.factor)
    return SitePlan(tuple(slots), eff)


def with_speed(rig: RigSpec, speed_m_s: float) -> RigSpec:
    return rig.model_copy(update={"robot": rig.robot.model_copy(update={"speed_m_s": speed_m_s})})


def with_added_antenna(rig: RigSpec, height_m: float) -> RigSpec:
    """The rig with one more antenna: the highest mount's copy at ``height_m``, on the next free port."""
    top = max(rig.antennas, key=lambda a: a.offset_m[2])
    port = max(a.port for a in rig.antennas) + 1
    added = AntennaSpec(
        port=port,
        offset_m=(top.offset_m[0], top.offset_m[1], height_m),
        boresight=top.boresight,
        gain_dbi=top.gain_dbi,
        beamwidth_deg=top.beamwidth_deg,
        front_to_back_db=top.front_to_back_db,
    )
    return rig.model_copy(update={"antennas": [*rig.antennas, added]})


@dataclass(frozen=True)
class Suggestion:
    kind: str  #: "speed" | "antenna_height"
    value: float | None  #: the first value that makes every slot decidable, None: none on the grid
    tried: tuple[float, ...]


def suggest(
    layout: LayoutSpec, rig: RigSpec, plan: SitePlan, progress: Callable[[str], None] | None = None
) -> list[Suggestion]:
    """The first slower speed, and the first added antenna height, that leave no slot undecidable.

    Speeds: the rig's times ``SPEED_FACTORS``, in that order. Heights: ``HEIGHT_GRID_M`` away
    from the existing mounts, nearest first to the mean height of the undecidable slots (where the
    antenna is missing). Both on the plan's efficiency factor.
    """
    if not plan.undecidable:
        return []
    site = site_from_layout(layout)
    eta = plan.efficiency.factor
    speeds = tuple(round(rig.robot.speed_m_s * f, 3) for f in SPEED_FACTORS)
    found_speed = None
    say = progress or (lambda _message: None)
    for v in speeds:
        say(f"plan: trying {v:g} m/s")
        _, ok = _plan(site, scan_from_rig(with_speed(rig, v)), eta)
        if ok.all():
            found_speed = v
            break
    index = {s: i for i, s in enumerate(site.slot_id)}
    bad = [index[s] for s in plan.undecidable]
    target_z = float(np.mean(0.5 * (site.min_m[bad, 2] + site.max_m[bad, 2])))
    existing = [a.offset_m[2] for a in rig.antennas]
    heights = tuple(
        sorted(
            (h for h in HEIGHT_GRID_M if all(abs(h - e) >= MIN_HEIGHT_STEP_M for e in existing)),
            key=lambda h: (abs(h - target_z), h),
        )
    )
    found_height = None
    for h in heights:
        say(f"plan: trying an added antenna at {h:g} m")
        _, ok = _plan(site, scan_from_rig(with_added_antenna(rig, h)), eta)
        if ok.all():
            found_height = h
            break
    return [Suggestion("speed", found_speed, speeds), Suggestion("antenna_height", found_height, heights)]


def plan_document(layout: LayoutSpec, rig: RigSpec, plan: SitePlan, suggestions: list[Suggestion]) -> dict:
    """The JSON ``shelfscan plan --json`` prints (docs/cli.md)."""

    def num(v: float) -> float | None:
        return None if not np.isfinite(v) else round(float(v), 4)

    return {
        "site_id": layout.site_id,
        "rig_id": rig.rig_id,
        "speed_m_s": rig.robot.speed_m_s,
        "frequency_plan": rig.frequency_plan.plan,
        "efficiency": {"factor": plan.efficiency.factor, **plan.efficiency.source},
        "slots": [
            {
                "slot_id": s.slot_id,
                "aisle_id": s.aisle_id,
                "sigma_m": [num(v) for v in s.sigma_m],
                "crlb_m": [num(v) for v in s.bound_m],
                "reads_per_tag": round(s.reads_per_tag, 1),
                "read_share": round(s.read_share, 3),
                "neighbours": [{"slot_id": n, "detection_probability": round(p, 3)} for n, p in s.neighbours],
                "false_flag_probability": round(s.false_flag, 3),
                "decidable": s.decidable,
            }
            for s in plan.slots
        ],
        "summary": {
            "slots": len(plan.slots),
            "decidable": len(plan.slots) - len(plan.undecidable),
            "undecidable": plan.undecidable,
        },
        "suggestions": [dataclasses.asdict(s) | {"tried": list(s.tried)} for s in suggestions],
    }
