"""A night's inventory as EPCIS 2.0 events (docs/epcis.md)."""

from __future__ import annotations

import json

from fastapi import APIRouter
from fastapi.responses import Response

from shelfscan.api.deps import Night, ReadAccess, SessionDep, SettingsDep
from shelfscan.reports import epcis

router = APIRouter(prefix="/epcis", tags=["epcis"], dependencies=[ReadAccess])


@router.get(
    "/events", responses={200: {"content": {epcis.MEDIA_TYPE: {}}, "description": "an EPCISDocument"}}
)
def night_events(
    session: SessionDep,
    settings: SettingsDep,
    night: Night = None,
) -> Response:
    """The night's EPCIS 2.0 document in JSON-LD: one ObjectEvent (OBSERVE, cycle_counting) per
    item its passes located and one more per misplacement, as ``shelfscan export epcis``."""
    document = epcis.night_document(session, settings, night)
    return Response(json.dumps(document), media_type=epcis.MEDIA_TYPE)
