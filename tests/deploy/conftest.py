"""Fixtures for the deployment tests: an empty database (no schema at all) on the chosen backend."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from shelfscan.db.engine import create
from sqlalchemy import Engine

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from _deploy_pg import drop_pg_database, new_pg_database, pg_url


@pytest.fixture
def empty_db_url(backend: str, tmp_path: Path) -> Iterator[str]:
    if backend == "sqlite":
        yield f"sqlite:///{tmp_path / 'empty.db'}"
        return
    name = new_pg_database("empty")
    yield pg_url(name)
    drop_pg_database(name)


@pytest.fixture
def empty_engine(empty_db_url: str) -> Iterator[Engine]:
    eng = create(empty_db_url)
    yield eng
    eng.dispose()
