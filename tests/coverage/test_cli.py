"""``shelfscan coverage`` and ``shelfscan report missing`` as a script runs them."""

from __future__ import annotations

import json
from datetime import UTC, datetime

from shelfscan.coverage.models import SlotCoverage
from shelfscan.db.engine import session_scope
from shelfscan.passes.models import Pass
from sqlalchemy import delete, func, select, update

from tests.api.api_seed import seed


def test_compute_decides_old_passes_and_the_listings_print_it(shelfscan, engine, db_url):
    ids = seed(db_url, prefix="CLI")
    with session_scope(engine) as session:
        session.execute(delete(SlotCoverage))  # as if stored before coverage existed
    before = json.loads(shelfscan("report", "missing").stdout)
    assert before["coverage_known"] is False and before["unread"] == [] and before["missing"] == []
    computed = json.loads(shelfscan("coverage", "compute", "--all-missing").stdout)
    assert [(c["pass_id"], c["slots"], c["slots_covered"]) for c in computed] == [(ids["pass"], 2, 2)]
    after = json.loads(shelfscan("report", "missing", "--pass-id", ids["pass"]).stdout)
    assert after["coverage_known"] and [m["item_id"] for m in after["unread"]] == [ids["GONE"]]
    listed = json.loads(shelfscan("coverage", "pass", ids["pass"]).stdout)
    assert listed["share_covered"] == 1.0 and len(listed["records"]) == 2
    slot = json.loads(shelfscan("coverage", "slot", ids["B"]).stdout)
    assert slot["passes_covered"] == [ids["pass"]] and slot["items"][0]["coverage"] == "unread"
    night = json.loads(shelfscan("coverage", "night", "--date", "2026-12-13", "--no-records").stdout)
    assert night["passes"] == [ids["pass"]] and "records" not in night
    # deciding again replaces the records, it does not add to them
    shelfscan("coverage", "compute", ids["pass"])
    with session_scope(engine) as session:
        assert session.scalar(select(func.count()).select_from(SlotCoverage)) == 2


def test_bad_requests_say_what_is_wrong_and_change_nothing(shelfscan, engine, db_url):
    ids = seed(db_url, prefix="BAD")
    nothing = shelfscan("coverage", "compute", check=False)
    assert nothing.returncode != 0 and "PASS_ID" in nothing.stderr
    unknown = shelfscan("coverage", "compute", "NO-SUCH-PASS", check=False)
    assert unknown.returncode == 1 and "NO-SUCH-PASS" in unknown.stderr and unknown.stdout == ""
    slot = shelfscan("coverage", "slot", "NO-SUCH-SLOT", check=False)
    assert slot.returncode == 1 and "NO-SUCH-SLOT" in slot.stderr
    with session_scope(engine) as session:
        session.execute(update(Pass).values(reads_pruned_at=datetime(2026, 12, 14, tzinfo=UTC)))
        kept = session.scalar(select(func.count()).select_from(SlotCoverage))
    pruned = shelfscan("coverage", "compute", ids["pass"], check=False)
    assert pruned.returncode == 1 and "pruned" in pruned.stderr
    with session_scope(engine) as session:
        assert session.scalar(select(func.count()).select_from(SlotCoverage)) == kept == 2
