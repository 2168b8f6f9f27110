"""What "the night of date D" is, for every report about a night (the nightly run, EPCIS export).

The night of ``D`` is the 24 hours before ``D`` at ``night_ends_hour_utc``; a pass belongs to it
by its start time (its ingestion time when the file gave none).
"""

from __future__ import annotations

from datetime import UTC, date, datetime, time, timedelta
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from shelfscan.config import Settings
from shelfscan.db.base import utcnow
from shelfscan.errors import InputError
from shelfscan.passes.models import Pass


def night_window(day: date, settings: Settings) -> tuple[datetime, datetime]:
    end = datetime.combine(day, time(hour=settings.night_ends_hour_utc), tzinfo=UTC)
    try:
        return end - timedelta(days=1), end
    except OverflowError:  # the first day there is: its night starts at the first time there is
        return datetime.min.replace(tzinfo=UTC), end


def parse_date(value: str | date | None) -> date:
    if value is None:
        return utcnow().date()
    if isinstance(value, date):
        return value
    try:
        return date.fromisoformat(value)
    except ValueError as exc:
        raise InputError(f"date: {value!r} is not an ISO date (YYYY-MM-DD)") from exc


def pass_started() -> Any:
    """A pass's start time as the nights count it."""
    return func.coalesce(Pass.started_at, Pass.created_at)


def night_passes(session: Session, day: date, settings: Settings) -> list[tuple[int, str]]:
    """``(pass_pk, pass_id)`` of the passes of the night of ``day``, oldest first."""
    start, end = night_window(day, settings)
    started = pass_started()
    return [
        (pk, pass_id)
        for pk, pass_id in session.execute(
            select(Pass.id, Pass.pass_id).where(started >= start, started < end).order_by(started, Pass.id)
        )
    ]
