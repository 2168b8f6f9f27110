import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from shelfscan.db.engine import create
from shelfscan.db.migrate import alembic_config, current_revision, declared_head, head_revision, upgrade
from shelfscan.models import Base
from sqlalchemy import Engine, create_engine, inspect, text
from sqlalchemy.engine import make_url

from tests.conftest import pg_scratch_name


def test_fresh_database_is_at_head(engine):
    assert current_revision(engine) == head_revision()
    tables = set(inspect(engine).get_table_names())
    assert {
        "sites",
        "slots",
        "items",
        "tags",
        "reference_tags",
        "passes",
        "read_blocks",
        "epcs",
        "jobs",
        "tag_estimates",
        "item_estimates",
    } <= tables


def test_read_blocks_primary_key_serves_pass_by_epc(engine):
    pk = inspect(engine).get_pk_constraint("read_blocks")
    assert pk["constrained_columns"] == ["pass_pk", "epc_pk", "first_seq"]
    assert "reads" not in inspect(engine).get_table_names()


def test_head_matches_the_models_exactly(engine):
    """What ``alembic check`` asserts: upgrading an empty database gives exactly the models' schema."""
    with engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        assert compare_metadata(context, Base.metadata) == []


@pytest.fixture
def empty_engine(backend: str, tmp_path: Path) -> Iterator[Engine]:
    if backend == "sqlite":
        eng = create(f"sqlite:///{tmp_path / 'empty.db'}")
        yield eng
        eng.dispose()
        return
    admin_url = os.environ.get(
        "SHELFSCAN_TEST_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
    )
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    name = pg_scratch_name("mig")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    eng = create(make_url(admin_url).set(database=name).render_as_string(hide_password=False))
    yield eng
    eng.dispose()
    with admin.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    admin.dispose()


def test_slot_probabilities_upgrade_keeps_positions_and_leaves_their_decision_open(empty_engine):
    upgrade(empty_engine, "0002")
    with empty_engine.begin() as c:
        c.execute(text("INSERT INTO sites (id, site_id, updated_at) VALUES (1, 'S', CURRENT_TIMESTAMP)"))
        c.execute(
            text(
                "INSERT INTO slots (id, site_pk, slot_id, min_x_m, min_y_m, min_z_m, max_x_m, max_y_m, max_z_m)"
                " VALUES (1, 1, 'A', 0, 0, 0, 1, 1, 1)"
            )
        )
        c.execute(text("INSERT INTO items (id, site_pk, item_id, slot_pk) VALUES (1, 1, 'I', 1)"))
        c.execute(
            text(
                "INSERT INTO passes (id, pass_id, source_sha256, source_name, source_format, reads_stored,"
                " reads_rejected, rejected_reasons, tags_seen, status, created_at)"
                " VALUES (1, 'P', 'sha', 'f.csv', 'csv', 0, 0, '{}', 0, 'stored', CURRENT_TIMESTAMP)"
            )
        )
        c.execute(
            text(
                "INSERT INTO item_positions (item_pk, x_m, y_m, z_m, sigma_x_m, sigma_y_m, sigma_z_m, pass_pk,"
                " plugin, passes_fused, misplaced, confidence, updated_at)"
                " VALUES (1, 2, 0.5, 0.5, 0.01, 0.01, 0.01, 1, 'mrl', 1, TRUE, 0.99, CURRENT_TIMESTAMP)"
            )
        )
    upgrade(empty_engine, "0002_slot_probabilities")
    assert current_revision(empty_engine) == "0002_slot_probabilities"
    columns = {c["name"] for c in inspect(empty_engine).get_columns("item_positions")}
    assert {"status", "p_assigned", "most_probable_slot_pk", "slot_probabilities", "status_reason"} <= columns
    estimate_columns = {c["name"] for c in inspect(empty_engine).get_columns("item_estimates")}
    assert {"slot_probabilities", "p_no_slot", "slot_probabilities_source"} <= estimate_columns
    assert "uncertain_rows" in {c["name"] for c in inspect(empty_engine).get_columns("reports")}
    with empty_engine.connect() as c:
        row = c.execute(
            text("SELECT misplaced, confidence, status, slot_probabilities FROM item_positions")
        ).one()
    assert (bool(row[0]), row[1], row[2], row[3]) == (True, 0.99, None, None)


def test_error_models_upgrade_keeps_estimates_and_reads_them_as_the_plugins_word(empty_engine):
    upgrade(empty_engine, "0003_pass_calibration")
    with empty_engine.begin() as c:
        c.execute(text("INSERT INTO sites (id, site_id, updated_at) VALUES (1, 'S', CURRENT_TIMESTAMP)"))
        c.execute(text("INSERT INTO items (id, site_pk, item_id) VALUES (1, 1, 'I')"))
        c.execute(
            text(
                "INSERT INTO passes (id, pass_id, source_sha256, source_name, source_format, reads_stored,"
                " reads_rejected, rejected_reasons, tags_seen, status, created_at)"
                " VALUES (1, 'P', 'sha', 'f.csv', 'csv', 0, 0, '{}', 0, 'stored', CURRENT_TIMESTAMP)"
            )
        )
        c.execute(
            text(
                "INSERT INTO item_estimates (pass_pk, plugin, plugin_version, params_hash, item_pk, x_m, y_m,"
                " z_m, sigma_x_m, sigma_y_m, sigma_z_m, quality, tags_used, created_at)"
                " VALUES (1, 'hologram', '1', 'h', 1, 1, 2, 3, 0.1, 0.2, 0.3, 'fair', 1, CURRENT_TIMESTAMP)"
            )
        )
    upgrade(empty_engine, "0004_pass_error_models")
    assert "pass_error_models" in inspect(empty_engine).get_table_names()
    with empty_engine.connect() as c:
        assert c.execute(text("SELECT count(*) FROM pass_error_models")).scalar_one() == 0
        assert tuple(c.execute(text("SELECT x_m, sigma_z_m FROM item_estimates")).one()) == (1.0, 0.3)
    command.downgrade(alembic_config(empty_engine), "0003_pass_calibration")
    assert "pass_error_models" not in inspect(empty_engine).get_table_names()
    with empty_engine.connect() as c:
        assert c.execute(text("SELECT count(*) FROM item_estimates")).scalar_one() == 1


def test_the_head_read_from_the_revision_files_is_alembics():
    # head_revision reads the files' declarations so that a command's start does not import alembic
    from alembic.script import ScriptDirectory

    assert head_revision() == ScriptDirectory.from_config(alembic_config()).get_current_head()


def test_the_current_revision_read_from_the_table_is_alembics(engine, empty_engine):
    for eng in (engine, empty_engine):
        with eng.connect() as connection:
            assert current_revision(eng) == MigrationContext.configure(connection).get_current_revision()


def test_a_history_that_is_not_one_chain_is_left_to_alembic(tmp_path):
    def revision(name: str, down: str) -> None:
        (tmp_path / f"{name}.py").write_text(f'revision: str = "{name}"\ndown_revision = {down}\n')

    revision("a", "None")
    revision("b", '"a"')
    assert declared_head(tmp_path) == "b"
    revision("c", '"a"')  # a second head
    assert declared_head(tmp_path) is None
    revision("d", '("b", "c")')  # merged
    assert declared_head(tmp_path) == "d"
    (tmp_path / "e.py").write_text('revision = "e"\ndown_revision = compute()\n')
    assert declared_head(tmp_path) is None
