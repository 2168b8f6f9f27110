"""The flow "localize a stored pass" split into shards, so that any number of workers share a night.

A localization is one parent job (kind ``localize``) and one child job per shard (kind
``localize_shard``):

1. **plan** (the parent, once): calibrate the pass (stored, as for an unsharded run), find the
   sweeps of the whole trajectory, and split its tags into shards - one per aisle of the
   layout, and the tags outside any aisle in shards of at most ``localize_shard_tags`` tags (an
   item's tags never split). The calibration and the sweeps go into the parent's ``context``,
   and the children are queued in the transaction that parks the parent as ``waiting``. It never
   holds the pass's reads (:func:`plan_data`): the EPCs come from the blocks' keys, the
   calibration loads only the tags it uses, the sweeps are streamed.
2. **shard** (a child, on any worker): load only its tags' reads (and the reference tags'),
   localize them with the shared calibration and sweeps and the pass's slots, and write its
   estimates in the transaction that marks it succeeded: exactly once, whoever ran it before.
3. **finish** (the parent again, queued by its last child): drop the estimates an earlier run of
   the same plugins left, then the steps that need every estimate of the pass - the error-model
   fit, the positions refresh, the slot coverage - once, in the transaction that completes it.

A shard sees exactly what the unsharded run gives the plugins for its tags (its groups, the same
calibration, sweeps, slots, surfaces and reference tags), so sharding changes no estimate.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from sqlalchemy import Engine, delete, or_, select
from sqlalchemy.orm import Session

from shelfscan.config import Settings
from shelfscan.coverage.service import store_pass_coverage
from shelfscan.errors import ConflictError, InputError, NotFoundError
from shelfscan.estimates.models import ItemEstimate as ItemRow
from shelfscan.estimates.models import TagEstimate as TagRow
from shelfscan.flows.calibrate_pass import calibrate_stored_pass
from shelfscan.flows.localize_pass import last_read_times, store_runs
from shelfscan.inventory.pass_error_models import fit_pass_error_models
from shelfscan.inventory.positions import refresh_positions
from shelfscan.jobs import queue
from shelfscan.jobs.kinds import plain_result
from shelfscan.jobs.models import Job
from shelfscan.jobs.runs import progress_of
from shelfscan.jobs.worker import Worker
from shelfscan.localize.api import PassCalibration, PassData, Sweep
from shelfscan.localize.calibration import CalibrationParams, summary
from shelfscan.localize.pass_scan import pass_index, pass_sweeps, scan_pass, self_calibration_tags
from shelfscan.localize.pass_site import PassSite, item_aisles, pass_site
from shelfscan.localize.prepare import build_pass_data, layout_slots
from shelfscan.localize.registry import PluginRegistry, installed, validate_params
from shelfscan.localize.runner import AUTO, localize_pass_data, split_params
from shelfscan.localize.shared_context import decode_context, encode_context
from shelfscan.observability.progress import board
from shelfscan.passes.models import Pass
from shelfscan.passes.reads import load_reads
from shelfscan.passes.table import empty_table
from shelfscan.sites.export import layout_dict
from shelfscan.sites.models import Slot

SHARD_KIND = "localize_shard"


@dataclass(frozen=True)
class Shard:
    """A part of a pass: its name (``aisle A01``, ``tags 3``), its tags and how many reads they have."""

    name: str
    epcs: tuple[str, ...]
    reads: int
    #: the aisle it is, or None for a shard of tags outside any aisle
    aisle: str | None = None


def plan_shards(site: PassSite, reads_per_epc: Mapping[str, int], max_tags: int) -> list[Shard]:
    """Split the pass's tags (those of ``reads_per_epc``, reference tags aside) into shards: one per
    aisle of the layout, in aisle order, then the rest (tags of items without an aisle, tags not in
    the layout) in shards of at most ``max_tags`` tags, never splitting an item's tags, in EPC order."""
    aisle_of_item = item_aisles(site)
    by_aisle: dict[str, list[str]] = {}
    units: dict[str, list[str]] = {}  # item id (or bare EPC) -> EPCs, for the tags outside any aisle
    references = {r.epc for r in site.reference_tags}
    for epc in sorted(e for e, n in reads_per_epc.items() if n > 0 and e not in references):
        item_id = site.tag_items.get(epc)
        aisle = aisle_of_item.get(item_id) if item_id is not None else None
        if aisle is not None:
            by_aisle.setdefault(aisle, []).append(epc)
        else:
            units.setdefault(item_id if item_id is not None else f"epc:{epc}", []).append(epc)
    shards = [
        Shard(f"aisle {aisle}", tuple(epcs), sum(reads_per_epc.get(e, 0) for e in epcs), aisle)
        for aisle, epcs in sorted(by_aisle.items())
    ]
    chunk: list[str] = []
    for _, epcs in sorted(units.items(), key=lambda kv: kv[1][0]):
        if chunk and len(chunk) + len(epcs) > max_tags:
            shards.append(_tags_shard(len(shards) + 1, chunk, reads_per_epc))
            chunk = []
        chunk.extend(epcs)
    if chunk:
        shards.append(_tags_shard(len(shards) + 1, chunk, reads_per_epc))
    return shards


