"""Pooling saved misplacement runs into one reliability table."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from scipy.stats import beta

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pool_reliability import jeffreys_interval, load, table


def _raw(path: Path, confidence: list[float], truly: list[bool], command: str) -> Path:
    path.write_text(json.dumps({"command": command, "confidence": confidence, "truly_misplaced": truly}))
    return path


def test_two_runs_pool_into_one_table(tmp_path: Path) -> None:
    a = _raw(tmp_path / "a.json", [0.01, 0.5, 0.9], [False, True, True], "run a")
    b = _raw(tmp_path / "b.json", [0.02, 0.55, 0.3], [False, False, False], "run b")
    commands, confidence, truly = load([a, b])
    assert commands == ["run a", "run b"] and confidence.size == 6 and int(truly.sum()) == 2
    rows = {line.split(" | ")[0]: line for line in table(commands, confidence, truly).splitlines()}
    # 0.4-0.6 holds 0.5 (misplaced) and 0.55 (not): share 1/2, mean confidence 0.525
    assert rows["| 0.4-0.6"].startswith("| 0.4-0.6 | 2 (fewer than 20) | 0.53 | 1 | 0.50 |")
    assert rows["| 0.6-0.8"] == "| 0.6-0.8 | 0 (fewer than 20) | - | 0 | - | - |"


def test_the_interval_is_jeffreys_and_closed_at_the_ends() -> None:
    lo, hi = jeffreys_interval(3, 20)
    assert lo == pytest.approx(beta.ppf(0.05, 3.5, 17.5)) and hi == pytest.approx(beta.ppf(0.95, 3.5, 17.5))
    assert jeffreys_interval(0, 20)[0] == 0.0 and jeffreys_interval(20, 20)[1] == 1.0
    assert jeffreys_interval(0, 0) == (0.0, 1.0)


def test_a_file_that_is_not_a_saved_run_is_refused_by_name(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"confidence": [0.1]}')
    with pytest.raises(SystemExit, match="bad.json: not a bench_misplacement.py --save-raw file"):
        load([bad])
    uneven = _raw(tmp_path / "uneven.json", [0.1, 0.2], [True], "x")
    with pytest.raises(SystemExit, match="uneven.json: 2 confidences for 1 truth flags"):
        load([uneven])
