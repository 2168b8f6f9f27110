"""The built-in job kinds, each a flow: ``localize`` (a plugin on a pass, then the items' current
positions; split into ``localize_shard`` children, see :mod:`shelfscan.flows.localize_shards`)
and ``nightly``. Workers get them, with any configured extra kinds, from :func:`job_kinds`.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import Engine, select

from shelfscan.config import Settings
from shelfscan.db.engine import session_scope
from shelfscan.errors import NotFoundError
from shelfscan.flows import localize_shards
from shelfscan.flows.localize_pass import run_localization
from shelfscan.flows.nightly import run_nightly as nightly
from shelfscan.jobs.kinds import Handler, load_kinds, plain_result
from shelfscan.jobs.queue import ClaimedJob, Recorded
from shelfscan.passes.models import Pass


def run_localize(engine: Engine, job: ClaimedJob, settings: Settings) -> dict[str, Any] | Recorded:
    if localize_shards.shardable(job.plugin or "auto", settings):
        return localize_shards.run_parent(engine, job, settings)
    with session_scope(engine) as session:
        pass_id = session.scalar(select(Pass.pass_id).where(Pass.id == job.pass_pk))
    if pass_id is None:
        raise NotFoundError(f"job {job.id}: pass {job.pass_pk} no longer exists")
    return plain_result(
        run_localization(engine, pass_id, job.plugin or "auto", job.params or None, job_pk=job.id)
    )


def run_nightly(engine: Engine, job: ClaimedJob, settings: Settings) -> dict[str, Any]:
    return nightly(
        engine,
        settings,
        date=job.params.get("date"),
        schedule=job.params.get("schedule", "manual"),
        period=job.params.get("period"),
        job_pk=job.id,
    )


BUILTIN: dict[str, Handler] = {
    "localize": run_localize,
    localize_shards.SHARD_KIND: localize_shards.run_shard,
    "nightly": run_nightly,
}


def job_kinds(settings: Settings) -> dict[str, Handler]:
    """The built-in kinds plus those of ``settings.job_kind_modules``."""
    return load_kinds(settings, BUILTIN)
