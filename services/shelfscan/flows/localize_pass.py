"""The flow "localize a stored pass": load its reads and layout, localize, store, refresh positions,
decide which slots the pass covered.

The localization itself is pure (``shelfscan.localize.runner.localize_pass_data``); this flow adds
the database on both sides, so that the estimates and the fetch-location answer behind them change
in one transaction.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from contextlib import nullcontext
from datetime import UTC, datetime
from typing import Any

import numpy as np
from sqlalchemy import Engine
from sqlalchemy.orm import Session

from shelfscan.config import get_settings
from shelfscan.coverage.service import store_pass_coverage
from shelfscan.errors import InputError
from shelfscan.estimates.service import replace_results
from shelfscan.flows.calibrate_pass import calibrate_stored_pass
from shelfscan.inventory.pass_error_models import fit_pass_error_models
from shelfscan.inventory.positions import refresh_positions
from shelfscan.localize.api import PassData
from shelfscan.localize.calibration import summary
from shelfscan.localize.heard_height import item_heard_heights_m
from shelfscan.localize.heard_position import item_heard_positions
from shelfscan.localize.prepare import build_pass_data
from shelfscan.localize.registry import PluginRegistry
from shelfscan.localize.runner import AUTO, localize_pass_data
from shelfscan.observability.progress import board
from shelfscan.passes.reads import load_reads
from shelfscan.passes.service import get_pass
from shelfscan.sites.export import layout_dict


def run_localization(
    engine: Engine,
    pass_id: str,
    plugin: str = AUTO,
    params: Mapping[str, Any] | None = None,
    *,
    job_pk: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    registry: PluginRegistry | None = None,
) -> dict[str, Any]:
    """Localize a stored pass and replace the results of each plugin that ran.

    ``progress(done, total)`` follows the plugins' work; by default a task ``localize PASS_ID`` on
    the process's progress board (a bar on a terminal, ``localize P: 35/183`` lines otherwise).
    """
    with Session(engine) as session:
        stored = get_pass(session, pass_id)
        if stored.reads_pruned_at is not None:
            raise InputError(
                f"pass {pass_id!r}: its raw reads were pruned on {stored.reads_pruned_at:%Y-%m-%d}; it cannot be localized again"
            )
        pass_pk, robot_id = stored.id, stored.robot_id
    reads = load_reads(engine, pass_pk)
    with Session(engine) as session:
        layout = layout_dict(session, epcs=set(reads["epc"].tolist()))
    # calibrated once, before any plugin runs, with the robot's last good calibration as prior
    data = calibrate_stored_pass(engine, pass_pk, build_pass_data(pass_id, reads, layout, robot_id=robot_id))
    # the task finishes its bar on success and takes it away on an error
    with board().task(f"localize {pass_id}") if progress is None else nullcontext() as task:
        outcome = localize_pass_data(data, plugin, params, registry=registry, progress=progress or task)
    last_read = last_read_times(reads)
    with Session(engine) as session, session.begin():
        store_runs(session, pass_pk, job_pk, data, outcome.runs, last_read)
        # how far each plugin's sigmas held on this pass, before any slot decision uses them
        error_models = fit_pass_error_models(session, pass_pk)
        # the fetch-location answer must change in the same transaction as the estimates behind it
        items_positioned = refresh_positions(session, pass_pk=pass_pk)
        # which slots the antennas looked at, from the reads already in memory
        coverage = store_pass_coverage(session, pass_pk, get_settings(), reads)
    return {
        "pass_id": pass_id,
        **outcome.summary(),
        "items_positioned": items_positioned,
        "error_models": {
            subject: {plugin: model.as_dict() for plugin, model in models.items()}
            for subject, models in error_models.items()
        },
        "calibration": summary(data.calibration) if data.calibration is not None else None,
        "coverage": coverage,
    }


def last_read_times(reads: Mapping[str, np.ndarray]) -> dict[str, datetime]:
    """When each EPC was last read in the pass."""
    if reads["t_s"].size == 0:
        return {}
    order = np.lexsort((reads["t_s"], reads["epc"]))
    epc, t = reads["epc"][order], reads["t_s"][order]
    last = np.append(epc[1:] != epc[:-1], True)
    return {str(e): datetime.fromtimestamp(float(s), UTC) for e, s in zip(epc[last], t[last], strict=True)}


def store_runs(
    session: Session,
    pass_pk: int,
    run_pk: int | None,
    data: PassData,
    runs: Iterable[Any],
    last_read: Mapping[str, Any],
    epcs: list[str] | None = None,
    item_ids: list[str] | None = None,
) -> None:
    """Write each plugin run's tag and item estimates, replacing the pass's earlier rows of that
    plugin (of only ``epcs`` and ``item_ids`` for one shard), each stamped with when its tags
    were last read."""
    item_epcs: dict[str, list[str]] = {}
    for epc, item_id in data.tag_items.items():
        item_epcs.setdefault(item_id, []).append(epc)
    # read power alone, not any plugin's: evidence of the level and the bay beside the position
    heard = item_heard_heights_m(data.groups, data.tag_items)
    heard_from = item_heard_positions(data.groups, data.tag_items)
    for run in runs:
        located = {t.epc for t in run.result.tags}
        replace_results(
            session,
            pass_pk=pass_pk,
            plugin=run.plugin.name,
            plugin_version=run.plugin.version,
            params_hash=run.params_hash,
            tags=run.result.tags,
            items=run.result.items,
            job_pk=run_pk,
            tag_observed_at={e: last_read[e] for e in located},
            item_observed_at={
                it.item_id: max(last_read[e] for e in item_epcs[it.item_id] if e in last_read)
                for it in run.result.items
                if it.item_id in item_epcs
            },
            item_tags_used={
                it.item_id: len(located & set(item_epcs.get(it.item_id, ()))) for it in run.result.items
            },
            item_heard_height_m=heard,
            item_heard_position=heard_from,
            only_epcs=epcs,
            only_items=item_ids,
        )
