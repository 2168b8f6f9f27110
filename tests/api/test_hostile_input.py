"""Input a careless or hostile client sends: a 4xx with a reason, never a 500, and bounded metrics.

Against a real ``shelfscan serve`` on the configured backend (PostgreSQL refuses NUL bytes in text
and integers beyond 4 bytes in key columns, which SQLite lets through: both must answer alike).
"""

from __future__ import annotations

import socket

import pytest
from fastapi.testclient import TestClient
from shelfscan.api.app import create_app
from shelfscan.config import Settings


@pytest.mark.parametrize(
    "path",
    [
        "/v1/locations/X%00",
        "/v1/locations/ITEM?x=%00",
        "/v1/passes/P%00A",
        "/v1/reports/misplaced?format=json%00",
    ],
)
def test_nul_byte_in_path_or_query_is_400(server, path):
    with server.client("read") as c:
        r = c.get(path)
    assert r.status_code == 400, r.text
    assert "NUL" in r.json()["detail"]
    assert r.headers["x-request-id"]


def test_nul_byte_in_a_batch_body_is_422(server):
    with server.client("read") as c:
        r = c.post("/v1/locations/batch", json={"ids": ["ITEM-1", "IT\u0000EM"]})
    assert r.status_code == 422, r.text
    assert "NUL" in r.json()["detail"]


def test_nul_byte_in_a_job_body_is_a_4xx(server):
    with server.client("admin") as c:
        r = c.post("/v1/jobs", json={"pass_id": "P\u0000-1"})
    assert 400 <= r.status_code < 500, r.text


@pytest.mark.parametrize(
    "path",
    ["/v1/jobs/2147483648", "/v1/reports/2147483648", "/v1/passes?offset=9223372036854775808", "/v1/jobs/0"],
)
def test_out_of_range_integers_are_422(server, path):
    with server.client("admin") as c:
        r = c.get(path)
    assert r.status_code == 422, r.text


def test_invented_method_names_do_not_grow_metrics(server):
    host, port = server.base_url.removeprefix("http://").split(":")
    # invented tokens (the HTTP parser may refuse them itself) and registered methods the API
    # does not serve (they reach the app, which counts them as one "other")
    for method in [f"ZQ{k}X" for k in range(5)] + ["PROPFIND", "PURGE"]:
        with socket.create_connection((host, int(port)), timeout=5) as s:
            s.sendall(f"{method} /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".encode())
            assert s.recv(1024).startswith(b"HTTP/1.1 ")
    with server.client(None) as c:
        metrics = c.get("/metrics").text
    assert not any(name in metrics for name in ("ZQ0X", "ZQ4X", "PROPFIND", "PURGE"))
    assert 'method="other"' in metrics


def test_an_unexpected_error_is_a_500_with_the_request_id(tmp_path):
    """The request id reaches the header, the body and the log line even when no handler took the error."""
    app = create_app(Settings(database_url=f"sqlite:///{tmp_path / 'x.db'}", serve_worker=False))

    @app.get("/boom")
    def boom() -> None:
        raise RuntimeError("boom")

    with TestClient(app, raise_server_exceptions=False) as client:
        r = client.get("/boom", headers={"X-Request-ID": "req-123"})
    assert r.status_code == 500
    assert r.headers["x-request-id"] == "req-123"
    assert "req-123" in r.json()["detail"]
