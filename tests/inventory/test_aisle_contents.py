"""One aisle's contents, the status counts per aisle, an item's history, and the console pages
built on them, on the small inventory of the API tests (worked out by hand there)."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest
from shelfscan.console import pages
from shelfscan.coverage.models import SlotCoverage
from shelfscan.db.engine import session_scope
from shelfscan.errors import NotFoundError
from shelfscan.estimates.models import ItemEstimate
from shelfscan.inventory.aisle import aisle_contents, status_counts_by_aisle
from shelfscan.inventory.history import item_history
from shelfscan.passes.models import Pass
from shelfscan.reports.models import Report
from shelfscan.sites.models import Item, Slot
from sqlalchemy import select, update

from tests.api.api_seed import seed


@pytest.fixture
def seeded(engine, db_url):  # type: ignore[no-untyped-def]
    ids = seed(db_url)
    with session_scope(engine) as session:
        session.execute(update(Slot).values(aisle_id="S01"))
    return ids


def test_the_aisle_holds_its_planned_items_and_the_never_located_one_as_unread(engine, seeded):
    with session_scope(engine) as session:
        contents = aisle_contents(session, "S01")
        counts = status_counts_by_aisle(session)
    assert contents.slots.slot_id == ("S-A", "S-B")
    by_id = {r["item_id"]: r for r in contents.positions}
    assert sorted(by_id) == ["S-EDGE", "S-IN", "S-OUT"]
    assert by_id["S-OUT"]["status"] == "misplaced" and by_id["S-OUT"]["slot_id"] == "S-B"
    assert contents.never_located == [{"item_id": "S-GONE", "assigned_slot_id": "S-B"}]
    # its slot was covered, its tag unread once: unread (missing only after a second such pass)
    assert contents.coverage["S-GONE"]["coverage"] == "unread"
    expected = {"unread": 1}
    for row in by_id.values():
        expected[row["status"]] = expected.get(row["status"], 0) + 1
    assert counts == {"S01": expected}


def test_an_aisle_without_slots_is_not_found(engine, seeded):
    with session_scope(engine) as session, pytest.raises(NotFoundError, match="S99"):
        aisle_contents(session, "S99")


def test_the_aisle_page_draws_each_item_once_with_its_status(engine, seeded):
    with session_scope(engine) as session:
        page = pages.aisle_page(session, "S01")
    svg = "".join(f["svg"] for f in page["faces"])
    for item_id in ("S-IN", "S-OUT", "S-EDGE", "S-GONE"):
        assert svg.count(f'data-item-id="{item_id}"') == 1, item_id
    assert 'data-item-id="S-GONE" data-status="unread"' in svg
    assert 'data-item-id="S-OUT" data-status="misplaced"' in svg
    assert page["counts"]["unread"] == 1 and page["counts"]["misplaced"] == 1
    assert page["counts"]["missing"] == 0 and page["missing"][0]["note"].startswith(
        "never located; unread in 1"
    )


def test_without_a_pass_that_covered_its_slot_an_unread_item_is_not_covered_never_missing(engine, seeded):
    with session_scope(engine) as session:
        b = session.scalar(select(Slot.id).where(Slot.slot_id == "S-B"))
        session.execute(update(SlotCoverage).where(SlotCoverage.slot_pk == b).values(covered=False))
    with session_scope(engine) as session:
        page = pages.aisle_page(session, "S01")
        counts = status_counts_by_aisle(session)
    svg = "".join(f["svg"] for f in page["faces"])
    assert 'data-item-id="S-GONE" data-status="not_covered"' in svg
    assert page["counts"]["not_covered"] == 1 and page["counts"]["missing"] == 0
    assert counts["S01"].get("not_covered") == 1 and "missing" not in counts["S01"]
    assert "no pass covered its slot" in page["missing"][0]["note"]
    # the misplaced item is joined to its assigned slot
    out = svg[svg.index('data-item-id="S-OUT"') :]
    assert out.index('class="assigned-link"') < out.index("</a>")


def test_the_history_lists_every_pass_newest_first(engine, seeded):
    with session_scope(engine) as session:
        first = session.scalar(select(ItemEstimate).join(Item).where(Item.item_id == "S-OUT"))
        later = Pass(
            pass_id="S-P2",
            source_sha256="2" * 64,
            source_name="p2.csv",
            source_format="csv",
            started_at=datetime(2026, 12, 14, 2, 0, tzinfo=UTC),
        )
        session.add(later)
        session.flush()
        session.add(
            ItemEstimate(
                pass_pk=later.id,
                item_pk=first.item_pk,
                plugin="hologram",
                plugin_version="2",
                params_hash="h",
                quality="fair",
                x_m=0.5,
                y_m=0.5,
                z_m=0.5,
                sigma_x_m=0.04,
                sigma_y_m=0.04,
                sigma_z_m=0.04,
                slot_probabilities={"S-A": 0.9},
                p_no_slot=0.1,
                observed_at=datetime(2026, 12, 14, 2, 5, tzinfo=UTC),
            )
        )
    with session_scope(engine) as session:
        history = item_history(session, "S-OUT")
    assert history["assigned_slot_id"] == "S-A" and history["aisle_id"] == "S01"
    assert [(e["pass_id"], e["plugin"]) for e in history["estimates"]] == [
        ("S-P2", "hologram"),
        ("S-P1", "mrl"),
    ]
    assert history["estimates"][0]["p_assigned"] == 0.9
    assert history["estimates"][0]["most_probable_slot_id"] == "S-A"
    assert history["estimates"][1]["sigma_m"] == [0.02, 0.02, 0.02]


def test_the_night_page_compares_with_the_night_before_and_filters(engine, seeded):
    def row(item_id: str, confidence: float) -> dict:
        return {
            "item_id": item_id,
            "assigned_slot_id": "S-A",
            "observed_slot_id": None,
            "position_m": [0.0, 0.0, 0.0],
            "distance_m": 0.5,
            "confidence": confidence,
            "pass_id": "S-P1",
        }

    with session_scope(engine) as session:
        session.add_all(
            [
                Report(
                    schedule="nightly",
                    period="2026-12-13",
                    status="done",
                    rows=[row("S-OUT", 0.99)],
                    uncertain_rows=[row("S-EDGE", 0.4)],
                ),
                Report(
                    schedule="nightly",
                    period="2026-12-14",
                    status="done",
                    rows=[row("S-EDGE", 0.97)],
                    uncertain_rows=[row("S-IN", 0.3)],
                ),
            ]
        )
    with session_scope(engine) as session:
        night = pages.night_rows(session)
        sure = pages.night_rows(session, min_confidence=0.5)
        uncertain = pages.night_rows(session, status="uncertain", aisle="S01")
        elsewhere = pages.night_rows(session, aisle="S99")
    assert night["report"]["period"] == "2026-12-14" and night["before"]["period"] == "2026-12-13"
    changes = night["changes"]
    assert [c["item_id"] for c in changes["new"]] == ["S-IN"]
    assert [c["item_id"] for c in changes["resolved"]] == ["S-OUT"]
    assert changes["changed"] == [{"item_id": "S-EDGE", "status": "misplaced", "status_before": "uncertain"}]
    assert [(r["item_id"], r["status"], r["aisle_id"]) for r in night["rows"]] == [
        ("S-EDGE", "misplaced", "S01"),
        ("S-IN", "uncertain", "S01"),
    ]
    assert [r["item_id"] for r in sure["rows"]] == ["S-EDGE"]
    assert [r["item_id"] for r in uncertain["rows"]] == ["S-IN"]
    assert elsewhere["rows"] == [] and elsewhere["total"] == 2
