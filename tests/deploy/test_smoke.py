"""The deployment, end to end: exactly the commands the units and containers run, on PostgreSQL.

``shelfscan migrate`` on an empty database, then ``shelfscan serve`` and two workers with the
settings the units set (the API runs no jobs itself; the migrations are found through
``SHELFSCAN_MIGRATIONS_DIR`` as in the image): ``shelfscan worker``, as systemd and compose run it,
and ``shelfscan serve --worker``, as the Kubernetes worker pods run it (for their probes). Then what a site does on day one: a token,
the layout, a simulated robot pass uploaded over HTTP, localization by a worker, and a
fetch-location answer; on the way, the JSON logs, request ids and metrics operators rely on.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import httpx
import numpy as np
import pytest
from _deploy_pg import drop_pg_database, new_pg_database, pg_url

REPO = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.slow, pytest.mark.postgres]

#: Upper bounds for waiting on processes; a healthy run takes a fraction of each.
START_TIMEOUT_S = 120.0
JOB_TIMEOUT_S = 300.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _shelfscan(*args: str, env: dict, cwd: Path) -> list[str]:
    return [sys.executable, "-m", "shelfscan.cli.main", *args]


def _run(args: list[str], env: dict, cwd: Path) -> dict:
    proc = subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, f"{' '.join(args[2:])} exited {proc.returncode}:\n{proc.stderr}"
    return json.loads(proc.stdout)


def _wait_until(what: str, check, timeout_s: float, procs: list[subprocess.Popen]):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for p in procs:
            assert p.poll() is None, f"{' '.join(p.args[3:])} exited {p.returncode} while waiting for {what}"
        value = check()
        if value:
            return value
        time.sleep(0.5)
    raise AssertionError(f"gave up waiting for {what} after {timeout_s:.0f} s")


@pytest.fixture
def deployment(backend, tmp_path):
    if backend != "postgresql":
        pytest.skip("the deployment smoke test runs against PostgreSQL: --backend postgresql")
    name = new_pg_database("smoke")
    migrations = tmp_path / "opt" / "migrations"
    shutil.copytree(REPO / "migrations", migrations, ignore=shutil.ignore_patterns("__pycache__"))
    work = tmp_path / "var"
    work.mkdir()
    env = {
        **os.environ,
        "SHELFSCAN_DATABASE_URL": pg_url(name),
        "SHELFSCAN_MIGRATIONS_DIR": str(migrations),
        "SHELFSCAN_LOG_LEVEL": "INFO",
        "SHELFSCAN_AUTO_LOCALIZE_PLUGINS": '["auto"]',
    }
    env.pop("SHELFSCAN_NIGHTLY_CRON", None)
    procs: list[subprocess.Popen] = []
    logs: dict[str, Path] = {}

    def start(label: str, *args: str, extra_env: dict | None = None) -> subprocess.Popen:
        logs[label] = tmp_path / f"{label}.log"
        p = subprocess.Popen(
            _shelfscan(*args, env=env, cwd=work),
            env={**env, **(extra_env or {})},
            cwd=work,
            stdout=subprocess.DEVNULL,
            stderr=logs[label].open("w"),
            start_new_session=True,
        )
        procs.append(p)
        return p

    yield {"env": env, "work": work, "start": start, "procs": procs, "logs": logs, "tmp": tmp_path}
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    drop_pg_database(name)


def test_migrate_serve_two_workers_upload_and_fetch(deployment):
    env, work, start, procs, logs = (deployment[k] for k in ("env", "work", "start", "procs", "logs"))

    # 1. shelfscan-migrate.service / the compose "migrate" service / the k8s Job
    migrated = _run(_shelfscan("migrate", env=env, cwd=work), env, work)
    assert migrated["from_revision"] is None and migrated["revision"]
    assert _run(_shelfscan("migrate", env=env, cwd=work), env, work)["from_revision"] == migrated["revision"]

    # 2. shelfscan-api.service and shelfscan-worker@1, @2
    port = _free_port()
    start(
        "api",
        "serve",
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
        extra_env={"SHELFSCAN_SERVE_WORKER": "false"},
    )
    start("worker-1", "worker")
    worker_port = _free_port()
    start("worker-2", "serve", "--worker", "--host", "127.0.0.1", "--port", str(worker_port))
    base = f"http://127.0.0.1:{port}"
    client = httpx.Client(base_url=base, timeout=60)
    worker_probe = httpx.Client(base_url=f"http://127.0.0.1:{worker_port}", timeout=60)

    def ready():  # type: ignore[no-untyped-def]
        try:
            r = client.get("/readyz")
        except httpx.TransportError:
            return None
        return r if r.status_code == 200 else None

    readyz = _wait_until("/readyz", ready, START_TIMEOUT_S, procs)
    assert readyz.json()["revision"] == migrated["revision"]
    assert client.get("/healthz").json() == {"status": "ok"}

    def worker_ready():  # type: ignore[no-untyped-def]
        try:
            return worker_probe.get("/readyz").status_code == 200
        except httpx.TransportError:
            return False

    _wait_until("the k8s-style worker's /readyz", worker_ready, START_TIMEOUT_S, procs)
    assert worker_probe.get("/healthz").json() == {"status": "ok"}

    # 3. A token, the layout and one simulated pass, over HTTP as a site's systems would.
    token = _run(
        _shelfscan(
            "token",
            "create",
            "--scope",
            "ingest",
            "--scope",
            "read",
            "--scope",
            "admin",
            "--name",
            "smoke",
            env=env,
            cwd=work,
        ),
        env,
        work,
    )["token"]
    auth = {"Authorization": f"Bearer {token}"}
    assert client.get("/v1/passes").status_code == 401
    sim = deployment["tmp"] / "sim"
    _run(
        _shelfscan("simulate", "mrl-3d", "--seed", "3", "--out", str(sim), "--no-mcap", env=env, cwd=work),
        env,
        work,
    )
    layout = json.loads((sim / "layout.json").read_text())
    truth = json.loads((sim / "truth.json").read_text())
    r = client.post("/v1/layout", json=layout, headers=auth)
    assert r.status_code == 200, r.text
    assert r.json()["items"] == len(layout["items"])

    body = (sim / "pass.csv").read_bytes()
    r = client.post(
        "/v1/passes",
        params={"filename": "pass.csv", "pass_id": "SMOKE-1"},
        content=body,
        headers={**auth, "Content-Type": "application/octet-stream", "X-Request-ID": "smoke-upload-1"},
    )
    assert r.status_code == 201, r.text
    assert r.headers["x-request-id"] == "smoke-upload-1"
    upload = r.json()
    assert upload["pass_id"] == "SMOKE-1" and upload["reads_stored"] > 1000 and upload["job_ids"]
    again = client.post(
        "/v1/passes",
        params={"filename": "pass.csv"},
        content=body,
        headers={**auth, "Content-Type": "application/octet-stream"},
    )
    assert again.status_code == 200 and again.json()["duplicate"] is True

    # 4. A worker (not the API) runs the localization job.
    def finished():  # type: ignore[no-untyped-def]
        jobs = [client.get(f"/v1/jobs/{j}", headers=auth).json() for j in upload["job_ids"]]
        return jobs if all(j.get("state") in ("succeeded", "failed") for j in jobs) else None

    jobs = _wait_until("the localization job", finished, JOB_TIMEOUT_S, procs)
    assert [j["state"] for j in jobs] == ["succeeded"] * len(jobs), [j.get("error") for j in jobs]

    # 5. Fetch-location: every simulated item has an answer near where the simulator put it.
    errors = []
    for item_id, item in truth["items"].items():
        r = client.get(f"/v1/locations/{item_id}", headers=auth)
        assert r.status_code == 200, f"{item_id}: {r.status_code} {r.text}"
        answer = r.json()
        assert answer["item_id"] == item_id and answer["pass_id"] == "SMOKE-1"
        assert all(s > 0 for s in answer["sigma_m"])
        errors.append(float(np.linalg.norm(np.subtract(answer["position_m"], item["position_m"]))))
    assert np.median(errors) < 0.25, f"fetch-location errors {np.round(errors, 3)} m"
    missing = client.get("/v1/locations/NO-SUCH-ITEM", headers=auth)
    assert missing.status_code == 404 and "NO-SUCH-ITEM" in missing.json()["detail"]

    # 6. What operators watch: Prometheus metrics and JSON logs carrying the request id.
    metrics = client.get("/metrics").text
    (deployment["tmp"] / "metrics.txt").write_text(metrics)
    assert 'shelfscan_passes_uploaded_total{duplicate="false"} 1' in metrics
    # The fetch latency histogram, labelled by route template. (The label has lacked the /v1 prefix
    # with FastAPI 0.16x's included routers; either spelling is accepted until the middleware is fixed.)
    fetch_count = re.search(
        r'shelfscan_http_request_duration_seconds_count\{method="GET",route="(?:/v1)?/locations/\{key\}"\} (\d+)',
        metrics,
    )
    assert fetch_count and int(fetch_count.group(1)) == len(truth["items"]) + 1, metrics

    worker_metrics = worker_probe.get("/metrics").text

    for p in procs:
        assert p.poll() is None, f"{' '.join(p.args[3:])} died"
        p.send_signal(signal.SIGTERM)
    # uvicorn shuts down gracefully on SIGTERM and then re-raises it, so the API's status is -SIGTERM
    # (systemd counts that as a clean stop); the workers finish their job in hand and exit 0.
    for p in procs:
        expected = (0, -signal.SIGTERM) if p.args[3] == "serve" else (0,)
        assert p.wait(timeout=90) in expected, f"{' '.join(p.args[3:])} did not stop cleanly on SIGTERM"

    api_log = [json.loads(line) for line in logs["api"].read_text().splitlines() if line.startswith("{")]
    assert any("shutdown complete" in e["msg"].lower() for e in api_log), api_log[-3:]
    upload_lines = [e for e in api_log if e.get("request_id") == "smoke-upload-1"]
    assert any(e.get("path") == "/v1/passes" and e.get("status") == 201 for e in upload_lines), api_log[-5:]
    ran = []
    for label in ("worker-1", "worker-2"):
        lines = [json.loads(line) for line in logs[label].read_text().splitlines() if line.startswith("{")]
        assert any(e["msg"] == "worker started" for e in lines), f"{label} log: {lines[:3]}"
        succeeded = [e for e in lines if e["msg"] == "job succeeded"]
        ran += succeeded
        if label == "worker-2":
            # The worker inside `serve --worker` counts its jobs where Prometheus can scrape them,
            # one per attempt and outcome: a parent that queued its shards is "waiting", not done.
            attempts = [e for e in lines if e["msg"] in ("job succeeded", "job waiting for its children")]
            for (kind, msg), n in Counter((e["kind"], e["msg"]) for e in attempts).items():
                state = "succeeded" if msg == "job succeeded" else "waiting"
                assert f'shelfscan_jobs_finished_total{{kind="{kind}",state="{state}"}} {n}' in worker_metrics
            for kind, n in Counter(e["kind"] for e in attempts).items():
                assert f'shelfscan_job_duration_seconds_count{{kind="{kind}"}} {n}' in worker_metrics
    # the upload's localization succeeded exactly once; every other job a worker finished is one of its shards
    assert sorted(e["job_id"] for e in ran if e["job_id"] in upload["job_ids"]) == sorted(upload["job_ids"])
    assert {e["kind"] for e in ran if e["job_id"] not in upload["job_ids"]} <= {"localize_shard"}
