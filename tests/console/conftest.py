"""The console's browser tests: the demo's data in a real ``shelfscan serve``, driven by Playwright
in the operating system's Chromium (``make setup`` installs it; Playwright's own browser download
is not used).

Screenshots of each page are saved under the test session's temporary folder
(``console-artefacts``), and also into ``SHELFSCAN_SCREENSHOT_DIR`` when it is set (that is how
docs/console.md's pictures are made).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.api.api_server import Server, make_tokens, start_server, stop_server
from tests.conftest import run_shelfscan

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
#: the night of the demo's simulated pass
DEMO_NIGHT = "2025-12-13"


@dataclass
class Demo:
    server: Server
    summary: dict
    artefacts: Path


@pytest.fixture(scope="package")
def demo(backend: str, _template: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Demo]:
    """``shelfscan demo --no-serve`` and ``shelfscan nightly`` on a fresh SQLite database, then a
    real ``shelfscan serve`` on it with a token of each scope."""
    if backend != "sqlite":
        pytest.skip("the browser tests run in the SQLite pass")
    work = tmp_path_factory.mktemp("console-demo")
    db = work / "shelfscan.db"
    shutil.copyfile(_template, db)
    db_url = f"sqlite:///{db}"
    # the demo's own aisle: the pages must show an item flagged misplaced and some that need a
    # look, and this pass gives both (two of its three misplaced items are flagged); a shorter
    # aisle flags none, its 50 items telling its error model too little
    done = run_shelfscan(
        "demo",
        "--no-serve",
        "--workdir",
        str(work / "files"),
        db_url=db_url,
        cwd=work,
    )
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["misplaced_item_ids"] and summary["uncertain_item_ids"], summary
    run_shelfscan("nightly", "--date", DEMO_NIGHT, db_url=db_url, cwd=work)
    server = start_server(db_url, work / "serve.log")
    server.tokens = make_tokens(db_url)
    yield Demo(server, summary, tmp_path_factory.mktemp("console-artefacts"))
    stop_server(server)


@pytest.fixture(scope="package")
def browser(demo: Demo) -> Iterator[object]:
    if not CHROMIUM.exists():
        pytest.fail("/usr/bin/chromium is missing: `make setup` installs Debian's chromium package")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


@dataclass
class Tab:
    """A browser page with everything that went wrong on it recorded."""

    page: object
    errors: list[str]
    offsite: list[str]


@pytest.fixture
def tab(browser, demo: Demo) -> Iterator[Tab]:  # type: ignore[no-untyped-def]
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    page = context.new_page()
    errors: list[str] = []
    offsite: list[str] = []
    page.on("console", lambda m: errors.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda exc: errors.append(f"page error: {exc}"))
    page.on("requestfailed", lambda r: errors.append(f"request failed: {r.url}"))

    def watch(request) -> None:  # type: ignore[no-untyped-def]
        if not request.url.startswith((demo.server.base_url, "data:", "about:", "blob:")):
            offsite.append(request.url)

    page.on("request", watch)
    yield Tab(page, errors, offsite)
    context.close()


def screenshot(demo: Demo, page, name: str) -> Path:  # type: ignore[no-untyped-def]
    path = demo.artefacts / f"{name}.png"
    page.screenshot(path=str(path), full_page=False)
    docs = os.environ.get("SHELFSCAN_SCREENSHOT_DIR")
    if docs:
        shutil.copyfile(path, Path(docs) / f"console-{name}.png")
    return path


def sign_in(demo: Demo, tab: Tab, path: str = "/console/aisles", scope: str = "read") -> None:
    page = tab.page
    page.goto(demo.server.base_url + path)
    page.fill("#token", demo.server.tokens[scope])
    # Wait for the page the sign-in redirects to: a test's next goto would otherwise abort it
    # mid-load, and the aborted request would read as a page error.
    with page.expect_navigation(wait_until="load"):
        page.click("section.sign-in button[type=submit]")
