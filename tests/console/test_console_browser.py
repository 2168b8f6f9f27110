"""The console in a real browser (Chromium, driven by Playwright) against a real ``shelfscan
serve`` holding the demo's data; what the pages show is checked against the HTTP API."""

from __future__ import annotations

import csv
import io
from collections import Counter

import pytest

from tests.console.conftest import DEMO_NIGHT, Demo, Tab, screenshot, sign_in

PAGES = ("/console/aisles", "/console/aisles/A01", "/console/night", "/console/passes")


def api(demo: Demo, path: str):  # type: ignore[no-untyped-def]
    with demo.server.client("read") as client:
        response = client.get(path)
    assert response.status_code == 200, response.text
    return response.json()


def test_without_a_session_every_page_sends_the_browser_to_the_sign_in_and_shows_no_data(
    demo: Demo, tab: Tab
):
    page = tab.page
    misplaced = demo.summary["misplaced_item_ids"][0]
    for path in (*PAGES, f"/console/items/{misplaced}", f"/console/passes/{demo.summary['pass_id']}"):
        page.goto(demo.server.base_url + path)
        assert page.url.startswith(demo.server.base_url + "/console/sign-in"), path
        # the page it came from is kept for after the sign-in: that is the visitor's own address
        back = page.locator('input[name="next"]').get_attribute("value")
        body = page.content().replace(back, "")
        assert "ITEM-" not in body and "A01-B" not in body and demo.summary["pass_id"] not in body, path
    response = page.request.get(demo.server.base_url + "/console/night.csv", max_redirects=0)
    assert response.status == 303 and "ITEM-" not in response.text()
    assert not tab.errors and not tab.offsite


def test_a_bad_token_or_one_without_the_read_scope_is_refused(demo: Demo, tab: Tab):
    page = tab.page
    page.goto(demo.server.base_url + "/console/sign-in")
    page.fill("#token", "sst_not-a-token")
    page.click("section.sign-in button[type=submit]")
    assert "not valid" in page.inner_text(".error")
    sign_in(demo, tab, scope="ingest")
    assert "the console needs read" in page.inner_text(".error")
    assert page.url.startswith(demo.server.base_url + "/console/sign-in")
    cookies = {c["name"]: c for c in page.context.cookies()}
    assert "shelfscan_console" not in cookies


def test_signing_in_sets_an_http_only_strict_cookie_and_the_pages_render_cleanly(demo: Demo, tab: Tab):
    sign_in(demo, tab, "/console/aisles/A01")
    page = tab.page
    assert page.url == demo.server.base_url + "/console/aisles/A01"
    cookie = next(c for c in page.context.cookies() if c["name"] == "shelfscan_console")
    assert cookie["httpOnly"] and cookie["sameSite"] == "Strict" and cookie["path"] == "/console"
    pass_id = demo.summary["pass_id"]
    item = demo.summary["misplaced_item_ids"][0]
    for name, path in (
        ("aisles", "/console/aisles"),
        ("aisle", "/console/aisles/A01"),
        ("item", f"/console/items/{item}"),
        ("night", "/console/night"),
        ("passes", "/console/passes"),
        ("pass", f"/console/passes/{pass_id}"),
    ):
        response = page.goto(demo.server.base_url + path)
        assert response.status == 200, path
        assert page.locator("h1").count() == 1
        screenshot(demo, page, name)
    assert tab.errors == [] and tab.offsite == []


#: what an item without a position shows for its coverage state (read: read, never located)
_UNPLACED = {"read": "not_located", "unknown": "not_covered"}


def _aisle_items_by_status(demo: Demo) -> Counter:
    """Per status, the items planned for aisle A01, from the API alone: the slot decision of a
    located item unless the passes that covered its slot since did not read it, else coverage."""
    positions = {r["item_id"]: r for r in api(demo, "/v1/positions")}
    coverage = {}
    for slot in {r["assigned_slot_id"] for r in positions.values() if r["assigned_slot_id"]}:
        coverage |= {i["item_id"]: i["coverage"] for i in api(demo, f"/v1/slots/{slot}/coverage")["items"]}

    def status(item_id: str) -> str:
        state = coverage[item_id]
        if item_id in positions and state not in ("unread", "missing"):
            return positions[item_id]["status"]
        return _UNPLACED.get(state, state) if item_id not in positions else state

    return Counter(status(i) for i in coverage)


