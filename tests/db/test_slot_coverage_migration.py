"""Revision 0007_slot_coverage: a database with passes, slots and reads upgrades, the passes stored
before get their coverage on demand from their reads, and downgrade drops only the new table."""

from alembic import command
from shelfscan.config import Settings
from shelfscan.coverage.service import pass_coverage, store_pass_coverage
from shelfscan.db.engine import session_scope
from shelfscan.db.migrate import alembic_config, current_revision, head_revision, upgrade
from sqlalchemy import inspect, text

from tests.db.test_migrations import empty_engine  # noqa: F401  (the fixture)


def _seed_at_0006(engine) -> None:  # type: ignore[no-untyped-def]
    with engine.begin() as c:
        c.execute(
            text("INSERT INTO sites (id, site_id, updated_at) VALUES (1, 'old-site', CURRENT_TIMESTAMP)")
        )
        for pk, slot_id, x0 in ((1, "OLD-A", 0.0), (2, "OLD-B", 5.0)):
            c.execute(
                text(
                    "INSERT INTO slots (id, site_pk, slot_id, min_x_m, min_y_m, min_z_m, max_x_m, max_y_m, max_z_m) "
                    "VALUES (:pk, 1, :slot, :x0, 0.9, 0.15, :x1, 1.4, 0.6)"
                ),
                {"pk": pk, "slot": slot_id, "x0": x0, "x1": x0 + 1.0},
            )
        c.execute(text("INSERT INTO items (id, site_pk, item_id, slot_pk) VALUES (1, 1, 'OLD-ITEM', 1)"))
        c.execute(
            text(
                "INSERT INTO tags (id, epc, item_pk, offset_x_m, offset_y_m, offset_z_m) VALUES (1, 'E01', 1, 0, 0, 0)"
            )
        )
        c.execute(text("INSERT INTO epcs (id, epc) VALUES (1, 'E01')"))
        c.execute(
            text(
                "INSERT INTO passes (id, pass_id, source_sha256, source_name, source_format, reads_stored, "
                "reads_rejected, rejected_reasons, tags_seen, status, created_at) VALUES "
                "(1, 'OLD-P', :sha, 'old.csv', 'csv', 3, 0, '{}', 1, 'stored', CURRENT_TIMESTAMP)"
            ),
            {"sha": "a" * 64},
        )
        # the antenna drove past OLD-A (x 0..1) looking +y, never near OLD-B (x 5..6)
        c.execute(
            text(
                "INSERT INTO reads (pass_pk, epc_pk, seq, t_s, antenna_port, phase_rad, rssi_dbm, frequency_hz, "
                "antenna_x_m, antenna_y_m, antenna_z_m, boresight_x, boresight_y, boresight_z) VALUES "
                "(1, 1, :seq, :t, 1, 1.0, -60, 915000000, :x, 0.25, 0.4, 0, 1, 0)"
            ),
            [{"seq": k, "t": 1.7e9 + k, "x": 0.2 + 0.3 * k} for k in range(3)],
        )


def test_upgrade_keeps_the_data_and_old_passes_get_coverage_on_demand(empty_engine):  # noqa: F811
    upgrade(empty_engine, "0006_epc_gs1")
    _seed_at_0006(empty_engine)
    upgrade(empty_engine)
    assert current_revision(empty_engine) == head_revision()
    command.check(alembic_config(empty_engine))
    with session_scope(empty_engine) as session:
        assert pass_coverage(session, "OLD-P")["coverage_known"] is False
        summary = store_pass_coverage(session, 1, Settings())
    assert (summary["slots"], summary["slots_covered"]) == (2, 1)
    with session_scope(empty_engine) as session:
        records = {r["slot_id"]: r for r in pass_coverage(session, "OLD-P")["records"]}
    assert records["OLD-A"]["covered"] and records["OLD-A"]["reads_per_tag"] == {"E01": 3}
    assert not records["OLD-B"]["covered"]
    indexes = {ix["name"] for ix in inspect(empty_engine).get_indexes("slot_coverage")}
    assert {"ix_slot_coverage_pass_pk", "ix_slot_coverage_slot_pk"} <= indexes

    command.downgrade(alembic_config(empty_engine), "0006_epc_gs1")
    assert "slot_coverage" not in inspect(empty_engine).get_table_names()
    with empty_engine.connect() as c:
        assert c.execute(text("SELECT count(*) FROM reads")).scalar() == 3
        assert c.execute(text("SELECT count(*) FROM slots")).scalar() == 2
