"""Shared fixtures: a real, freshly migrated database per test, on SQLite or PostgreSQL.

Choose the backend with ``--backend sqlite|postgresql`` (default sqlite) or
``SHELFSCAN_TEST_BACKEND``. PostgreSQL is reached at ``SHELFSCAN_TEST_PG_URL`` (default
``postgresql+psycopg://postgres@127.0.0.1:5432/postgres``). Each test gets its own database copied
from a template migrated once per session, so tests are isolated even across subprocesses and
server processes.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

# One BLAS thread per process: the suite already runs a pytest-xdist worker per core (and the CLI
# and servers it starts), and OpenBLAS's default of a thread per core on top of that made the
# numeric tests 2-3 times slower on a 2-core machine. Set before anything imports numpy; the
# subprocesses the tests start inherit it.
for _blas_threads in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_blas_threads, "1")

import pytest
from shelfscan.db.engine import create
from shelfscan.db.migrate import upgrade
from sqlalchemy import Engine, create_engine, text
from sqlalchemy.engine import make_url

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
PG_URL = os.environ.get("SHELFSCAN_TEST_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres")


def pg_scratch_name(kind: str) -> str:
    """A new database name for the suite: ``<pass database>_<kind>_<random>``, so that the
    databases one pass makes are named after the one ``SHELFSCAN_TEST_PG_URL`` names (``make
    test``'s ``PG_TEST_DB``) and two suites sharing a server can tell theirs apart; ``shelfscan_...``
    when it names the server's default ``postgres``."""
    database = make_url(PG_URL).database
    prefix = database if database and database != "postgres" else "shelfscan"
    return f"{prefix}_{kind}_{uuid.uuid4().hex[:12]}"


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--backend",
        default=os.environ.get("SHELFSCAN_TEST_BACKEND", "sqlite"),
        choices=["sqlite", "postgresql"],
        help="database the suite runs against",
    )
    parser.addoption(
        "--every-test",
        action="store_true",
        help="on --backend postgresql, also run the tests that take no database fixture (they run"
        " in the SQLite pass; see pytest_collection_modifyitems)",
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The PostgreSQL pass runs only the tests that can tell the two backends apart.

    A test reaches the pass's database only through a fixture built on ``backend`` (``db_url``,
    ``engine``, ``shelfscan``, the API's ``server``, ``empty_db_url``...). A test that requests
    none of them cannot see which backend the pass is for: it runs exactly as it does in the
    SQLite pass, so it runs there only and is deselected here (pytest counts it as deselected).
    Such tests may still use a database of their own (a SQLite file in ``tmp_path``, or both
    backends side by side): they do so the same way in either pass. ``--every-test`` runs
    them here too.

    In either pass the longest files then go first (:data:`LONGEST_FILES`).
    """
    if config.getoption("--backend") == "postgresql" and not config.getoption("--every-test"):
        keep = [item for item in items if "backend" in getattr(item, "fixturenames", ())]
        if len(keep) < len(items):
            kept = set(map(id, keep))
            config.hook.pytest_deselected(items=[item for item in items if id(item) not in kept])
            items[:] = keep
    _longest_files_first(items)


#: The test files that take longest (``--durations``, both passes), longest first. The Makefile's
#: passes hand whole files to the workers in collection order (``--dist loadfile
#: --no-loadscope-reorder``): these start first and the many short files fill in beside them,
#: where a long file handed out near the end kept one core busy alone. Order only: no test's
#: outcome depends on it (every test has its own database).
LONGEST_FILES = (
    "tests/jobs/test_sharded_localize.py",
    "plugins/shelfml/tests/test_shelfml_localize.py",
    "tests/reports/test_foxglove_scene.py",
    "tests/reports/test_nightly.py",
    "tests/inventory/test_relocalize.py",
    "tests/ingest/test_bad_input.py",
    "tests/observability/test_progress.py",
    "tests/inventory/test_cli_inventory.py",
    "tests/api/test_pipeline.py",
    "tests/console/test_console_browser.py",
    "tests/inventory/test_gs1_items.py",
    "tests/jobs/test_plan_streaming.py",
    "tests/inventory/test_three_outcomes.py",
    "tests/coverage/test_cli.py",
    "tests/db/test_compact_reads_migration.py",
    "tests/api/test_schema_fuzz.py",
    "plugins/threedloc/tests/test_threedloc_plugin.py",
    "tests/api/test_demo.py",
    "tests/reports/test_epcis_export.py",
    "tests/inventory/test_pass_error_models.py",
    "tests/api/test_body_limits.py",
    "tests/jobs/test_workers_pg.py",
    "tests/deploy/test_docs_contracts.py",
)


def _longest_files_first(items: list[pytest.Item]) -> None:
    rank = {path: i for i, path in enumerate(LONGEST_FILES)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::", 1)[0], len(rank)))  # stable


@pytest.fixture(scope="session")
def backend(request: pytest.FixtureRequest) -> str:
    return request.config.getoption("--backend")


def _pg_admin() -> Engine:
    return create_engine(PG_URL, isolation_level="AUTOCOMMIT")


def _pg_url(name: str) -> str:
    return make_url(PG_URL).set(database=name).render_as_string(hide_password=False)


@pytest.fixture(scope="session")
def _template(backend: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    if backend == "sqlite":
        path = tmp_path_factory.mktemp("template") / "template.db"
        engine = create(f"sqlite:///{path}")
        upgrade(engine)
        engine.dispose()
        yield str(path)
        return
    name = pg_scratch_name(f"tpl_{os.getpid()}")
    admin = _pg_admin()
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    engine = create(_pg_url(name))
    upgrade(engine)
    engine.dispose()
    yield name
    with admin.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    admin.dispose()


class _PgDatabases:
    """The PostgreSQL test databases of one pytest process, copied from the template.

    Creating a copy takes 0.1-0.5 s and dropping one about a second, mostly waiting on the disk
    (each test on PostgreSQL makes and drops one): one thread of its own drops each test's
    database after the test and has the next test's copy made meanwhile, so the next test's work
    overlaps that wait. A drop that fails fails the session at its end.
    """

    def __init__(self, template: str) -> None:
        self.template = template
        self.admin = _pg_admin()
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pg-databases")
        self.drops: list[Future[None]] = []
        self.spare: Future[str] | None = None

    def _create(self) -> str:
        name = pg_scratch_name("t")
        with self.admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}" TEMPLATE "{self.template}"'))
        return name

    def _drop(self, name: str) -> None:
        with self.admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))

    def new(self) -> str:
        name = self.spare.result() if self.spare else self._create()
        self.spare = self.pool.submit(self._create)
        return name

    def drop(self, name: str) -> None:
        self.drops.append(self.pool.submit(self._drop, name))

    def close(self) -> None:
        if self.spare:
            self.drop(self.spare.result())
        self.pool.shutdown(wait=True)
        self.admin.dispose()
        for done in self.drops:
            done.result()


@pytest.fixture(scope="session")
def _pg_databases(_template: str) -> Iterator[_PgDatabases]:
    databases = _PgDatabases(_template)
    yield databases
    databases.close()


@pytest.fixture
def db_url(backend: str, _template: str, tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[str]:
    """URL of a new database at migration head, dropped after the test."""
    if backend == "sqlite":
        path = tmp_path / "shelfscan.db"
        shutil.copyfile(_template, path)
        yield f"sqlite:///{path}"
        return
    databases: _PgDatabases = request.getfixturevalue("_pg_databases")
    name = databases.new()
    yield _pg_url(name)
    databases.drop(name)


@pytest.fixture
def engine(db_url: str) -> Iterator[Engine]:
    eng = create(db_url)
    yield eng
    eng.dispose()


def run_shelfscan(
    *args: str,
    db_url: str,
    check: bool = True,
    cwd: Path | None = None,
    timeout: float = 300,
    env: dict | None = None,
) -> subprocess.CompletedProcess[str]:
    """Run the real ``shelfscan`` command in a subprocess against ``db_url``."""
    full_env = {**os.environ, "SHELFSCAN_DATABASE_URL": db_url, **(env or {})}
    proc = subprocess.run(
        [sys.executable, "-m", "shelfscan.cli.main", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=full_env,
        timeout=timeout,
    )
    if check and proc.returncode != 0:
        raise AssertionError(
            f"shelfscan {' '.join(args)} exited {proc.returncode}\nstderr:\n{proc.stderr}\nstdout:\n{proc.stdout}"
        )
    return proc


@pytest.fixture
def shelfscan(db_url: str):  # type: ignore[no-untyped-def]
    """``shelfscan(*args, check=True)``: the CLI in a subprocess on this test's database."""

    def _run(*args: str, check: bool = True, **kw):  # type: ignore[no-untyped-def]
        return run_shelfscan(*args, db_url=db_url, check=check, **kw)

    return _run


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    return SHARED


@pytest.fixture(scope="session")
def adarf_dir() -> Path:
    """The real AdaRF data: ``SHELFSCAN_ADARF_DIR`` (as the benchmarks take it), else the
    workplace's copy beside the repository; the test is skipped without either."""
    named = os.environ.get("SHELFSCAN_ADARF_DIR")
    path = Path(named) if named else SHARED / "data" / "adarf-d1"
    if not path.is_dir():
        pytest.skip(f"the AdaRF data set is not at {path} (set SHELFSCAN_ADARF_DIR)")
    return path
