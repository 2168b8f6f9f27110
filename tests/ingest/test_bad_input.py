"""Every kind of bad pass file, through the real CLI: one line naming the file and the place,
a non-zero exit, and a database left exactly as it was (row counts of every table ingest writes).

The full matrix runs the CLI's real entry point (``shelfscan.cli.main.main``) in this process,
because a subprocess per case costs seconds of imports; one case of each kind also runs through
the ``shelfscan`` subprocess fixture.
"""

from __future__ import annotations

import gzip
import sys
from types import SimpleNamespace

import pytest
from shelfscan.cli.main import main
from shelfscan.config import get_settings
from shelfscan.formats.mcap_pass import PassMcapWriter
from sqlalchemy import text

from tests.ingest.passes import csv_lines, read_fields, robot_transforms, write_csv, write_pass

#: Small chunks, so a bad line late in a file comes after chunks were already written.
SMALL_CHUNKS = {"SHELFSCAN_INGEST_CHUNK_READS": "100"}


def row_counts(engine) -> dict[str, int]:
    """Rows of ``passes`` and ``epcs``, and the reads stored (``read_blocks`` holds many a row)."""
    with engine.connect() as conn:
        counts = {t: conn.execute(text(f"SELECT count(*) FROM {t}")).scalar_one() for t in ("passes", "epcs")}
        counts["reads"] = conn.execute(text("SELECT coalesce(sum(n_reads), 0) FROM read_blocks")).scalar_one()
        return counts


@pytest.fixture
def cli(db_url, monkeypatch, capsys):
    """``cli(*args, env=None)``: the real ``shelfscan`` entry point in-process -> returncode, stdout, stderr."""

    def run(*args: str, check: bool = True, env: dict | None = None) -> SimpleNamespace:
        monkeypatch.setenv("SHELFSCAN_DATABASE_URL", db_url)
        for key, value in (env or {}).items():
            monkeypatch.setenv(key, value)
        monkeypatch.setattr(sys, "argv", ["shelfscan", *args])
        get_settings.cache_clear()
        capsys.readouterr()
        code = 0
        try:
            main()
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        finally:
            for key in env or {}:
                monkeypatch.delenv(key)
            get_settings.cache_clear()
        out = capsys.readouterr()
        return SimpleNamespace(returncode=code, stdout=out.out, stderr=out.err)

    yield run
    get_settings.cache_clear()


@pytest.fixture
def seeded(cli, engine, tmp_path):
    """A database holding one good pass, so "unchanged" is not just "empty"."""
    assert cli("ingest", str(write_pass(tmp_path / "good.mcap", n_reads=5))).returncode == 0
    return row_counts(engine)


def assert_refused(run, engine, before, path, expected, env=None):
    proc = run("ingest", str(path), check=False, env=env)
    assert proc.returncode != 0, proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert expected in lines[0], lines[0]
    assert proc.stdout == ""
    assert row_counts(engine) == before


def _csv(tmp_path, n=1100, line=None, replace=None, name="pass.csv", header=None):
    lines = csv_lines(n)
    if header is not None:
        lines[0] = header
    if line is not None:
        fields = lines[line - 1].split(",")
        column = lines[0].split(",").index(replace[0])
        fields[column] = replace[1]
        lines[line - 1] = ",".join(fields)
    return write_csv(tmp_path / name, lines)


CSV_CASES = {
    "phase outside [0, 2pi)": (
        dict(line=1042, replace=("phase_rad", "7.9")),
        "pass.csv line 1042: phase_rad 7.9 is outside [0, 2*pi)",
    ),
    "negative phase": (
        dict(line=3, replace=("phase_rad", "-0.1")),
        "pass.csv line 3: phase_rad -0.1 is outside [0, 2*pi)",
    ),
    "non-numeric": (
        dict(line=1042, replace=("rssi_dbm", "loud")),
        "pass.csv line 1042: rssi_dbm 'loud' is not a number",
    ),
    "NaN": (
        dict(line=17, replace=("phase_rad", "nan")),
        "pass.csv line 17: phase_rad nan is not a finite number",
    ),
    "infinite": (
        dict(line=1099, replace=("antenna_x_m", "inf")),
        "pass.csv line 1099: antenna_x_m inf is not a finite number",
    ),
    "zero frequency": (
        dict(line=250, replace=("frequency_hz", "0")),
        "pass.csv line 250: frequency_hz 0 is not positive",
    ),
    "negative frequency": (
        dict(line=2, replace=("frequency_hz", "-9e8")),
        "pass.csv line 2: frequency_hz -900000000 is not positive",
    ),
    "empty required value": (
        dict(line=600, replace=("epc", "")),
        "pass.csv line 600: epc '' is not a hex EPC",
    ),
    "missing column": (
        dict(
            header="timestamp_s,epc,antenna_port,phase_rad,rssi_dbm,frequency_hz_x,antenna_x_m,antenna_y_m,antenna_z_m"
        ),
        "pass.csv line 1: missing column(s) frequency_hz",
    ),
}