def test_the_aisle_page_draws_every_item_of_the_aisle_with_the_status_the_api_gives(demo: Demo, tab: Tab):
    sign_in(demo, tab, "/console/aisles/A01")
    page = tab.page
    expected = _aisle_items_by_status(demo)
    assert sum(expected.values()) >= demo.summary["items_located"]
    drawn = Counter(
        page.locator("svg.elevation a.item").evaluate_all("els => els.map(e => e.dataset.status)")
    )
    for status in ("in_place", "misplaced", "uncertain", "unread", "missing", "not_covered", "not_located"):
        assert drawn[status] == expected[status], status
        shown = page.locator(f'#counts li[data-status="{status}"] b').inner_text()
        assert int(shown) == expected[status], status
    assert drawn["misplaced"] == demo.summary["misplaced"] and drawn["uncertain"] == demo.summary["uncertain"]


def _centre(box: dict) -> tuple[float, float]:
    return box["x"] + box["width"] / 2, box["y"] + box["height"] / 2


def _inside(point: tuple[float, float], box: dict) -> bool:
    x, y = point
    return (
        box["x"] - 0.5 <= x <= box["x"] + box["width"] + 0.5
        and box["y"] - 0.5 <= y <= box["y"] + box["height"] + 0.5
    )


def test_each_misplaced_item_is_drawn_where_the_report_says_and_linked_to_its_assigned_slot(
    demo: Demo, tab: Tab
):
    sign_in(demo, tab, "/console/aisles/A01")
    page = tab.page
    rows = api(demo, "/v1/reports/misplaced")
    assert sorted(r["item_id"] for r in rows) == sorted(demo.summary["misplaced_item_ids"])
    slots = {
        s: page.locator(f'svg.elevation rect.slot[data-slot-id="{s}"]').bounding_box()
        for s in page.locator("svg.elevation rect.slot").evaluate_all("els => els.map(e => e.dataset.slotId)")
    }
    for row in rows:
        marker = page.locator(f'svg.elevation a.item[data-item-id="{row["item_id"]}"]')
        assert marker.get_attribute("data-status") == "misplaced"
        found = _centre(marker.locator("circle.mark").bounding_box())
        if row["observed_slot_id"] is not None:
            assert _inside(found, slots[row["observed_slot_id"]]), row
        assert not _inside(found, slots[row["assigned_slot_id"]]), row
        # the dashed line starts at the assigned slot's centre
        assigned = _centre(marker.locator("rect.assigned").bounding_box())
        slot_centre = _centre(slots[row["assigned_slot_id"]])
        assert abs(assigned[0] - slot_centre[0]) < 1.5 and abs(assigned[1] - slot_centre[1]) < 1.5, row
    page.locator(f'svg.elevation a.item[data-item-id="{rows[0]["item_id"]}"] circle.mark').click()
    page.wait_for_url(f"**/console/items/{rows[0]['item_id']}")
    assert tab.errors == []


def _shown(page) -> list[dict]:  # type: ignore[no-untyped-def]
    return page.locator("#night tbody tr").evaluate_all(
        "els => els.map(e => ({item_id: e.dataset.itemId, status: e.dataset.status,"
        " aisle: e.dataset.aisleId, confidence: parseFloat(e.dataset.confidence)}))"
    )


def _apply_filters(page) -> None:  # type: ignore[no-untyped-def]
    # The filters are a GET form: wait for the page it loads, or the rows read next may be the
    # previous page's, or none while the new one loads (seen on a loaded machine).
    with page.expect_navigation(wait_until="load"):
        page.click("#filters button[type=submit]")


