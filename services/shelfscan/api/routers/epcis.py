"""A night's inventory as EPCIS 2.0 events (docs/epcis.md)."""

from __future__ import annotations

import json
import re
from datetime import date
from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import Response
from pydantic import BeforeValidator

from shelfscan.api.deps import ReadAccess, SessionDep, SettingsDep
from shelfscan.reports import epcis

router = APIRouter(prefix="/epcis", tags=["epcis"], dependencies=[ReadAccess])


def _iso_date_only(value: object) -> object:
    """Only ``YYYY-MM-DD``: pydantic alone would also take a number as seconds since 1970
    (``night=0`` as 1970-01-01), which the schema's ``format: date`` does not allow."""
    if isinstance(value, str) and not re.fullmatch(r"[0-9]{4}-[0-9]{2}-[0-9]{2}", value):
        raise ValueError("night must be a date, YYYY-MM-DD")
    return value


@router.get(
    "/events", responses={200: {"content": {epcis.MEDIA_TYPE: {}}, "description": "an EPCISDocument"}}
)
def night_events(
    session: SessionDep,
    settings: SettingsDep,
    night: Annotated[
        date | None,
        BeforeValidator(_iso_date_only),
        Query(description="the night's date, YYYY-MM-DD (the night ending that morning); default today"),
    ] = None,
) -> Response:
    """The night's EPCIS 2.0 document in JSON-LD: one ObjectEvent (OBSERVE, cycle_counting) per
    item its passes located and one more per misplacement, as ``shelfscan export epcis``."""
    document = epcis.night_document(session, settings, night)
    return Response(json.dumps(document), media_type=epcis.MEDIA_TYPE)
