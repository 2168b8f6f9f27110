"""Looking up stored passes (the API, the CLI and the localization runner all call these)."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from shelfscan.errors import NotFoundError
from shelfscan.passes.models import Pass


def get_pass(session: Session, pass_id: str) -> Pass:
    """The pass ``pass_id``; NotFoundError if there is none."""
    found = session.scalar(select(Pass).where(Pass.pass_id == pass_id))
    if found is None:
        raise NotFoundError(f"pass {pass_id} not found")
    return found


def list_passes(
    session: Session,
    *,
    robot_id: str | None = None,
    site_id: str | None = None,
    status: str | None = None,
    limit: int = 100,
    offset: int = 0,
) -> Sequence[Pass]:
    """Passes, newest first (by ``started_at``, then by when they were stored)."""
    query = select(Pass)
    if robot_id is not None:
        query = query.where(Pass.robot_id == robot_id)
    if site_id is not None:
        query = query.where(Pass.site_id == site_id)
    if status is not None:
        query = query.where(Pass.status == status)
    query = query.order_by(Pass.started_at.desc().nulls_last(), Pass.id.desc()).limit(limit).offset(offset)
    return session.scalars(query).all()
