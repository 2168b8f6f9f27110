"""A night's inventory as EPCIS 2.0 events (docs/epcis.md)."""

from __future__ import annotations

import json
from datetime import date
from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import Response
from pydantic import BeforeValidator

from shelfscan.api.deps import ReadAccess, SessionDep, SettingsDep, iso_date_only
from shelfscan.reports import epcis

router = APIRouter(prefix="/epcis", tags=["epcis"], dependencies=[ReadAccess])


@router.get(
    "/events", responses={200: {"content": {epcis.MEDIA_TYPE: {}}, "description": "an EPCISDocument"}}
)
def night_events(
    session: SessionDep,
    settings: SettingsDep,
    night: Annotated[
        date | None,
        BeforeValidator(iso_date_only),
        Query(description="the night's date, YYYY-MM-DD (the night ending that morning); default today"),
    ] = None,
) -> Response:
    """The night's EPCIS 2.0 document in JSON-LD: one ObjectEvent (OBSERVE, cycle_counting) per
    item its passes located and one more per misplacement, as ``shelfscan export epcis``."""
    document = epcis.night_document(session, settings, night)
    return Response(json.dumps(document), media_type=epcis.MEDIA_TYPE)