@pytest.mark.parametrize("case", list(CSV_CASES))
def test_bad_csv(cli, engine, seeded, tmp_path, case):
    kwargs, expected = CSV_CASES[case]
    assert_refused(cli, engine, seeded, _csv(tmp_path, **kwargs), expected, env=SMALL_CHUNKS)


def test_short_csv_line(cli, engine, seeded, tmp_path):
    lines = csv_lines(300)
    lines[200] = lines[200].rsplit(",", 1)[0]
    assert_refused(
        cli,
        engine,
        seeded,
        write_csv(tmp_path / "pass.csv", lines),
        "pass.csv line 201: expected 9 fields, found 8",
        env=SMALL_CHUNKS,
    )


def test_empty_files(cli, engine, seeded, tmp_path):
    (tmp_path / "empty.csv").write_bytes(b"")
    assert_refused(cli, engine, seeded, tmp_path / "empty.csv", "empty.csv: file is empty")
    (tmp_path / "empty.mcap").write_bytes(b"")
    assert_refused(cli, engine, seeded, tmp_path / "empty.mcap", "empty.mcap: file is empty")
    write_csv(tmp_path / "header.csv", csv_lines(0))
    assert_refused(cli, engine, seeded, tmp_path / "header.csv", "header.csv: no reads after the header")


def test_truncated_gzip_csv(cli, engine, seeded, tmp_path):
    data = gzip.compress(("\n".join(csv_lines(3000)) + "\n").encode())
    (tmp_path / "pass.csv.gz").write_bytes(data[: len(data) // 2])
    assert_refused(
        cli, engine, seeded, tmp_path / "pass.csv.gz", "pass.csv.gz: corrupt or truncated gzip data"
    )


def test_truncated_mcap(cli, engine, seeded, tmp_path):
    data = write_pass(tmp_path / "full.mcap", n_reads=400).read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: int(len(data) * 0.6)])
    assert_refused(cli, engine, seeded, tmp_path / "cut.mcap", "cut.mcap: truncated")


