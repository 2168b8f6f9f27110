"""Fault drills: the server killed mid-upload, and the disk filling during ingest.

Each leaves the database as it was (no partial pass) and says what happened; what a crash leaves
on disk is cleaned at the next start.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from api_server import make_tokens, start_server, stop_server
from shelfscan.db.engine import create
from sqlalchemy import text


def _passes(db_url: str) -> int:
    engine = create(db_url)
    with engine.connect() as conn:
        n = conn.execute(text("SELECT count(*) FROM passes")).scalar_one()
    engine.dispose()
    return n


def test_server_killed_mid_upload_stores_nothing_and_its_spool_is_cleaned_at_restart(api_db_url, tmp_path):
    upload_dir = tmp_path / "uploads"
    env = {"SHELFSCAN_UPLOAD_DIR": str(upload_dir), "SHELFSCAN_SERVE_WORKER": "false"}
    server = start_server(api_db_url, tmp_path / "serve1.log", env=env)
    server.tokens = make_tokens(api_db_url)
    before = _passes(api_db_url)
    spool = upload_dir / "shelfscan-uploads"
    host, port = server.base_url.removeprefix("http://").split(":")
    sock = socket.create_connection((host, int(port)), timeout=10)
    try:
        sock.sendall(
            (
                f"POST /v1/passes?filename=big.csv HTTP/1.1\r\nHost: x\r\n"
                f"Authorization: Bearer {server.tokens['ingest']}\r\nContent-Length: {50 * 1024**2}\r\n\r\n"
            ).encode()
            + b"timestamp_s,epc,antenna_port,phase_rad,rssi_dbm,frequency_hz,antenna_x_m,antenna_y_m,antenna_z_m\n"
            + b"x" * (1024**2)
        )
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not (spool.is_dir() and any(spool.iterdir())):
            time.sleep(0.1)
        assert spool.is_dir() and any(spool.iterdir()), "the upload never reached the spool"
        server.process.send_signal(signal.SIGKILL)
        server.process.wait(timeout=10)
    finally:
        sock.close()
    assert _passes(api_db_url) == before
    left = list(spool.iterdir())
    assert left, "a killed server leaves its spool file: the drill needs one to clean"
    restarted = start_server(api_db_url, tmp_path / "serve2.log", env=env)
    try:
        assert list(spool.iterdir()) == []
    finally:
        stop_server(restarted)


def _mount_tmpfs(path: Path, size: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True
    )
    return done.returncode == 0


def test_disk_filling_during_ingest_is_a_clean_error_and_stores_nothing(backend, tmp_path, _template):
    if backend != "sqlite":
        pytest.skip("the drill fills the disk under an embedded SQLite database")
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root")
    disk = tmp_path / "small-disk"
    if not _mount_tmpfs(disk, "700k"):
        pytest.skip("tmpfs cannot be mounted here")
    try:
        shutil.copyfile(_template, disk / "shelfscan.db")
        db_url = f"sqlite:///{disk / 'shelfscan.db'}"
        from tests.ingest.passes import CSV_HEADER, write_csv

        # measured values with noise in every digit: stored reads are compressed blocks, and the
        # regular values of csv_lines would shrink to a few bytes a read and never fill the disk
        rng = np.random.default_rng(0)
        n = 20_000
        t = 1_765_584_000.0 + np.sort(rng.uniform(0, 100, n))
        big = write_csv(
            tmp_path / "big.csv",
            [CSV_HEADER]
            + [
                f"{t[k]:.6f},E2801160600002091234{k % 500:04d},1,{rng.uniform(0, 6.28):.6f},"
                f"{rng.uniform(-80, -40):.4f},915250000,{rng.uniform(0, 10):.6f},{rng.uniform(0, 1):.6f},"
                f"{rng.uniform(0, 2):.6f}"
                for k in range(n)
            ],
        )
        env = {**os.environ, "SHELFSCAN_DATABASE_URL": db_url}
        done = subprocess.run(
            [sys.executable, "-m", "shelfscan.cli.main", "ingest", str(big)],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode != 0, done.stdout
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1, done.stderr
        assert "disk is full" in lines[0] and "nothing was changed" in lines[0]
        assert _passes(db_url) == 0
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)
