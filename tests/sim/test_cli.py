"""``shelfscan simulate`` end to end in a subprocess."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path


def test_simulate_writes_the_four_files(tmp_path: Path) -> None:
    out = tmp_path / "pass"
    # `simulate` needs no database, so this skips the per-test database of the `shelfscan` fixture
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "shelfscan.cli.main",
            "simulate",
            "3dloc-free",
            "--seed",
            "3",
            "--out",
            str(out),
            "--set",
            "n_boxes=2",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
        cwd=tmp_path,
        env={**os.environ, "SHELFSCAN_DATABASE_URL": f"sqlite:///{tmp_path / 'unused.db'}"},
    )
    summary = json.loads(proc.stdout)
    assert summary["pass_id"] == "SIM-3dloc-free-3"
    assert sorted(Path(p).name for p in summary["files"].values()) == [
        "layout.json",
        "pass.csv",
        "pass.mcap",
        "truth.json",
    ]
    assert summary["items"] == 2 and summary["tags"] == 24 and summary["misplaced"] == 0
    assert summary["reads"] == sum(1 for _ in open(out / "pass.csv")) - 1
    truth = json.loads((out / "truth.json").read_text())
    assert truth["seed"] == 3 and len(truth["items"]) == 2


def _run_in_process(monkeypatch, capsys, *args: str) -> tuple[int, str]:  # type: ignore[no-untyped-def]
    """The real entry point, in this process (a subprocess per failure case would only add start-up time)."""
    import pytest
    from shelfscan.cli.main import main

    monkeypatch.setattr(sys, "argv", ["shelfscan", *args])
    with pytest.raises(SystemExit) as exit_info:
        main()
    return int(exit_info.value.code or 0), capsys.readouterr().err


def test_bad_preset_or_override_fails_in_one_line_and_writes_nothing(
    monkeypatch, capsys, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    code, err = _run_in_process(monkeypatch, capsys, "simulate", "moon", "--out", str(tmp_path / "x"))
    assert code != 0
    assert "moon" in err and "mrl-2d" in err and "warehouse" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
    code, err = _run_in_process(
        monkeypatch, capsys, "simulate", "aisle", "--out", str(tmp_path / "y"), "--set", "n_bay=3"
    )
    assert code != 0 and "n_bay" in err
    assert not (tmp_path / "y").exists()


def test_a_warehouse_reports_its_progress_on_stderr(tmp_path: Path) -> None:
    # a small warehouse: the command treats the preset as the big one (lines off a terminal)
    out = tmp_path / "night"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "shelfscan.cli.main",
            "simulate",
            "warehouse",
            "--seed",
            "2",
            "--out",
            str(out),
            "--set",
            "n_aisles=1",
            "--set",
            "n_bays=3",
            "--workers",
            "2",
            "--no-csv",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
        cwd=tmp_path,
        env={**os.environ, "SHELFSCAN_DATABASE_URL": f"sqlite:///{tmp_path / 'unused.db'}"},
    )
    summary = json.loads(proc.stdout)
    lines = proc.stderr.splitlines()
    assert lines[0] == "simulate warehouse: building the scene, then the inventory rounds in 2 processes"
    chunks = [line for line in lines if line.startswith("simulate warehouse: ") and "chunks" in line]
    done, total = chunks[-1].split(": ")[1].split(" ")[0].split("/")
    assert done == total and int(total) >= 1
    assert any(
        line.startswith(f"simulate warehouse: {summary['reads']} reads generated in ") for line in lines
    )
    assert lines[-1].startswith(f"pass.mcap: {summary['reads']}/{summary['reads']} reads")
    assert sorted(Path(p).name for p in summary["files"].values()) == [
        "layout.json",
        "pass.mcap",
        "truth.json",
    ]