def test_corrupt_mcap(cli, engine, seeded, tmp_path):
    data = bytearray(write_pass(tmp_path / "full.mcap", n_reads=400).read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = bytes(64)
    (tmp_path / "bad.mcap").write_bytes(bytes(data))
    assert_refused(cli, engine, seeded, tmp_path / "bad.mcap", "bad.mcap: corrupt")
    (tmp_path / "text.mcap").write_text("hello")
    assert_refused(cli, engine, seeded, tmp_path / "text.mcap", "text.mcap: not an MCAP file")


def test_mcap_without_reads(cli, engine, seeded, tmp_path):
    path = tmp_path / "noreads.mcap"
    with PassMcapWriter(path) as w:
        robot_transforms(w)
    assert_refused(cli, engine, seeded, path, "noreads.mcap: no messages on /rfid/reads")


def test_mcap_without_transforms(cli, engine, seeded, tmp_path):
    path = write_pass(tmp_path / "notf.mcap", n_reads=5, transforms=False)
    assert_refused(cli, engine, seeded, path, "notf.mcap: no transforms on /tf, /tf_static or /robot/pose")


def test_mcap_bad_read_value_names_the_message(cli, engine, seeded, tmp_path):
    extra = [dict(read_fields(k)) for k in range(300)] + [dict(read_fields(0), phase_rad=7.9)]
    path = write_pass(tmp_path / "bad.mcap", n_reads=0, extra_reads=extra)
    assert_refused(
        cli,
        engine,
        seeded,
        path,
        "bad.mcap: /rfid/reads message 301: phase_rad 7.9 is outside [0, 2*pi)",
        env=SMALL_CHUNKS,
    )
    extra[7]["frequency_hz"] = float("inf")  # json.dumps writes Infinity: not JSON
    path = write_pass(tmp_path / "inf.mcap", n_reads=0, extra_reads=extra[:10])
    assert_refused(cli, engine, seeded, path, "inf.mcap: /rfid/reads message 8: not valid JSON")


@pytest.mark.parametrize("kind", ["csv", "mcap"])
def test_refusals_through_the_subprocess_cli(shelfscan, engine, seeded, tmp_path, kind):
    if kind == "csv":
        path, expected = (
            _csv(tmp_path, line=1042, replace=("phase_rad", "7.9")),
            CSV_CASES["phase outside [0, 2pi)"][1],
        )
    else:
        data = write_pass(tmp_path / "full.mcap", n_reads=400).read_bytes()
        (tmp_path / "cut.mcap").write_bytes(data[: int(len(data) * 0.6)])
        path, expected = tmp_path / "cut.mcap", "cut.mcap: truncated"
    assert_refused(shelfscan, engine, seeded, path, expected, env=SMALL_CHUNKS)


def test_missing_trailing_text_field(cli, engine, seeded, tmp_path):
    # reader_id is last and a text column: numpy's parser never sees it, the field count must.
    lines = [line + ",r1" for line in csv_lines(50)]
    lines[0] = lines[0].rsplit(",", 1)[0] + ",reader_id"
    lines[30] = lines[30].rsplit(",", 1)[0]
    assert_refused(
        cli,
        engine,
        seeded,
        write_csv(tmp_path / "pass.csv", lines),
        "pass.csv line 31: expected 10 fields, found 9",
    )


def test_blank_lines_filling_a_whole_chunk_are_skipped(cli, engine, seeded, tmp_path):
    """A valid file whose trailing blank lines make up a chunk of their own is stored whole."""
    lines = csv_lines(10) + ["", "", ""]
    path = write_csv(tmp_path / "trailing.csv", lines)
    proc = cli("ingest", str(path), env={"SHELFSCAN_INGEST_CHUNK_READS": "10"})
    assert proc.returncode == 0, proc.stderr
    assert '"reads_stored": 10' in proc.stdout
    assert row_counts(engine)["reads"] == seeded["reads"] + 10


def test_a_line_without_end_is_refused_before_it_is_read_whole(cli, engine, seeded, tmp_path):
    lines = csv_lines(20)
    lines[5] = lines[5] + "," + "A" * 200_000
    path = write_csv(tmp_path / "long.csv", lines)
    assert_refused(
        cli,
        engine,
        seeded,
        path,
        "long.csv line 6: longer than 65,536 characters (SHELFSCAN_INGEST_MAX_LINE_CHARS)",
    )


def test_gzip_bomb_is_refused_at_the_inflated_limit(cli, engine, seeded, tmp_path):
    """One header line, then a run of a single byte: a few kB that inflate past the limit."""
    path = tmp_path / "bomb.csv.gz"
    with gzip.open(path, "wb") as fh:
        fh.write((csv_lines(1)[0] + "\n").encode())
        block = b"A" * (1 << 20)
        for _ in range(64):
            fh.write(block)
    assert path.stat().st_size < 200_000
    assert_refused(
        cli,
        engine,
        seeded,
        path,
        "bomb.csv.gz: inflates to more than 16,777,216 bytes",
        env={
            "SHELFSCAN_INGEST_MAX_INFLATED_BYTES": str(16 * 1024**2),
            "SHELFSCAN_INGEST_MAX_LINE_CHARS": str(1 << 30),
        },
    )


def test_nul_byte_in_reader_id_is_refused(cli, engine, seeded, tmp_path):
    lines = csv_lines(5)
    lines = [lines[0] + ",reader_id"] + [line + ",R1" for line in lines[1:]]
    lines[3] = lines[3][: -len("R1")] + "R\x001"
    path = write_csv(tmp_path / "nul.csv", lines)
    assert_refused(cli, engine, seeded, path, "nul.csv line 4: reader_id 'R\\x001' is not a string")


def test_mcap_chunk_over_the_record_limit_is_refused(cli, engine, seeded, tmp_path):
    """A chunk is checked against the limit by its header, before it is inflated."""
    path = write_pass(tmp_path / "big-chunks.mcap", n_reads=300)
    assert_refused(
        cli,
        engine,
        seeded,
        path,
        "over the limit of 2,048 (SHELFSCAN_INGEST_MAX_RECORD_BYTES)",
        env={"SHELFSCAN_INGEST_MAX_RECORD_BYTES": "2048"},
    )


def test_mcap_chunks_inflating_past_the_total_limit_are_refused(cli, engine, seeded, tmp_path):
    path = write_pass(tmp_path / "many-chunks.mcap", n_reads=300)
    assert_refused(
        cli,
        engine,
        seeded,
        path,
        "chunks inflate to more than 10,000 bytes",
        env={"SHELFSCAN_INGEST_MAX_INFLATED_BYTES": "10000"},
    )
