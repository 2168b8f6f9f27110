"""The job queue on the jobs table: enqueue, claim with a lease, renew it, finish, retry, fail.

Claiming takes the oldest runnable job - queued and due, or running under a lease that has expired
(its worker died) - with ``SELECT ... FOR UPDATE SKIP LOCKED`` on PostgreSQL, so any number of
workers on any hosts never block on or take the same row. Every state change is a conditional
``UPDATE`` that names the state (and lease owner) it expects, which fences off a worker that lost
its lease and makes claiming safe on SQLite too, where ``FOR UPDATE`` does not exist.

Lease times come from the workers' clocks: hosts must keep time (NTP) to within a small fraction
of ``job_lease_s``.

A job may have children (``parent_pk``): a parent that has queued its parts calls
:func:`wait_for_children` and leaves the queue as ``waiting``; the transaction that brings its last
child to a final state (succeeded, or failed for good) queues the parent again, which then runs its
last step once. Both sides lock the parent's row first, so on PostgreSQL two children finishing at
once, or a child finishing while its parent goes to wait, cannot both miss the wake-up.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import Engine, and_, or_, select, update
from sqlalchemy.orm import Session

from shelfscan.db.base import utcnow
from shelfscan.db.engine import session_scope
from shelfscan.jobs.models import FINAL_JOB_STATES, Job
from shelfscan.jobs.service import create_job


@dataclass(frozen=True)
class ClaimedJob:
    """What a worker needs of a job it holds; a plain value, so no session has to stay open."""

    id: int
    kind: str
    pass_pk: int | None
    plugin: str | None
    params: dict[str, Any]
    attempts: int
    max_attempts: int
    #: the worker holding the lease (what a handler recording its own outcome must name)
    owner: str = ""
    parent_pk: int | None = None


@dataclass(frozen=True)
class Recorded:
    """What a handler returns when it recorded its job's outcome itself, in the transaction of its
    work (:func:`succeed_in`, :func:`wait_for_children`): the worker then records nothing more.
    ``kept`` is False when the lease had been taken over and the work was rolled back; ``parked``
    when the job was left ``waiting`` for its children rather than finished."""

    kept: bool
    parked: bool = False


def enqueue(
    session: Session,
    kind: str,
    *,
    pass_pk: int | None = None,
    plugin: str | None = None,
    params: dict[str, Any] | None = None,
    max_attempts: int = 3,
    run_after: datetime | None = None,
    parent_pk: int | None = None,
) -> Job:
    job = create_job(
        session, pass_pk=pass_pk, plugin=plugin, params=params or {}, kind=kind, max_attempts=max_attempts
    )
    if run_after is not None:
        job.run_after = run_after
    if parent_pk is not None:
        job.parent_pk = parent_pk
        session.flush()
    return job


def _runnable(now: datetime):  # type: ignore[no-untyped-def]
    return or_(
        and_(Job.state == "queued", Job.run_after <= now),
        and_(Job.state == "running", Job.lease_expires_at < now),
    )


def claim(
    engine: Engine,
    owner: str,
    lease_s: float,
    *,
    kinds: list[str] | None = None,
    parent_pk: int | None = None,
) -> ClaimedJob | None:
    """Take the next runnable job for ``owner`` (of ``kinds``; with ``parent_pk``, only that job's
    children), or None when there is nothing to do."""
    while True:
        now = utcnow()
        with session_scope(engine) as session:
            query = select(Job).where(_runnable(now)).order_by(Job.run_after, Job.id).limit(1)
            if kinds is not None:
                query = query.where(Job.kind.in_(kinds))
            if parent_pk is not None:
                query = query.where(Job.parent_pk == parent_pk)
            job = session.scalars(query.with_for_update(skip_locked=True)).first()
            if job is None:
                return None
            if job.state == "running" and job.attempts >= job.max_attempts:
                # Its last worker died holding it: no attempts are left to give.
                session.execute(
                    update(Job)
                    .where(Job.id == job.id, Job.state == "running")
                    .values(
                        state="failed",
                        finished_at=now,
                        lease_owner=None,
                        lease_expires_at=None,
                        error=f"worker {job.lease_owner} stopped renewing its lease during attempt {job.attempts} "
                        f"of {job.max_attempts}",
                    )
                )
                _wake_parent(session, job.parent_pk)
                continue
            claimed = ClaimedJob(
                id=job.id,
                kind=job.kind,
                pass_pk=job.pass_pk,
                plugin=job.plugin,
                params=dict(job.params or {}),
                attempts=job.attempts + 1,
                max_attempts=job.max_attempts,
                owner=owner,
                parent_pk=job.parent_pk,
            )
            won = session.execute(
                update(Job)
                .where(Job.id == job.id, Job.state == job.state, Job.attempts == job.attempts)
                .values(
                    state="running",
                    attempts=claimed.attempts,
                    lease_owner=owner,
                    lease_expires_at=now + timedelta(seconds=lease_s),
                    started_at=now,
                    error=None,
                )
                .execution_options(synchronize_session=False)
            ).rowcount
            if won != 1:
                continue  # another worker took it between our read and our write (SQLite)
            return claimed


def renew(engine: Engine, job_id: int, owner: str, lease_s: float) -> bool:
    """Extend ``owner``'s lease; False when the job is no longer theirs."""
    with session_scope(engine) as session:
        return _update_held(session, job_id, owner, lease_expires_at=utcnow() + timedelta(seconds=lease_s))


