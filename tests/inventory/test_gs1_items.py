"""GS1 identities at ingest and in the inventory: decoded once per EPC, items found by EPC URI or
Digital Link, positions filtered by GTIN. On the configured database, through the real ingest and
layout import."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import shelfscan.epcs.service as epc_service
from shelfscan.epcs.models import Epc
from shelfscan.errors import NotFoundError
from shelfscan.ingest.pipeline import ingest_file
from shelfscan.inventory.locate import locate, locate_many
from shelfscan.inventory.queries import item_positions
from sqlalchemy import select
from sqlalchemy.orm import Session

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "api"))
from gs1_seed import EPCS, GTIN, SHIRT_URI, STRAY, seed_gs1

from tests.ingest.passes import T0, write_csv

HEADER = "epc,timestamp_s,antenna_port,phase_rad,rssi_dbm,frequency_hz,antenna_x_m,antenna_y_m,antenna_z_m"


def _csv(path: Path, epcs: list[str], reads_per_epc: int) -> Path:
    rows = [
        f"{epc},{T0 + 0.01 * k:.3f},1,{0.01 * k:.2f},-60,902750000,0.5,0.0,0.8"
        for k, epc in enumerate(e for e in epcs for _ in range(reads_per_epc))
    ]
    return write_csv(path, [HEADER, *rows])


def test_ingest_decodes_each_new_epc_once_and_keeps_unknown_ones_valid(engine, tmp_path, monkeypatch):
    calls: list[str] = []
    real = epc_service.decode_epc
    monkeypatch.setattr(epc_service, "decode_epc", lambda epc: calls.append(epc) or real(epc))
    epcs = [EPCS["SHIRT-1"], EPCS["PALLET-1"], "E28011606000020912345678", "3000E2009A9040060AF000000372"]
    first = ingest_file(engine, _csv(tmp_path / "a.csv", epcs, reads_per_epc=50))
    assert (first.reads_stored, first.reads_rejected) == (200, 0)
    assert sorted(calls) == sorted(epcs)  # once per distinct EPC, not once per read
    again = ingest_file(engine, _csv(tmp_path / "b.csv", [*epcs, STRAY], reads_per_epc=3))
    assert again.reads_stored == 15 and calls[len(epcs) :] == [STRAY]  # only the one new EPC
    with Session(engine) as session:
        rows = {e.epc: e for e in session.scalars(select(Epc))}
    shirt = rows[EPCS["SHIRT-1"]]
    assert (shirt.gs1_scheme, shirt.epc_uri, shirt.gtin, shirt.serial) == (
        "sgtin-96",
        SHIRT_URI,
        GTIN,
        "6789",
    )
    assert shirt.gs1_element_string == f"(01){GTIN}(21)6789"
    pallet = rows[EPCS["PALLET-1"]]
    assert (pallet.epc_uri, pallet.gtin, pallet.gs1_element_string) == (
        "urn:epc:id:sscc:0614141.1234567890",
        None,
        "(00)106141412345678908",
    )
    for raw in ("E28011606000020912345678", "3000E2009A9040060AF000000372"):
        assert (rows[raw].gs1_scheme, rows[raw].epc_uri, rows[raw].gtin) == (None, None, None)


@pytest.fixture
def gs1(db_url):
    return seed_gs1(db_url)


@pytest.mark.parametrize(
    "key",
    [
        "SHIRT-1",
        EPCS["SHIRT-1"],
        EPCS["SHIRT-1"].lower(),
        SHIRT_URI,
        "urn:epc:tag:sgtin-96:3.0614141.812345.6789",
        f"urn:epc:raw:96.x{EPCS['SHIRT-1']}",
        f"https://id.gs1.org/01/{GTIN}/21/6789",
        f"https://shop.example/p/01/{GTIN}/10/LOT1/21/6789?17=271231",
    ],
)
def test_an_item_is_found_by_id_hex_epc_uri_or_digital_link(engine, gs1, key):
    with Session(engine) as session:
        found = locate(session, key)
    assert found["item_id"] == "SHIRT-1" and found["slot_id"] == "G-A"
    assert found.get("epc", EPCS["SHIRT-1"]) == EPCS["SHIRT-1"]


def test_sscc_grai_and_giai_links_find_their_items(engine, gs1):
    keys = [
        "https://id.gs1.org/00/106141412345678908",
        "https://id.gs1.org/8003/006141411234525678",
        "https://id.gs1.org/8004/0614141482",
        "urn:epc:id:giai:0614141.482",
    ]
    with Session(engine) as session:
        found = locate_many(session, keys)
    assert [f["item_id"] for f in found["locations"]] == ["PALLET-1", "CRATE-1", "PUMP-1", "PUMP-1"]
    assert found["not_found"] == []


def test_a_gs1_epc_outside_the_layout_is_located_as_a_bare_tag_by_its_uri(engine, gs1):
    with Session(engine) as session:
        found = locate(session, "urn:epc:id:sgtin:0614141.812345.9999")
    assert found["item_id"] is None and found["epc"] == STRAY and found["position_m"] == [3.0, 0.5, 0.5]


def test_what_a_key_does_not_name_is_not_found_with_the_reason(engine, gs1):
    keys = [
        f"https://id.gs1.org/01/{GTIN}",  # a product, not an item
        f"https://id.gs1.org/01/{GTIN}/21/1234",  # an identity no EPC has
        "urn:epc:id:sgtin:0614141.812345.6791",  # SHIRT-3's tag, never located
        "urn:epc:id:sgtin:0614141",  # malformed
        "NO-SUCH-ITEM",
    ]
    with Session(engine) as session:
        found = locate_many(session, keys)
        with pytest.raises(NotFoundError) as single:
            locate(session, keys[0])
    assert found["locations"] == []
    reasons = {nf["id"]: nf["reason"] for nf in found["not_found"]}
    assert list(reasons) == keys
    assert f"list its units with gtin={GTIN}" in reasons[keys[0]] and single.value.message == reasons[keys[0]]
    assert reasons[keys[1]] == f"no EPC read or planned decodes to (01){GTIN}(21)1234"
    assert "belongs to item 'SHIRT-3', which has not been located" in reasons[keys[2]]
    assert "not a valid EPC pure identity URI" in reasons[keys[3]]
    assert reasons[keys[4]] == "no item with id 'NO-SUCH-ITEM' and no EPC 'NO-SUCH-ITEM' is known"


def test_positions_filter_by_gtin_of_any_length(engine, gs1):
    with Session(engine) as session:
        everything = item_positions(session)
        shirts = item_positions(session, gtin=GTIN)
        of_pass = item_positions(session, pass_id="G-P1", plugin="mrl", gtin=GTIN)
        other = item_positions(session, gtin="00614141123452")  # a valid GTIN no tag carries
        with pytest.raises(NotFoundError) as bad:
            item_positions(session, gtin="80614141123457")
    assert len(everything) == 6
    # SHIRT-3 is a unit too but was never located; the stray shirt is no item
    assert [p["item_id"] for p in shirts] == ["SHIRT-1", "SHIRT-2"]
    assert [p["item_id"] for p in of_pass] == ["SHIRT-1", "SHIRT-2"] and of_pass[0]["status"] is None
    assert other == [] and "check digit" in bad.value.message


def test_cli_locate_and_positions_by_gtin(shelfscan, gs1):
    one = json.loads(shelfscan("locate", f"https://id.gs1.org/01/{GTIN}/21/6790").stdout)
    assert one["item_id"] == "SHIRT-2"
    many = json.loads(shelfscan("locate", "PUMP-1", SHIRT_URI, "urn:epc:id:sgtin:0614141.812345.1").stdout)
    assert [f["item_id"] for f in many["locations"]] == ["PUMP-1", "SHIRT-1"]
    assert [nf["id"] for nf in many["not_found"]] == ["urn:epc:id:sgtin:0614141.812345.1"]
    missing = shelfscan("locate", f"https://id.gs1.org/01/{GTIN}", check=False)
    assert missing.returncode == 1 and "names the product GTIN" in missing.stderr and missing.stdout == ""
    shirts = json.loads(shelfscan("positions", "--gtin", "80614141123458", "--format", "json").stdout)
    assert [p["item_id"] for p in shirts] == ["SHIRT-1", "SHIRT-2"] and "gtin" not in shirts[0]
    bad = shelfscan("positions", "--gtin", "123", check=False)
    assert bad.returncode != 0 and "gtin: '123'" in bad.stderr
