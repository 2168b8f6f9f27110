"""Fetch-location (what picking robots call) and inventory queries over HTTP."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field
from starlette.routing import Route

from shelfscan.api.deps import ReadAccess, SessionDep, read_only, require
from shelfscan.api.json_bytes import OrjsonResponse
from shelfscan.inventory import locate, queries

router = APIRouter(tags=["inventory"], dependencies=[ReadAccess])


class Orientation(BaseModel):
    quaternion_xyzw: list[float]
    yaw_rad: float | None
    up_axis: str | None


class OrientationCandidate(Orientation):
    probability: float = Field(..., description="P(this orientation | the pass's reads)")


class CandidateSlot(BaseModel):
    slot_id: str | None = Field(..., description="null: in no slot")
    probability: float


class ItemLocation(BaseModel):
    """formats.md section 4, plus what a picking arm needs beyond it."""

    item_id: str | None
    epc: str | None = Field(None, description="present when asked by EPC")
    position_m: list[float] = Field(..., description="centroid in map")
    sigma_m: list[float] = Field(..., description="one-sigma uncertainty per axis")
    orientation: Orientation | None = Field(
        None, description="only where the method estimates it, and is sure enough of it"
    )
    orientation_candidates: list[OrientationCandidate] | None = Field(
        None,
        description="the orientations the method weighed, most probable first, with their probabilities; "
        "without an orientation record the orientation is ambiguous and these are what it could be",
    )
    slot_id: str | None = Field(..., description="the slot containing position_m")
    plugin: str
    pass_id: str
    observed_at: str | None
    assigned_slot_id: str | None = None
    misplaced: bool | None = Field(None, description='status == "misplaced"')
    distance_m: float | None = Field(None, description="distance outside the assigned slot")
    confidence: float | None = Field(None, description="1 - p_assigned")
    passes_fused: int | None = None
    status: Literal["in_place", "misplaced", "uncertain"] | None = Field(
        None, description="from P(assigned slot); null without an assigned slot"
    )
    p_assigned: float | None = Field(None, description="P(the item stands in its assigned slot)")
    most_probable_slot_id: str | None = Field(
        None, description="the slot of highest probability; null when 'in no slot' is the most probable"
    )
    slot_probabilities: dict[str, float] | None = Field(
        None, description="P per slot id; the remainder is P(in none of them)"
    )
    candidate_slots: list[CandidateSlot] | None = Field(
        None, description="uncertain items only: where it may be, most probable first"
    )
    status_reason: str | None = Field(None, description="uncertain items only: why, in words")
    approach_normal: list[float] | None = Field(
        None,
        description="boxes: outward normal (map) of the face toward the aisle; approach along its negative. "
        "Absent for an ambiguous orientation whose candidates disagree on it",
    )


class BatchRequest(BaseModel):
    ids: list[Annotated[str, Field(min_length=1, pattern=r"\S")]] = Field(
        ..., min_length=1, max_length=1000, description="item ids or EPCs, at most 1000"
    )


class NotFound(BaseModel):
    id: str
    reason: str


class BatchResponse(BaseModel):
    locations: list[ItemLocation]
    not_found: list[NotFound]


_NOT_FOUND = {404: {"description": "unknown id, or known but never located; detail says which"}}


@router.get("/locations/{key:path}", response_model=ItemLocation, responses=_NOT_FOUND)
async def fetch_location(key: str, request: Request) -> OrjsonResponse:
    """The newest position of an item, by item id or by the EPC of one of its tags: in hex, as an
    EPC URI (``urn:epc:id:sgtin:...``) or as a GS1 Digital Link URI, URL-encoded (its slashes may
    stay, or be sent as ``%2F``)."""
    return await _locate(request, key)


@router.get("/locations", response_model=ItemLocation, responses=_NOT_FOUND)
async def fetch_location_by_query(
    request: Request,
    key: str = Query(
        ..., min_length=1, description="item id, EPC hex, EPC URI or GS1 Digital Link URI (URL-encoded)"
    ),
) -> OrjsonResponse:
    """``GET /v1/locations/{key}`` with the key as a query parameter: the form for a GS1 Digital
    Link URI, whose slashes some proxies do not pass in a path."""
    return await _locate(request, key)


async def _locate(request: Request, key: str) -> OrjsonResponse:
    locator = request.app.state.locator
    if locator is not None:
        row = await locator.fetch(key)
        if row is not None:
            return OrjsonResponse(locate.location_json(row))
    return OrjsonResponse(
        await run_in_threadpool(read_only, request, lambda conn: locate.locate_fast(conn, key))
    )


_check_read = require("read")


async def fetch_location_lane(request: Request) -> OrjsonResponse:
    """``fetch_location`` as a plain Starlette endpoint, routed ahead of the FastAPI one.

    FastAPI's dependency and parameter machinery was a third of the server's CPU per fetch at the
    benchmark's load; this lane does the same checks by hand (the read scope, the one path
    parameter). The FastAPI route stays registered, so the OpenAPI schema documents it.
    """
    await _check_read(request)
    # FastAPI's routes put themselves in the scope and Starlette's do not; the request metrics are
    # labelled by the route found there
    request.scope["route"] = FETCH_LANE
    return await _locate(request, request.path_params["key"])


FETCH_LANE = Route("/v1/locations/{key:path}", fetch_location_lane, methods=["GET"])
FAST_LANES = [FETCH_LANE]


@router.post("/locations/batch", response_model=BatchResponse)
async def fetch_locations(body: BatchRequest, request: Request) -> OrjsonResponse:
    """Many items at once; ids that have no position are listed in ``not_found`` with the reason."""
    keys = locate.parse_keys(body.ids)
    return OrjsonResponse(
        await run_in_threadpool(read_only, request, lambda conn: locate.locate_many(conn, keys))
    )


@router.get("/slots/{slot_id}/items")
def slot_items(slot_id: str, session: SessionDep) -> dict[str, Any]:
    """Items assigned to a slot and items observed in it."""
    return queries.items_in_slot(session, slot_id)


@router.get("/inventory/misplaced")
def misplaced(session: SessionDep) -> list[dict[str, Any]]:
    """Items whose P(assigned slot) is below the misplaced threshold, most confident first."""
    return queries.misplaced_rows(session)


@router.get("/inventory/uncertain")
def uncertain(session: SessionDep) -> list[dict[str, Any]]:
    """Items that need a look (P(assigned slot) between the thresholds), with the reason in words."""
    return queries.uncertain_rows(session)


@router.get("/inventory/missing")
def missing(session: SessionDep, pass_id: str | None = None) -> dict[str, Any]:
    """Items the pass did not read, by its coverage (newest pass by default): missing (their slot
    covered and they unread in N covered passes in a row), unread (fewer so far) and not covered
    (their slot not covered: never missing)."""
    return queries.missing_items(session, pass_id=pass_id)


@router.get("/inventory/unexpected")
def unexpected(session: SessionDep, pass_id: str | None = None) -> dict[str, Any]:
    """EPCs the pass read that are not in the layout (newest pass by default)."""
    return queries.unexpected_epcs(session, pass_id=pass_id)


@router.get("/positions")
def positions(
    session: SessionDep,
    pass_id: str | None = Query(None, min_length=1),
    plugin: str | None = Query(None, min_length=1),
    status: Literal["in_place", "misplaced", "uncertain"] | None = None,
    gtin: str | None = Query(
        None,
        pattern=r"^([0-9]{8}|[0-9]{12,14})$",
        description="only the units of this product (GTIN-8/12/13/14, check digit verified) by their tags' EPCs",
    ),
) -> list[dict[str, Any]]:
    """Every located item, as ``shelfscan positions`` (``pass_id``/``plugin``: that pass's or
    plugin's newest estimates). With ``status``, the current positions with that slot decision,
    narrowed to those whose newest evidence came from ``pass_id``/``plugin`` when given: one pass's
    estimate alone is evidence, not a decision. With ``gtin``, where all units of that product are."""
    if status is None:
        return queries.item_positions(session, pass_id=pass_id, plugin=plugin, gtin=gtin)
    return [
        r
        for r in queries.item_positions(session, gtin=gtin)
        if r["status"] == status
        and (pass_id is None or r["pass_id"] == pass_id)
        and (plugin is None or r["plugin"] == plugin)
    ]