def succeed(engine: Engine, job_id: int, owner: str, result: dict[str, Any]) -> bool:
    with session_scope(engine) as session:
        return succeed_in(session, job_id, owner, result)


def succeed_in(session: Session, job_id: int, owner: str, result: dict[str, Any]) -> bool:
    """Mark the job succeeded inside the caller's transaction, so that its results and its
    completion commit together (or not at all: False when ``owner`` no longer holds it, and the
    caller must roll back)."""
    parent_pk = session.scalar(select(Job.parent_pk).where(Job.id == job_id))
    if parent_pk is not None:
        _lock(session, parent_pk)
    won = _update_held(
        session,
        job_id,
        owner,
        state="succeeded",
        finished_at=utcnow(),
        result=result,
        lease_owner=None,
        lease_expires_at=None,
    )
    if won:
        _wake_parent(session, parent_pk)
    return won


def wait_for_children(session: Session, job: ClaimedJob, result: dict[str, Any]) -> bool:
    """Park the running ``job`` as ``waiting`` (``result`` shown meanwhile) until its last child
    finishes; at once back to ``queued`` when none is left unfinished. Waiting gives its attempt
    back: only runs of the job's own steps count against ``max_attempts``. False when the job was
    no longer ``job.owner``'s (the caller must roll back)."""
    _lock(session, job.id)
    won = _update_held(
        session,
        job.id,
        job.owner,
        state="waiting",
        attempts=job.attempts - 1,
        result=result,
        lease_owner=None,
        lease_expires_at=None,
    )
    if won:
        _wake(session, job.id)
    return won


def _update_held(session: Session, job_id: int, owner: str | None, **values: Any) -> bool:
    """Set ``values`` on the job if it is still running under ``owner``'s lease; False when it is
    not (the lease was taken over, or the job ended meanwhile)."""
    held = (Job.id == job_id, Job.state == "running", Job.lease_owner == owner)
    statement = update(Job).where(*held).values(**values).execution_options(synchronize_session=False)
    return session.execute(statement).rowcount == 1


def _lock(session: Session, job_id: int) -> None:
    """Hold the job's row until the transaction ends (PostgreSQL; SQLite serializes writers anyway)."""
    session.execute(select(Job.id).where(Job.id == job_id).with_for_update())


def _wake_parent(session: Session, parent_pk: int | None) -> None:
    if parent_pk is not None:
        _lock(session, parent_pk)
        _wake(session, parent_pk)


def _wake(session: Session, parent_pk: int) -> None:
    """Queue the waiting ``parent_pk`` again when none of its children is left unfinished."""
    unfinished = session.scalar(
        select(Job.id).where(Job.parent_pk == parent_pk, Job.state.not_in(FINAL_JOB_STATES)).limit(1)
    )
    if unfinished is None:
        session.execute(
            update(Job)
            .where(Job.id == parent_pk, Job.state == "waiting")
            .values(state="queued", run_after=utcnow())
            .execution_options(synchronize_session=False)
        )


def retry_delay_s(attempt: int, backoff_s: float) -> float:
    """Wait before the attempt after ``attempt``: ``backoff * 2**(attempt - 1)``."""
    return backoff_s * 2 ** max(attempt - 1, 0)


def fail(
    engine: Engine, job: ClaimedJob, owner: str, error: str, backoff_s: float, *, retry: bool = True
) -> str | None:
    """Record a failed attempt: back to ``queued`` after a backoff while attempts remain, else
    ``failed``. Returns the new state, or None when the job was no longer ``owner``'s."""
    now = utcnow()
    final = not retry or job.attempts >= job.max_attempts
    values: dict[str, Any] = {"error": error, "lease_owner": None, "lease_expires_at": None}
    if final:
        values.update(state="failed", finished_at=now)
    else:
        values.update(
            state="queued", run_after=now + timedelta(seconds=retry_delay_s(job.attempts, backoff_s))
        )
    with session_scope(engine) as session:
        if final and job.parent_pk is not None:
            _lock(session, job.parent_pk)
        changed = _update_held(session, job.id, owner, **values)
        if changed and final:
            _wake_parent(session, job.parent_pk)
    return values["state"] if changed else None
