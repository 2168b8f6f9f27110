"""Coverage of a pass: decided from its reads and the layout, stored per slot, listed per pass,
slot and night; and what it makes of an item whose tags were not read.

The localize flow stores a pass's coverage in the transaction that stores its estimates;
``shelfscan coverage compute`` (and ``POST /v1/passes/{id}/coverage``) does it for a pass stored
before, from its raw reads while retention has kept them.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import UTC
from typing import Any

import numpy as np
from sqlalchemy import delete, func, insert, select
from sqlalchemy.orm import Session

from shelfscan.config import Settings
from shelfscan.coverage import geometry
from shelfscan.coverage.models import SlotCoverage
from shelfscan.errors import InputError, NotFoundError
from shelfscan.passes.models import Pass
from shelfscan.passes.reads import STREAM_BLOCKS, block_index, epc_names, iter_reads
from shelfscan.passes.table import ReadTable
from shelfscan.sites.models import SLOT_BOX_COLUMNS, Item, ReferenceTag, Site, Slot, Surface, Tag

#: Item coverage states (beside the slot decision's in_place / misplaced / uncertain).
READ = "read"
UNREAD = "unread"
MISSING = "missing"
NOT_COVERED = "not_covered"
#: the pass (or night) has no coverage record for the item's slot
UNKNOWN = "unknown"
#: keys per ``IN (...)`` list: below SQLite's bound-parameter limit
_IN_BATCH = 5_000
#: Surface kinds that stop UHF: metal shelf backs and walls (a floor is never between).
OPAQUE_KINDS = ("shelf_back", "wall")


@dataclass(frozen=True)
class SiteGeometry:
    """The slots (rows in ``slot_pk`` order) and what the decision needs about them."""

    slot_pk: np.ndarray
    slot_id: list[str]
    min_m: np.ndarray
    max_m: np.ndarray
    #: per slot row: the EPCs of the tags of the items assigned to it
    own_epcs: list[list[str]]
    reference_epc: list[str]
    reference_xyz_m: np.ndarray
    occluders: geometry.Occluders


def _site_pks(session: Session, stored: Pass) -> list[int] | None:
    """The pass's site, when it names one the layout has; else None: every site."""
    if stored.site_id is None:
        return None
    pk = session.scalar(select(Site.id).where(Site.site_id == stored.site_id))
    return None if pk is None else [pk]


def load_site_geometry(session: Session, site_pks: list[int] | None = None) -> SiteGeometry:
    """Slots, their items' tags, reference tags and opaque surfaces (of ``site_pks``, or all)."""

    def of_sites(model: Any) -> list[Any]:
        return [] if site_pks is None else [model.site_pk.in_(site_pks)]

    slots = session.execute(
        select(
            Slot.id,
            Slot.slot_id,
            *SLOT_BOX_COLUMNS,
        )
        .where(*of_sites(Slot))
        .order_by(Slot.id)
    ).all()
    boxes = np.array([r[2:8] for r in slots], dtype=float).reshape(-1, 6)
    row_of = {r[0]: i for i, r in enumerate(slots)}
    own: list[list[str]] = [[] for _ in slots]
    for epc, slot_pk in session.execute(
        select(Tag.epc, Item.slot_pk)
        .join(Item, Item.id == Tag.item_pk)
        .where(Item.slot_pk.is_not(None), *of_sites(Item))
        .order_by(Tag.epc)
    ):
        if slot_pk in row_of:
            own[row_of[slot_pk]].append(epc)
    refs = session.execute(
        select(ReferenceTag.epc, ReferenceTag.x_m, ReferenceTag.y_m, ReferenceTag.z_m)
        .where(*of_sites(ReferenceTag))
        .order_by(ReferenceTag.epc)
    ).all()
    planes = session.scalars(select(Surface).where(Surface.kind.in_(OPAQUE_KINDS), *of_sites(Surface))).all()

    def bound(values: Iterable[float | None]) -> list[float]:
        return [np.nan if v is None else float(v) for v in values]

    occluders = geometry.Occluders(
        np.array([[p.point_x_m, p.point_y_m, p.point_z_m] for p in planes], dtype=float).reshape(-1, 3),
        np.array([[p.normal_x, p.normal_y, p.normal_z] for p in planes], dtype=float).reshape(-1, 3),
        np.array([bound((p.min_x_m, p.min_y_m, p.min_z_m)) for p in planes], dtype=float).reshape(-1, 3),
        np.array([bound((p.max_x_m, p.max_y_m, p.max_z_m)) for p in planes], dtype=float).reshape(-1, 3),
    )
    return SiteGeometry(
        slot_pk=np.array([r[0] for r in slots], dtype=np.int64),
        slot_id=[r[1] for r in slots],
        min_m=boxes[:, :3],
        max_m=boxes[:, 3:],
        own_epcs=own,
        reference_epc=[r[0] for r in refs],
        reference_xyz_m=np.array([r[1:4] for r in refs], dtype=float).reshape(-1, 3),
        occluders=occluders,
    )


