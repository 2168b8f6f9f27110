"""Coverage over HTTP: per slot, per pass and per night (docs/service.md, "Coverage")."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Query

from shelfscan.api.deps import AdminAccess, Night, ReadAccess, SessionDep, SettingsDep
from shelfscan.coverage import service
from shelfscan.passes.service import get_pass
from shelfscan.reports.coverage import night_coverage_report

router = APIRouter(tags=["coverage"])


@router.get("/slots/{slot_id}/coverage", dependencies=[ReadAccess])
def slot_coverage(slot_id: str, session: SessionDep, settings: SettingsDep) -> dict[str, Any]:
    """The slot's coverage record in every pass that has one (newest first: covered, how near an
    antenna came, reads per tag, the neighbours' and reference tags' cross-check), the passes that
    covered it, and each assigned item's coverage state now (read, unread, missing, not_covered)."""
    return service.slot_coverage(session, slot_id, settings)


@router.get("/passes/{pass_id}/coverage", dependencies=[ReadAccess])
def pass_coverage(pass_id: str, session: SessionDep) -> dict[str, Any]:
    """The pass's coverage: share of slots covered, the uncovered ones, one record per slot
    (``coverage_known`` false when it was never decided: POST to this path decides it)."""
    return service.pass_coverage(session, pass_id)


@router.post("/passes/{pass_id}/coverage", dependencies=[AdminAccess])
def compute_pass_coverage(pass_id: str, session: SessionDep, settings: SettingsDep) -> dict[str, Any]:
    """Decide (again) which slots the pass covered, from its stored reads, with the current
    settings; for passes localized before coverage existed. 422 once retention pruned its reads."""
    stored = get_pass(session, pass_id)
    return service.store_pass_coverage(session, stored.id, settings)


@router.get("/coverage", dependencies=[ReadAccess])
def night_coverage(
    session: SessionDep,
    settings: SettingsDep,
    night: Night = None,
    records: bool = Query(True, description="include one record per slot"),
) -> dict[str, Any]:
    """The night's coverage: per slot covered or not over its passes (the passes that covered it,
    reads per tag), the share of the site covered, the uncovered slots, and the items missing,
    unread and not covered."""
    return night_coverage_report(session, settings, night, records=records)
