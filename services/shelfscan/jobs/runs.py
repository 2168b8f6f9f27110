"""Starting localization runs through the queue, and describing jobs, for the API and the CLI."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from shelfscan.db.base import utcnow
from shelfscan.errors import InputError, NotFoundError
from shelfscan.jobs.models import FINAL_JOB_STATES, JOB_STATES, Job
from shelfscan.jobs.queue import enqueue
from shelfscan.passes.models import Pass


def job_json(job: Job, pass_id: str | None = None, progress: dict[str, Any] | None = None) -> dict[str, Any]:
    iso = lambda v: None if v is None else v.isoformat()
    duration_s = None
    if job.started_at and job.finished_at:
        duration_s = round((job.finished_at - job.started_at).total_seconds(), 3)
    return {
        "job_id": job.id,
        "kind": job.kind,
        "parent_job_id": job.parent_pk,
        "pass_id": pass_id,
        "plugin": job.plugin,
        "params": job.params,
        "state": job.state,
        "attempts": job.attempts,
        "max_attempts": job.max_attempts,
        "created_at": iso(job.created_at),
        "run_after": iso(job.run_after),
        "started_at": iso(job.started_at),
        "finished_at": iso(job.finished_at),
        "duration_s": duration_s,
        "lease_owner": job.lease_owner,
        "lease_expires_at": iso(job.lease_expires_at),
        "error": job.error,
        "result": job.result,
        "progress": progress,
    }


def progress_of(session: Session, jobs: list[Job]) -> dict[int, dict[str, Any]]:
    """Progress of the jobs among ``jobs`` that have children (a sharded localization): shards
    done / total, reads done / total, reads per second over the wall time since the first shard
    started, and the time left at that rate."""
    parents = {j.id: j for j in jobs if (j.result or {}).get("shards_total") is not None}
    if not parents:
        return {}
    rows = session.execute(
        select(Job.parent_pk, Job.state, Job.result, Job.started_at, Job.finished_at).where(
            Job.parent_pk.in_(sorted(parents))
        )
    ).all()
    out: dict[int, dict[str, Any]] = {}
    now = utcnow()
    for parent_id, parent in parents.items():
        children = [r for r in rows if r.parent_pk == parent_id]
        done = [r for r in children if r.state == "succeeded"]
        reads_total = int((parent.result or {}).get("reads_total") or 0)
        reads_done = sum(int((r.result or {}).get("reads", 0)) for r in done)
        started = [r.started_at for r in children if r.started_at is not None]
        unfinished = any(r.state not in FINAL_JOB_STATES for r in children)
        finished = [r.finished_at for r in done if r.finished_at is not None]
        end = now if unfinished or not finished else max(finished)
        elapsed_s = (end - min(started)).total_seconds() if started else 0.0
        rate = reads_done / elapsed_s if elapsed_s > 0 and reads_done else None
        out[parent_id] = {
            "shards_total": len(children),
            "shards_done": len(done),
            "shards_running": sum(1 for r in children if r.state == "running"),
            "shards_failed": sum(1 for r in children if r.state == "failed"),
            "reads_total": reads_total,
            "reads_done": reads_done,
            "reads_per_s": None if rate is None else round(rate, 1),
            "eta_s": 0.0
            if reads_done >= reads_total and not unfinished
            else (None if rate is None else round((reads_total - reads_done) / rate, 1)),
        }
    return out


def get_job_json(session: Session, job_id: int) -> dict[str, Any]:
    row = session.execute(
        select(Job, Pass.pass_id).outerjoin(Pass, Pass.id == Job.pass_pk).where(Job.id == job_id)
    ).first()
    if row is None:
        raise NotFoundError(f"job {job_id} does not exist")
    return job_json(row[0], row[1], progress_of(session, [row[0]]).get(job_id))


def list_jobs(
    session: Session,
    *,
    state: str | None = None,
    pass_id: str | None = None,
    kind: str | None = None,
    limit: int = 100,
    offset: int = 0,
) -> list[dict[str, Any]]:
    query = select(Job, Pass.pass_id).outerjoin(Pass, Pass.id == Job.pass_pk)
    if state is not None:
        if state not in JOB_STATES:
            raise InputError(f"state: {state!r} is not a job state ({', '.join(JOB_STATES)})")
        query = query.where(Job.state == state)
    if pass_id is not None:
        query = query.where(Pass.pass_id == pass_id)
    if kind is not None:
        query = query.where(Job.kind == kind)
    rows = session.execute(query.order_by(Job.id.desc()).limit(limit).offset(offset)).all()
    progress = progress_of(session, [job for job, _ in rows])
    return [job_json(job, p, progress.get(job.id)) for job, p in rows]


def start_localization(
    session: Session,
    pass_id: str,
    plugin: str = "auto",
    params: dict[str, Any] | None = None,
    *,
    max_attempts: int = 3,
) -> dict[str, Any]:
    """Queue a localization run, checking the pass, plugin and parameters first so that bad input
    is refused before anything is stored."""
    from shelfscan.localize.registry import installed, validate_params

    if not isinstance(params, dict):
        raise InputError("params: must be an object of parameter names to values")
    pass_pk = session.scalar(select(Pass.id).where(Pass.pass_id == pass_id))
    if pass_pk is None:
        raise NotFoundError(f"pass {pass_id!r} does not exist")
    registry = installed()
    if plugin == "auto":
        known = {f"{p.name}.{k}" for p in registry.plugins.values() for k in p.cls.Params.model_fields}
        known |= {k for p in registry.plugins.values() for k in p.cls.Params.model_fields}
        unknown = sorted(set(params) - known)
        if unknown:
            raise InputError(f"params: {unknown[0]!r} is a parameter of none of the installed plugins")
    else:
        if plugin not in registry.plugins:
            raise InputError(
                f"plugin: no localization plugin named {plugin!r} "
                f"(installed: {', '.join(registry.names()) or 'none'}, or auto)"
            )
        validate_params(registry.get(plugin), params)
    job = enqueue(
        session, "localize", pass_pk=pass_pk, plugin=plugin, params=params, max_attempts=max_attempts
    )
    return job_json(job, pass_id)
