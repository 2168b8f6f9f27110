"""Passes: upload (streamed to disk, size-limited, idempotent like ``shelfscan ingest``), list, show."""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse
from starlette.background import BackgroundTask

from shelfscan.api.deps import IngestAccess, Offset, ReadAccess, ReadOrIngestAccess, SessionDep
from shelfscan.db.engine import session_scope
from shelfscan.errors import InputError, ShelfscanError
from shelfscan.ingest.pipeline import MAX_PASS_ID_CHARS, MAX_ROBOT_ID_CHARS
from shelfscan.observability.metrics import PASSES_UPLOADED, READS_INGESTED

router = APIRouter(prefix="/passes", tags=["passes"])
poses_router = APIRouter(prefix="/poses", tags=["passes"])

SUFFIXES = (".mcap", ".csv", ".csv.gz")


class TooLarge(ShelfscanError):
    status_code = 413


def pass_json(p: Any) -> dict[str, Any]:
    if isinstance(p, dict):
        return p
    iso = lambda v: None if v is None else v.isoformat()
    return {
        "pass_id": p.pass_id,
        "robot_id": p.robot_id,
        "site_id": p.site_id,
        "route_id": p.route_id,
        "started_at": iso(p.started_at),
        "ended_at": iso(p.ended_at),
        "source_name": p.source_name,
        "source_format": p.source_format,
        "reads_stored": p.reads_stored,
        "reads_rejected": p.reads_rejected,
        "rejected_reasons": p.rejected_reasons,
        "tags_seen": p.tags_seen,
        "status": p.status,
        "created_at": iso(p.created_at),
        "reads_pruned_at": iso(p.reads_pruned_at),
    }


def spool_folder(upload_dir: str | None) -> Path:
    """Where uploads are streamed to while they are ingested: one folder, so stale files can be found."""
    return Path(upload_dir or tempfile.gettempdir()) / "shelfscan-uploads"


def clean_stale_spool(upload_dir: str | None) -> int:
    """Remove spool files of processes that no longer run (killed mid-upload); returns how many.

    A spool file's name carries the pid of the server that wrote it, so servers sharing the folder
    never delete each other's uploads in progress.
    """
    folder = spool_folder(upload_dir)
    removed = 0
    for path in folder.glob("upload-*-*"):
        pid_text = path.name.split("-", 2)[1]
        if not pid_text.isdigit() or int(pid_text) == os.getpid():
            continue
        try:
            os.kill(int(pid_text), 0)
            continue  # alive: its upload is in progress
        except ProcessLookupError:
            pass
        except PermissionError:
            continue  # alive, under another user
        path.unlink(missing_ok=True)
        removed += 1
    return removed


async def _spool(request: Request, suffix: str) -> Path:
    """Stream the request body to a temporary file, enforcing the upload size limit."""
    settings = request.app.state.settings
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > settings.upload_max_bytes:
        raise TooLarge(
            f"body: {declared} bytes exceeds the upload limit of {settings.upload_max_bytes} bytes"
        )
    spool_dir = spool_folder(settings.upload_dir)
    spool_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f"upload-{os.getpid()}-", suffix=suffix, dir=spool_dir)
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
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Path(tmp)


def _poses_dir(settings: Any) -> Path:
    return Path(settings.upload_dir or tempfile.gettempdir()) / "shelfscan-poses"


@poses_router.post("", status_code=201, dependencies=[IngestAccess])
async def upload_poses(
    request: Request,
    filename: str = Query(
        ..., description="the poses MCAP's name (must end in .mcap)", pattern=r"\.[mM][cC][aA][pP]$"
    ),
) -> JSONResponse:
    """Upload the robot's transforms, recorded by its own stack, as an MCAP body.

    Answers ``poses_id``; a reads-only MCAP (from ``shelfscan collect``) is then uploaded to
    ``POST /v1/passes?poses_id=...``, the HTTP form of ``shelfscan ingest reads.mcap --poses``.
    """
    name = Path(filename).name
    if not name.lower().endswith(".mcap"):
        raise InputError(f"filename: {filename!r} must end in .mcap")
    tmp = await _spool(request, ".mcap")
    try:
        await run_in_threadpool(_check_poses, tmp, name)
        digest = await run_in_threadpool(_sha256, tmp)
        target = _poses_dir(request.app.state.settings) / f"{digest}.mcap"
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    return JSONResponse({"poses_id": digest, "filename": name}, status_code=201)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _check_poses(path: Path, name: str) -> None:
    from shelfscan.ingest.mcap import read_transforms

    read_transforms(path, name)  # raises InputError naming the file when there are no usable transforms


