"""What each console page shows, from the domains' own service functions (the same ones the API
and the CLI call), ready for its template."""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from shelfscan.calibration.service import calibration_json
from shelfscan.console import charts, elevation
from shelfscan.coverage.models import SlotCoverage
from shelfscan.coverage.service import pass_coverage
from shelfscan.errors import NotFoundError
from shelfscan.inventory.aisle import (
    MISSING,
    NOT_COVERED,
    NOT_LOCATED,
    UNREAD,
    aisle_contents,
    coverage_status,
    neighbour_aisles,
    status_counts_by_aisle,
)
from shelfscan.inventory.history import item_history
from shelfscan.inventory.locate import locate
from shelfscan.inventory.slot_table import load_slots
from shelfscan.jobs.runs import list_jobs
from shelfscan.passes.service import get_pass, list_passes
from shelfscan.passes.summary import antenna_track, reads_per_tag
from shelfscan.reports.changes import report_changes
from shelfscan.reports.service import get_report, list_reports, misplacement_report
from shelfscan.sites.models import Slot

ITEM_HREF = "/console/items/{item_id}"
NIGHT_STATUSES = ("misplaced", "uncertain")


def aisles_index(session: Session) -> dict[str, Any]:
    counts = status_counts_by_aisle(session)
    return {
        "aisles": [{"aisle_id": a, "counts": c, "items": sum(c.values())} for a, c in counts.items()],
        "statuses": (*elevation.STATUSES[:3], UNREAD, MISSING, NOT_COVERED, NOT_LOCATED),
    }


def _found_here(row: dict[str, Any], own: set[str]) -> bool:
    """In one of the aisle's slots, or in no slot at all (drawn where it is: the elevation keeps
    its height and place along the aisle, whatever its depth)."""
    return row["slot_id"] is None or row["slot_id"] in own


def aisle_page(session: Session, aisle_id: str) -> dict[str, Any]:
    """The faces of one aisle as SVG, the count per status, and the items that need attention."""
    contents = aisle_contents(session, aisle_id)
    slots = contents.slots
    faces = elevation.rack_faces(slots.min_m, slots.max_m)
    row_of = {s: i for i, s in enumerate(slots.slot_id)}
    face_of = {int(r): (k, j) for k, f in enumerate(faces) for j, r in enumerate(f.rows.tolist())}
    own = set(slots.slot_id)
    markers: list[list[dict[str, Any]]] = [[] for _ in faces]
    attention = []
    counts = dict.fromkeys(elevation.STATUSES, 0)

    def where_assigned(slot_id: str | None) -> tuple[int, int] | None:
        return face_of.get(row_of[slot_id]) if slot_id in row_of else None

    for row in contents.positions:
        status = row["status"] or "unassigned"
        note = ""
        coverage = contents.coverage.get(row["item_id"])
        # located once, but the passes that covered its slot since did not read it
        if coverage is not None and coverage["coverage"] in (UNREAD, MISSING):
            status = coverage["coverage"]
            note = _unread_note(coverage)
        counts[status] += 1
        assigned = where_assigned(row["assigned_slot_id"])
        marker = {"item_id": row["item_id"], "status": status, "note": note, "slot_index": None}
        if _found_here(row, own):
            k = (
                face_of[row_of[row["slot_id"]]][0]
                if row["slot_id"] in row_of
                else elevation.nearest_face(faces, row["position_m"])
            )
            marker.update(position_m=row["position_m"], sigma_m=row["sigma_m"])
            if assigned is not None and assigned[0] == k:
                marker["slot_index"] = assigned[1]
            elif row["assigned_slot_id"] is not None and status != "in_place":
                other = contents.other_aisles.get(row["assigned_slot_id"], aisle_id)
                marker["note"] = "; ".join(
                    n for n in (note, f"assigned {row['assigned_slot_id']} (aisle {other})") if n
                )
        else:
            # planned here, found in another aisle: drawn in its assigned slot, with where it is
            k, marker["slot_index"] = assigned  # type: ignore[misc]
            marker.update(position_m=None, sigma_m=None)
            where = f"{row['slot_id']} (aisle {contents.other_aisles.get(row['slot_id'])})"
            marker["note"] = "; ".join(n for n in (note, f"found in {where}") if n)
        markers[k].append(marker)
        if status in ("misplaced", "uncertain", UNREAD, MISSING):
            attention.append({**row, "status": status, "note": marker["note"]})
    unplaced = []
    for item in contents.never_located:
        state = contents.coverage.get(item["item_id"])
        status = coverage_status(state["coverage"]) if state is not None else NOT_COVERED
        note = _never_located_note(status, state)
        counts[status] += 1
        unplaced.append({**item, "status": status, "note": note})
        k, j = where_assigned(item["assigned_slot_id"])  # type: ignore[misc]
        markers[k].append(
            {
                "item_id": item["item_id"],
                "status": status,
                "position_m": None,
                "sigma_m": None,
                "slot_index": j,
                "note": note,
            }
        )
    svgs = [
        {
            "name": f.name,
            "svg": elevation.face_svg(
                f, slots.slot_id, slots.min_m, slots.max_m, markers[k], item_href=ITEM_HREF
            ),
        }
        for k, f in enumerate(faces)
    ]
    previous, following = neighbour_aisles(session, aisle_id)
    return {
        "aisle_id": aisle_id,
        "faces": svgs,
        "counts": {s: n for s, n in counts.items() if n or s != "unassigned"},
        "attention": attention,
        "missing": unplaced,
        "slots": len(slots.slot_id),
        "previous": previous,
        "next": following,
    }


