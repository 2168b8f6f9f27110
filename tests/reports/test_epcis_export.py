"""EPCIS 2.0 export of a night: the document meets the standard's requirements (epcis_checks), and
read back it gives what the inventory holds, through the function, the CLI and the layout's GLNs."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from shelfscan.config import Settings
from shelfscan.epcs.models import Epc
from shelfscan.errors import InputError
from shelfscan.inventory.queries import item_positions
from shelfscan.reports.epcis import night_document
from shelfscan.sites.service import import_layout
from sqlalchemy import select
from sqlalchemy.orm import Session

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "api"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from epcis_checks import check_document
from gs1_seed import EPCS, SITE_GLN, SLOT_A_SGLN, seed_gs1

NIGHT = "2026-12-14"  # the seeded pass starts at 02:00 UTC that morning; nights end at 06:00
SETTINGS = Settings(night_ends_hour_utc=6)


@pytest.fixture
def document(engine, db_url):
    seed_gs1(db_url)
    with Session(engine) as session:
        return night_document(session, SETTINGS, NIGHT)


def read_back(document: dict, session: Session) -> dict[str, dict]:
    """The observations a consumer gets from the document: per item id, its EPCs in hex, where
    it is (slot id through the layout's GS1 locations), its position and sigma."""
    hex_of = {uri: epc for epc, uri in session.execute(select(Epc.epc, Epc.epc_uri)) if uri}
    out = {}
    for event in document["epcisBody"]["eventList"]:
        if "shelfscan:misplacement" in event:
            continue
        p = event["shelfscan:position"]
        out[event["shelfscan:itemID"]] = {
            "epcs": [
                hex_of.get(u) or u.removeprefix("urn:epc:raw:").split(".x")[1] for u in event["epcList"]
            ],
            "bizLocation": event["bizLocation"]["id"],
            "position_m": [p["shelfscan:xM"], p["shelfscan:yM"], p["shelfscan:zM"]],
            "sigma_m": [p["shelfscan:sigmaXM"], p["shelfscan:sigmaYM"], p["shelfscan:sigmaZM"]],
            "pass_id": event["shelfscan:passID"],
        }
    return out


def test_a_night_is_a_valid_epcis_document_one_object_event_per_located_item(engine, document):
    check_document(document)
    check_document(json.loads(json.dumps(document)))  # nothing that does not survive JSON
    observe = [e for e in document["epcisBody"]["eventList"] if "shelfscan:misplacement" not in e]
    assert [e["shelfscan:itemID"] for e in observe] == sorted(i for i in EPCS if i != "SHIRT-3")
    assert {(e["type"], e["action"], e["bizStep"]) for e in observe} == {
        ("ObjectEvent", "OBSERVE", "cycle_counting")
    }
    by_item = {e["shelfscan:itemID"]: e for e in observe}
    shirt = by_item["SHIRT-1"]
    assert shirt["epcList"] == ["urn:epc:id:sgtin:0614141.812345.6789"]
    assert by_item["CHIP-1"]["epcList"] == [f"urn:epc:raw:96.x{EPCS['CHIP-1']}"]  # no GS1 identity
    assert shirt["eventTime"] == "2026-12-14T02:00:00.000Z" and shirt["eventTimeZoneOffset"] == "+00:00"
    # the site's GLN is the read point; the slot's SGLN, else the documented slot URI, the location
    assert shirt["readPoint"] == {"id": f"https://id.gs1.org/414/{SITE_GLN}"}
    assert shirt["bizLocation"] == {"id": SLOT_A_SGLN}
    assert by_item["PUMP-1"]["bizLocation"] == {"id": "urn:shelfscan:site:G:slot:G-B"}


def test_reading_the_document_back_gives_the_nights_positions_and_tags(engine, document):
    with Session(engine) as session:
        back = read_back(document, session)
        expected = item_positions(session, pass_id="G-P1")
    slot_of = {SLOT_A_SGLN: "G-A", "urn:shelfscan:site:G:slot:G-B": "G-B"}
    assert {
        item_id: (o["epcs"], slot_of[o["bizLocation"]], o["position_m"], o["sigma_m"], o["pass_id"])
        for item_id, o in back.items()
    } == {
        p["item_id"]: ([EPCS[p["item_id"]]], p["slot_id"], p["position_m"], p["sigma_m"], p["pass_id"])
        for p in expected
    }


def test_a_misplacement_is_its_own_event_with_where_it_is_and_where_it_belongs(document):
    misplaced = [e for e in document["epcisBody"]["eventList"] if "shelfscan:misplacement" in e]
    assert [e["shelfscan:itemID"] for e in misplaced] == ["PUMP-1"]
    event = misplaced[0]
    assert (event["type"], event["action"], event["bizStep"]) == ("ObjectEvent", "OBSERVE", "cycle_counting")
    assert event["bizLocation"] == {"id": "urn:shelfscan:site:G:slot:G-B"}
    facts = event["shelfscan:misplacement"]
    assert (
        facts["shelfscan:assignedBizLocation"] == SLOT_A_SGLN and facts["shelfscan:assignedSlotID"] == "G-A"
    )
    assert facts["shelfscan:pAssigned"] < 0.05
    assert event["epcList"] == ["urn:epc:id:giai:0614141.482"]


def test_event_ids_are_stable_and_other_nights_are_empty(engine, document):
    with Session(engine) as session:
        again = night_document(session, SETTINGS, NIGHT)
        before = night_document(session, SETTINGS, "2026-12-13")
        after = night_document(session, SETTINGS, "2026-12-15")
        with pytest.raises(InputError) as bad:
            night_document(session, SETTINGS, "14.12.2026")
        first = night_document(session, SETTINGS, "0001-01-01")
    ids = [e["eventID"] for e in document["epcisBody"]["eventList"]]
    assert ids == [e["eventID"] for e in again["epcisBody"]["eventList"]] and len(set(ids)) == len(ids)
    assert before["epcisBody"]["eventList"] == [] and after["epcisBody"]["eventList"] == []
    check_document(before)
    assert "YYYY-MM-DD" in bad.value.message and first["epcisBody"]["eventList"] == []


def test_cli_export_epcis_prints_or_writes_the_document(shelfscan, db_url, tmp_path):
    seed_gs1(db_url)
    env = {"SHELFSCAN_NIGHT_ENDS_HOUR_UTC": "6"}
    printed = json.loads(shelfscan("export", "epcis", "--night", NIGHT, env=env).stdout)
    check_document(printed)
    out = tmp_path / "night.jsonld"
    assert shelfscan("export", "epcis", "--night", NIGHT, "--out", str(out), env=env).stdout == ""
    written = json.loads(out.read_text())
    assert [e["eventID"] for e in written["epcisBody"]["eventList"]] == [
        e["eventID"] for e in printed["epcisBody"]["eventList"]
    ]
    bad = shelfscan("export", "epcis", "--night", "yesterday", check=False)
    assert bad.returncode != 0 and "date: 'yesterday'" in bad.stderr and bad.stdout == ""


def test_layout_gs1_locations_are_optional_and_checked(engine):
    base = {"site_id": "L", "slots": [{"slot_id": "L-1", "min_m": [0, 0, 0], "max_m": [1, 1, 1]}]}
    import_layout(engine, base)  # a file from before GS1 locations stays valid
    link = {**base, "gln": "https://brand.example/x/414/0614141000005/254/7"}
    import_layout(engine, link)
    from shelfscan.sites.models import Site

    with Session(engine) as session:
        assert session.scalar(select(Site.gln).where(Site.site_id == "L")) == (
            "https://id.gs1.org/414/0614141000005/254/7"
        )
    for bad, path, says in (
        ({**base, "gln": "0614141000006"}, "gln", "check digit"),
        (
            {**base, "slots": [{**base["slots"][0], "gln": "urn:epc:id:sgtin:0614141.812345.1"}]},
            "slots[0].gln",
            "neither",
        ),
    ):
        with pytest.raises(InputError) as error:
            import_layout(engine, bad)
        assert f"layout.json: {path}: " in error.value.message and says in error.value.message