def decide(site: SiteGeometry, reads: ReadTable, settings: Settings) -> list[dict[str, Any]]:
    """One coverage record per slot of ``site`` from a pass's ``reads`` (:func:`decide_from` of
    their merged antenna poses and their reads per EPC)."""
    xyz = np.column_stack([reads["antenna_x_m"], reads["antenna_y_m"], reads["antenna_z_m"]])
    bore = np.column_stack([reads["boresight_x"], reads["boresight_y"], reads["boresight_z"]])
    poses, boresights = geometry.thin_poses(xyz, bore)
    # a Counter over the EPC objects: no fixed-width string copy of 10^7 EPCs
    reads_of = Counter(np.asarray(reads["epc"], dtype=object).tolist())
    return decide_from(site, poses, boresights, reads_of, settings)


def streamed_inputs(
    session: Session, pass_pk: int, blocks: int = STREAM_BLOCKS
) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """What :func:`decide_from` needs of a stored pass, a chunk of its reads at a time: the merged
    antenna poses (each chunk's keys merged into the pass's) and the reads per EPC (from the
    blocks' keys). Holds a chunk of reads and the pass's distinct poses, never all its reads."""
    connection = session.connection()
    key_xyz, key_bore = np.zeros(0, np.int64), np.zeros(0, np.int64)
    for raw, _ in iter_reads(connection, pass_pk, blocks=blocks):
        xyz = np.column_stack([raw["antenna_x_m"], raw["antenna_y_m"], raw["antenna_z_m"]])
        bore = np.column_stack([raw["boresight_x"], raw["boresight_y"], raw["boresight_z"]])
        part_xyz, part_bore = geometry.pose_keys(xyz, bore)
        key_xyz, key_bore = geometry.merge_keys(
            np.concatenate([key_xyz, part_xyz]), np.concatenate([key_bore, part_bore])
        )
    pks, counts = block_index(connection, pass_pk).reads_per_epc_pk()
    names = epc_names(connection, pks.tolist())
    poses, boresights = geometry.poses_of_keys(key_xyz, key_bore)
    return poses, boresights, {names[int(pk)]: int(n) for pk, n in zip(pks, counts, strict=True)}


