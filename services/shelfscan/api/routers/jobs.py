"""Jobs over HTTP: list, show, and start a localization run."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, Query
from pydantic import BaseModel, Field

from shelfscan.api.deps import AdminAccess, Offset, ReadOrIngestAccess, RowId, SessionDep, SettingsDep
from shelfscan.jobs import runs

router = APIRouter(prefix="/jobs", tags=["jobs"])


class LocalizeRequest(BaseModel):
    pass_id: str = Field(..., min_length=1)
    plugin: str = Field("auto", min_length=1)
    params: dict[str, Any] = Field(default_factory=dict)


@router.get("", dependencies=[ReadOrIngestAccess])
def list_jobs(
    session: SessionDep,
    state: Literal["queued", "running", "waiting", "succeeded", "failed"] | None = None,
    pass_id: str | None = None,
    kind: str | None = None,
    limit: int = Query(100, ge=1, le=1000),
    offset: Offset = 0,
) -> list[dict[str, Any]]:
    return runs.list_jobs(session, state=state, pass_id=pass_id, kind=kind, limit=limit, offset=offset)


@router.get("/{job_id}", dependencies=[ReadOrIngestAccess])
def show_job(job_id: RowId, session: SessionDep) -> dict[str, Any]:
    """State, attempts, timings, error and result of one job; for a sharded localization also its
    ``progress``: shards done / total, reads done / total, reads per second and the ETA."""
    return runs.get_job_json(session, job_id)


@router.post("", status_code=202, dependencies=[AdminAccess])
def start_job(body: LocalizeRequest, session: SessionDep, settings: SettingsDep) -> dict[str, Any]:
    """Queue a localization run of ``plugin`` (default ``auto``) with ``params`` on a pass."""
    return runs.start_localization(
        session, body.pass_id, body.plugin, body.params, max_attempts=settings.job_max_attempts
    )
