"""rig.json: defaults shared with the simulator, and every error naming its file and field."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from shelfscan.errors import InputError
from shelfscan.planning.rig import parse_rig
from shelfscan.sim import SimConfig

RIG = {
    "antennas": [{"port": 1, "offset_m": [0.0, 0.25, 0.75], "boresight": [0.0, 2.0, 0.0]}],
    "frequency_plan": {"plan": "fcc"},
    "robot": {"speed_m_s": 0.3},
    "route": [{"start_m": [-1.5, 0.0], "end_m": [11.5, 0.0], "aisle_id": "A01"}],
}


def _with(path: tuple, value: object) -> dict:
    doc = json.loads(json.dumps(RIG))
    node = doc
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


def test_a_minimal_rig_takes_the_simulators_reader_numbers() -> None:
    rig = parse_rig(RIG)
    sim = SimConfig()
    assert rig.reader.read_rate_hz == sim.read_rate_hz and rig.reader.antenna_dwell_s == sim.antenna_dwell_s
    assert rig.tags.sensitivity_dbm == sim.tag_sensitivity_dbm
    assert rig.antennas[0].gain_dbi == sim.antenna_gain_dbi
    assert rig.antennas[0].boresight == (0.0, 1.0, 0.0)  # normalised
    assert rig.frequency_plan.channel_dwell_s is None and rig.reader.pi_ambiguity is False


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (("robot", "speed_m_s"), KeyError, "rig.json: robot.speed_m_s: is required"),
        (("robot", "speed_m_s"), -0.3, "rig.json: robot.speed_m_s: Input should be greater than 0"),
        (
            ("antennas", 0, "boresight"),
            [0, 0, 0],
            "rig.json: antennas[0].boresight: must not be the zero vector",
        ),
        (("frequency_plan", "plan"), "gsm", "rig.json: frequency_plan.plan: Input should be"),
        (("route",), [], "rig.json: route: List should have at least 1 item"),
        (
            ("route", 0, "end_m"),
            [-1.5, 0.0],
            "rig.json: route[0]: start_m and end_m must be at least 1 mm apart",
        ),
        (("reader",), {"read_rate_hz": 0}, "rig.json: reader.read_rate_hz: Input should be greater than 0"),
        (
            ("antennas", 0, "offset_m"),
            [0, "up", 1],
            "rig.json: antennas[0].offset_m[1]: Input should be a valid number",
        ),
    ],
)
def test_a_bad_field_is_named(path: tuple, value: object, message: str) -> None:
    with pytest.raises(InputError) as err:
        parse_rig(_with(path, value))
    assert str(err.value).startswith(message), str(err.value)


def test_duplicate_ports_name_the_second_antenna() -> None:
    doc = _with(("antennas",), RIG["antennas"] * 2)
    with pytest.raises(InputError, match=r"rig.json: antennas\[1\].port: duplicate antenna port 1"):
        parse_rig(doc)


def test_a_file_that_is_not_json_names_its_line(tmp_path: Path) -> None:
    path = tmp_path / "rig.json"
    path.write_text('{\n  "antennas": [\n}')
    with pytest.raises(InputError, match=r"rig.json line 3 column 1: invalid JSON"):
        parse_rig(path)
    with pytest.raises(InputError, match="rig.json: cannot read"):
        parse_rig(tmp_path / "missing.json", source_name="rig.json")


def test_the_documented_examples_parse() -> None:
    docs = Path(__file__).resolve().parents[2] / "docs"
    block = next(
        b
        for b in re.findall(r"```json\n(.*?)```", (docs / "formats.md").read_text(), re.DOTALL)
        if '"antennas"' in b
    )
    rig = parse_rig(json.loads(block))
    assert rig.reader.pi_ambiguity and rig.frequency_plan.plan == "fcc" and len(rig.antennas) == 2
    example = parse_rig(docs / "examples" / "rig-aisle.json")
    assert example.route[0].aisle_id == "A01" and example.robot.speed_m_s == 0.3