def reference_aisles(data: PassSite | PassData) -> dict[str, str]:
    """Each reference tag's aisle: that of the slot whose centre is nearest to it (none without slots)."""
    slots = [s for s in data.slots if s.aisle_id is not None]
    if not slots or not data.reference_tags:
        return {}
    centres_m = np.array([0.5 * (s.min_m + s.max_m) for s in slots])  # (n_slots, 3)
    refs_m = np.array([r.position_m for r in data.reference_tags])  # (n_refs, 3)
    _, nearest = cKDTree(centres_m).query(refs_m)  # a k-d tree: a site has 10^4-10^5 slots
    return {r.epc: str(slots[k].aisle_id) for r, k in zip(data.reference_tags, nearest, strict=True)}


def _tags_shard(number: int, epcs: list[str], reads_per_epc: Mapping[str, int]) -> Shard:
    return Shard(f"tags {number}", tuple(epcs), sum(reads_per_epc.get(e, 0) for e in epcs))


class _LeaseLost(Exception):
    """Rolls a transaction back: another worker holds the job now and records it."""


def _pass_of(session: Session, pass_pk: int | None, job_id: int) -> Pass:
    stored = session.get(Pass, pass_pk) if pass_pk is not None else None
    if stored is None:
        raise NotFoundError(f"job {job_id}: pass {pass_pk} no longer exists")
    if stored.reads_pruned_at is not None:
        raise InputError(
            f"pass {stored.pass_id!r}: its raw reads were pruned on {stored.reads_pruned_at:%Y-%m-%d}; it cannot be localized again"
        )
    return stored


@dataclass(frozen=True)
class PlanInput:
    """What the plan needs of a whole pass: its site summary, calibration, sweeps and reads per EPC."""

    site: PassSite
    calibration: PassCalibration | None
    sweeps: tuple[Sweep, ...]
    reads_per_epc: dict[str, int]


def plan_data(engine: Engine, pass_pk: int, pass_id: str, robot_id: str | None) -> PlanInput:
    """What the plan needs of the whole pass, without ever holding its reads or its whole layout:
    the layout's summary for its EPCs (:func:`pass_site`), its sweeps, its calibration
    (calibrated and stored, as an unsharded run does) and the reads of each EPC.

    The calibration gets the reads it uses from the whole pass and no other: the reference tags'
    and the tags self-calibration would pick (:func:`self_calibration_tags`, from one scan that
    counts each tag's cells); the sweeps are streamed (:func:`pass_sweeps`). Both equal the
    unsharded run's bit for bit."""
    with engine.connect() as connection:
        index = pass_index(connection, pass_pk)
    with Session(engine) as session:
        site = pass_site(session, index.epc)
    references = {r.epc for r in site.reference_tags}
    params = CalibrationParams()
    with engine.connect() as connection:
        scan = scan_pass(connection, pass_pk, index, references)
        sweeps = pass_sweeps(connection, pass_pk, index, scan)
    calibrating = [e for e in index.epc if e in references]
    calibrating += self_calibration_tags(scan.cells_per_epc, scan.cells, references, params)
    reads = load_reads(engine, pass_pk, calibrating) if calibrating else empty_table()
    # the calibration reads the groups, the reference tags, the surfaces and the sweeps (the
    # track correction's legs), nothing else of the layout
    data = build_pass_data(pass_id, reads, site.reference_layout(), sweeps=sweeps, robot_id=robot_id)
    data = replace(data, surfaces=site.surfaces)
    del reads  # the groups hold sorted copies
    calibration = calibrate_stored_pass(engine, pass_pk, data, params).calibration
    return PlanInput(site, calibration, sweeps, index.reads_per_epc())


