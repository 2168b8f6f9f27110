"""Rows as the first release (revision 0001) wrote them, inserted through the database's own schema.

The tables are reflected rather than taken from today's models, and only 0001's columns are
given: that is what an old server still running during an upgrade writes, so inserting these into
a database at head also checks the upgrade rule (every column added later is nullable or has a
server default).
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from shelfscan.passes.block_store import write_rows
from sqlalchemy import Engine, MetaData, func, select

T0 = datetime(2026, 10, 1, 2, 0, tzinfo=UTC)
READS_PER_PASS = 40


def tables(engine: Engine) -> MetaData:
    meta = MetaData()
    meta.reflect(engine)
    return meta


def seed(engine: Engine, *, passes: dict[str, datetime] | None = None) -> dict[str, int]:
    """A site, two slots, two items with one tag each, and passes with reads and estimates.

    ``passes`` maps pass id -> start time (default: one pass at ``T0``). Returns the primary keys.
    """
    passes = passes or {"P-OLD": T0}
    m = tables(engine).tables
    keys: dict[str, int] = {}
    with engine.begin() as c:
        keys["site"] = c.execute(
            m["sites"].insert().values(site_id="demo", updated_at=T0)
        ).inserted_primary_key[0]
        for n, slot_id in enumerate(["A01-B01-L1", "A01-B02-L1"]):
            keys[slot_id] = c.execute(
                m["slots"]
                .insert()
                .values(
                    site_pk=keys["site"],
                    slot_id=slot_id,
                    aisle_id="A01",
                    min_x_m=float(n),
                    min_y_m=0.6,
                    min_z_m=0.2,
                    max_x_m=n + 1.0,
                    max_y_m=1.1,
                    max_z_m=0.6,
                )
            ).inserted_primary_key[0]
        for n, (item_id, epc, slot_id) in enumerate(
            [
                ("ITEM-1", "E200000000000000000000A1", "A01-B01-L1"),
                ("ITEM-2", "E200000000000000000000A2", "A01-B02-L1"),
            ]
        ):
            item_pk = c.execute(
                m["items"]
                .insert()
                .values(
                    site_pk=keys["site"],
                    item_id=item_id,
                    sku=f"SKU-{n}",
                    slot_pk=keys[slot_id],
                    dim_x_m=0.3,
                    dim_y_m=0.2,
                    dim_z_m=0.1,
                )
            ).inserted_primary_key[0]
            keys[item_id] = item_pk
            c.execute(
                m["tags"]
                .insert()
                .values(epc=epc, item_pk=item_pk, offset_x_m=0.0, offset_y_m=0.0, offset_z_m=0.0)
            )
            keys[epc] = c.execute(m["epcs"].insert().values(epc=epc)).inserted_primary_key[0]
        for k, (pass_id, started_at) in enumerate(passes.items()):
            pass_pk = c.execute(
                m["passes"]
                .insert()
                .values(
                    pass_id=pass_id,
                    robot_id="R1",
                    site_id="demo",
                    route_id="A01",
                    started_at=started_at,
                    ended_at=started_at + timedelta(minutes=5),
                    source_sha256=f"{k:064x}",
                    source_name=f"{pass_id}.csv",
                    source_format="csv",
                    reads_stored=READS_PER_PASS,
                    reads_rejected=0,
                    rejected_reasons={},
                    tags_seen=2,
                    status="stored",
                    created_at=started_at,
                )
            ).inserted_primary_key[0]
            keys[pass_id] = pass_pk
            rows = [
                {
                    "pass_pk": pass_pk,
                    "epc_pk": keys["E200000000000000000000A1" if i % 2 else "E200000000000000000000A2"],
                    "seq": i,
                    "t_s": started_at.timestamp() + 0.1 * i,
                    "antenna_port": 1,
                    "phase_rad": 0.01 * i,
                    "rssi_dbm": -60.0,
                    "frequency_hz": 920_625_000,
                    "antenna_x_m": 0.05 * i,
                    "antenna_y_m": 0.0,
                    "antenna_z_m": 0.8,
                }
                for i in range(READS_PER_PASS)
            ]
            if "reads" in m:  # a database before 0010: a row per read, as the first release wrote them
                c.execute(m["reads"].insert(), rows)
            else:
                write_rows(c, pass_pk, rows)
            job_pk = c.execute(
                m["jobs"]
                .insert()
                .values(
                    kind="localize",
                    pass_pk=pass_pk,
                    plugin="mrl",
                    params={},
                    state="succeeded",
                    attempts=1,
                    max_attempts=3,
                    run_after=started_at,
                    created_at=started_at,
                    result={"items_located": 2},
                )
            ).inserted_primary_key[0]
            for item_id in ("ITEM-1", "ITEM-2"):
                c.execute(
                    m["item_estimates"]
                    .insert()
                    .values(
                        pass_pk=pass_pk,
                        job_pk=job_pk,
                        plugin="mrl",
                        plugin_version="1.0.0",
                        params_hash="0" * 64,
                        item_pk=keys[item_id],
                        x_m=0.5,
                        y_m=0.8,
                        z_m=0.4,
                        sigma_x_m=0.02,
                        sigma_y_m=0.02,
                        sigma_z_m=0.03,
                        quality="good",
                        tags_used=1,
                        observed_at=started_at,
                        created_at=started_at,
                    )
                )
    return keys


def counts(engine: Engine) -> dict[str, int]:
    """Row count of every table the first release had (``reads``: the stored reads, in whichever layout)."""
    m = tables(engine).tables
    names = ["sites", "slots", "items", "tags", "epcs", "passes", "jobs", "item_estimates"]
    with engine.connect() as c:
        out = {name: c.scalar(select(func.count()).select_from(m[name])) for name in names}
    out["reads"] = reads_of(engine)
    return out


def reads_of(engine: Engine, pass_pk: int | None = None) -> int:
    """Reads stored (of one pass, or all): rows of ``reads`` before 0010, ``n_reads`` of ``read_blocks`` since."""
    m = tables(engine).tables
    if "reads" in m:
        table, total = m["reads"], func.count()
    else:
        table = m["read_blocks"]
        total = func.coalesce(func.sum(table.c.n_reads), 0)
    query = select(total).select_from(table)
    if pass_pk is not None:
        query = query.where(table.c.pass_pk == pass_pk)
    with engine.connect() as c:
        return int(c.scalar(query))


def rows_of_blocks(connection, pass_pk: int) -> list[dict]:
    """The reads of a pass at head as the row-per-read layout held them (NULL for unknown)."""
    from shelfscan.passes.reads import iter_reads

    out = []
    for raw, readers in iter_reads(connection, pass_pk):
        for i in range(len(raw["seq"])):
            row = {
                "pass_pk": pass_pk,
                "epc_pk": int(raw["epc_pk"][i]),
                "seq": int(raw["seq"][i]),
                "t_s": float(raw["t_s"][i]),
                "antenna_port": int(raw["antenna_port"][i]),
                "phase_rad": float(raw["phase_rad"][i]),
                "rssi_dbm": float(raw["rssi_dbm"][i]),
                "frequency_hz": int(raw["frequency_hz"][i]),
                "antenna_x_m": float(raw["antenna_x_m"][i]),
                "antenna_y_m": float(raw["antenna_y_m"][i]),
                "antenna_z_m": float(raw["antenna_z_m"][i]),
            }
            for name in ("boresight_x", "boresight_y", "boresight_z", "doppler_hz"):
                v = float(raw[name][i])
                row[name] = None if v != v else v
            channel = int(raw["channel_index"][i])
            row["channel_index"] = None if channel < 0 else channel
            code = int(raw["reader_code"][i])
            row["reader_id"] = None if code < 0 else readers[code]
            out.append(row)
    return out
