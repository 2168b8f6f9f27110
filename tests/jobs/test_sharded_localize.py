"""Sharded localization on a real database: the shards give the unsharded run's estimates, a re-run
replaces them, a shard whose worker died is taken over, and the parent finishes once."""

from __future__ import annotations

import numpy as np
import pytest
from shelfscan.config import Settings
from shelfscan.db.engine import session_scope
from shelfscan.estimates.models import ItemEstimate, TagEstimate
from shelfscan.flows.job_kinds import job_kinds
from shelfscan.flows.localize_pass import run_localization
from shelfscan.flows.localize_shards import SHARD_KIND, plan_shards, run_shard
from shelfscan.ingest.pipeline import ingest_file
from shelfscan.inventory.models import ItemPosition
from shelfscan.jobs import queue, runs
from shelfscan.jobs.models import Job
from shelfscan.jobs.worker import Worker
from shelfscan.localize.pass_site import PassSite
from shelfscan.localize.prepare import build_pass_data
from shelfscan.sim import simulate, write_pass
from shelfscan.sites.service import import_layout
from sqlalchemy import select

#: two aisles of the warehouse preset, both faces, one bay of two levels: four aisle faces' worth
#: of items in a few seconds of localization
SMALL_WAREHOUSE = {"n_aisles": 2, "n_bays": 1, "n_levels": 2}
PLUGIN = "hologram"


