"""Revision 0010_compact_reads: rows of ``reads`` move into ``read_blocks`` and back, every value kept.

The data is big enough to page: 45,000 reads over two passes and 1,600 EPCs (the upgrade pages
20,000 rows, the downgrade 1,000 blocks), with every optional field both present and NULL, two
readers and none, equal timestamps, and on SQLite full double precision in the floats.
"""

from __future__ import annotations

import numpy as np
from alembic import command
from shelfscan.db.engine import session_scope
from shelfscan.db.migrate import alembic_config, current_revision, head_revision, upgrade
from shelfscan.passes.models import ReadBlock
from shelfscan.passes.reads import load_reads
from sqlalchemy import func, select, text

from tests.db.test_migrations import empty_engine  # noqa: F401  (the fixture)
from tests.deploy._deploy_seed import rows_of_blocks

BEFORE = "0009_sharded_jobs"
COLUMNS = (
    "pass_pk",
    "epc_pk",
    "seq",
    "t_s",
    "antenna_port",
    "phase_rad",
    "rssi_dbm",
    "frequency_hz",
    "antenna_x_m",
    "antenna_y_m",
    "antenna_z_m",
    "boresight_x",
    "boresight_y",
    "boresight_z",
    "channel_index",
    "doppler_hz",
    "reader_id",
)


def _rows(pass_pk: int, n: int, n_epcs: int, seed: int, *, optional: bool) -> list[dict]:
    rng = np.random.default_rng(seed)
    t = 1_765_584_000.0 + np.sort(rng.uniform(0, 600, n))
    t[10:20] = t[10]  # equal timestamps: seq keeps them apart
    rows = []
    for i in range(n):
        known = optional and i % 3 != 0
        rows.append(
            {
                "pass_pk": pass_pk,
                "epc_pk": int(rng.integers(1, n_epcs + 1)),
                "seq": i,
                "t_s": float(t[i]),
                "antenna_port": int(rng.integers(1, 5)),
                "phase_rad": float(rng.uniform(0, 2 * np.pi)),
                "rssi_dbm": float(rng.uniform(-80, -40)),
                "frequency_hz": int(902_750_000 + 500_000 * rng.integers(0, 50)),
                "antenna_x_m": float(0.4 * (t[i] - t[0]) + rng.normal(0, 0.01)),
                "antenna_y_m": float(rng.normal(0.25, 0.01)),
                "antenna_z_m": float(rng.choice([0.5, 1.2])),
                "boresight_x": float(rng.normal(0, 1e-3)) if known else None,
                "boresight_y": 1.0 if known else None,
                "boresight_z": -0.0 if known else None,
                "channel_index": int(rng.integers(1, 51)) if known else None,
                "doppler_hz": float(rng.normal(0, 3)) if known and i % 2 else None,
                "reader_id": (["R1", "R2"][i % 2] if i % 5 else None) if optional else None,
            }
        )
    return rows


def _seed(engine) -> None:  # type: ignore[no-untyped-def]
    with engine.begin() as c:
        for pk in (1, 2):
            c.execute(
                text(
                    "INSERT INTO passes (id, pass_id, source_sha256, source_name, source_format, reads_stored, "
                    "reads_rejected, rejected_reasons, tags_seen, status, created_at) VALUES "
                    "(:id, :pid, :sha, 'p.csv', 'csv', 0, 0, '{}', 0, 'stored', '2026-12-01 00:00:00')"
                ),
                {"id": pk, "pid": f"P{pk}", "sha": f"{pk:064d}"},
            )
        c.execute(
            text("INSERT INTO epcs (id, epc) VALUES (:id, :epc)"),
            [{"id": k, "epc": f"E2{k:022X}"} for k in range(1, 1601)],
        )
        rows = _rows(1, 30_000, 1_600, 1, optional=True) + _rows(2, 15_000, 40, 2, optional=False)
        c.execute(
            text(f"INSERT INTO reads ({', '.join(COLUMNS)}) VALUES ({', '.join(':' + n for n in COLUMNS)})"),
            rows,
        )


#: REAL columns, read back as their exact double (PostgreSQL sends a float4 as its shortest decimal otherwise).
REAL_COLUMNS = {
    "phase_rad",
    "rssi_dbm",
    "antenna_x_m",
    "antenna_y_m",
    "antenna_z_m",
    "boresight_x",
    "boresight_y",
    "boresight_z",
    "doppler_hz",
}


def _reads(engine) -> list[dict]:  # type: ignore[no-untyped-def]
    exact = [f"CAST({c} AS DOUBLE PRECISION) AS {c}" if c in REAL_COLUMNS else c for c in COLUMNS]
    with engine.connect() as c:
        rows = c.execute(text(f"SELECT {', '.join(exact)} FROM reads ORDER BY pass_pk, seq")).mappings()
        return [dict(r) for r in rows]


def test_upgrade_moves_every_read_and_downgrade_restores_the_rows(empty_engine):  # noqa: F811
    upgrade(empty_engine, BEFORE)
    _seed(empty_engine)
    before = _reads(empty_engine)

    upgrade(empty_engine)
    assert current_revision(empty_engine) == head_revision()
    command.check(alembic_config(empty_engine))
    with empty_engine.connect() as c:
        after = rows_of_blocks(c, 1) + rows_of_blocks(c, 2)
        blocks = c.execute(select(func.count()).select_from(ReadBlock)).scalar()
        per_pass = dict(
            c.execute(
                select(ReadBlock.pass_pk, func.sum(ReadBlock.n_reads)).group_by(ReadBlock.pass_pk)
            ).all()
        )
    assert per_pass == {1: 30_000, 2: 15_000}
    assert blocks < 0.2 * len(before)  # blocks, not a row per read
    assert sorted(after, key=lambda r: (r["pass_pk"], r["seq"])) == before

    # the loader orders equal timestamps by seq, as the row table did
    table = load_reads(empty_engine, 1)
    assert table["t_s"].size == 30_000 and table["reader_id"].tolist().count(None) == 6_000

    command.downgrade(alembic_config(empty_engine), BEFORE)
    assert _reads(empty_engine) == before
    # the delete trigger points at the restored table again
    with empty_engine.begin() as c:
        c.execute(text("DELETE FROM passes WHERE id = 2"))
    assert {r["pass_pk"] for r in _reads(empty_engine)} == {1}


def test_deleting_a_pass_deletes_its_blocks(empty_engine):  # noqa: F811
    upgrade(empty_engine, BEFORE)
    _seed(empty_engine)
    upgrade(empty_engine)
    with session_scope(empty_engine) as s:
        s.execute(text("DELETE FROM passes WHERE id = 1"))
    with empty_engine.connect() as c:
        left = dict(c.execute(select(ReadBlock.pass_pk, func.count()).group_by(ReadBlock.pass_pk)).all())
    assert list(left) == [2]
