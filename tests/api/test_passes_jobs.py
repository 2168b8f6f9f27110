"""Pass upload (streamed, size-limited, idempotent), pass listing, and jobs over HTTP."""

from __future__ import annotations

import math

import httpx
import pytest
from shelfscan.localize.phase import SPEED_OF_LIGHT_M_S


def _csv(n: int = 40, epc: str = "E2801160600002091234AAAA", phase_rad: float | None = None) -> bytes:
    lines = [
        "timestamp_s,epc,antenna_port,phase_rad,rssi_dbm,frequency_hz,antenna_x_m,antenna_y_m,antenna_z_m"
    ]
    for i in range(n):
        x = 0.05 * i
        d = math.dist((x, 0.0, 0.8), (1.0, 0.6, 0.8))
        phase = (
            (4 * math.pi * d * 920.625e6 / SPEED_OF_LIGHT_M_S) % (2 * math.pi)
            if phase_rad is None
            else phase_rad
        )
        lines.append(f"{1765584000 + 0.05 * i:.6f},{epc},1,{phase:.5f},-61.5,920625000,{x:.4f},0.0000,0.8000")
    return ("\n".join(lines) + "\n").encode()


def _count(c, path: str, **params: str) -> int:  # type: ignore[no-untyped-def]
    return len(c.get(path, params={"limit": 1000, **params}).json())


def _localize_jobs(c) -> int:  # type: ignore[no-untyped-def]
    # the jobs a request starts: an upload's own localization may queue its shard jobs meanwhile
    return _count(c, "/v1/jobs", kind="localize")


def test_upload_stores_queues_localization_and_is_idempotent(server):
    body = _csv()
    with server.client("ingest") as c:
        first = c.post(
            "/v1/passes",
            params={"filename": "night.csv", "pass_id": "API-P1"},
            content=body,
            headers={"Content-Type": "application/octet-stream"},
        )
        again = c.post("/v1/passes", params={"filename": "night.csv", "pass_id": "API-P1"}, content=body)
        shown = c.get("/v1/passes/API-P1")
        jobs = c.get("/v1/jobs", params={"pass_id": "API-P1", "kind": "localize"}).json()
    assert first.status_code == 201, first.text
    assert first.json()["pass_id"] == "API-P1" and first.json()["reads_stored"] == 40
    assert first.json()["duplicate"] is False and len(first.json()["job_ids"]) == 1
    assert again.status_code == 200 and again.json()["duplicate"] is True and again.json()["job_ids"] == []
    assert shown.status_code == 200 and shown.json()["reads_stored"] == 40
    assert [j["job_id"] for j in jobs] == first.json()["job_ids"]
    assert jobs[0]["kind"] == "localize" and jobs[0]["plugin"] == "auto"


def test_bad_uploads_are_refused_and_change_nothing(server):
    with server.client("ingest") as c:
        before = _count(c, "/v1/passes"), _localize_jobs(c)
        wrong_name = c.post("/v1/passes", params={"filename": "night.txt"}, content=_csv())
        no_name = c.post("/v1/passes", content=_csv())
        empty = c.post("/v1/passes", params={"filename": "x.csv"}, content=b"")
        bad_phase = c.post("/v1/passes", params={"filename": "bad.csv"}, content=_csv(phase_rad=7.9))
        too_big = c.post("/v1/passes", params={"filename": "big.csv"}, content=b"0" * (5 * 1024 * 1024))
        after = _count(c, "/v1/passes"), _localize_jobs(c)
    assert wrong_name.status_code == 422 and "filename" in wrong_name.json()["detail"]
    assert no_name.status_code == 422 and "filename" in no_name.json()["detail"]
    assert empty.status_code == 422 and "empty" in empty.json()["detail"]
    assert bad_phase.status_code == 422 and "phase_rad" in bad_phase.json()["detail"], bad_phase.text
    assert too_big.status_code == 413 and "limit" in too_big.json()["detail"]
    assert after == before


def test_unknown_pass_is_404(server):
    with server.client("read") as c:
        r = c.get("/v1/passes/NOPE")
    assert r.status_code == 404 and "NOPE" in r.json()["detail"]


