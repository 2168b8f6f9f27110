"""Liveness, readiness and metrics: unauthenticated, for load balancers and Prometheus."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse, PlainTextResponse
from sqlalchemy import text
from sqlalchemy.exc import InterfaceError, OperationalError

from shelfscan.api.deps import EngineDep
from shelfscan.observability.metrics import DATABASE_UP, JOBS_IN_QUEUE, render

router = APIRouter(tags=["health"])


@router.get("/healthz")
def healthz() -> dict[str, str]:
    """The process is up (it does not touch the database)."""
    return {"status": "ok"}


@router.get("/readyz")
def readyz(engine: EngineDep) -> JSONResponse:
    """The database answers and its schema is at the revision this code needs."""
    from shelfscan.db.migrate import current_revision, head_revision

    try:
        with engine.connect() as connection:
            connection.execute(text("SELECT 1"))
        current = current_revision(engine)
    except Exception as exc:
        return JSONResponse(
            {"status": "unavailable", "database": f"unreachable: {type(exc).__name__}"}, status_code=503
        )
    head = head_revision()
    if current != head:
        return JSONResponse(
            {
                "status": "unavailable",
                "database": "reachable",
                "revision": current,
                "head": head,
                "detail": "run `shelfscan migrate`",
            },
            status_code=503,
        )
    return JSONResponse({"status": "ready", "database": "reachable", "revision": current})


@router.get("/metrics", response_class=PlainTextResponse)
def metrics(engine: EngineDep) -> PlainTextResponse:
    from sqlalchemy import func, select

    from shelfscan.jobs.models import Job

    # Metrics matter most while the database is down: the queue gauges go stale, the rest is served.
    try:
        with engine.connect() as connection:
            counts = dict(
                connection.execute(
                    select(Job.state, func.count())
                    .where(Job.state.in_(("queued", "running", "waiting")))
                    .group_by(Job.state)
                ).all()
            )
    except (OperationalError, InterfaceError):
        DATABASE_UP.labels().set(0)
    else:
        DATABASE_UP.labels().set(1)
        for state in ("queued", "running", "waiting"):
            JOBS_IN_QUEUE.labels(state=state).set(counts.get(state, 0))
    return PlainTextResponse(render(), media_type="text/plain; version=0.0.4; charset=utf-8")
