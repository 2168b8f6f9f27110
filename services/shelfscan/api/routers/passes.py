"""Passes: upload (streamed to disk, size-limited, idempotent like ``shelfscan ingest``), list, show."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from shelfscan.api.deps import IngestAccess, ReadOrIngestAccess, SessionDep
from shelfscan.db.engine import session_scope
from shelfscan.errors import InputError, ShelfscanError
from shelfscan.observability.metrics import PASSES_UPLOADED

router = APIRouter(prefix="/passes", tags=["passes"])

SUFFIXES = (".mcap", ".csv", ".csv.gz")


class TooLarge(ShelfscanError):
    status_code = 413


def pass_json(p: Any) -> dict[str, Any]:
    if isinstance(p, dict):
        return p
    iso = lambda v: None if v is None else v.isoformat()
    return {"pass_id": p.pass_id, "robot_id": p.robot_id, "site_id": p.site_id, "route_id": p.route_id,
            "started_at": iso(p.started_at), "ended_at": iso(p.ended_at), "source_name": p.source_name,
            "source_format": p.source_format, "reads_stored": p.reads_stored, "reads_rejected": p.reads_rejected,
            "rejected_reasons": p.rejected_reasons, "tags_seen": p.tags_seen, "status": p.status,
            "created_at": iso(p.created_at), "reads_pruned_at": iso(p.reads_pruned_at)}


@router.post("", status_code=201, dependencies=[IngestAccess], responses={200: {"description": "already ingested"}})
async def upload_pass(
    request: Request,
    filename: str = Query(..., description="the file's name; its ending (.mcap, .csv, .csv.gz) gives the format"),
    pass_id: str | None = Query(None, description="overrides the pass id in the file"),
    robot_id: str | None = Query(None),
) -> JSONResponse:
    """Upload one pass as the request body (``Content-Type: application/octet-stream``).

    A file already ingested is recognised and answered with ``duplicate: true`` (200). A new pass
    (201) queues localization with the plugins of the ``auto_localize_plugins`` setting.
    """
    settings = request.app.state.settings
    name = Path(filename).name
    suffix = next((s for s in sorted(SUFFIXES, key=len, reverse=True) if name.lower().endswith(s)), None)
    if suffix is None:
        raise InputError(f"filename: {filename!r} must end in {', '.join(SUFFIXES)}")
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > settings.upload_max_bytes:
        raise TooLarge(f"body: {declared} bytes exceeds the upload limit of {settings.upload_max_bytes} bytes")
    spool_dir = settings.upload_dir or None
    if spool_dir:
        os.makedirs(spool_dir, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="upload-", suffix=suffix, dir=spool_dir)
    try:
        size = 0
        with os.fdopen(fd, "wb") as out:
            async for chunk in request.stream():
                size += len(chunk)
                if size > settings.upload_max_bytes:
                    raise TooLarge(f"body: more than the upload limit of {settings.upload_max_bytes} bytes")
                out.write(chunk)
        if size == 0:
            raise InputError("body: the upload is empty")
        engine = request.app.state.engine
        result, job_ids = await run_in_threadpool(_ingest_and_queue, engine, settings, tmp, name, pass_id, robot_id)
    finally:
        Path(tmp).unlink(missing_ok=True)
    PASSES_UPLOADED.labels(duplicate=str(bool(result.duplicate)).lower()).inc()
    body = {"pass_id": result.pass_id, "reads_stored": result.reads_stored, "reads_rejected": result.reads_rejected,
            "rejected_reasons": result.rejected_reasons, "duplicate": result.duplicate, "job_ids": job_ids}
    return JSONResponse(body, status_code=200 if result.duplicate else 201)


def _ingest_and_queue(engine, settings, path: str, name: str, pass_id: str | None, robot_id: str | None):  # type: ignore[no-untyped-def]
    from shelfscan.ingest.pipeline import ingest_file
    from shelfscan.jobs.queue import enqueue

    result = ingest_file(engine, Path(path), pass_id=pass_id, robot_id=robot_id, source_name=name)
    job_ids: list[int] = []
    if not result.duplicate:
        with session_scope(engine) as session:
            for plugin in settings.auto_localize_plugins:
                job = enqueue(session, "localize", pass_pk=result.pass_pk, plugin=plugin, params={},
                              max_attempts=settings.job_max_attempts)
                job_ids.append(job.id)
    return result, job_ids


@router.get("", dependencies=[ReadOrIngestAccess])
def list_passes(session: SessionDep, limit: int = Query(100, ge=1, le=1000), offset: int = Query(0, ge=0)) -> list[dict[str, Any]]:
    """Passes, newest first."""
    from sqlalchemy import select

    from shelfscan.passes.models import Pass

    rows = session.scalars(select(Pass).order_by(Pass.created_at.desc(), Pass.id.desc()).limit(limit).offset(offset))
    return [pass_json(p) for p in rows]


@router.get("/{pass_id}", dependencies=[ReadOrIngestAccess])
def show_pass(pass_id: str, session: SessionDep) -> dict[str, Any]:
    from sqlalchemy import select

    from shelfscan.errors import NotFoundError
    from shelfscan.passes.models import Pass

    stored = session.scalar(select(Pass).where(Pass.pass_id == pass_id))
    if stored is None:
        raise NotFoundError(f"pass {pass_id!r} does not exist")
    return pass_json(stored)