@pytest.fixture(scope="module")
def warehouse_files(tmp_path_factory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("warehouse")
    sim = simulate("warehouse", 3, **SMALL_WAREHOUSE)
    write_pass(sim, out)
    return out, sim


def _stored(engine, warehouse_files) -> str:  # type: ignore[no-untyped-def]
    out, _ = warehouse_files
    import_layout(engine, out / "layout.json")
    return ingest_file(engine, out / "pass.mcap").pass_id


def _estimates(engine) -> tuple[list[tuple], list[tuple], list[tuple]]:  # type: ignore[no-untyped-def]
    """Every stored tag and item estimate and item position, as comparable tuples."""
    with session_scope(engine) as session:
        tags = sorted(
            (
                r.plugin,
                r.epc,
                r.x_m,
                r.y_m,
                r.z_m,
                r.sigma_x_m,
                r.sigma_y_m,
                r.sigma_z_m,
                r.quality,
                r.reads_used,
            )
            for r in session.scalars(select(TagEstimate))
        )
        items = sorted(
            (r.plugin, r.item_pk, r.x_m, r.y_m, r.z_m, r.sigma_x_m, r.quality, r.tags_used, r.observed_at)
            for r in session.scalars(select(ItemEstimate))
        )
        positions = sorted(
            (r.item_pk, r.x_m, r.y_m, r.z_m, r.sigma_x_m, r.slot_pk)
            for r in session.scalars(select(ItemPosition))
        )
    return tags, items, positions


def _settings(db_url: str, **kw) -> Settings:  # type: ignore[no-untyped-def]
    return Settings(database_url=db_url, job_backoff_s=0.0, **kw)


def _localize_job(engine, pass_id: str) -> int:  # type: ignore[no-untyped-def]
    with session_scope(engine) as session:
        return runs.start_localization(session, pass_id, PLUGIN, {})["job_id"]


def test_shards_give_the_unsharded_estimates_and_a_rerun_replaces_them(engine, db_url, warehouse_files):
    pass_id = _stored(engine, warehouse_files)
    unsharded = run_localization(engine, pass_id, PLUGIN)
    before = _estimates(engine)
    assert unsharded["tags_located"] > 50 and before[0]

    settings = _settings(db_url)
    job_id = _localize_job(engine, pass_id)
    worker = Worker(engine, settings, kinds=job_kinds(settings))
    assert worker.run(burst=True) >= 3  # the plan, the shards, the finish
    with session_scope(engine) as session:
        shown = runs.get_job_json(session, job_id)
        children = session.scalars(select(Job).where(Job.parent_pk == job_id)).all()
    assert shown["state"] == "succeeded", shown["error"]
    aisles = {s["aisle_id"] for s in warehouse_files[1].layout["slots"]}
    assert {c.params["shard"] for c in children} == {f"aisle {a}" for a in aisles}
    assert {(c.kind, c.state, c.attempts) for c in children} == {(SHARD_KIND, "succeeded", 1)}
    # the same estimates, item positions and counts as the unsharded run, and not one row twice
    assert _estimates(engine) == before
    result = shown["result"]
    assert (result["tags_located"], result["items_located"]) == (
        unsharded["tags_located"],
        unsharded["items_located"],
    )
    assert result["coverage"] == unsharded["coverage"]
    assert result["plugins"][PLUGIN]["tags"] == unsharded["plugins"][PLUGIN]["tags"]
    progress = shown["progress"]
    assert progress["shards_done"] == progress["shards_total"] == len(children) == len(aisles)
    assert progress["reads_done"] == progress["reads_total"] > 0 and progress["eta_s"] == 0.0

    # a re-run replaces the run before: the same rows, none doubled
    again = _localize_job(engine, pass_id)
    Worker(engine, settings, kinds=job_kinds(settings)).run(burst=True)
    with session_scope(engine) as session:
        assert session.get(Job, again).state == "succeeded"
    assert _estimates(engine) == before


def test_a_shard_whose_worker_died_is_taken_over_and_the_dead_worker_writes_nothing(
    engine, db_url, warehouse_files
):
    pass_id = _stored(engine, warehouse_files)
    settings = _settings(db_url)
    kinds = job_kinds(settings)
    job_id = _localize_job(engine, pass_id)
    assert Worker(engine, settings, kinds={"localize": kinds["localize"]}).run_one()  # the plan only
    with session_scope(engine) as session:
        parent = session.get(Job, job_id)
        assert parent.state == "waiting" and parent.attempts == 0  # waiting gives its attempt back
        assert runs.get_job_json(session, job_id)["progress"]["shards_done"] == 0
    dead = queue.claim(engine, "dead-worker", lease_s=-1, kinds=[SHARD_KIND])  # its lease ran out
    assert dead is not None and dead.parent_pk == job_id
    assert Worker(engine, settings, kinds=kinds).run(burst=True) >= 2
    with session_scope(engine) as session:
        taken = session.get(Job, dead.id)
        parent = session.get(Job, job_id)
    assert (taken.state, taken.attempts) == ("succeeded", 2)
    assert parent.state == "succeeded", parent.error
    after = _estimates(engine)
    # the dead worker comes back and finishes its shard: fenced off, its writes rolled back
    assert run_shard(engine, dead, settings) == queue.Recorded(kept=False)
    assert _estimates(engine) == after
    with session_scope(engine) as session:
        assert session.get(Job, dead.id).result["worker"] != "dead-worker"


def test_a_shard_that_fails_for_good_fails_the_run_with_its_error(engine, db_url, warehouse_files):
    pass_id = _stored(engine, warehouse_files)
    settings = _settings(db_url)
    kinds = job_kinds(settings)
    job_id = _localize_job(engine, pass_id)
    Worker(engine, settings, kinds={"localize": kinds["localize"]}).run_one()

    def broken(engine, job, settings):  # type: ignore[no-untyped-def]
        raise RuntimeError("disk on fire")

    Worker(engine, settings, kinds={**kinds, SHARD_KIND: broken}).run(burst=True)
    with session_scope(engine) as session:
        parent = session.get(Job, job_id)
        children = session.scalars(select(Job).where(Job.parent_pk == job_id)).all()
    assert {c.state for c in children} == {"failed"}
    assert parent.state == "failed" and "disk on fire" in parent.error and "shard(s) failed" in parent.error


def test_a_pass_without_aisles_is_split_per_n_tags_without_splitting_an_item(warehouse_files):
    _, sim = warehouse_files
    layout = {**sim.layout, "slots": [{**s, "aisle_id": None} for s in sim.layout["slots"]]}
    data = build_pass_data("P", sim.reads, layout)
    epcs = data.epcs()
    shards = plan_shards(PassSite.of(data), dict.fromkeys(epcs, 1), max_tags=10)
    assert all(s.name.startswith("tags ") for s in shards)
    assert sorted(e for s in shards for e in s.epcs) == epcs  # every tag once
    owner = {e: i for s in shards for e in s.epcs for i in [data.tag_items.get(e)]}
    for item_id in set(owner.values()) - {None}:
        assert len({s.name for s in shards for e in s.epcs if owner[e] == item_id}) == 1
    biggest_item = max(len(i.tags) for i in data.items.values())
    assert max(len(s.epcs) for s in shards) <= max(10, biggest_item)
    assert sum(s.reads for s in shards) == len(epcs)


def test_two_worker_processes_share_the_shards_of_a_pass_on_postgresql(backend, engine, db_url, tmp_path):
    if backend != "postgresql":
        pytest.skip("worker concurrency needs PostgreSQL (run with --backend postgresql)")
    from test_workers_pg import _start_worker, _wait_for

    sim = simulate("warehouse", 4, n_aisles=4, n_bays=1, n_levels=2)
    write_pass(sim, tmp_path)
    import_layout(engine, tmp_path / "layout.json")
    pass_id = ingest_file(engine, tmp_path / "pass.mcap").pass_id
    job_id = _localize_job(engine, pass_id)
    workers = [_start_worker(db_url, lease_s=30.0) for _ in range(2)]

    def finished() -> bool:
        with session_scope(engine) as session:
            return session.get(Job, job_id).state in ("succeeded", "failed")

    try:
        _wait_for(finished, 600, "the sharded run to finish")
    finally:
        for w in workers:
            w.terminate()
            w.wait(timeout=60)
    with session_scope(engine) as session:
        parent = session.get(Job, job_id)
        children = session.scalars(select(Job).where(Job.parent_pk == job_id)).all()
        tags = session.scalars(select(TagEstimate.epc).where(TagEstimate.pass_pk == parent.pass_pk)).all()
    assert parent.state == "succeeded", parent.error
    assert len(children) == 4 and {c.state for c in children} == {"succeeded"}
    pids = {c.result["worker"].split(":")[1] for c in children}
    assert pids == {str(w.pid) for w in workers}, "both workers took shards"
    assert len(tags) == len(set(tags)) == parent.result["tags_located"]  # each tag once


def test_a_worker_killed_in_a_shard_is_taken_over_and_the_pass_completes_once_on_postgresql(
    backend, engine, db_url, warehouse_files
):
    if backend != "postgresql":
        pytest.skip("worker processes need PostgreSQL (run with --backend postgresql)")
    import signal

    from test_workers_pg import _start_worker, _wait_for

    pass_id = _stored(engine, warehouse_files)
    job_id = _localize_job(engine, pass_id)
    first = _start_worker(db_url, lease_s=2.0)
    second = None

    def in_a_shard() -> bool:
        with session_scope(engine) as session:
            return (
                session.scalar(select(Job.id).where(Job.parent_pk == job_id, Job.state == "running").limit(1))
                is not None
            )

    try:
        _wait_for(in_a_shard, 300, "the first worker to start a shard")
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10)
        second = _start_worker(db_url, lease_s=2.0)

        def finished() -> bool:
            with session_scope(engine) as session:
                return session.get(Job, job_id).state in ("succeeded", "failed")

        _wait_for(finished, 600, "the second worker to finish the pass")
    finally:
        for proc in (first, second):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=60)
    with session_scope(engine) as session:
        parent = session.get(Job, job_id)
        children = session.scalars(select(Job).where(Job.parent_pk == job_id)).all()
        tags = session.scalars(select(TagEstimate.epc).where(TagEstimate.pass_pk == parent.pass_pk)).all()
    assert parent.state == "succeeded", parent.error
    taken_over = [c for c in children if c.attempts == 2]
    assert taken_over and all(c.result["worker"].split(":")[1] == str(second.pid) for c in taken_over)
    assert {c.state for c in children} == {"succeeded"}
    assert len(tags) == len(set(tags)) == parent.result["tags_located"]