def _unread_note(state: dict[str, Any]) -> str:
    last = state["last_read_pass_id"]
    return f"unread in {state['unread_passes']} covered pass(es)" + (f" since {last}" if last else "")


def _never_located_note(status: str, state: dict[str, Any] | None) -> str:
    """Why an item without a position shows the status it does, in words."""
    if status == NOT_LOCATED:
        return f"read (last in {state['last_read_pass_id']}) but never located" if state else "never located"
    if status == NOT_COVERED:
        if state is None or state["coverage"] != NOT_COVERED:
            return "never located; no pass's coverage of its slot is known"
        return "never located; no pass covered its slot"
    return f"never located; {_unread_note(state)}" if state else "never located"


def item_page(session: Session, item_id: str) -> dict[str, Any]:
    """An item's estimates across passes and the fetch answer a picker gets for it now."""
    history = item_history(session, item_id)
    try:
        fetch, fetch_error = locate(session, item_id), None
    except NotFoundError as exc:
        fetch, fetch_error = None, exc.message
    return {**history, "fetch": fetch, "fetch_error": fetch_error}


def _with_aisles(
    rows: list[dict[str, Any]], status: str, aisle_of: dict[str, str | None]
) -> list[dict[str, Any]]:
    return [{**r, "status": status, "aisle_id": aisle_of.get(r["assigned_slot_id"])} for r in rows]


def night_rows(
    session: Session,
    report_id: int | None = None,
    *,
    aisle: str | None = None,
    status: str | None = None,
    min_confidence: float | None = None,
) -> dict[str, Any]:
    """The morning report (a stored one; the newest by default, else the live inventory's) as one
    list of rows with ``status`` and the assigned slot's ``aisle_id``, filtered; and what changed
    since the stored report before it."""
    stored = [r for r in list_reports(session, 1000) if r["status"] == "done"]
    chosen = next((r for r in stored if r["report_id"] == report_id), None) if report_id else None
    if report_id and chosen is None:
        raise NotFoundError(f"report {report_id} does not exist or is not finished")
    chosen = chosen or (stored[0] if stored else None)
    if chosen is None:
        live = misplacement_report(session)
        rows, uncertain, before = live["rows"], live["uncertain"], None
    else:
        report = get_report(session, chosen["report_id"])
        rows, uncertain = report.rows, report.uncertain_rows or []
        older = [
            r for r in stored if r["report_id"] < chosen["report_id"] and r["period"] != chosen["period"]
        ]
        before = get_report(session, older[0]["report_id"]) if older else None
    slots = load_slots(session)
    aisle_of = dict(zip(slots.slot_id, slots.aisle_id, strict=True))
    everything = _with_aisles(rows, "misplaced", aisle_of) + _with_aisles(uncertain, "uncertain", aisle_of)
    shown = [
        r
        for r in everything
        if (aisle is None or r["aisle_id"] == aisle)
        and (status is None or r["status"] == status)
        and (min_confidence is None or (r["confidence"] or 0.0) >= min_confidence)
    ]
    changes = None
    if before is not None:
        changes = report_changes(rows, uncertain, before.rows, before.uncertain_rows)
    return {
        "report": chosen,
        "reports": stored,
        "before": None if before is None else {"report_id": before.id, "period": before.period},
        "rows": shown,
        "total": len(everything),
        "changes": changes,
        "aisles": sorted({a for a in aisle_of.values() if a is not None}),
    }


