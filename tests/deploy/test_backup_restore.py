"""Backup and restore of the production database exactly as docs/operations.md tells operators to."""

from __future__ import annotations

import shutil
import subprocess

import pytest
from _deploy_pg import drop_pg_database, new_pg_database, pg_url
from _deploy_seed import T0, counts, seed, tables
from shelfscan.db.engine import create
from shelfscan.db.migrate import current_revision, head_revision
from sqlalchemy import select
from sqlalchemy.engine import make_url

pytestmark = pytest.mark.postgres


def _libpq_args(url: str) -> list[str]:
    u = make_url(url)
    return ["-h", u.host or "127.0.0.1", "-p", str(u.port or 5432), "-U", u.username or "postgres"]


@pytest.fixture
def restore_target(backend):
    if backend != "postgresql":
        pytest.skip("backup and restore are documented for PostgreSQL; run with --backend postgresql")
    for tool in ("pg_dump", "pg_restore"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} is not installed")
    name = new_pg_database("restore")
    yield name
    drop_pg_database(name)


def test_pg_dump_then_pg_restore_gives_the_same_database(restore_target, engine, db_url, tmp_path):
    seed(engine, passes={"P-1": T0, "P-2": T0.replace(day=2)})
    before = counts(engine)
    dump = tmp_path / "shelfscan.dump"
    source = make_url(db_url).database

    # The commands of docs/operations.md, "Backup and restore".
    subprocess.run(
        ["pg_dump", *_libpq_args(db_url), "--format=custom", "--file", str(dump), source],
        check=True,
        capture_output=True,
        text=True,
    )
    subprocess.run(
        [
            "pg_restore",
            *_libpq_args(db_url),
            "--no-owner",
            "--exit-on-error",
            "--dbname",
            restore_target,
            str(dump),
        ],
        check=True,
        capture_output=True,
        text=True,
    )

    restored = create(pg_url(restore_target))
    try:
        assert current_revision(restored) == head_revision()
        assert counts(restored) == before
        for name in ("passes", "read_blocks", "item_estimates"):
            t_src, t_dst = tables(engine).tables[name], tables(restored).tables[name]
            order = list(t_src.primary_key.columns)
            with engine.connect() as a, restored.connect() as b:
                assert (
                    b.execute(select(t_dst).order_by(*[t_dst.c[c.name] for c in order])).all()
                    == a.execute(select(t_src).order_by(*order)).all()
                )
        # Sequences came back too: a row written after the restore gets a fresh key.
        passes = tables(restored).tables["passes"]
        with restored.begin() as c:
            new_pk = c.execute(
                passes.insert().values(
                    pass_id="P-AFTER-RESTORE",
                    source_sha256="f" * 64,
                    source_name="x.csv",
                    source_format="csv",
                    reads_stored=0,
                    reads_rejected=0,
                    rejected_reasons={},
                    tags_seen=0,
                    status="stored",
                    created_at=T0,
                )
            ).inserted_primary_key[0]
        assert new_pk > before["passes"]
    finally:
        restored.dispose()