def test_a_plugin_that_needs_the_whole_pass_is_not_sharded(db_url):
    from shelfscan.flows.localize_shards import shardable

    settings = _settings(db_url)
    assert shardable("hologram", settings) and shardable("auto", settings)
    assert not shardable("shelfml", settings)  # it decides pi flips on all the pass's tags at once
    assert not shardable("hologram", _settings(db_url, localize_shard_tags=0))


def test_a_worker_for_an_unknown_kind_is_refused_before_it_opens_the_database(tmp_path):
    from tests.conftest import run_shelfscan

    url = f"sqlite:///{tmp_path / 'never.db'}"
    done = run_shelfscan("worker", "--kind", "localize_shards", "--burst", db_url=url, check=False)
    assert done.returncode != 0
    assert "--kind 'localize_shards': no such job kind (localize, localize_shard, nightly)" in done.stderr
    assert not (tmp_path / "never.db").exists()


def test_each_reference_tag_belongs_to_the_aisle_of_its_nearest_slot(warehouse_files):
    from shelfscan.flows.localize_shards import reference_aisles

    _, sim = warehouse_files
    data = build_pass_data("P", sim.reads, sim.layout)
    assigned = reference_aisles(data)
    assert set(assigned) == {r.epc for r in data.reference_tags}
    assert set(assigned.values()) == {s.aisle_id for s in data.slots}  # every aisle has its own
    for ref in data.reference_tags:
        # the nearest slot by distance to its box (not to its centre): of the same aisle
        gap_m = [
            (
                float(
                    np.linalg.norm(
                        np.maximum(0, np.maximum(s.min_m - ref.position_m, ref.position_m - s.max_m))
                    )
                ),
                s,
            )
            for s in data.slots
        ]
        assert min(gap_m, key=lambda g: g[0])[1].aisle_id == assigned[ref.epc]