def decide_from(
    site: SiteGeometry,
    poses: np.ndarray,
    boresights: np.ndarray,
    reads_of: Mapping[str, int],
    settings: Settings,
) -> list[dict[str, Any]]:
    """One coverage record per slot of ``site`` from a pass's merged antenna poses
    (:func:`geometry.thin_poses`) and its reads per EPC: the geometric decision
    (:func:`geometry.slot_geometry`), the reads of the slot's tags, and the cross-check by its
    neighbour slots' and reference tags' reads."""
    n = len(site.slot_id)
    centre = 0.5 * (site.min_m + site.max_m)
    seen = geometry.slot_geometry(
        poses,
        boresights,
        centre,
        settings.coverage_range_m,
        np.radians(settings.coverage_beam_half_width_deg),
        site.occluders,
    )
    own_tags = np.array([len(e) for e in site.own_epcs], dtype=np.int64)
    own_read = np.array(
        [sum(1 for e in tags if reads_of.get(e, 0)) for tags in site.own_epcs], dtype=np.int64
    )
    d = settings.coverage_neighbourhood_m
    i, j = geometry.neighbour_pairs(site.min_m, site.max_m, d)
    neighbours = np.bincount(i, minlength=n)
    neighbour_tags = np.bincount(i, weights=own_tags[j], minlength=n).astype(np.int64)
    neighbour_read = np.bincount(i, weights=own_read[j], minlength=n).astype(np.int64)
    box, point = geometry.points_near_boxes(site.reference_xyz_m, site.min_m, site.max_m, d)
    ref_was_read = np.array([reads_of.get(e, 0) > 0 for e in site.reference_epc], dtype=np.int64)
    ref_tags = np.bincount(box, minlength=n)
    ref_read = np.bincount(box, weights=ref_was_read[point] if point.size else None, minlength=n).astype(
        np.int64
    )
    odd = geometry.suspicious(seen.covered, own_read, neighbour_tags + ref_tags, neighbour_read + ref_read)
    out = []
    for k in range(n):
        note = None
        if odd[k]:
            note = (
                f"covered by {seen.poses[k]} antenna pose(s), yet none of its {own_tags[k]} tag(s), its "
                f"{neighbours[k]} neighbour slots' {neighbour_tags[k]} tag(s) nor its {ref_tags[k]} "
                "reference tag(s) were read: check the reader and the poses"
            )
        elif not seen.covered[k] and own_read[k]:
            note = (
                f"not covered by the antennas' poses, yet {own_read[k]} of its {own_tags[k]} tag(s) "
                "were read (from beyond the range or the beam): its unread items stay not covered"
            )
        out.append(
            {
                "slot_pk": int(site.slot_pk[k]),
                "covered": bool(seen.covered[k]),
                "suspicious": bool(odd[k]),
                "poses_in_beam": int(seen.poses[k]),
                "nearest_range_m": None if np.isnan(seen.range_m[k]) else round(float(seen.range_m[k]), 4),
                "nearest_off_axis_deg": (
                    None
                    if np.isnan(seen.off_axis_rad[k])
                    else round(float(np.degrees(seen.off_axis_rad[k])), 2)
                ),
                "reads_per_tag": {e: int(reads_of.get(e, 0)) for e in site.own_epcs[k]},
                "tags_read": int(own_read[k]),
                "neighbour_slots": int(neighbours[k]),
                "neighbour_tags": int(neighbour_tags[k]),
                "neighbour_tags_read": int(neighbour_read[k]),
                "reference_tags": int(ref_tags[k]),
                "reference_tags_read": int(ref_read[k]),
                "note": note,
                "range_m": settings.coverage_range_m,
                "beam_half_width_deg": settings.coverage_beam_half_width_deg,
            }
        )
    return out


def store_pass_coverage(
    session: Session, pass_pk: int, settings: Settings, reads: ReadTable | None = None
) -> dict[str, Any]:
    """Decide and store (replacing any before) the coverage of pass ``pass_pk``; ``reads`` are its
    reads when the caller holds them already, else they are streamed (:func:`streamed_inputs`).
    Returns the pass's summary."""
    stored = session.get(Pass, pass_pk)
    if stored is None:
        raise NotFoundError(f"pass with key {pass_pk} does not exist")
    if reads is None:
        if stored.reads_pruned_at is not None:
            raise InputError(
                f"pass {stored.pass_id!r}: its raw reads were pruned on {stored.reads_pruned_at:%Y-%m-%d}; "
                "its coverage cannot be decided any more"
            )
    site = load_site_geometry(session, _site_pks(session, stored))
    if reads is None:
        rows = decide_from(site, *streamed_inputs(session, pass_pk), settings)
    else:
        rows = decide(site, reads, settings)
    session.execute(delete(SlotCoverage).where(SlotCoverage.pass_pk == pass_pk))
    if rows:
        session.execute(insert(SlotCoverage), [{"pass_pk": pass_pk, **r} for r in rows])
    return _summary(stored.pass_id, rows)


