"""A night's coverage: which slots its passes covered, the share of the site, and what that makes
of the items they did not read (the morning report's coverage section, ``GET /v1/coverage``,
``shelfscan coverage night``)."""

from __future__ import annotations

from datetime import date
from typing import Any

from sqlalchemy.orm import Session

from shelfscan.config import Settings
from shelfscan.coverage.service import MISSING, NOT_COVERED, UNREAD, item_states, night_coverage
from shelfscan.reports.nights import night_passes, parse_date


def night_coverage_report(
    session: Session, settings: Settings, day: str | date | None = None, *, records: bool = True
) -> dict[str, Any]:
    """The night of ``day``: per slot covered or not (``records``, left out with ``records=False``),
    the uncovered slots, the share covered, and the items ``missing``, ``unread`` and
    ``not_covered`` over the night's passes (formats.md, "Coverage")."""
    night = parse_date(day)
    passes = night_passes(session, night, settings)
    report = night_coverage(session, passes)
    states = item_states(session, settings, window=[pk for pk, _ in passes]) if passes else {}
    items: dict[str, list[dict[str, Any]]] = {MISSING: [], UNREAD: [], NOT_COVERED: []}
    for state in sorted(states.values(), key=lambda s: s["item_id"]):
        if state["coverage"] in items:
            items[state["coverage"]].append(state)
    out = {
        "night": night.isoformat(),
        **{k: v for k, v in report.items() if k != "records"},
        "missing_after_passes": settings.missing_after_passes,
        "items_missing": items[MISSING],
        "items_unread": items[UNREAD],
        "items_not_covered": items[NOT_COVERED],
    }
    if records:
        out["records"] = report["records"]
    return out


def coverage_summary(report: dict[str, Any]) -> dict[str, Any]:
    """The counts the morning report's summary carries, with the uncovered slots by id."""
    return {
        "share_covered": report["share_covered"],
        "slots": report["slots"],
        "slots_covered": report["slots_covered"],
        "slots_not_covered": report["slots_not_covered"],
        "suspicious_slots": report["suspicious"],
        "items_missing": len(report["items_missing"]),
        "items_unread": len(report["items_unread"]),
        "items_not_covered": len(report["items_not_covered"]),
    }