@router.post(
    "", status_code=201, dependencies=[IngestAccess], responses={200: {"description": "already ingested"}}
)
async def upload_pass(
    request: Request,
    filename: str = Query(
        ...,
        description="the file's name; its ending (.mcap, .csv, .csv.gz) gives the format",
        pattern=r"\.([mM][cC][aA][pP]|[cC][sS][vV]|[cC][sS][vV]\.[gG][zZ])$",
    ),
    pass_id: str | None = Query(
        None, description="overrides the pass id in the file", min_length=1, max_length=MAX_PASS_ID_CHARS
    ),
    robot_id: str | None = Query(None, min_length=1, max_length=MAX_ROBOT_ID_CHARS),
    poses_id: str | None = Query(
        None,
        description="robot transforms uploaded before to POST /v1/poses, for a reads-only MCAP",
        pattern=r"^[0-9a-f]{64}$",
    ),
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
    poses_path = None
    if poses_id is not None:
        if not re.fullmatch(r"[0-9a-f]{64}", poses_id):
            raise InputError(f"poses_id: {poses_id!r} is not an id returned by POST /v1/poses")
        poses_path = _poses_dir(settings) / f"{poses_id}.mcap"
        if not poses_path.is_file():
            raise InputError(f"poses_id: no poses file {poses_id} was uploaded", status_code=404)
    tmp = await _spool(request, suffix)
    try:
        engine = request.app.state.engine
        result, job_ids = await run_in_threadpool(
            _ingest_and_queue, engine, settings, str(tmp), name, pass_id, robot_id, poses_path
        )
    finally:
        tmp.unlink(missing_ok=True)
    PASSES_UPLOADED.labels(duplicate=str(bool(result.duplicate)).lower()).inc()
    if not result.duplicate:
        READS_INGESTED.labels(outcome="stored").inc(result.reads_stored)
        READS_INGESTED.labels(outcome="rejected").inc(result.reads_rejected)
    body = {
        "pass_id": result.pass_id,
        "reads_stored": result.reads_stored,
        "reads_rejected": result.reads_rejected,
        "rejected_reasons": result.rejected_reasons,
        "duplicate": result.duplicate,
        "job_ids": job_ids,
    }
    return JSONResponse(body, status_code=200 if result.duplicate else 201)


def _ingest_and_queue(
    engine,
    settings,
    path: str,
    name: str,
    pass_id: str | None,
    robot_id: str | None,  # type: ignore[no-untyped-def]
    poses_path: Path | None = None,
):
    from shelfscan.ingest.pipeline import ingest_file
    from shelfscan.jobs.queue import enqueue

    result = ingest_file(
        engine, Path(path), pass_id=pass_id, robot_id=robot_id, source_name=name, poses_path=poses_path
    )
    job_ids: list[int] = []
    if not result.duplicate:
        with session_scope(engine) as session:
            for plugin in settings.auto_localize_plugins:
                job = enqueue(
                    session,
                    "localize",
                    pass_pk=result.pass_pk,
                    plugin=plugin,
                    params={},
                    max_attempts=settings.job_max_attempts,
                )
                job_ids.append(job.id)
    return result, job_ids


@router.get("", dependencies=[ReadOrIngestAccess])
def list_passes(
    session: SessionDep, limit: int = Query(100, ge=1, le=1000), offset: Offset = 0
) -> list[dict[str, Any]]:
    """Passes, newest first."""
    from sqlalchemy import select

    from shelfscan.passes.models import Pass

    rows = session.scalars(
        select(Pass).order_by(Pass.created_at.desc(), Pass.id.desc()).limit(limit).offset(offset)
    )
    return [pass_json(p) for p in rows]


@router.get("/{pass_id}", dependencies=[ReadOrIngestAccess])
def show_pass(pass_id: str, session: SessionDep) -> dict[str, Any]:
    """One pass, with its reader phase calibration once it was localized.

    ``calibration`` is null before; else ``source`` (``reference_tags``, ``self``, ``prior`` or
    ``none``), ``modulus_rad`` (``2 pi``, or ``pi`` where the reader reports a pi ambiguity) and
    ``channels``: per reader, antenna port and carrier the offset and its sigma (radians, up to one
    constant per antenna), ``residual_rad`` (RMS of the calibrating tags' wrapped residuals on that
    channel: large values point at multipath or a bad channel) and the row's ``source``.
    """
    from shelfscan.calibration.service import calibration_json
    from shelfscan.passes.service import get_pass

    stored = get_pass(session, pass_id)
    return {**pass_json(stored), "calibration": calibration_json(session, stored.id)}


@router.get(
    "/{pass_id}/scene.mcap",
    dependencies=[ReadAccess],
    response_class=FileResponse,
    responses={
        200: {"content": {"application/octet-stream": {}}, "description": "the scene as an MCAP file"}
    },
)
async def pass_scene(pass_id: str, request: Request) -> FileResponse:
    """The pass as a Foxglove scene, the file ``shelfscan export foxglove`` writes (docs/foxglove.md).

    Antenna and robot poses over time, slots, reference tags, the pass's item and tag estimates
    with their one-sigma ellipsoids, and every tag's RSSI and phase as plottable series; for a
    pass whose raw reads were pruned, the layout and the estimates alone (said in its ``/log``).
    The file is built whole before it is sent.
    """
    settings = request.app.state.settings
    folder = Path(settings.upload_dir or tempfile.gettempdir())
    fd, tmp = tempfile.mkstemp(prefix="shelfscan-scene-", suffix=".mcap", dir=folder)
    os.close(fd)
    try:
        await run_in_threadpool(_write_scene_file, request.app.state.engine, pass_id, Path(tmp))
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return FileResponse(
        tmp,
        media_type="application/octet-stream",
        filename=f"{pass_id}.mcap",
        background=BackgroundTask(Path(tmp).unlink, missing_ok=True),
    )


def _write_scene_file(engine: Any, pass_id: str, path: Path) -> None:
    from shelfscan.reports.foxglove_scene import write_scene

    with path.open("wb") as out:
        write_scene(engine, pass_id, out)