def plan(
    engine: Engine, parent: queue.ClaimedJob, settings: Settings
) -> tuple[list[int] | None, dict[str, Any]]:
    """Calibrate the parent's pass once, split it into shards and queue them as ``parent``'s
    children; the parent is parked as ``waiting`` in the same transaction unless it is run inline
    (``parent.owner`` empty: ``shelfscan localize``). Returns the children's ids and the parent's
    result meanwhile."""
    _check_plugin(parent.plugin or AUTO, dict(parent.params or {}), settings)
    with Session(engine) as session:
        stored = _pass_of(session, parent.pass_pk, parent.id)
        pass_pk, pass_id, robot_id = stored.id, stored.pass_id, stored.robot_id
    data = plan_data(engine, pass_pk, pass_id, robot_id)
    shards = plan_shards(data.site, data.reads_per_epc, settings.localize_shard_tags or 1)
    context = {
        **encode_context(data.calibration, data.sweeps),
        "slot_aisles": sorted({s.aisle_id for s in data.site.slots if s.aisle_id is not None}),
        "slot_ids": sorted(s.slot_id for s in data.site.slots if s.aisle_id is None),
        "reference_aisles": reference_aisles(data.site),
    }
    waiting = {
        "pass_id": pass_id,
        "shards_total": len(shards),
        "reads_total": sum(s.reads for s in shards),
        "calibration": summary(data.calibration) if data.calibration is not None else None,
    }
    try:
        with Session(engine) as session, session.begin():
            job = session.get(Job, parent.id)
            if job is None:
                raise NotFoundError(f"job {parent.id} does not exist")
            job.context = context
            if not parent.owner:
                job.result = waiting
            children = [
                queue.enqueue(
                    session,
                    SHARD_KIND,
                    pass_pk=pass_pk,
                    plugin=parent.plugin,
                    params={"shard": s.name, "aisle": s.aisle, "epcs": list(s.epcs), "reads": s.reads},
                    max_attempts=parent.max_attempts,
                    parent_pk=parent.id,
                ).id
                for s in shards
            ]
            if parent.owner and not queue.wait_for_children(session, parent, waiting):
                raise _LeaseLost
    except _LeaseLost:  # another worker plans it now: nothing of ours stays
        return None, waiting
    return children, waiting


def shardable(plugin: str, settings: Settings) -> bool:
    """Whether a run of ``plugin`` (or the ``auto`` chain) is split into shards: sharding is on
    (``localize_shard_tags`` > 0) and no plugin it runs declares ``whole_pass``."""
    if settings.localize_shard_tags <= 0:
        return False
    registry = installed()
    if plugin != AUTO:
        return plugin not in registry.plugins or not registry.get(plugin).whole_pass
    return not any(p.whole_pass for p in registry.auto_chain(settings.auto_order))


def _check_plugin(plugin: str, params: dict[str, Any], settings: Settings) -> None:
    """Refuse an unknown plugin or a bad parameter before any work, as an unsharded run does."""
    registry = installed()
    if plugin != AUTO:
        chosen = registry.get(plugin)
        validate_params(chosen, split_params(params, [chosen], auto=False)[chosen.name])
        return
    chain = registry.auto_chain(settings.auto_order)
    if not chain:
        raise NotFoundError(
            "auto needs a localization plugin that declares auto_order, and none of the installed ones does "
            f"(installed: {', '.join(registry.names()) or 'none'})"
        )
    routed = split_params(params, chain, auto=True)
    for loaded in chain:
        validate_params(loaded, routed[loaded.name])


