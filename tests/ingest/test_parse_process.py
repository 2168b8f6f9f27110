"""Parsing in a child process: the same rows as parsing in-process, the same errors, no orphans."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
from shelfscan.config import get_settings
from shelfscan.errors import InputError
from shelfscan.ingest import parse_process
from shelfscan.ingest.pipeline import ingest_file
from shelfscan.passes.models import Pass
from shelfscan.passes.reads import load_reads
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from tests.ingest.passes import csv_lines, read_fields, write_csv, write_pass


def _count_passes(engine) -> int:
    with Session(engine) as session:
        return session.scalar(select(func.count()).select_from(Pass))


@pytest.mark.parametrize("kind", ["mcap", "csv"])
def test_child_parsing_stores_exactly_what_in_process_parsing_stores(engine, tmp_path, monkeypatch, kind):
    settings = get_settings()
    monkeypatch.setattr(settings, "ingest_chunk_reads", 7)  # several batches through the pipe
    if kind == "mcap":
        extra = [
            dict(read_fields(k), reader_id="r-left", channel_index=k + 1, doppler_hz=-2.5 * k)
            for k in range(3)
        ]
        first = write_pass(
            tmp_path / "a.mcap", n_reads=38, metadata={"pass_id": "IN-PROCESS"}, extra_reads=extra
        )
        second = write_pass(tmp_path / "b.mcap", n_reads=38, metadata={"pass_id": "CHILD"}, extra_reads=extra)
    else:
        first = write_csv(tmp_path / "a.csv", csv_lines(40))
        second = write_csv(tmp_path / "b.csv", csv_lines(40) + [""])  # other bytes, same reads
    monkeypatch.setattr(settings, "ingest_parse_process", "never")
    here = ingest_file(engine, first, pass_id="IN-PROCESS")
    monkeypatch.setattr(settings, "ingest_parse_process", "always")
    there = ingest_file(engine, second, pass_id="CHILD")
    assert (there.reads_stored, there.reads_rejected, there.rejected_reasons) == (
        here.reads_stored,
        here.reads_rejected,
        here.rejected_reasons,
    )
    assert here.reads_stored > 7 * 3
    a, b = load_reads(engine, here.pass_pk), load_reads(engine, there.pass_pk)
    assert a.keys() == b.keys()
    for name in a:
        if a[name].dtype.kind == "f":
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
        else:
            assert list(a[name]) == list(b[name]), name


def test_an_error_in_the_child_is_the_same_error_and_stores_nothing(engine, tmp_path, monkeypatch):
    monkeypatch.setattr(get_settings(), "ingest_parse_process", "always")
    lines = csv_lines(12)
    lines[9] = lines[9].replace(",1,", ",one,", 1)
    path = write_csv(tmp_path / "bad.csv", lines)
    with pytest.raises(InputError) as raised:
        ingest_file(engine, path)
    monkeypatch.setattr(get_settings(), "ingest_parse_process", "never")
    with pytest.raises(InputError) as expected:
        ingest_file(engine, path)
    assert str(raised.value) == str(expected.value)
    assert "bad.csv" in str(raised.value) and "line 10" in str(raised.value)
    assert _count_passes(engine) == 0


def _slow_batches(n: int):
    from tests.ingest.test_parse_process import _batch  # the child imports this module afresh

    for _ in range(n):
        yield _batch()
        time.sleep(0.05)


def _batch():
    from shelfscan.ingest.batch import Batch

    return Batch({"t_s": np.zeros(3)}, ["E2"], np.zeros(3, dtype=np.int64))


def _die():
    yield _batch()
    os.kill(os.getpid(), signal.SIGKILL)
    yield _batch()


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # a zombie is gone for our purposes: read its state
    with open(f"/proc/{pid}/stat") as fh:
        return fh.read().split(") ", 1)[1][0] == "Z"


def test_a_child_that_dies_is_an_error_not_a_short_pass():
    batches = parse_process.batches_in_child(_die, ())
    assert len(next(batches)) == 3
    with pytest.raises(RuntimeError, match="ended unexpectedly"):
        next(batches)


def test_closing_early_stops_the_child(tmp_path):
    # other tests' servers (a session's fixtures) may be children of this process too
    before = _children()
    batches = parse_process.batches_in_child(_slow_batches, (10_000,))
    next(batches)
    child_pids = sorted(_children() - before)
    assert child_pids
    batches.close()
    assert all(_gone(pid) for pid in child_pids)


def _children() -> set[int]:
    return {int(p) for p in os.listdir("/proc") if p.isdigit() and _is_child(int(p))}


def _is_child(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return int(fh.read().split(") ", 1)[1].split()[1]) == os.getpid()
    except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
        return False


@pytest.mark.parametrize(
    ("mode", "size", "expected"),
    [
        ("always", 0, True),
        ("never", 10**12, False),
        ("auto", 1, False),
    ],
)
def test_when_the_child_is_used(mode, size, expected):
    assert parse_process.wanted(mode, size, 16 * 1024**2) is expected


def test_auto_uses_the_child_for_big_files_only_with_a_spare_core(monkeypatch):
    monkeypatch.setattr(parse_process, "usable_cores", lambda: 2)
    assert parse_process.wanted("auto", 16 * 1024**2, 16 * 1024**2)
    monkeypatch.setattr(parse_process, "usable_cores", lambda: 1)
    assert not parse_process.wanted("auto", 10**12, 16 * 1024**2)
