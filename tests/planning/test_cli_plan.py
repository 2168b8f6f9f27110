"""``shelfscan plan`` as a subprocess: JSON and table on a small layout, a bad rig names its field."""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _site import layout, rig


def test_plan_prints_every_slot_as_json_and_as_a_table(shelfscan, tmp_path: Path) -> None:
    (tmp_path / "layout.json").write_text(json.dumps(layout(n_bays=2, n_levels=2)))
    (tmp_path / "rig.json").write_text(json.dumps(rig(n_bays=2)))
    args = ("plan", "--layout", str(tmp_path / "layout.json"), "--rig", str(tmp_path / "rig.json"))
    doc = json.loads(shelfscan(*args, "--json").stdout)
    assert doc["site_id"] == "plan-test" and doc["rig_id"] == "test" and doc["frequency_plan"] == "fixed"
    assert [s["slot_id"] for s in doc["slots"]] == ["A01-B01-L1", "A01-B01-L2", "A01-B02-L1", "A01-B02-L2"]
    for s in doc["slots"]:
        assert len(s["sigma_m"]) == 3 and all(v is None or v > 0 for v in s["sigma_m"])
        assert {n["slot_id"] for n in s["neighbours"]} <= {x["slot_id"] for x in doc["slots"]} - {
            s["slot_id"]
        }
        assert len(s["neighbours"]) == 2  # the bay beside and the level above or below
    assert doc["efficiency"]["factor"] > 0 and doc["efficiency"]["label"]
    assert doc["summary"]["slots"] == 4
    assert doc["summary"]["decidable"] == sum(s["decidable"] for s in doc["slots"])

    table = shelfscan(*args, "--no-suggest").stdout
    assert "A01-B02-L2" in table and "decidable" in table and "slots decidable" in table


def test_a_bad_rig_fails_naming_the_field_and_prints_nothing(shelfscan, tmp_path: Path) -> None:
    (tmp_path / "layout.json").write_text(json.dumps(layout(n_bays=2, n_levels=2)))
    (tmp_path / "rig.json").write_text(json.dumps(rig(robot={"speed_m_s": 0})))
    out = shelfscan(
        "plan", "--layout", str(tmp_path / "layout.json"), "--rig", str(tmp_path / "rig.json"), check=False
    )
    assert out.returncode != 0 and out.stdout == ""
    assert "rig.json: robot.speed_m_s: Input should be greater than 0" in out.stderr
