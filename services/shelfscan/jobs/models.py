"""The jobs table: the record of every localization run (and of scheduled work)."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import ForeignKey, Index, Integer, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from shelfscan.db.base import Base, JsonType, UtcDateTime, utcnow

#: ``waiting``: a parent job whose children are not all finished; the last child to finish queues it again
JOB_STATES = ("queued", "running", "waiting", "succeeded", "failed")
#: states a job never leaves
FINAL_JOB_STATES = ("succeeded", "failed")


class Job(Base):
    __tablename__ = "jobs"
    __table_args__ = (Index("ix_jobs_state_run_after", "state", "run_after"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(32), default="localize")
    #: the job this one is a part of (a shard of a sharded localization); deleted with it
    parent_pk: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    pass_pk: Mapped[int | None] = mapped_column(ForeignKey("passes.id", ondelete="CASCADE"), index=True)
    plugin: Mapped[str | None] = mapped_column(String(64))
    params: Mapped[dict] = mapped_column(JsonType, default=dict)
    state: Mapped[str] = mapped_column(String(16), default="queued")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    run_after: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    lease_owner: Mapped[str | None] = mapped_column(String(128))
    lease_expires_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    finished_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    error: Mapped[str | None] = mapped_column(Text)
    result: Mapped[dict | None] = mapped_column(JsonType)
    #: what a parent computed once for all its children (a pass's calibration and sweeps); not shown
    context: Mapped[dict | None] = mapped_column(JsonType)
