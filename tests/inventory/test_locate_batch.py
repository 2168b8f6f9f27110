"""Fetch-location's query paths: a batch costs a fixed number of queries, however many of its ids
are unknown, and the PostgreSQL lane answers exactly as the general path does."""

from __future__ import annotations

import asyncio
import random
from datetime import UTC, datetime

import pytest
import shelfscan.models  # noqa: F401  (complete metadata)
from shelfscan.inventory.fetch_pg import AsyncLocator, compile_for_postgresql
from shelfscan.inventory.locate import BY_ITEM_ID, locate_many, location_json
from shelfscan.inventory.models import ItemPosition
from shelfscan.passes.models import Pass
from shelfscan.sites.models import Item
from shelfscan.sites.service import import_layout
from sqlalchemy import event, select, text
from sqlalchemy.orm import Session

LAYOUT = {
    "site_id": "S",
    "slots": [{"slot_id": "A01-B01-L1", "min_m": [0, 0, 0], "max_m": [1, 1, 1]}],
    "items": [{"item_id": "ITEM-1", "slot_id": "A01-B01-L1", "tags": [{"epc": "E2800000000000000000AAAA"}]}],
}


def test_a_thousand_unknown_ids_take_a_handful_of_queries(engine):
    import_layout(engine, LAYOUT, source_name="test")
    statements: list[str] = []
    event.listen(engine, "before_cursor_execute", lambda *a: statements.append(a[2]))
    keys = [f"NOPE-{k}" for k in range(1000)] + ["ITEM-1", "E2800000000000000000AAAA"]
    with Session(engine) as session:
        found = locate_many(session, keys)
    assert found["locations"] == []
    reasons = {nf["id"]: nf["reason"] for nf in found["not_found"]}
    assert len(reasons) == 1002
    assert reasons["NOPE-7"] == "no item with id 'NOPE-7' and no EPC 'NOPE-7' is known"
    assert reasons["ITEM-1"] == "item 'ITEM-1' is in the layout but has not been located by any pass yet"
    assert "belongs to item 'ITEM-1'" in reasons["E2800000000000000000AAAA"]
    assert len(statements) <= 6, statements


def _positioned_layout(engine, n_items: int) -> None:  # type: ignore[no-untyped-def]
    """``n_items`` items in one slot, each with a current position from one pass."""
    layout = {
        "site_id": "S",
        "slots": [{"slot_id": "A01-B01-L1", "min_m": [0, 0, 0], "max_m": [1, 1, 1]}],
        "items": [
            {"item_id": f"ITEM-{i:04d}", "slot_id": "A01-B01-L1", "tags": [{"epc": f"E280{i:020X}"}]}
            for i in range(n_items)
        ],
    }
    import_layout(engine, layout, source_name="test")
    seen = datetime(2026, 12, 1, 2, 0, tzinfo=UTC)
    with Session(engine) as session, session.begin():
        run = Pass(pass_id="P1", source_sha256="0" * 64, source_name="t", source_format="csv")
        session.add(run)
        session.flush()
        for item in session.query(Item):
            i = int(item.item_id.split("-")[1])
            session.add(
                ItemPosition(
                    item_pk=item.id,
                    x_m=0.001 * i,
                    y_m=0.5,
                    z_m=0.5,
                    sigma_x_m=0.03,
                    sigma_y_m=0.03,
                    sigma_z_m=0.03,
                    slot_pk=item.slot_pk,
                    pass_pk=run.id,
                    plugin="mrl",
                    observed_at=seen,
                )
            )


def test_a_thousand_id_batch_answers_every_known_id_in_order_and_marks_the_unknown(engine):
    _positioned_layout(engine, 600)
    rng = random.Random(3)
    known = [f"ITEM-{i:04d}" for i in rng.sample(range(600), 600)]
    unknown = [f"NOPE-{k}" for k in range(400)]
    keys = known[:300] + unknown[:200] + known[300:] + unknown[200:]
    statements: list[str] = []
    event.listen(engine, "before_cursor_execute", lambda *a: statements.append(a[2]))
    with Session(engine) as session:
        found = locate_many(session, keys)
    assert [loc["item_id"] for loc in found["locations"]] == known
    assert all(loc["slot_id"] == "A01-B01-L1" and loc["pass_id"] == "P1" for loc in found["locations"])
    first = found["locations"][0]
    assert first["position_m"] == [0.001 * int(first["item_id"][5:]), 0.5, 0.5]
    assert [nf["id"] for nf in found["not_found"]] == unknown
    assert found["not_found"][0]["reason"] == "no item with id 'NOPE-0' and no EPC 'NOPE-0' is known"
    # one array (or IN) parameter per query, not a thousand: the statement text has no trace of the ids
    assert len(statements) <= 6 and not any("NOPE" in s or "ITEM-" in s for s in statements)


def test_the_postgresql_lane_answers_as_the_general_path_and_survives_a_dropped_connection(backend, engine):
    if backend != "postgresql":
        pytest.skip("the async lane is PostgreSQL's")
    _positioned_layout(engine, 3)
    with Session(engine) as session, session.begin():
        position = session.get(
            ItemPosition, session.scalar(select(Item.id).where(Item.item_id == "ITEM-0001"))
        )
        position.orientation_candidates = [{"quaternion_xyzw": [0, 0, 0, 1], "probability": 1.0}]
        position.qx, position.qy, position.qz, position.qw = 0.0, 0.0, 0.0, 1.0
    locator = AsyncLocator(engine.url, compile_for_postgresql(BY_ITEM_ID), size=2)

    async def drill() -> list:  # type: ignore[type-arg]
        # a value PostgreSQL refuses (not UTF-8) costs the lane its connection: first, so one is left
        answers = [await locator.fetch("bad \udcff")]
        answers += [await locator.fetch("ITEM-0001"), await locator.fetch("NOPE")]
        # the server ends the lane's backend between two fetches (a restart, an idle timeout)
        pid = locator._idle[0].pgconn.backend_pid
        with engine.connect() as conn:
            conn.execute(text("SELECT pg_terminate_backend(:pid)"), {"pid": pid})
        await asyncio.sleep(0.2)
        answers.append(await locator.fetch("ITEM-0002"))  # a dead lane is never the one asked
        await locator.close()
        return answers

    refused, lane_row, unknown, after_drop = asyncio.run(drill())
    with Session(engine) as session:
        general = locate_many(session, ["ITEM-0001", "ITEM-0002"])["locations"]
    assert location_json(lane_row) == general[0]
    assert general[0]["orientation_candidates"] == [{"quaternion_xyzw": [0, 0, 0, 1], "probability": 1.0}]
    assert unknown is None and refused is None  # the general path answers these (404, 422)
    assert after_drop is not None and location_json(after_drop) == general[1]
