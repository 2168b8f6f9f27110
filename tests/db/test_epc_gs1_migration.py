"""Revision 0006_epc_gs1: the GS1 columns, and the EPCs already stored decoded on the way up."""

from alembic import command
from shelfscan.db.migrate import alembic_config, current_revision, head_revision, upgrade
from sqlalchemy import inspect, text

from tests.db.test_migrations import empty_engine  # noqa: F401  (the fixture)

#: TDS 2.1 worked examples and what they decode to.
STORED = {
    "3074257BF7194E4000001A85": (
        "sgtin-96",
        "urn:epc:id:sgtin:0614141.812345.6789",
        "80614141123458",
        "6789",
    ),
    "3174257BF4499602D2000000": ("sscc-96", "urn:epc:id:sscc:0614141.1234567890", None, None),
    "3374257BF40C0E400000162E": ("grai-96", "urn:epc:id:grai:0614141.12345.5678", None, "5678"),
    "3474257BF4000000000001E2": ("giai-96", "urn:epc:id:giai:0614141.482", None, None),
    # a chip's factory EPC, and one whose header says SGTIN-96 but has 16 bits too many
    "E28011606000020912345678": (None, None, None, None),
    "3000E2009A9040060AF000000372": (None, None, None, None),
}
#: More EPCs than one page of the data migration, so its paging is exercised.
SERIALS = 5_003


def test_upgrade_decodes_the_epcs_already_stored_and_downgrade_drops_the_columns(empty_engine):  # noqa: F811
    upgrade(empty_engine, "0005_orientation_candidates")
    many = [f"3034257BF7194E{0x4000000000 + i:010X}" for i in range(SERIALS)]
    with empty_engine.begin() as c:
        c.execute(text("INSERT INTO epcs (epc) VALUES (:epc)"), [{"epc": e} for e in [*STORED, *many]])
    upgrade(empty_engine)
    assert current_revision(empty_engine) == head_revision()
    command.check(alembic_config(empty_engine))
    with empty_engine.connect() as c:
        rows = {
            r.epc: (r.gs1_scheme, r.epc_uri, r.gtin, r.serial)
            for r in c.execute(text("SELECT epc, gs1_scheme, epc_uri, gtin, serial FROM epcs"))
        }
        per_gtin = c.execute(
            text("SELECT gtin, count(*) FROM epcs WHERE gtin IS NOT NULL GROUP BY gtin ORDER BY gtin")
        ).all()
    assert {e: rows[e] for e in STORED} == STORED
    assert rows[many[-1]] == (
        "sgtin-96",
        f"urn:epc:id:sgtin:0614141.812345.{SERIALS - 1}",
        "80614141123458",
        str(SERIALS - 1),
    )
    assert [tuple(r) for r in per_gtin] == [("80614141123458", SERIALS + 1)]
    indexes = {ix["name"] for ix in inspect(empty_engine).get_indexes("epcs")}
    assert {"ix_epcs_gtin", "ix_epcs_epc_uri", "ix_epcs_gs1_element_string"} <= indexes

    command.downgrade(alembic_config(empty_engine), "0005_orientation_candidates")
    columns = {col["name"] for col in inspect(empty_engine).get_columns("epcs")}
    assert columns == {"id", "epc"}
    with empty_engine.connect() as c:
        assert c.execute(text("SELECT count(*) FROM epcs")).scalar() == len(STORED) + SERIALS
