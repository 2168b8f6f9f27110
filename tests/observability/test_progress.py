"""Progress on stderr: a bar on a terminal, plain periodic lines otherwise, results on stdout alone.

The board is driven with a fake clock for the plain lines, drawn into a string with the bar
forced for the terminal form, and the real ``shelfscan`` commands run once with stderr on a
pseudo-terminal (``pty``) and once on a pipe.
"""

from __future__ import annotations

import io
import json
import os
import pty
import re
import select
import subprocess
import sys
from pathlib import Path

import pytest
from shelfscan.observability.progress import ProgressBoard

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def plain_board() -> tuple[ProgressBoard, io.StringIO, Clock]:
    out, clock = io.StringIO(), Clock()
    return ProgressBoard(out, terminal=False, every_s=2.0, clock=clock), out, clock


def test_plain_lines_come_every_interval_and_at_the_end():
    board, out, clock = plain_board()
    task = board.task("localize P-1", total=183)
    for done in range(1, 184):
        clock.t += 0.0625  # 11.4 s in all: a line every 2 s, then the last count
        task.update(done, 183)
    task.finish()
    lines = out.getvalue().splitlines()
    assert lines == [
        "localize P-1: 32/183",
        "localize P-1: 64/183",
        "localize P-1: 96/183",
        "localize P-1: 128/183",
        "localize P-1: 160/183",
        "localize P-1: 183/183",
    ]


def test_plain_lines_of_an_unknown_total_carry_the_rate_and_every_n_counts():
    board, out, clock = plain_board()
    task = board.task("pass.csv", unit="reads", every_n=100_000)
    for k in range(1, 6):
        clock.t += 0.5
        task.update(k * 60_000)
    task.finish("pass.csv: stored 300,000 reads, rejected 0 in 2.5 s")
    assert out.getvalue().splitlines() == [
        "pass.csv: 120,000 reads (120,000/s)",
        "pass.csv: 240,000 reads (120,000/s)",
        "pass.csv: stored 300,000 reads, rejected 0 in 2.5 s",
    ]


def test_a_restarted_count_is_a_new_stage_and_an_abandoned_task_says_nothing():
    board, out, clock = plain_board()
    task = board.task("localize P-2")
    task.update(10, 10)
    task.update(1, 4)  # auto's next plugin counts its own tags
    assert task.total == 4 and task.done == 1
    clock.t += 3.0
    task.update(2, 4)
    task.abandon()
    assert out.getvalue().splitlines() == ["localize P-2: 2/4"]
    assert board._open == []


def test_an_outer_task_without_lines_is_silent_off_a_terminal():
    board, out, clock = plain_board()
    with board.task("relocalize", total=3, unit="passes", lines=False) as task:
        for n in range(1, 4):
            clock.t += 5
            board.say(f"relocalize {n}/3: pass P-{n}: localizing with auto")
            task.update(n)
    assert out.getvalue().splitlines() == [
        f"relocalize {n}/3: pass P-{n}: localizing with auto" for n in (1, 2, 3)
    ]


def test_the_bar_shows_count_rate_and_eta_and_leaves_its_summary():
    out = io.StringIO()
    clock = Clock()
    board = ProgressBoard(out, terminal=True, clock=clock)
    task = board.task("pass.mcap", total=10_000, unit="reads")
    task.update(2_500)
    board.say("a warning meanwhile")
    board.refresh()
    drawn = ANSI.sub("", out.getvalue())
    assert "pass.mcap" in drawn and "2,500/10,000 reads" in drawn and "ETA" in drawn
    assert "a warning meanwhile" in drawn
    task.update(10_000)
    task.finish("pass.mcap: stored 10,000 reads, rejected 0 in 1.0 s")
    assert board._live is None  # the live display stops with its last task
    final = ANSI.sub("", out.getvalue())
    assert "pass.mcap: stored 10,000 reads, rejected 0 in 1.0 s" in final
    assert "\x1b[?25l" in out.getvalue() and out.getvalue().endswith("\x1b[?25h")  # cursor hidden, then back


def _run_on(stderr_tty: bool, args: list[str], env: dict[str, str]) -> tuple[str, str]:
    """The real command with stdout on a pipe and stderr on a pty (or a pipe): (stdout, stderr)."""
    command = [sys.executable, "-m", "shelfscan.cli.main", *args]
    if not stderr_tty:
        done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300, check=True)
        return done.stdout, done.stderr
    master, slave = pty.openpty()
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=slave, env=env)
    os.close(slave)
    seen = b""
    while True:
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(master, 1 << 16)
            except OSError:  # the child closed its end
                break
            if not chunk:
                break
            seen += chunk
        elif proc.poll() is not None:
            break
    stdout = proc.stdout.read().decode()  # type: ignore[union-attr]
    assert proc.wait(timeout=60) == 0, seen.decode(errors="replace")
    os.close(master)
    return stdout, seen.decode(errors="replace")


@pytest.mark.parametrize("on_terminal", [True, False], ids=["pty", "pipe"])
def test_simulate_ingest_localize_show_a_bar_on_a_terminal_and_lines_otherwise(
    on_terminal: bool, db_url: str, tmp_path: Path
):
    env = {**os.environ, "SHELFSCAN_DATABASE_URL": db_url, "COLUMNS": "120"}
    out, err = _run_on(
        on_terminal, ["simulate", "mrl-2d", "--seed", "3", "--out", str(tmp_path), "--no-csv"], env
    )
    assert json.loads(out)["preset"] == "mrl-2d"  # stdout is the result alone
    _run_on(False, ["layout", "import", str(tmp_path / "layout.json")], env)
    out_ingest, err_ingest = _run_on(on_terminal, ["ingest", str(tmp_path / "pass.mcap")], env)
    assert json.loads(out_ingest)["reads_stored"] > 0
    out_loc, err_loc = _run_on(on_terminal, ["localize", "SIM-mrl-2d-3", "--plugin", "mrl"], env)
    assert json.loads(out_loc)["status"] == "succeeded"
    stored = re.compile(r"pass\.mcap: stored [\d,]+ reads, rejected 0 in [\d.]+ s")
    if on_terminal:
        for text in (err, err_ingest, err_loc):
            assert "\x1b[?25l" in text, text  # a live display was drawn
        assert "simulate mrl-2d: " in ANSI.sub("", err)  # the finished task's summary replaces its bar
        assert stored.search(ANSI.sub("", err_ingest))
        assert re.search(r"localize SIM-mrl-2d-3: (\d+)/\1", ANSI.sub("", err_loc))
    else:
        # off a terminal a small preset prints at most its own plain periodic lines (none when it
        # takes under the interval, some on a loaded machine), never a bar
        assert all(line.startswith("simulate mrl-2d: ") for line in err.splitlines()), err
        assert "\x1b" not in err + err_ingest + err_loc
        assert [line for line in err_ingest.splitlines() if not stored.fullmatch(line)] == []
        # periodic lines while it runs (how many depends on the machine's speed), the count last:
        # reads done of the pass's, their rate, shards done of the total and the time left
        lines = err_loc.strip().splitlines()
        line = r"localize SIM-mrl-2d-3: (\d+)/(\d+) reads \([\d,]+/s\), (\d+)/(\d+) shards(, ETA \d+ s)?"
        assert all(re.fullmatch(line, text) for text in lines), lines
        last = re.fullmatch(line, lines[-1])
        assert last and last[1] == last[2] and last[3] == last[4], lines
