"""A real ``shelfscan serve`` process on 127.0.0.1 (ephemeral port) per test module, on the
configured backend, with its own database and tokens of each scope."""

from __future__ import annotations

import os
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from tests.conftest import pg_scratch_name

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:  # api_seed and api_server, imported by the test modules
    sys.path.insert(0, str(HERE))

from api_server import Server, make_tokens, start_server, stop_server

PG_URL = os.environ.get("SHELFSCAN_TEST_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres")


@pytest.fixture(scope="module")
def api_db_url(backend: str, _template: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    if backend == "sqlite":
        path = tmp_path_factory.mktemp("api") / "shelfscan.db"
        shutil.copyfile(_template, path)
        yield f"sqlite:///{path}"
        return
    name = pg_scratch_name("api")
    admin = create_engine(PG_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}" TEMPLATE "{_template}"'))
    yield make_url(PG_URL).set(database=name).render_as_string(hide_password=False)
    with admin.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    admin.dispose()


@pytest.fixture(scope="module")
def server(api_db_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    srv = start_server(
        api_db_url,
        tmp_path_factory.mktemp("serve") / "serve.log",
        env={"SHELFSCAN_UPLOAD_MAX_BYTES": str(4 * 1024 * 1024), "SHELFSCAN_SERVE_WORKER": "true"},
    )
    srv.tokens = make_tokens(api_db_url)
    yield srv
    stop_server(srv)