def test_the_night_page_is_the_stored_report_and_its_filters_and_csv_follow_it(demo: Demo, tab: Tab):
    sign_in(demo, tab, "/console/night")
    page = tab.page
    reports = api(demo, "/v1/reports")
    assert [r["period"] for r in reports] == [DEMO_NIGHT]
    stored = api(demo, f"/v1/reports/{reports[0]['report_id']}")
    misplaced = {r["item_id"]: r for r in stored["rows"]}
    uncertain = {r["item_id"]: r for r in stored["uncertain_rows"]}
    assert DEMO_NIGHT in page.inner_text("main")
    everything = _shown(page)
    assert sorted(r["item_id"] for r in everything) == sorted([*misplaced, *uncertain])
    assert {r["status"] for r in everything if r["item_id"] in misplaced} == {"misplaced"}

    confidences = sorted(r["confidence"] for r in everything)
    threshold = round(confidences[len(confidences) // 2], 2)
    page.fill("#filter-confidence", str(threshold))
    _apply_filters(page)
    sure = sorted(r["item_id"] for r in everything if r["confidence"] >= threshold)
    assert 0 < len(sure) < len(everything)
    assert sorted(r["item_id"] for r in _shown(page)) == sure

    page.select_option("#filter-status", "misplaced")
    _apply_filters(page)
    rows = _shown(page)
    sure_misplaced = sorted(i for i, r in misplaced.items() if r["confidence"] >= threshold)
    assert sorted(r["item_id"] for r in rows) == sure_misplaced and {r["status"] for r in rows} <= {
        "misplaced"
    }

    page.select_option("#filter-aisle", "A01")
    _apply_filters(page)
    assert sorted(r["item_id"] for r in _shown(page)) == sure_misplaced  # the demo has one aisle

    with page.expect_download() as download:
        page.click("#csv")
    lines = list(csv.DictReader(io.StringIO(open(download.value.path()).read())))
    assert sorted(line["item_id"] for line in lines) == sure_misplaced
    for line in lines:
        assert line["status"] == "misplaced"
        assert float(line["confidence"]) == pytest.approx(misplaced[line["item_id"]]["confidence"], abs=1e-4)

    page.select_option("#filter-status", "uncertain")
    page.fill("#filter-confidence", "")
    _apply_filters(page)
    assert sorted(r["item_id"] for r in _shown(page)) == sorted(uncertain)
    assert "No earlier night" in page.inner_text("#changes")
    # a navigation that became a download ends, for the browser, as an aborted request
    assert [e for e in tab.errors if e != f"request failed: {download.value.url}"] == []


def test_the_item_page_shows_its_history_and_the_fetch_answer(demo: Demo, tab: Tab):
    item = demo.summary["misplaced_item_ids"][0]
    sign_in(demo, tab, f"/console/items/{item}")
    page = tab.page
    fetch = api(demo, f"/v1/locations/{item}")
    assert page.inner_text('#fetch [data-field="status"]') == fetch["status"] == "misplaced"
    shown_position = [float(v) for v in page.inner_text('#fetch [data-field="position_m"]').split(",")]
    assert shown_position == pytest.approx(fetch["position_m"], abs=6e-4)
    per_pass = next(
        r for r in api(demo, f"/v1/positions?pass_id={demo.summary['pass_id']}") if r["item_id"] == item
    )
    history = page.locator("#history tbody tr")
    assert history.count() >= 1
    newest = history.nth(0)
    assert newest.get_attribute("data-pass-id") == demo.summary["pass_id"]
    assert newest.get_attribute("data-plugin") == per_pass["plugin"]
    sigma = [float(v) for v in newest.locator('[data-field="sigma_m"]').inner_text().split(",")]
    assert sigma == pytest.approx(per_pass["sigma_m"], abs=6e-4)
    assert tab.errors == []


def test_the_pass_page_shows_reads_per_tag_the_calibration_plot_and_the_jobs(demo: Demo, tab: Tab):
    pass_id = demo.summary["pass_id"]
    sign_in(demo, tab, f"/console/passes/{pass_id}")
    page = tab.page
    stored = api(demo, f"/v1/passes/{pass_id}")
    assert page.locator("#tags tbody tr").count() == stored["tags_seen"]
    reads = page.locator("#tags tbody tr td:nth-child(2)").evaluate_all("els => els.map(e => +e.textContent)")
    assert sum(reads) == stored["reads_stored"]
    with_residual = [c for c in stored["calibration"]["channels"] if c["residual_rad"] is not None]
    assert page.locator("#residuals svg circle").count() == len(with_residual) > 0
    assert page.locator("#path svg polyline").count() >= 1
    coverage = api(demo, f"/v1/passes/{pass_id}/coverage")
    shown = page.locator("#coverage")
    assert int(shown.get_attribute("data-covered")) == coverage["slots_covered"] > 0
    assert int(shown.get_attribute("data-slots")) == coverage["slots"]
    # one plan rectangle per bay, covered where any of its levels was
    assert page.locator("#path svg rect.box.slot-covered").count() >= 1
    jobs = api(demo, f"/v1/jobs?pass_id={pass_id}")
    shown = page.locator("#jobs tbody tr").evaluate_all("els => els.map(e => +e.dataset.jobId)")
    assert sorted(shown) == sorted(j["job_id"] for j in jobs)
    assert tab.errors == []


def test_sign_out_needs_the_forms_csrf_token(demo: Demo, tab: Tab):
    sign_in(demo, tab)
    page = tab.page
    forged = page.request.post(
        demo.server.base_url + "/console/sign-out", form={"csrf": "x" * 64}, max_redirects=0
    )
    assert forged.status == 403
    page.goto(demo.server.base_url + "/console/aisles")
    assert page.url.endswith("/console/aisles")  # still signed in
    page.click("form.sign-out button")
    page.wait_for_url("**/console/sign-in")
    page.goto(demo.server.base_url + "/console/aisles")
    assert page.url.startswith(demo.server.base_url + "/console/sign-in")


#: ReDoc's bundle hard-codes its vendor's logo from a CDN: the page's Content-Security-Policy
#: refuses it before it is fetched (Playwright still reports the attempt), and Chromium says so.
REDOC_LOGO = "https://cdn.redoc.ly/redoc/logo-mini.svg"


@pytest.mark.parametrize("path", ["/docs", "/redoc"])
def test_the_api_docs_reference_no_other_host(demo: Demo, path: str):
    import re

    import httpx

    page = httpx.get(demo.server.base_url + path, timeout=30)
    assert page.status_code == 200
    links = re.findall(r"""(?:src|href)\s*=\s*["']([^"']+)["']""", page.text)
    assert links, page.text
    assert [u for u in links if re.match(r"^(https?:)?//", u)] == []
    assert "cdn" not in page.text.lower()
    for url in links:
        assert httpx.get(demo.server.base_url + url, timeout=30).status_code == 200, url


@pytest.mark.parametrize("path", ["/docs", "/redoc"])
def test_the_api_docs_render_from_the_service_alone(demo: Demo, tab: Tab, path: str):
    page = tab.page
    page.goto(demo.server.base_url + path)
    if path == "/docs":
        page.wait_for_selector(".swagger-ui .opblock", timeout=20_000)
    else:
        page.wait_for_selector("[data-section-id]", timeout=20_000)
    assert page.get_by_text("/v1/locations/{key}").count() >= 1
    allowed = [REDOC_LOGO] if path == "/redoc" else []
    assert tab.offsite == allowed
    if allowed:
        refused = [e for e in tab.errors if REDOC_LOGO in e and "Content Security Policy" in e]
        assert len(refused) == 1, tab.errors
    assert [e for e in tab.errors if REDOC_LOGO not in e] == []


def test_a_console_form_over_the_size_limit_is_refused_before_it_is_read(demo: Demo):
    import httpx

    big = "token=" + "x" * (64 * 1024)
    response = httpx.post(
        demo.server.base_url + "/console/sign-in",
        content=big,
        headers={"Content-Type": "application/x-www-form-urlencoded"},
        timeout=30,
    )
    assert response.status_code == 413 and "limit" in response.json()["detail"]
    assert httpx.get(demo.server.base_url + "/console/sign-in", timeout=30).status_code == 200


def test_signing_out_is_a_post_only(demo: Demo):
    import httpx

    response = httpx.get(demo.server.base_url + "/console/sign-out", timeout=30)
    assert response.status_code == 405 and response.headers["allow"] == "POST"
