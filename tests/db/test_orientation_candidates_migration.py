"""Revision 0005_orientation_candidates: a database with estimates and positions upgrades, keeps them, and
round-trips candidates; downgrade drops only the new columns."""

import json

from alembic import command
from shelfscan.db.migrate import alembic_config, current_revision, upgrade
from sqlalchemy import inspect, text

from tests.db.test_migrations import empty_engine  # noqa: F401  (the fixture)

CANDIDATES = [
    {"quaternion_xyzw": [0.0, 0.0, 0.0, 1.0], "yaw_rad": 0.0, "up_axis": "+z", "probability": 0.7},
    {
        "quaternion_xyzw": [0.7071068, 0.0, 0.0, 0.7071068],
        "yaw_rad": 0.0,
        "up_axis": "-y",
        "probability": 0.3,
    },
]


def _seed_0003(engine) -> None:
    with engine.begin() as c:
        c.execute(text("INSERT INTO sites (id, site_id, updated_at) VALUES (1, 'S', CURRENT_TIMESTAMP)"))
        c.execute(text("INSERT INTO items (id, site_pk, item_id) VALUES (1, 1, 'BOX-1')"))
        c.execute(
            text(
                "INSERT INTO passes (id, pass_id, source_sha256, source_name, source_format, reads_stored,"
                " reads_rejected, rejected_reasons, tags_seen, status, created_at)"
                " VALUES (1, 'P', 'sha', 'f.csv', 'csv', 0, 0, '{}', 0, 'stored', CURRENT_TIMESTAMP)"
            )
        )
        c.execute(
            text(
                "INSERT INTO item_estimates (id, pass_pk, plugin, plugin_version, params_hash, item_pk, x_m, y_m,"
                " z_m, sigma_x_m, sigma_y_m, sigma_z_m, qx, qy, qz, qw, yaw_rad, up_axis, quality, tags_used,"
                " created_at) VALUES (1, 1, '3dloc', '0.1.0', 'h', 1, 1, 2, 0.8, 0.01, 0.02, 0.01, 0, 0, 0, 1,"
                " 0, '+z', 'good', 12, CURRENT_TIMESTAMP)"
            )
        )
        c.execute(
            text(
                "INSERT INTO item_positions (item_pk, x_m, y_m, z_m, sigma_x_m, sigma_y_m, sigma_z_m, qx, qy, qz,"
                " qw, yaw_rad, up_axis, pass_pk, plugin, passes_fused, misplaced, updated_at)"
                " VALUES (1, 1, 2, 0.8, 0.01, 0.02, 0.01, 0, 0, 0, 1, 0, '+z', 1, '3dloc', 1, FALSE,"
                " CURRENT_TIMESTAMP)"
            )
        )


def test_upgrade_keeps_estimates_and_positions_with_no_candidates(empty_engine):  # noqa: F811
    upgrade(empty_engine, "0004_pass_error_models")
    _seed_0003(empty_engine)
    upgrade(empty_engine, "0005_orientation_candidates")
    assert current_revision(empty_engine) == "0005_orientation_candidates"
    for table in ("item_estimates", "item_positions"):
        assert "orientation_candidates" in {c["name"] for c in inspect(empty_engine).get_columns(table)}
    with empty_engine.connect() as c:
        est = c.execute(text("SELECT x_m, qw, up_axis, orientation_candidates FROM item_estimates")).one()
        pos = c.execute(text("SELECT x_m, qw, up_axis, orientation_candidates FROM item_positions")).one()
    # rows from before the revision had no posterior: null, orientation untouched
    assert tuple(est) == (1.0, 1.0, "+z", None)
    assert tuple(pos) == (1.0, 1.0, "+z", None)

    with empty_engine.begin() as c:
        c.execute(
            text(
                "UPDATE item_positions SET qx = NULL, qy = NULL, qz = NULL, qw = NULL, orientation_candidates = :c"
            ),
            {"c": json.dumps(CANDIDATES)},
        )
    with empty_engine.connect() as c:
        stored = c.execute(text("SELECT orientation_candidates FROM item_positions")).scalar_one()
    stored = json.loads(stored) if isinstance(stored, str) else stored
    assert stored == CANDIDATES

    command.downgrade(alembic_config(empty_engine), "0004_pass_error_models")
    for table in ("item_estimates", "item_positions"):
        assert "orientation_candidates" not in {c["name"] for c in inspect(empty_engine).get_columns(table)}
    with empty_engine.connect() as c:
        assert c.execute(text("SELECT x_m, up_axis FROM item_estimates")).one() == (1.0, "+z")
