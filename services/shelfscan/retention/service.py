"""Dropping the raw reads of old passes.

Raw reads are the bulk of the data (see docs/benchmarks.md, storage), but once a pass is localized
the estimates are what the inventory and the reports use. Pruning deletes a pass's rows in
``read_blocks`` and marks the pass ``pruned``; the pass, its jobs, its estimates and everything reported
from them stay. Each pass is pruned in its own transaction, so an interrupted prune leaves every
pass either whole or pruned, never half of each, and never holds one huge transaction open
against a serving database.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timedelta

from sqlalchemy import Engine, delete, func, select, update

from shelfscan.db.base import utcnow
from shelfscan.db.engine import session_scope
from shelfscan.jobs.models import Job
from shelfscan.passes.models import Pass, ReadBlock

#: Jobs in these states may still be reading a pass's reads, so that pass waits for the next prune.
ACTIVE_JOB_STATES = ("queued", "running", "waiting")


@dataclass
class PruneResult:
    cutoff: datetime
    dry_run: bool
    passes_pruned: list[str] = field(default_factory=list)
    passes_skipped_busy: list[str] = field(default_factory=list)
    reads_deleted: int = 0

    def as_json(self) -> dict:
        return {
            "cutoff": self.cutoff.isoformat(),
            "dry_run": self.dry_run,
            "passes_pruned": len(self.passes_pruned),
            "reads_deleted": self.reads_deleted,
            "pass_ids": self.passes_pruned,
            "skipped_busy": self.passes_skipped_busy,
        }


def pass_age_reference(p: Pass) -> datetime:
    """When a pass happened: the robot's start time if the file said, else when it was ingested."""
    return p.started_at or p.created_at


def prune_reads(
    engine: Engine, older_than: timedelta, *, now: datetime | None = None, dry_run: bool = False
) -> PruneResult:
    """Delete the reads of every pass that happened before ``now - older_than``."""
    now = now or utcnow()
    result = PruneResult(cutoff=now - older_than, dry_run=dry_run)
    for pass_pk, pass_id in _candidates(engine, result.cutoff):
        with session_scope(engine) as session:
            busy = session.scalar(
                select(func.count())
                .select_from(Job)
                .where(Job.pass_pk == pass_pk, Job.state.in_(ACTIVE_JOB_STATES))
            )
            if busy:
                result.passes_skipped_busy.append(pass_id)
                continue
            n = session.scalar(select(func.sum(ReadBlock.n_reads)).where(ReadBlock.pass_pk == pass_pk)) or 0
            if not dry_run:
                session.execute(delete(ReadBlock).where(ReadBlock.pass_pk == pass_pk))
                session.execute(
                    update(Pass).where(Pass.id == pass_pk).values(status="pruned", reads_pruned_at=now)
                )
            result.reads_deleted += int(n)
            result.passes_pruned.append(pass_id)
    return result


def _candidates(engine: Engine, cutoff: datetime) -> list[tuple[int, str]]:
    # The passes table is small (one row per robot pass); filtering in Python keeps the date
    # comparison identical on SQLite, which stores datetimes as text, and PostgreSQL.
    with session_scope(engine) as session:
        rows = session.scalars(select(Pass).where(Pass.status != "pruned").order_by(Pass.id)).all()
        return [(p.id, p.pass_id) for p in rows if pass_age_reference(p) < cutoff]


def prune_configured(
    engine: Engine, reads_retention: str | None, *, now: datetime | None = None
) -> PruneResult | None:
    """The nightly job's retention step: prune by the ``reads_retention`` setting, if it is set."""
    from shelfscan.retention.duration import parse_age

    if not reads_retention:
        return None
    return prune_reads(engine, parse_age(reads_retention, what="SHELFSCAN_READS_RETENTION"), now=now)