def test_start_job_checks_input_first(server):
    with server.client("ingest") as c:
        c.post(
            "/v1/passes",
            params={"filename": "jobs.csv", "pass_id": "API-J1"},
            content=_csv(epc="E280116060000209FFFF0001"),
        )
    with server.client("admin") as c:
        before = _localize_jobs(c)
        no_pass = c.post("/v1/jobs", json={"pass_id": "NOPE"})
        no_plugin = c.post("/v1/jobs", json={"pass_id": "API-J1", "plugin": "nope"})
        bad_param = c.post(
            "/v1/jobs", json={"pass_id": "API-J1", "plugin": "mrl", "params": {"no_such_param": 1}}
        )
        missing = c.post("/v1/jobs", json={"plugin": "mrl"})
        assert _localize_jobs(c) == before
        ok = c.post("/v1/jobs", json={"pass_id": "API-J1", "plugin": "mrl"})
        shown = c.get(f"/v1/jobs/{ok.json()['job_id']}")
        unknown = c.get("/v1/jobs/987654")
    assert no_pass.status_code == 404 and "NOPE" in no_pass.json()["detail"]
    assert no_plugin.status_code == 422 and "plugin" in no_plugin.json()["detail"]
    assert bad_param.status_code == 422 and "no_such_param" in bad_param.json()["detail"]
    assert missing.status_code == 422 and "pass_id" in missing.json()["detail"]
    assert ok.status_code == 202 and ok.json()["plugin"] == "mrl" and ok.json()["pass_id"] == "API-J1"
    assert shown.status_code == 200 and shown.json()["job_id"] == ok.json()["job_id"]
    assert set(shown.json()) >= {"state", "attempts", "created_at", "started_at", "finished_at", "error"}
    assert unknown.status_code == 404 and "987654" in unknown.json()["detail"]


@pytest.mark.parametrize("query", [{"state": "bogus"}, {"limit": 0}])
def test_bad_job_filters_are_4xx(server, query):
    with server.client("read") as c:
        r = c.get("/v1/jobs", params=query)
    assert r.status_code == 422


def _reads_and_poses(tmp_path):
    """A reads-only MCAP (what `shelfscan collect` writes) and the robot's own transforms MCAP."""
    from shelfscan.formats.mcap_pass import PassMcapWriter, Transform

    t0 = 1765584000.0
    reads, poses = tmp_path / "reads.mcap", tmp_path / "robot.mcap"
    with PassMcapWriter(reads) as w:
        for i in range(30):
            w.add_read(
                t_s=t0 + 0.1 * i + 0.05,
                epc="E280116060000209ABCD0001",
                antenna_port=1,
                phase_rad=1.0,
                rssi_dbm=-60.0,
                frequency_hz=920.625e6,
            )
    with PassMcapWriter(poses) as w:
        w.add_transforms([Transform(t0, "base_link", "rfid_ant_1", (0.0, 0.0, 0.8))], static=True)
        for i in range(40):
            w.add_transforms([Transform(t0 + 0.1 * i, "map", "base_link", (0.01 * i, 0.0, 0.0))])
    return reads.read_bytes(), poses.read_bytes()


def test_a_reads_only_mcap_is_placed_with_poses_uploaded_first(server, tmp_path):
    reads, poses = _reads_and_poses(tmp_path)
    with server.client("ingest") as c:
        alone = c.post("/v1/passes", params={"filename": "reads.mcap"}, content=reads)
        uploaded = c.post("/v1/poses", params={"filename": "robot.mcap"}, content=poses)
        poses_id = uploaded.json()["poses_id"]
        placed = c.post(
            "/v1/passes",
            params={"filename": "reads.mcap", "poses_id": poses_id, "pass_id": "API-POSES"},
            content=reads,
        )
        unknown = c.post("/v1/passes", params={"filename": "reads.mcap", "poses_id": "0" * 64}, content=reads)
        malformed = c.post(
            "/v1/passes", params={"filename": "reads.mcap", "poses_id": "../etc"}, content=reads
        )
        not_poses = c.post("/v1/poses", params={"filename": "robot.mcap"}, content=reads)
    assert alone.status_code == 422 and "transforms" in alone.json()["detail"]
    assert uploaded.status_code == 201, uploaded.text
    assert placed.status_code == 201, placed.text
    assert placed.json()["reads_stored"] == 30 and placed.json()["reads_rejected"] == 0
    assert unknown.status_code == 404 and "poses_id" in unknown.json()["detail"]
    assert malformed.status_code == 422 and "poses_id" in malformed.json()["detail"]
    assert not_poses.status_code == 422 and "robot.mcap" in not_poses.json()["detail"]
    metrics = {
        line.split(" ")[0]: float(line.split(" ")[1])
        for line in httpx.get(f"{server.base_url}/metrics").text.splitlines()
        if line and not line.startswith("#")
    }
    assert metrics['shelfscan_reads_ingested_total{outcome="stored"}'] >= 30
    assert 'shelfscan_jobs{state="queued"}' in metrics and 'shelfscan_jobs{state="running"}' in metrics
