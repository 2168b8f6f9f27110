"""The misplacement and "needs a look" reports: computed from the current inventory, rendered, stored."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from shelfscan.errors import InputError, NotFoundError
from shelfscan.inventory.queries import misplaced_rows, uncertain_rows
from shelfscan.inventory.slot_table import load_slots
from shelfscan.reports import render
from shelfscan.reports.models import Report
from shelfscan.sites.models import Slot

FORMATS = ("json", "csv", "html")


def slot_boxes(session: Session) -> list[dict[str, Any]]:
    """Every slot for the plan view, in the database's order of slot ids."""
    slots = load_slots(session, order_by=Slot.slot_id)
    return [
        {"slot_id": slot_id, "aisle_id": aisle_id, "min_m": lo.tolist(), "max_m": hi.tolist()}
        for slot_id, aisle_id, lo, hi in zip(
            slots.slot_id, slots.aisle_id, slots.min_m, slots.max_m, strict=True
        )
    ]


def misplacement_report(session: Session) -> dict[str, Any]:
    """``{"rows": [...], "uncertain": [...], "summary": {...}}``: misplaced rows as formats.md
    section 4, most confident first, and the "needs a look" rows, least likely in place first."""
    rows = render.report_rows(misplaced_rows(session))
    uncertain = render.uncertain_report_rows(uncertain_rows(session))
    by_slot: dict[str, int] = {}
    for r in rows:
        by_slot[r["assigned_slot_id"]] = by_slot.get(r["assigned_slot_id"], 0) + 1
    summary = {
        "misplaced": len(rows),
        "by_assigned_slot": dict(sorted(by_slot.items())),
        "not_in_any_slot": sum(1 for r in rows if r["observed_slot_id"] is None),
        "uncertain": len(uncertain),
    }
    return {"rows": rows, "uncertain": uncertain, "summary": summary}


def render_report(
    session: Session,
    fmt: str,
    rows: list[dict[str, Any]] | None = None,
    *,
    uncertain: list[dict[str, Any]] | None = None,
    title: str = "shelfscan: misplaced items",
    coverage: dict[str, Any] | None = None,
) -> tuple[str, str]:
    """The misplacement report as ``(text, media type)`` in ``fmt``; the HTML page has a "needs a
    look" section with the uncertain items (``uncertain``, or the current ones with ``rows``
    None); with ``coverage`` (a night's coverage report), its coverage section."""
    import json

    _check_format(fmt)
    if rows is None:
        report = misplacement_report(session)
        rows, uncertain = report["rows"], report["uncertain"]
    if fmt == "json":
        return json.dumps(rows), "application/json"
    if fmt == "csv":
        return render.to_csv(rows), "text/csv; charset=utf-8"
    page = render.to_html(rows, slot_boxes(session), title=title, uncertain=uncertain, coverage=coverage)
    return page, "text/html; charset=utf-8"


def render_uncertain(
    session: Session,
    fmt: str,
    rows: list[dict[str, Any]] | None = None,
    *,
    title: str = "shelfscan: items that need a look",
) -> tuple[str, str]:
    """The "needs a look" report (status uncertain) as ``(text, media type)`` in ``fmt``."""
    import json

    _check_format(fmt)
    if rows is None:
        rows = render.uncertain_report_rows(uncertain_rows(session))
    if fmt == "json":
        return json.dumps(rows), "application/json"
    if fmt == "csv":
        return render.to_csv(rows, uncertain=True), "text/csv; charset=utf-8"
    return render.uncertain_html(rows, slot_boxes(session), title=title), "text/html; charset=utf-8"


def _check_format(fmt: str) -> None:
    if fmt not in FORMATS:
        raise InputError(f"format: {fmt!r} is not one of {', '.join(FORMATS)}")


def report_json(report: Report, *, with_rows: bool = True) -> dict[str, Any]:
    out = {
        "report_id": report.id,
        "schedule": report.schedule,
        "period": report.period,
        "kind": report.kind,
        "status": report.status,
        "job_id": report.job_pk,
        "summary": report.summary,
        "webhook_status": report.webhook_status,
        "created_at": report.created_at.isoformat() if report.created_at else None,
        "finished_at": report.finished_at.isoformat() if report.finished_at else None,
    }
    if with_rows:
        out["rows"] = report.rows
        out["uncertain_rows"] = report.uncertain_rows
    return out


def list_reports(session: Session, limit: int = 100) -> list[dict[str, Any]]:
    return [
        report_json(r, with_rows=False)
        for r in session.scalars(select(Report).order_by(Report.id.desc()).limit(limit))
    ]


def get_report(session: Session, report_id: int) -> Report:
    report = session.get(Report, report_id)
    if report is None:
        raise NotFoundError(f"report {report_id} does not exist")
    return report
