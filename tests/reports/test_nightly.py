"""``shelfscan nightly``: localize what the night lacks, then store, write and post the report."""

from __future__ import annotations

import json
import sys
import threading
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "api"))
from api_seed import seed


class _Hook(BaseHTTPRequestHandler):
    received: list[dict] = []  # type: ignore[type-arg]
    status = 200

    def do_POST(self) -> None:
        body = self.rfile.read(int(self.headers["Content-Length"]))
        type(self).received.append(json.loads(body))
        self.send_response(type(self).status)
        self.end_headers()

    def log_message(self, *args) -> None:  # type: ignore[no-untyped-def]
        pass


@pytest.fixture
def webhook():  # type: ignore[no-untyped-def]
    handler = type("Hook", (_Hook,), {"received": [], "status": 200})
    server = HTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield handler, f"http://127.0.0.1:{server.server_port}/hook"
    server.shutdown()


def _reports(db_url: str) -> list:  # type: ignore[type-arg]
    from shelfscan.db.engine import create, session_scope
    from shelfscan.models import Report
    from sqlalchemy import select

    engine = create(db_url)
    with session_scope(engine) as session:
        rows = [
            (r.schedule, r.period, r.status, len(r.rows), len(r.uncertain_rows))
            for r in session.scalars(select(Report))
        ]
    engine.dispose()
    return rows


def test_nightly_stores_writes_and_posts_the_report_once_per_night(shelfscan, db_url, tmp_path, webhook):
    hook, url = webhook
    ids = seed(db_url, prefix="NGT")
    env = {"SHELFSCAN_REPORT_DIR": str(tmp_path / "reports"), "SHELFSCAN_REPORT_WEBHOOK_URL": url}
    out = json.loads(shelfscan("nightly", "--date", "2026-12-20", env=env).stdout)
    assert (out["passes"], out["misplaced"], out["uncertain"], out["webhook"]) == (0, 1, 1, "200")
    files = sorted(Path(f).name for f in out["files"])
    assert files == [
        "coverage-2026-12-20.json",
        "epcis-2026-12-20.jsonld",
        "misplaced-2026-12-20.csv",
        "misplaced-2026-12-20.html",
        "misplaced-2026-12-20.json",
        "uncertain-2026-12-20.csv",
        "uncertain-2026-12-20.html",
        "uncertain-2026-12-20.json",
    ]
    folder = tmp_path / "reports"
    assert json.loads((folder / "misplaced-2026-12-20.json").read_text())[0]["item_id"] == ids["OUT"]
    uncertain = json.loads((folder / "uncertain-2026-12-20.json").read_text())
    assert [r["item_id"] for r in uncertain] == [ids["EDGE"]] and "one pass" in uncertain[0]["reason"]
    assert "Needs a look" in (folder / "misplaced-2026-12-20.html").read_text()
    epcis = json.loads((folder / "epcis-2026-12-20.jsonld").read_text())
    assert epcis["type"] == "EPCISDocument" and epcis["epcisBody"]["eventList"] == []  # no pass that night
    assert hook.received[0]["date"] == "2026-12-20" and hook.received[0]["rows"][0]["item_id"] == ids["OUT"]
    assert [r["item_id"] for r in hook.received[0]["uncertain"]] == [ids["EDGE"]]
    assert hook.received[0]["summary"]["uncertain"] == 1
    # no pass that night: nothing covered, nothing can be missing
    assert (out["share_covered"], out["slots_not_covered"], out["items_missing"]) == (None, 0, 0)
    assert hook.received[0]["coverage"]["passes"] == [] and hook.received[0]["coverage"]["slots"] == 0

    shelfscan("nightly", "--date", "2026-12-20", env=env)
    assert _reports(db_url) == [("manual", "2026-12-20", "done", 1, 1)]  # replaced, not duplicated
    assert len(hook.received) == 2


def test_the_nights_report_lists_its_coverage_and_the_items_it_leaves_unread(shelfscan, db_url, tmp_path):
    ids = seed(db_url, prefix="NGC")
    env = {"SHELFSCAN_REPORT_DIR": str(tmp_path / "reports")}
    # the seed's pass started 2026-12-13 02:00 UTC: the night of 2026-12-13
    out = json.loads(shelfscan("nightly", "--date", "2026-12-13", env=env).stdout)
    assert (out["share_covered"], out["slots_not_covered"], out["items_missing"]) == (1.0, 0, 0)
    coverage = json.loads((tmp_path / "reports" / "coverage-2026-12-13.json").read_text())
    assert coverage["passes"] == [ids["pass"]] and coverage["slots_covered"] == 2
    assert [i["item_id"] for i in coverage["items_unread"]] == [ids["GONE"]]
    page = (tmp_path / "reports" / "misplaced-2026-12-13.html").read_text()
    assert 'id="coverage"' in page and "2 of 2 slot(s) covered (100.0 % of the site)" in page
    assert ids["GONE"] in page.split('id="coverage"')[1] and 'id="not-covered"' not in page


def test_a_failing_webhook_fails_the_run_and_stores_nothing(shelfscan, db_url, webhook):
    hook, url = webhook
    hook.status = 500
    seed(db_url, prefix="NGF")
    proc = shelfscan(
        "nightly", "--date", "2026-12-20", env={"SHELFSCAN_REPORT_WEBHOOK_URL": url}, check=False
    )
    assert proc.returncode != 0 and "webhook" in proc.stderr and "500" in proc.stderr
    assert _reports(db_url) == []


def test_bad_date_is_refused(shelfscan):
    proc = shelfscan("nightly", "--date", "13/12/2026", check=False)
    assert proc.returncode != 0 and "date" in proc.stderr and "13/12/2026" in proc.stderr


def test_nightly_localizes_the_nights_passes_that_lack_it_and_only_once(shelfscan, engine, db_url, tmp_path):
    from shelfscan.db.engine import session_scope
    from shelfscan.ingest.pipeline import ingest_file
    from shelfscan.models import Pass
    from shelfscan.sim import simulate, write_pass
    from shelfscan.sites.service import import_layout
    from sqlalchemy import select

    write_pass(simulate("mrl-3d", 1), tmp_path)
    import_layout(engine, tmp_path / "layout.json")
    ingested = ingest_file(engine, tmp_path / "pass.mcap")
    with session_scope(engine) as session:
        p = session.scalar(select(Pass).where(Pass.pass_id == ingested.pass_id))
        started = p.started_at or p.created_at
    # The night of D ends at 06:00 UTC on D: a pass belongs to the D whose window holds its start.
    from datetime import timedelta

    day = (started + timedelta(hours=18)).date().isoformat()
    first = json.loads(shelfscan("nightly", "--date", day).stdout)
    assert (first["passes"], first["localized"], first["localization_failures"]) == (1, 1, 0)
    positions = json.loads(shelfscan("positions", "--format", "json").stdout)
    assert len(positions) > 0 and {p["pass_id"] for p in positions} == {ingested.pass_id}
    second = json.loads(shelfscan("nightly", "--date", day).stdout)
    assert (second["passes"], second["localized"]) == (1, 0)
