"""Revision 0009_sharded_jobs: a database with jobs upgrades, its jobs keep their state and become
parents of none, a queued job still runs, and downgrade drops only the new columns."""

from alembic import command
from shelfscan.db.engine import session_scope
from shelfscan.db.migrate import alembic_config, current_revision, head_revision, upgrade
from shelfscan.jobs import queue
from shelfscan.jobs.models import Job
from sqlalchemy import inspect, text

from tests.db.test_migrations import empty_engine  # noqa: F401  (the fixture)


def _seed_before_sharding(engine) -> None:  # type: ignore[no-untyped-def]
    with engine.begin() as c:
        for state in ("succeeded", "queued"):  # ids 1 and 2, from the table's own sequence
            c.execute(
                text(
                    "INSERT INTO jobs (kind, params, state, attempts, max_attempts, run_after, created_at, result) "
                    "VALUES ('probe', '{}', :state, 0, 3, '2026-01-01 00:00:00', '2026-01-01 00:00:00', :result)"
                ),
                {"state": state, "result": '{"ok": 1}' if state == "succeeded" else None},
            )


def test_upgrade_keeps_the_jobs_and_a_queued_one_still_runs(empty_engine):  # noqa: F811
    upgrade(empty_engine, "0008_slot_aisle_index")
    _seed_before_sharding(empty_engine)
    upgrade(empty_engine)
    assert current_revision(empty_engine) == head_revision()
    command.check(alembic_config(empty_engine))
    with session_scope(empty_engine) as session:
        done, queued = session.get(Job, 1), session.get(Job, 2)
        assert (done.state, done.result, done.parent_pk, done.context) == ("succeeded", {"ok": 1}, None, None)
        assert (queued.state, queued.parent_pk) == ("queued", None)
    claimed = queue.claim(empty_engine, "w", 60)
    assert claimed is not None and (claimed.id, claimed.parent_pk) == (2, None)
    with session_scope(empty_engine) as session:
        child = queue.enqueue(session, "probe", parent_pk=2).id
    assert queue.claim(empty_engine, "w", 60, parent_pk=2).id == child
    indexes = {ix["name"] for ix in inspect(empty_engine).get_indexes("jobs")}
    assert "ix_jobs_parent_pk" in indexes

    command.downgrade(alembic_config(empty_engine), "0008_slot_aisle_index")
    columns = {c["name"] for c in inspect(empty_engine).get_columns("jobs")}
    assert "parent_pk" not in columns and "context" not in columns and "result" in columns
    with empty_engine.connect() as c:
        assert c.execute(text("SELECT id FROM jobs ORDER BY id")).scalars().all() == [1, 2]
