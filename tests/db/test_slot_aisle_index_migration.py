"""Revision 0008_slot_aisle_index: a database with slots in aisles upgrades with its rows intact, the
aisle page's lookups by aisle find the same slots through the new index, and downgrade drops only
the index."""

from alembic import command
from shelfscan.db.engine import session_scope
from shelfscan.db.migrate import alembic_config, current_revision, head_revision, upgrade
from shelfscan.inventory.aisle import aisle_ids, neighbour_aisles
from shelfscan.inventory.slot_table import load_slots
from shelfscan.sites.models import Slot
from sqlalchemy import inspect, text

from tests.db.test_migrations import empty_engine  # noqa: F401  (the fixture)

AISLES = ("A01", "A02", "B07")


def _seed_at_0007(engine) -> None:  # type: ignore[no-untyped-def]
    with engine.begin() as c:
        c.execute(
            text("INSERT INTO sites (id, site_id, updated_at) VALUES (1, 'old-site', CURRENT_TIMESTAMP)")
        )
        rows = [
            {"pk": 1 + 3 * a + k, "slot": f"{aisle}-S{k}", "aisle": aisle, "x0": float(k)}
            for a, aisle in enumerate(AISLES)
            for k in range(3)
        ]
        # and one slot in no aisle
        rows.append({"pk": 100, "slot": "LOOSE", "aisle": None, "x0": 9.0})
        c.execute(
            text(
                "INSERT INTO slots (id, site_pk, slot_id, aisle_id, min_x_m, min_y_m, min_z_m, max_x_m, max_y_m, max_z_m) "
                "VALUES (:pk, 1, :slot, :aisle, :x0, 0.9, 0.15, :x0 + 1.0, 1.4, 0.6)"
            ),
            rows,
        )


def test_upgrade_indexes_the_aisles_and_keeps_every_slot(empty_engine):  # noqa: F811
    upgrade(empty_engine, "0007_slot_coverage")
    _seed_at_0007(empty_engine)
    assert "ix_slots_aisle_id" not in {ix["name"] for ix in inspect(empty_engine).get_indexes("slots")}
    upgrade(empty_engine)
    assert current_revision(empty_engine) == head_revision()
    command.check(alembic_config(empty_engine))
    indexes = {ix["name"]: ix for ix in inspect(empty_engine).get_indexes("slots")}
    assert indexes["ix_slots_aisle_id"]["column_names"] == ["aisle_id"]
    with session_scope(empty_engine) as session:
        assert aisle_ids(session) == list(AISLES)
        assert neighbour_aisles(session, "A01") == (None, "A02")
        assert neighbour_aisles(session, "A02") == ("A01", "B07")
        assert neighbour_aisles(session, "B07") == ("A02", None)
        assert load_slots(session, Slot.aisle_id == "A02", order_by=Slot.slot_id).slot_id == (
            "A02-S0",
            "A02-S1",
            "A02-S2",
        )
    if empty_engine.dialect.name == "sqlite":
        with empty_engine.connect() as c:
            plan = " ".join(
                str(r[-1])
                for r in c.execute(text("EXPLAIN QUERY PLAN SELECT id FROM slots WHERE aisle_id = 'A02'"))
            )
        assert "ix_slots_aisle_id" in plan

    command.downgrade(alembic_config(empty_engine), "0007_slot_coverage")
    assert "ix_slots_aisle_id" not in {ix["name"] for ix in inspect(empty_engine).get_indexes("slots")}
    with empty_engine.connect() as c:
        assert c.execute(text("SELECT count(*) FROM slots")).scalar() == 10
        assert c.execute(text("SELECT count(*) FROM slots WHERE aisle_id = 'B07'")).scalar() == 3
