"""GS1 over HTTP, against a real server: items by Digital Link URIs in the path (encoded or not)
and as ``key``, by EPC URIs; positions filtered by GTIN; a night's EPCIS 2.0 events."""

from __future__ import annotations

import sys
from pathlib import Path
from urllib.parse import quote

import pytest
from gs1_seed import EPCS, GTIN, SHIRT_URI, seed_gs1

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "reports"))
from epcis_checks import check_document

LINK = f"https://id.gs1.org/01/{GTIN}/21/6790"


@pytest.fixture(scope="module")
def seeded(server):  # type: ignore[no-untyped-def]
    return seed_gs1(server.db_url)


@pytest.mark.parametrize(
    "path",
    [
        f"/v1/locations/{quote(LINK, safe='')}",  # every slash as %2F
        f"/v1/locations/{LINK}",  # slashes left as they are
        f"/v1/locations?key={quote(LINK, safe='')}",
        f"/v1/locations/{quote(SHIRT_URI.replace('6789', '6790'), safe='')}",
        f"/v1/locations/{EPCS['SHIRT-2'].lower()}",
    ],
)
def test_an_item_is_fetched_by_digital_link_epc_uri_or_hex(server, seeded, path):
    with server.client("read") as c:
        r = c.get(path)
    assert r.status_code == 200, r.text
    assert r.json()["item_id"] == "SHIRT-2" and r.json()["epc"] == EPCS["SHIRT-2"]


def test_a_digital_link_of_a_product_is_404_and_says_to_filter_by_gtin(server, seeded):
    with server.client("read") as c:
        r = c.get("/v1/locations", params={"key": f"https://id.gs1.org/01/{GTIN}"})
        missing = c.get("/v1/locations")
    assert r.status_code == 404 and f"gtin={GTIN}" in r.json()["detail"]
    assert missing.status_code == 422


def test_batch_takes_gs1_keys_beside_ids(server, seeded):
    with server.client("read") as c:
        r = c.post(
            "/v1/locations/batch", json={"ids": ["PUMP-1", LINK, "https://id.gs1.org/00/106141412345678908"]}
        )
    assert r.status_code == 200, r.text
    assert [loc["item_id"] for loc in r.json()["locations"]] == ["PUMP-1", "SHIRT-2", "PALLET-1"]


def test_positions_by_gtin_and_a_bad_gtin_is_refused(server, seeded):
    with server.client("read") as c:
        shirts = c.get("/v1/positions", params={"gtin": GTIN})
        in_place = c.get("/v1/positions", params={"gtin": GTIN, "status": "in_place"})
        misplaced = c.get("/v1/positions", params={"gtin": GTIN, "status": "misplaced"})
        bad = c.get("/v1/positions", params={"gtin": "80614141123457"})
        short = c.get("/v1/positions", params={"gtin": "12345"})
    assert shirts.status_code == 200, shirts.text
    assert [p["item_id"] for p in shirts.json()] == ["SHIRT-1", "SHIRT-2"]
    assert [p["item_id"] for p in in_place.json()] == ["SHIRT-1", "SHIRT-2"] and misplaced.json() == []
    assert bad.status_code == 404 and "check digit" in bad.json()["detail"]
    assert short.status_code == 422


def test_epcis_events_of_a_night_are_json_ld_and_meet_the_standard(server, seeded):
    with server.client("read") as c:
        r = c.get("/v1/epcis/events", params={"night": "2026-12-14"})
        empty = c.get("/v1/epcis/events", params={"night": "2026-12-10"})
        bad = c.get("/v1/epcis/events", params={"night": "2026-13-01"})
        # a number is no date, though pydantic alone would read it as seconds since 1970
        number = c.get("/v1/epcis/events", params={"night": "0"})
    with server.client("ingest") as c:
        denied = c.get("/v1/epcis/events", params={"night": "2026-12-14"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/ld+json"
    check_document(r.json())
    events = r.json()["epcisBody"]["eventList"]
    assert sorted({e["shelfscan:itemID"] for e in events}) == sorted(i for i in EPCS if i != "SHIRT-3")
    assert sum("shelfscan:misplacement" in e for e in events) == 1
    assert empty.status_code == 200 and empty.json()["epcisBody"]["eventList"] == []
    assert bad.status_code == 422 and "night" in bad.json()["detail"]
    assert number.status_code == 422 and "night" in number.json()["detail"]
    assert denied.status_code == 403
