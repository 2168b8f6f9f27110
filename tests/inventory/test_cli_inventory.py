"""``shelfscan positions``, ``tags``, ``report misplaced`` and ``token`` as subprocesses."""

from __future__ import annotations

import csv
import io
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "api"))
from api_seed import seed

POSITION_FIELDS = {
    "item_id",
    "position_m",
    "sigma_m",
    "slot_id",
    "plugin",
    "pass_id",
    "observed_at",
    "status",
    "most_probable_slot_id",
    "slot_probabilities",
}


def test_positions_tags_and_report_follow_the_formats(shelfscan, db_url):
    ids = seed(db_url, prefix="CLI")
    positions = json.loads(shelfscan("positions", "--format", "json").stdout)
    assert {p["item_id"] for p in positions} == {ids["IN"], ids["OUT"], ids["EDGE"]}
    assert all(set(p) == POSITION_FIELDS for p in positions)  # formats.md section 4, nothing else
    by_id = {p["item_id"]: p for p in positions}
    assert by_id[ids["OUT"]]["slot_id"] == ids["B"] and by_id[ids["IN"]]["slot_id"] == ids["A"]
    assert by_id[ids["OUT"]]["observed_at"] == "2026-12-13T02:00:00Z"

    filtered = json.loads(
        shelfscan("positions", "--pass-id", ids["pass"], "--plugin", "mrl", "--format", "json").stdout
    )
    assert {p["item_id"] for p in filtered} == set(by_id)
    none = json.loads(shelfscan("positions", "--plugin", "hologram", "--format", "json").stdout)
    assert none == []
    bad = shelfscan("positions", "--pass-id", "NOPE", check=False)
    assert bad.returncode != 0 and "NOPE" in bad.stderr and bad.stdout == ""

    tags = json.loads(shelfscan("tags", "--format", "json").stdout)
    assert tags == [
        {
            "epc": ids["unexpected"],
            "position_m": [3.0, 0.5, 0.5],
            "sigma_m": [0.1, 0.1, 0.1],
            # no error model for a pass of three items: the plugin's word
            "plugin_sigma_m": [0.1, 0.1, 0.1],
            "plugin": "mrl",
            "pass_id": ids["pass"],
        }
    ]

    rows = json.loads(shelfscan("report", "misplaced", "--format", "json").stdout)
    assert [r["item_id"] for r in rows] == [ids["OUT"]]
    assert set(rows[0]) == {
        "item_id",
        "assigned_slot_id",
        "observed_slot_id",
        "position_m",
        "distance_m",
        "confidence",
        "pass_id",
        "most_probable_slot_id",
        "slot_probabilities",
    }
    table = list(csv.DictReader(io.StringIO(shelfscan("report", "misplaced", "--format", "csv").stdout)))
    assert [r["item_id"] for r in table] == [ids["OUT"]] and table[0]["observed_slot_id"] == ids["B"]
    page = shelfscan("report", "misplaced", "--format", "html").stdout
    assert page.startswith("<!doctype html>") and "<svg" in page and ids["OUT"] in page


def test_token_create_list_revoke(shelfscan):
    created = json.loads(
        shelfscan("token", "create", "--scope", "read", "--scope", "ingest", "--name", "robot-7").stdout
    )
    assert created["token"].startswith("sst_") and created["scopes"] == ["ingest", "read"]
    listed = json.loads(shelfscan("token", "list").stdout)
    assert [t["name"] for t in listed] == ["robot-7"] and "token" not in listed[0]
    assert created["token"] not in json.dumps(listed)
    revoked = json.loads(shelfscan("token", "revoke", str(created["id"])).stdout)
    assert revoked["revoked_at"] is not None
    bad = shelfscan("token", "create", "--scope", "root", check=False)
    assert bad.returncode != 0 and "root" in bad.stderr
    missing = shelfscan("token", "revoke", "999", check=False)
    assert missing.returncode != 0 and "999" in missing.stderr