def run_shard(
    engine: Engine,
    job: queue.ClaimedJob,
    settings: Settings,
    registry: PluginRegistry | None = None,
) -> queue.Recorded:
    """Localize one shard and store its estimates in the transaction that completes it."""
    started = time.process_time()
    with Session(engine) as session:
        stored = _pass_of(session, job.pass_pk, job.id)
        pass_pk, pass_id, robot_id = stored.id, stored.pass_id, stored.robot_id
        parent = session.get(Job, job.parent_pk) if job.parent_pk is not None else None
        if parent is None or parent.context is None:
            raise NotFoundError(f"job {job.id}: its parent job {job.parent_pk} has no shared context")
        plugin, params, context = parent.plugin or "auto", dict(parent.params or {}), parent.context
        epcs = list(job.params["epcs"])
        layout = layout_dict(session, epcs=epcs)
        slots = _pass_slots(session, context["slot_aisles"], context["slot_ids"])
    calibration, sweeps = decode_context(context)
    # the reference tags of its own aisles: every shard reading all of them would read a share of
    # the whole night (no shipped plugin locates with another aisle's reference reads)
    aisle = job.params.get("aisle")
    reference_aisles = context.get("reference_aisles", {})
    references = [
        str(r["epc"]).upper()
        for r in layout.get("reference_tags", [])
        if aisle is None or reference_aisles.get(str(r["epc"]).upper(), aisle) == aisle
    ]
    reads = load_reads(engine, pass_pk, [*epcs, *references])
    data = build_pass_data(
        pass_id, reads, layout, sweeps=sweeps, epcs=epcs, robot_id=robot_id, calibration=calibration
    )
    data = replace(data, slots=slots)
    outcome = localize_pass_data(data, plugin, params or None, registry=registry, progress=_quiet)
    last_read = last_read_times(reads)
    shard_items = sorted(set(data.tag_items.values()))
    result = plain_result(
        {
            "shard": job.params.get("shard"),
            **outcome.summary(),
            # the shard's own reads (what progress counts); the reference tags' come on top
            "reads": int(job.params.get("reads", 0)),
            "reads_loaded": int(reads["t_s"].size),
            "cpu_s": round(time.process_time() - started, 3),
            "worker": job.owner,
        }
    )
    try:
        with Session(engine) as session, session.begin():
            store_runs(session, pass_pk, job.parent_pk, data, outcome.runs, last_read, epcs, shard_items)
            if not queue.succeed_in(session, job.id, job.owner, result):
                raise _LeaseLost
    except _LeaseLost:
        return queue.Recorded(kept=False)
    return queue.Recorded(kept=True)


def _quiet(done: int, total: int) -> None:
    """A shard's plugins report to no bar: the parent's progress counts whole shards."""


def _pass_slots(session: Session, aisles: list[str], slot_ids: list[str]) -> tuple:
    """The slots the unsharded pass gives its plugins: those of its aisles and its items' own."""
    query = select(Slot).where(or_(Slot.aisle_id.in_(aisles), Slot.slot_id.in_(slot_ids)))
    rows = [
        {
            "slot_id": s.slot_id,
            "aisle_id": s.aisle_id,
            "min_m": [s.min_x_m, s.min_y_m, s.min_z_m],
            "max_m": [s.max_x_m, s.max_y_m, s.max_z_m],
        }
        for s in session.scalars(query)
    ]
    return layout_slots({"slots": rows})


def finish(session: Session, parent: queue.ClaimedJob, settings: Settings) -> dict[str, Any]:
    """The per-pass steps after every shard, in the caller's transaction; returns the run's result.

    A shard that failed for good fails the run (a new run localizes the pass again)."""
    children = session.scalars(select(Job).where(Job.parent_pk == parent.id).order_by(Job.id)).all()
    failed = [c for c in children if c.state == "failed"]
    if failed:
        raise ConflictError(
            f"{len(failed)} of {len(children)} shard(s) failed; "
            f"{failed[0].params.get('shard')} (job {failed[0].id}): {failed[0].error}"
        )
    stored = _pass_of(session, parent.pass_pk, parent.id)
    merged = merge_results([c.result or {} for c in children])
    ran = sorted(merged["plugins"])
    # an earlier run of the same plugins: replaced, as an unsharded run replaces all their rows
    for row in (TagRow, ItemRow):
        session.execute(
            delete(row).where(
                row.pass_pk == stored.id,
                row.plugin.in_(ran),
                or_(row.job_pk.is_(None), row.job_pk != parent.id),
            )
        )
    error_models = fit_pass_error_models(session, stored.id)
    items_positioned = refresh_positions(session, pass_pk=stored.id)
    coverage = store_pass_coverage(session, stored.id, settings)
    waiting = session.scalar(select(Job.result).where(Job.id == parent.id)) or {}
    return plain_result(
        {
            "pass_id": stored.pass_id,
            **merged,
            "items_positioned": items_positioned,
            "error_models": {
                subject: {plugin: model.as_dict() for plugin, model in models.items()}
                for subject, models in error_models.items()
            },
            "calibration": waiting.get("calibration"),
            "coverage": coverage,
            "shards_total": len(children),
            "reads_total": waiting.get("reads_total"),
            # CPU of the shards, summed over the workers that ran them
            "shards_cpu_s": round(sum(float((c.result or {}).get("cpu_s", 0.0)) for c in children), 3),
        }
    )


