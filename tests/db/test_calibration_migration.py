"""Revision 0003_pass_calibration: upgrades an empty database, matches the models, downgrades."""

from alembic import command
from shelfscan.db.engine import create
from shelfscan.db.migrate import alembic_config, current_revision, head_revision, upgrade
from sqlalchemy import inspect


def test_empty_database_upgrades_to_head_and_matches_the_models(db_url):
    engine = create(db_url)
    try:
        assert current_revision(engine) == head_revision()
        tables = set(inspect(engine).get_table_names())
        assert {"pass_calibrations", "surfaces"} <= tables
        command.check(alembic_config(engine))  # raises if the models and the schema differ
        command.downgrade(alembic_config(engine), "0002_slot_probabilities")
        assert not {"pass_calibrations", "surfaces"} & set(inspect(engine).get_table_names())
        upgrade(engine)
        assert current_revision(engine) == head_revision()
        fks = inspect(engine).get_foreign_keys("pass_calibrations")
        assert [fk["name"] for fk in fks] == ["fk_pass_calibrations_pass_pk_passes"]
    finally:
        engine.dispose()
