"""Coverage over HTTP against a real server: per slot, per pass, per night; 404s; the write scope."""

from __future__ import annotations

import pytest
from api_seed import seed


@pytest.fixture(scope="module")
def ids(server):  # type: ignore[no-untyped-def]
    return seed(server.db_url, prefix="COV")


def test_a_slot_lists_the_passes_that_covered_it_reads_per_tag_and_its_items_states(server, ids):
    with server.client("read") as c:
        b = c.get(f"/v1/slots/{ids['B']}/coverage")
        a = c.get(f"/v1/slots/{ids['A']}/coverage")
        unknown = c.get("/v1/slots/NO-SUCH-SLOT/coverage")
    assert b.status_code == 200, b.text
    body = b.json()
    assert body["slot_id"] == ids["B"] and body["passes_covered"] == [ids["pass"]]
    (record,) = body["passes"]
    assert record["covered"] and not record["suspicious"] and record["reads_per_tag"] == {"COVEGONE": 0}
    # no boresight in these reads: the range alone decides, the nearest pose 1.8 m away
    assert record["nearest_range_m"] == pytest.approx((1.0 + 1.5**2) ** 0.5, abs=0.02)
    assert record["nearest_off_axis_deg"] is None and record["started_at"].startswith("2026-12-13T02:00")
    assert [(i["item_id"], i["coverage"], i["unread_passes"]) for i in body["items"]] == [
        (ids["GONE"], "unread", 1)
    ]
    states = {i["item_id"]: i["coverage"] for i in a.json()["items"]}
    assert states == {ids["IN"]: "read", ids["OUT"]: "read", ids["EDGE"]: "read"}
    assert unknown.status_code == 404 and "NO-SUCH-SLOT" in unknown.json()["detail"]


def test_a_pass_lists_its_coverage_and_an_admin_may_decide_it_again(server, ids):
    with server.client("read") as c:
        listed = c.get(f"/v1/passes/{ids['pass']}/coverage")
        unknown = c.get("/v1/passes/NO-SUCH-PASS/coverage")
        refused = c.post(f"/v1/passes/{ids['pass']}/coverage")
    with server.client("admin") as c:
        again = c.post(f"/v1/passes/{ids['pass']}/coverage")
        unknown_post = c.post("/v1/passes/NO-SUCH-PASS/coverage")
    assert listed.status_code == 200, listed.text
    body = listed.json()
    assert (body["slots"], body["slots_covered"], body["share_covered"], body["slots_not_covered"]) == (
        2,
        2,
        1.0,
        [],
    )
    assert [r["slot_id"] for r in body["records"]] == [ids["A"], ids["B"]]
    assert unknown.status_code == 404 and "NO-SUCH-PASS" in unknown.json()["detail"]
    assert refused.status_code == 403
    assert again.status_code == 200 and again.json()["slots_covered"] == 2
    assert unknown_post.status_code == 404


def test_the_night_gives_the_share_covered_and_the_unsettled_items(server, ids):
    with server.client("read") as c:
        night = c.get("/v1/coverage", params={"night": "2026-12-13"})
        empty = c.get("/v1/coverage", params={"night": "2026-12-01", "records": "false"})
        bad = c.get("/v1/coverage", params={"night": "0"})
    assert night.status_code == 200, night.text
    body = night.json()
    assert (
        body["passes"] == [ids["pass"]] and body["share_covered"] == 1.0 and body["slots_not_covered"] == []
    )
    assert {r["slot_id"]: r["passes"] for r in body["records"]} == {
        ids["A"]: [ids["pass"]],
        ids["B"]: [ids["pass"]],
    }
    assert [i["item_id"] for i in body["items_unread"]] == [ids["GONE"]]
    assert body["items_missing"] == [] and body["items_not_covered"] == []
    nothing = empty.json()
    assert nothing["passes"] == [] and nothing["share_covered"] is None and "records" not in nothing
    assert bad.status_code == 422 and "night" in bad.json()["detail"]


def test_the_routes_are_in_the_openapi_schema(server):
    with server.client("read") as c:
        paths = c.get("/openapi.json").json()["paths"]
    assert {"get"} <= set(paths["/v1/slots/{slot_id}/coverage"])
    assert {"get", "post"} <= set(paths["/v1/passes/{pass_id}/coverage"])
    assert "get" in paths["/v1/coverage"]