def passes_index(session: Session) -> dict[str, Any]:
    return {"passes": list_passes(session, limit=200)}


def _coverage_boxes(session: Session, pass_pk: int, records: list[dict[str, Any]]) -> list[charts.Box]:
    """The pass's slots in plan view, marked covered or not (levels of one bay share a rectangle:
    a bay is drawn covered where any of its levels was)."""
    covered = {r["slot_id"]: r["covered"] for r in records}
    if not covered:
        return []
    # by subquery: a warehouse pass has more slots than a statement may bind parameters
    slots = load_slots(
        session, Slot.id.in_(select(SlotCoverage.slot_pk).where(SlotCoverage.pass_pk == pass_pk))
    )
    plan: dict[tuple[float, float, float, float], list[str]] = {}
    for slot_id, lo, hi in zip(slots.slot_id, slots.min_m, slots.max_m, strict=True):
        plan.setdefault((float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])), []).append(slot_id)
    boxes = []
    for (x0, y0, x1, y1), ids in plan.items():
        hit = [i for i in ids if covered[i]]
        css = "slot-covered" if hit else "slot-not-covered"
        title = f"{', '.join(sorted(ids))}: " + (
            f"covered ({len(hit)} of {len(ids)})" if hit else "not covered"
        )
        boxes.append(charts.Box(x0, y0, x1, y1, css, title))
    return boxes


def pass_page(session: Session, pass_id: str) -> dict[str, Any]:
    """A pass: the antennas' path over the slots it covered (plan view), reads per tag, the
    calibration residuals, its jobs."""
    stored = get_pass(session, pass_id)
    track = antenna_track(session, stored)
    coverage = pass_coverage(session, pass_id)
    path_svg = (
        charts.plot_svg(
            [charts.Series(f"antenna {port}", t[:, 1], t[:, 2]) for port, t in track.items()],
            x_label="map x (m)",
            y_label="map y (m)",
            lines=True,
            equal_aspect=True,
            aria_label="antenna path and the slots it covered, plan view",
            boxes=_coverage_boxes(session, stored.id, coverage["records"]),
        )
        if track
        else None
    )
    calibration = calibration_json(session, stored.id)
    residual_svg = None
    if calibration is not None:
        channels = calibration["channels"]
        ports = sorted({c["antenna_port"] for c in channels})
        series = []
        for port in ports:
            mine = [c for c in channels if c["antenna_port"] == port and c["residual_rad"] is not None]
            series.append(
                charts.Series(
                    f"antenna {port}",
                    np.array([c["frequency_hz"] / 1e6 for c in mine]),
                    np.array([c["residual_rad"] for c in mine]),
                )
            )
        if any(len(s.x) for s in series):
            residual_svg = charts.plot_svg(
                series,
                x_label="carrier (MHz)",
                y_label="RMS residual (rad)",
                aria_label="calibration residual per channel",
            )
    tags = reads_per_tag(session, stored)
    jobs = list_jobs(session, pass_id=pass_id)
    return {
        "pass": stored,
        "coverage": coverage,
        "path_svg": path_svg,
        "calibration": calibration,
        "residual_svg": residual_svg,
        "tags": tags,
        "max_reads": max((t["reads"] for t in tags), default=0),
        "jobs": jobs,
        "live": any(j["state"] in ("queued", "running", "waiting") for j in jobs),
    }