@pytest.fixture(scope="module")
def drifting_files(tmp_path_factory):  # type: ignore[no-untyped-def]
    """Three short aisles of one level with a gyro that drifts metres by the last one."""
    out = tmp_path_factory.mktemp("drifting")
    sim = simulate("warehouse", 1, n_aisles=3, n_bays=3, n_levels=1, gyro_drift_rad_s=6e-3)
    write_pass(sim, out)
    return out, sim


def test_the_shards_localize_on_the_track_the_plan_corrected(engine, db_url, drifting_files):
    out, sim = drifting_files
    pass_id = _stored(engine, drifting_files)
    settings = _settings(db_url)
    job_id = _localize_job(engine, pass_id)
    assert Worker(engine, settings, kinds=job_kinds(settings)).run(burst=True) >= 3
    with session_scope(engine) as session:
        shown = runs.get_job_json(session, job_id)
    assert shown["state"] == "succeeded", shown["error"]
    # the plan's correction is the whole pass's (tests/jobs/test_plan_streaming.py checks it bit
    # for bit); here the shards must have localized on it
    assert shown["result"]["calibration"]["track_correction_m"] > 1.0
    truth = {e: np.asarray(p) for e, p in sim.truth["tags"].items()}
    errors_m = [np.linalg.norm(np.array(t[2:5]) - truth[t[1]]) for t in _estimates(engine)[0]]
    reported = np.linalg.norm(
        sim.true_antenna_xyz_m[:, :2] - np.column_stack([sim.reads["antenna_x_m"], sim.reads["antenna_y_m"]]),
        axis=1,
    )
    # the track is off by 2.4 m at P90; the tags' median error is 1.12 m on the reported track
    # and 0.46 m on the corrected one (the same pass through the pure functions)
    assert np.percentile(reported, 90) > 1.0 and np.median(errors_m) < 0.6
