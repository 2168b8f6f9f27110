"""Localizing stored passes again: every pass started in a time range, oldest first, each as a
recorded localize job, so that positions computed by older plugins or older rules are recomputed
(``shelfscan localize --since DATE``; docs/operations.md).

A pass whose raw reads were pruned cannot be localized again: it is skipped with a message, and its
stored estimates stay. One failing pass does not stop the others; it is listed with its error.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable, Mapping
from datetime import UTC, date, datetime, time
from typing import Any

from sqlalchemy import Engine, func, select
from sqlalchemy.orm import Session

from shelfscan.errors import InputError, ShelfscanError
from shelfscan.flows.localize_pass import run_localization
from shelfscan.jobs.models import Job
from shelfscan.jobs.service import create_job, mark_failed, mark_running, mark_succeeded
from shelfscan.observability.progress import board
from shelfscan.passes.models import Pass


def parse_when(value: str, *, field: str) -> datetime:
    """An ISO date (midnight UTC) or date-time (UTC where it names no zone) from the command line."""
    text = value.strip()
    try:
        if len(text) == 10:
            return datetime.combine(date.fromisoformat(text), time(), tzinfo=UTC)
        when = datetime.fromisoformat(text.replace("Z", "+00:00").replace("z", "+00:00"))
    except ValueError:
        raise InputError(
            f"{field}: {value!r} is not an ISO date or date-time (YYYY-MM-DD or YYYY-MM-DDTHH:MM[:SS][Z])"
        ) from None
    return when.replace(tzinfo=UTC) if when.tzinfo is None else when.astimezone(UTC)


def passes_between(session: Session, since: datetime, until: datetime | None) -> list[tuple[int, str, Any]]:
    """``(pk, pass_id, reads_pruned_at)`` of the passes started in ``[since, until)``, oldest first;
    a pass's start is its ingestion time where the file gave none."""
    started = func.coalesce(Pass.started_at, Pass.created_at)
    query = select(Pass.id, Pass.pass_id, Pass.reads_pruned_at).where(started >= since)
    if until is not None:
        query = query.where(started < until)
    return [tuple(r) for r in session.execute(query.order_by(started, Pass.id))]


def start_job(engine: Engine, pass_id: str, plugin: str, params: Mapping[str, Any], *, owner: str) -> int:
    """Record a localize job for the pass as running (the pass may be unknown: the run says so)."""
    with Session(engine) as session, session.begin():
        pass_pk = session.scalar(select(Pass.id).where(Pass.pass_id == pass_id))
        job = create_job(session, pass_pk=pass_pk, plugin=plugin, params=dict(params))
        mark_running(session, job, owner=owner)
        return job.id


def finish_job(
    engine: Engine, job_id: int, summary: dict[str, Any] | None, error: BaseException | None
) -> str | None:
    """Mark the job succeeded with ``summary``, or failed with ``error``; returns the error as stored."""
    with Session(engine) as session, session.begin():
        job = session.get(Job, job_id)
        if error is None:
            mark_succeeded(session, job, summary or {})
            return None
        message = str(error) if isinstance(error, ShelfscanError) else traceback.format_exc(limit=5)
        mark_failed(session, job, message or type(error).__name__)
        return message


def relocalize(
    engine: Engine,
    *,
    since: datetime,
    until: datetime | None = None,
    plugin: str = "auto",
    params: Mapping[str, Any] | None = None,
    say: Callable[[str], None] = lambda message: None,
) -> dict[str, Any]:
    """Localize again every stored pass started in ``[since, until)``, oldest first.

    ``say`` gets one line of progress per pass. Returns what was localized, skipped and failed.
    """
    if until is not None and until <= since:
        raise InputError(
            f"--until ({until:%Y-%m-%dT%H:%M:%SZ}) must be after --since ({since:%Y-%m-%dT%H:%M:%SZ})"
        )
    with Session(engine) as session:
        passes = passes_between(session, since, until)
    localized: list[dict[str, Any]] = []
    skipped: list[dict[str, Any]] = []
    failed: list[dict[str, Any]] = []
    # a bar over the passes on a terminal; each pass says its own line anyway
    with board().task("relocalize", total=len(passes), unit="passes", lines=False) as task:
        for n, (_, pass_id, pruned_at) in enumerate(passes, start=1):
            task.update(n - 1)
            head = f"relocalize {n}/{len(passes)}: pass {pass_id}"
            if pruned_at is not None:
                reason = f"its raw reads were pruned on {pruned_at:%Y-%m-%d}; its stored estimates stay"
                say(f"{head}: skipped, {reason}")
                skipped.append({"pass_id": pass_id, "reason": reason})
                continue
            say(f"{head}: localizing with {plugin}")
            job_id = start_job(engine, pass_id, plugin, params or {}, owner="cli:relocalize")
            try:
                summary = run_localization(engine, pass_id, plugin, dict(params or {}), job_pk=job_id)
            except Exception as exc:  # one broken pass must not keep the others from being redone
                finish_job(engine, job_id, None, exc)
                error = str(exc) if isinstance(exc, ShelfscanError) else f"{type(exc).__name__}: {exc}"
                say(f"{head}: failed: {error}")
                failed.append({"pass_id": pass_id, "job_id": job_id, "error": error})
                continue
            finish_job(engine, job_id, summary, None)
            localized.append(
                {
                    "pass_id": pass_id,
                    "job_id": job_id,
                    "tags_located": summary["tags_located"],
                    "items_located": summary["items_located"],
                }
            )
        task.update(len(passes))
    return {
        "since": since.strftime("%Y-%m-%dT%H:%M:%SZ"),
        "until": None if until is None else until.strftime("%Y-%m-%dT%H:%M:%SZ"),
        "plugin": plugin,
        "passes": len(passes),
        "localized": localized,
        "skipped": skipped,
        "failed": failed,
    }