def _summary(pass_id: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    covered = sum(1 for r in rows if r["covered"])
    return {
        "pass_id": pass_id,
        "slots": len(rows),
        "slots_covered": covered,
        "share_covered": round(covered / len(rows), 4) if rows else None,
        "suspicious": sum(1 for r in rows if r["suspicious"]),
    }


def _record_json(row: SlotCoverage, slot_id: str, pass_id: str | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"slot_id": slot_id} if pass_id is None else {"pass_id": pass_id}
    out.update(
        covered=row.covered,
        suspicious=row.suspicious,
        poses_in_beam=row.poses_in_beam,
        nearest_range_m=row.nearest_range_m,
        nearest_off_axis_deg=row.nearest_off_axis_deg,
        reads_per_tag=dict(sorted(row.reads_per_tag.items())),
        tags=len(row.reads_per_tag),
        tags_read=row.tags_read,
        neighbour_slots=row.neighbour_slots,
        neighbour_tags=row.neighbour_tags,
        neighbour_tags_read=row.neighbour_tags_read,
        reference_tags=row.reference_tags,
        reference_tags_read=row.reference_tags_read,
        note=row.note,
        range_m=row.range_m,
        beam_half_width_deg=row.beam_half_width_deg,
    )
    return out


def _started() -> Any:
    return func.coalesce(Pass.started_at, Pass.created_at)


def pass_coverage(session: Session, pass_id: str) -> dict[str, Any]:
    """The stored coverage of one pass: a summary and one record per slot, by slot id."""
    stored = session.scalar(select(Pass).where(Pass.pass_id == pass_id))
    if stored is None:
        raise NotFoundError(f"pass {pass_id!r} does not exist")
    rows = session.execute(
        select(SlotCoverage, Slot.slot_id)
        .join(Slot, Slot.id == SlotCoverage.slot_pk)
        .where(SlotCoverage.pass_pk == stored.id)
        .order_by(Slot.slot_id)
    ).all()
    records = [_record_json(r, slot_id) for r, slot_id in rows]
    summary = _summary(pass_id, records)
    return {
        **summary,
        "coverage_known": bool(records),
        "slots_not_covered": [r["slot_id"] for r in records if not r["covered"]],
        "records": records,
    }


def slot_coverage(session: Session, slot_id: str, settings: Settings) -> dict[str, Any]:
    """A slot's coverage record in every pass that has one (newest first), the passes that
    covered it, and the coverage state of each item assigned to it now."""
    slot_pk = session.scalar(select(Slot.id).where(Slot.slot_id == slot_id))
    if slot_pk is None:
        raise NotFoundError(f"slot {slot_id!r} does not exist")
    rows = session.execute(
        select(SlotCoverage, Pass.pass_id, _started())
        .join(Pass, Pass.id == SlotCoverage.pass_pk)
        .where(SlotCoverage.slot_pk == slot_pk)
        .order_by(_started().desc(), Pass.id.desc())
    ).all()
    passes = [
        {**_record_json(r, slot_id, pass_id), "started_at": t.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")}
        for r, pass_id, t in rows
    ]
    states = item_states(session, settings, slot_pks=[slot_pk])
    return {
        "slot_id": slot_id,
        "passes_covered": [p["pass_id"] for p in passes if p["covered"]],
        "passes": passes,
        "items": [states[k] for k in sorted(states, key=lambda k: states[k]["item_id"])],
    }


def night_coverage(session: Session, passes: list[tuple[int, str]]) -> dict[str, Any]:
    """Per slot over the night's ``passes`` (``(pass_pk, pass_id)``): covered when one of them
    covered it, the passes that did, the reads per tag summed over them, suspicious when every
    pass that covered it was; the share of the site covered; and the uncovered slots."""
    pks = [pk for pk, _ in passes]
    name = dict(passes)
    rows = (
        session.execute(
            select(SlotCoverage, Slot.slot_id)
            .join(Slot, Slot.id == SlotCoverage.slot_pk)
            .where(SlotCoverage.pass_pk.in_(pks))
            .order_by(Slot.slot_id)
        ).all()
        if pks
        else []
    )
    slots: dict[str, dict[str, Any]] = {}
    for r, slot_id in rows:
        entry = slots.setdefault(
            slot_id,
            {
                "slot_id": slot_id,
                "covered": False,
                "passes": [],
                "suspicious_passes": [],
                "reads_per_tag": {},
            },
        )
        if r.covered:
            entry["covered"] = True
            entry["passes"].append(name[r.pass_pk])
            if r.suspicious:
                entry["suspicious_passes"].append(name[r.pass_pk])
        for epc, n in r.reads_per_tag.items():
            entry["reads_per_tag"][epc] = entry["reads_per_tag"].get(epc, 0) + n
    records = []
    for entry in slots.values():
        entry["passes"].sort()
        entry["suspicious"] = bool(entry["passes"]) and len(entry["suspicious_passes"]) == len(
            entry["passes"]
        )
        entry["reads_per_tag"] = dict(sorted(entry["reads_per_tag"].items()))
        records.append(entry)
    computed = sorted({name[r.pass_pk] for r, _ in rows})
    covered = sum(1 for e in records if e["covered"])
    return {
        "passes": [p for _, p in passes],
        "passes_with_coverage": computed,
        "slots": len(records),
        "slots_covered": covered,
        "share_covered": round(covered / len(records), 4) if records else None,
        "slots_not_covered": [e["slot_id"] for e in records if not e["covered"]],
        "suspicious": [e["slot_id"] for e in records if e["suspicious"]],
        "records": records,
    }


def item_states(
    session: Session,
    settings: Settings,
    *,
    window: Iterable[int] | None = None,
    slot_pks: Iterable[int] | None = None,
) -> dict[int, dict[str, Any]]:
    """The coverage state of each item assigned to a slot (of ``slot_pks``, or all), by item key.

    ``window`` is the pass keys asked about (one pass, a night's); None: the current inventory,
    where each slot's window is its newest pass that covered it or read one of its items.

    - ``read``: a pass of the window read one of the item's tags;
    - ``not_covered``: no pass of the window covered its slot (never missing);
    - ``unread``: covered, not read, and unread in fewer than ``missing_after_passes`` covered
      passes in a row (counted back from the window's newest covering pass to the last pass that
      read it; a suspicious pass does not count, one that did not cover the slot is skipped);
    - ``missing``: unread in ``missing_after_passes`` covered passes in a row;
    - ``unknown``: the window has no coverage record of its slot.

    ``unread_passes`` is that count.
    """
    window_set = None if window is None else set(window)
    # plain Core rows: these selects load no ORM entities, and the ORM's result handling cost more
    # than the queries themselves on an aisle's thousand items (flushed first, as session.execute
    # would: a caller's pending coverage rows count)
    if session.autoflush:
        session.flush()
    connection = session.connection()
    wanted = None if slot_pks is None else set(slot_pks)
    # a long list of slots is filtered here rather than bound into one IN (...) list
    slot_list = None if wanted is None or len(wanted) > _IN_BATCH else sorted(wanted)

    def of_slots(column: Any, keys: list[int] | None) -> list[Any]:
        return [] if keys is None else [column.in_(keys)]

    items = [
        row
        for row in connection.execute(
            select(Item.id, Item.item_id, Item.slot_pk, Slot.slot_id)
            .join(Slot, Slot.id == Item.slot_pk)
            # the slots' own keys too: PostgreSQL otherwise scans every slot to join a few hundred
            .where(*of_slots(Item.slot_pk, slot_list), *of_slots(Slot.id, slot_list))
            .order_by(Item.item_id)
        )
        if wanted is None or row[2] in wanted
    ]
    if not items:
        return {}
    epcs: dict[int, list[str]] = {}
    for item_pk, epc in connection.execute(
        select(Tag.item_pk, Tag.epc)
        .join(Item, Item.id == Tag.item_pk)
        .where(Item.slot_pk.is_not(None), *of_slots(Item.slot_pk, slot_list))
    ):
        epcs.setdefault(item_pk, []).append(epc)
    rows_q = (
        select(
            SlotCoverage.slot_pk,
            SlotCoverage.pass_pk,
            SlotCoverage.covered,
            SlotCoverage.suspicious,
            SlotCoverage.reads_per_tag,
            Pass.pass_id,
        )
        .join(Pass, Pass.id == SlotCoverage.pass_pk)
        .order_by(_started().desc(), Pass.id.desc())
    )

    def grouped(query: Any) -> dict[int, list[Any]]:
        out: dict[int, list[Any]] = {}
        for row in connection.execute(query):
            out.setdefault(row.slot_pk, []).append(row)
        return out

    if window_set is None:
        history = grouped(rows_q.where(*of_slots(SlotCoverage.slot_pk, slot_list)))
    elif not window_set:
        history = {}
    else:
        newest = session.scalar(select(func.max(_started())).where(Pass.id.in_(window_set)))
        history = grouped(
            rows_q.where(SlotCoverage.pass_pk.in_(window_set), *of_slots(SlotCoverage.slot_pk, slot_list))
        )
        # only the slots with an item the window did not read need the passes before it
        deeper = sorted(
            {
                slot_pk
                for item_pk, _, slot_pk, _ in items
                if slot_pk in history
                and not any(_was_read(r.reads_per_tag, epcs.get(item_pk, [])) for r in history[slot_pk])
            }
        )
        for start in range(0, len(deeper), _IN_BATCH):
            batch = deeper[start : start + _IN_BATCH]
            history.update(grouped(rows_q.where(SlotCoverage.slot_pk.in_(batch), _started() <= newest)))
    need = settings.missing_after_passes
    out = {}
    for item_pk, item_id, slot_pk, slot_id in items:
        state, streak, last_read, last_covered = _walk(
            history.get(slot_pk, []), epcs.get(item_pk, []), window_set, need
        )
        out[item_pk] = {
            "item_id": item_id,
            "assigned_slot_id": slot_id,
            "coverage": state,
            "unread_passes": streak,
            "last_read_pass_id": last_read,
            "last_covered_pass_id": last_covered,
        }
    return out


def _was_read(reads_per_tag: Mapping[str, int], tags: list[str]) -> bool:
    return any(reads_per_tag.get(e, 0) > 0 for e in tags)


def _walk(
    rows: list[Any], tags: list[str], window: set[int] | None, need: int
) -> tuple[str, int, str | None, str | None]:
    """(state, unread passes in a row, last pass that read it, newest window pass that covered
    the slot) from the slot's coverage rows, newest first (see :func:`item_states`)."""
    # whether each row read one of the item's tags, asked once per row
    was_read = [_was_read(r.reads_per_tag, tags) for r in rows]
    if window is None:
        anchor = next((k for k, r in enumerate(rows) if r.covered or was_read[k]), None)
        if anchor is None:
            return (NOT_COVERED if rows else UNKNOWN), 0, None, None
        mine = [anchor]
    else:
        mine = [k for k, r in enumerate(rows) if r.pass_pk in window]
        if not mine:
            return UNKNOWN, 0, None, None
    last_read = next((r.pass_id for r, read in zip(rows, was_read, strict=True) if read), None)
    covering = [k for k in mine if rows[k].covered]
    newest_covering = rows[covering[0]].pass_id if covering else None
    if any(was_read[k] for k in mine):
        return READ, 0, last_read, newest_covering
    if not covering:
        return NOT_COVERED, 0, last_read, None
    first = next(k for k, r in enumerate(rows) if r.pass_pk == rows[covering[0]].pass_pk)
    streak = 0
    for r, read in zip(rows[first:], was_read[first:], strict=True):
        if read:
            break
        if r.covered and not r.suspicious:
            streak += 1
            if streak >= need:
                break
    return (MISSING if streak >= need else UNREAD), streak, last_read, newest_covering
