"""End to end through a real server: layout import, pass upload, automatic localization by the
worker, fetch-location, the misplacement report, and an idempotent re-run."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from api_server import make_tokens, start_server, stop_server
from shelfscan.db.engine import create, session_scope
from sqlalchemy import func, select

#: the demo's aisle cut from 10 bays to 4 (48 items, 3 of them misplaced): the test checks the
#: pipeline's plumbing, which the bay count does not change, and localizes it twice on each backend;
#: the accuracy on the full aisle is the benchmarks' (docs/benchmarks.md)
SIZES: dict[str, dict[str, int]] = {"aisle": {"n_bays": 4}}


@pytest.fixture(params=["mrl-3d", "aisle"])
def simulated(request, tmp_path_factory: pytest.TempPathFactory) -> Path:  # type: ignore[no-untyped-def]
    """A simulated pass: ``mrl-3d`` (one shelf) and ``aisle`` (the demo's realistic aisle, shorter)."""
    from shelfscan.sim import simulate, write_pass

    out = tmp_path_factory.mktemp(request.param)
    write_pass(simulate(request.param, 1, **SIZES.get(request.param, {})), out)
    return out


@pytest.fixture
def fresh_server(db_url: str, tmp_path: Path):  # type: ignore[no-untyped-def]
    srv = start_server(db_url, tmp_path / "serve.log", env={"SHELFSCAN_SERVE_WORKER": "true"})
    srv.tokens = make_tokens(db_url)
    yield srv
    stop_server(srv)


def _wait_job(client, job_id: int, timeout_s: float = 300) -> dict:  # type: ignore[no-untyped-def, type-arg]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["state"] in ("succeeded", "failed"):
            return job
        time.sleep(0.5)
    raise AssertionError(f"job {job_id} did not finish: {job}")


def _estimate_rows(db_url: str) -> int:
    import shelfscan.models  # noqa: F401
    from shelfscan.estimates.models import ItemEstimate, TagEstimate

    engine = create(db_url)
    with session_scope(engine) as session:
        n = session.scalar(select(func.count()).select_from(ItemEstimate)) + session.scalar(
            select(func.count()).select_from(TagEstimate)
        )
    engine.dispose()
    return n


def test_upload_localize_fetch_report_and_rerun(fresh_server, simulated):
    server, aisle = fresh_server, simulated
    layout = json.loads((aisle / "layout.json").read_text())
    truth = json.loads((aisle / "truth.json").read_text())
    with server.client("admin") as admin:
        counts = admin.post("/v1/layout", json=layout)
        assert counts.status_code == 200, counts.text
        assert counts.json()["items"] == len(layout["items"]) and counts.json()["slots"] == len(
            layout["slots"]
        )
    with server.client("ingest") as robot:
        up = robot.post(
            "/v1/passes", params={"filename": "pass.mcap"}, content=(aisle / "pass.mcap").read_bytes()
        )
    assert up.status_code == 201, up.text
    assert up.json()["pass_id"] == truth["pass_id"] and up.json()["reads_stored"] > 0
    with server.client("admin") as c:
        job = _wait_job(c, up.json()["job_ids"][0])
        assert job["state"] == "succeeded", job
        assert job["attempts"] == 1 and job["started_at"] and job["finished_at"]
        located = job["result"]["items_located"]
        assert located > 0, job["result"]

        positions = c.get("/v1/positions").json()
        assert len(positions) == job["result"]["items_positioned"]
        some = positions[len(positions) // 2]
        fetched = c.get(f"/v1/locations/{some['item_id']}").json()
        assert fetched["position_m"] == some["position_m"] and fetched["pass_id"] == truth["pass_id"]
        assert fetched["slot_id"] == some["slot_id"]
        report = c.get("/v1/reports/misplaced").json()
        assert all(r["observed_slot_id"] != r["assigned_slot_id"] for r in report)
        assert {r["item_id"] for r in report} <= {p["item_id"] for p in positions}

        rows_before = _estimate_rows(server.db_url)
        rerun = c.post("/v1/jobs", json={"pass_id": truth["pass_id"], "plugin": "auto"})
        assert rerun.status_code == 202
        again = _wait_job(c, rerun.json()["job_id"])
        assert again["state"] == "succeeded"
        assert _estimate_rows(server.db_url) == rows_before  # replaced, not duplicated
        assert c.get(f"/v1/locations/{some['item_id']}").json()["position_m"] == fetched["position_m"]