def merge_results(results: list[Mapping[str, Any]]) -> dict[str, Any]:
    """The shards' summaries as one (they hold disjoint tags and items, so counts add up)."""
    not_located: dict[str, int] = {}
    plugins: dict[str, dict[str, Any]] = {}
    for r in results:
        for reason, n in (r.get("not_located") or {}).items():
            not_located[reason] = not_located.get(reason, 0) + int(n)
        for name, run in (r.get("plugins") or {}).items():
            entry = plugins.get(name)
            if entry is None:
                plugins[name] = {**run, **({"auto": dict(run["auto"])} if "auto" in run else {})}
                continue
            for key in ("tags", "items"):
                entry[key] = int(entry[key]) + int(run.get(key, 0))
            entry["seconds"] = round(float(entry["seconds"]) + float(run.get("seconds", 0.0)), 3)
            if "auto" in run and "auto" in entry:
                entry["auto"]["accepted"] = int(entry["auto"]["accepted"]) + int(run["auto"]["accepted"])
    return {
        "tags_located": sum(int(r.get("tags_located", 0)) for r in results),
        "items_located": sum(int(r.get("items_located", 0)) for r in results),
        "not_located": not_located,
        "plugins": dict(sorted(plugins.items())),
    }


def run_parent(
    engine: Engine, job: queue.ClaimedJob, settings: Settings, say: Callable[[str], None] | None = None
) -> queue.Recorded:
    """The ``localize`` job on a worker: plan and wait, or (queued again by its last shard) finish."""
    with Session(engine) as session:
        unfinished = session.scalar(
            select(Job.id).where(Job.parent_pk == job.id, Job.state.not_in(("succeeded", "failed"))).limit(1)
        )
        waiting = session.scalar(select(Job.result).where(Job.id == job.id)) or {}
    # planned once its result says how many shards it has (none, for a pass without tag reads)
    if waiting.get("shards_total") is None:
        children, _ = plan(engine, job, settings)
        return queue.Recorded(kept=children is not None, parked=True)
    if unfinished is not None:  # taken over between plan and the last shard: wait again
        with Session(engine) as session, session.begin():
            kept = queue.wait_for_children(session, job, waiting)
        return queue.Recorded(kept=kept, parked=True)
    try:
        with Session(engine) as session, session.begin():
            result = finish(session, job, settings)
            if not queue.succeed_in(session, job.id, job.owner, result):
                raise _LeaseLost
    except _LeaseLost:
        return queue.Recorded(kept=False)
    return queue.Recorded(kept=True)


def run_inline(engine: Engine, job_id: int, settings: Settings) -> dict[str, Any]:
    """``shelfscan localize``: plan the job ``job_id`` (recorded as running by the caller), run
    its shards in this process (workers of the same database may take some: they are queued like
    any), wait for the last one and finish. Progress goes to the process's board: reads done of
    the total, their rate, shards done and the time left."""
    with Session(engine) as session:
        row = session.get(Job, job_id)
        if row is None:
            raise NotFoundError(f"job {job_id} does not exist")
        parent = queue.ClaimedJob(
            id=row.id,
            kind=row.kind,
            pass_pk=row.pass_pk,
            plugin=row.plugin,
            params=dict(row.params or {}),
            attempts=row.attempts,
            max_attempts=row.max_attempts,
        )
    _, waiting = plan(engine, parent, settings)
    worker = Worker(engine, settings, kinds={SHARD_KIND: run_shard}, parent_pk=job_id)
    with board().task(f"localize {waiting['pass_id']}", total=waiting["reads_total"], unit="reads") as task:
        while True:
            ran = worker.run_one()
            with Session(engine) as session:
                shown = progress_of(session, [session.get(Job, job_id)])[job_id]
            eta = "" if shown["eta_s"] is None else f", ETA {shown['eta_s']:.0f} s"
            task.update(
                shown["reads_done"], note=f"{shown['shards_done']}/{shown['shards_total']} shards{eta}"
            )
            if shown["shards_done"] + shown["shards_failed"] == shown["shards_total"]:
                break
            if not ran:  # the rest is on other workers
                time.sleep(settings.job_poll_s)
    with Session(engine) as session, session.begin():
        return finish(session, parent, settings)
