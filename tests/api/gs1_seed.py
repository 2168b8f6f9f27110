"""An inventory whose tags carry GS1 EPCs (TDS 2.1's worked examples), imported through the layout
import (so the EPCs are interned and decoded as in production) and located by hand-written estimates."""

from __future__ import annotations

from datetime import UTC, datetime

import shelfscan.models  # noqa: F401
from shelfscan.db.engine import create, session_scope
from shelfscan.epcs.service import intern_epcs
from shelfscan.estimates.models import ItemEstimate, TagEstimate
from shelfscan.inventory.positions import refresh_positions
from shelfscan.passes.models import Pass
from shelfscan.sites.models import Item
from shelfscan.sites.service import import_layout

T0 = datetime(2026, 12, 14, 2, 0, tzinfo=UTC)
#: The product all shirts are units of (TDS 2.1 section 14.5.1's SGTIN-96 example).
GTIN = "80614141123458"
SHIRT_URI = "urn:epc:id:sgtin:0614141.812345.6789"
EPCS = {
    "SHIRT-1": "3074257BF7194E4000001A85",  # urn:epc:id:sgtin:0614141.812345.6789
    "SHIRT-2": "3074257BF7194E4000001A86",  # ... serial 6790
    "SHIRT-3": "3074257BF7194E4000001A87",  # ... serial 6791, never located
    "PALLET-1": "3174257BF4499602D2000000",  # urn:epc:id:sscc:0614141.1234567890
    "CRATE-1": "3374257BF40C0E400000162E",  # urn:epc:id:grai:0614141.12345.5678
    "PUMP-1": "3474257BF4000000000001E2",  # urn:epc:id:giai:0614141.482
    "CHIP-1": "E28011606000020912345678",  # a chip's factory EPC: no GS1 identity
}
#: The site's GLN (GS1 General Specifications' example company prefix 0614141) and slot G-A's SGLN.
SITE_GLN = "0614141000005"
SLOT_A_SGLN = "urn:epc:id:sgln:0614141.00001.A"
#: A GS1 EPC outside the layout that a pass located (a shirt of the same product, serial 9999).
STRAY = "3074257BF7194E400000270F"


def seed_gs1(db_url: str) -> dict[str, str]:
    """Slot ``G-A`` [0,1]^3 (with an SGLN) holds every item, ``G-B`` beside it (no GS1 location)
    none; all but SHIRT-3 were located inside G-A, but PUMP-1 in G-B (misplaced)."""
    engine = create(db_url)
    import_layout(
        engine,
        {
            "site_id": "G",
            "gln": SITE_GLN,
            "slots": [
                {"slot_id": "G-A", "min_m": [0, 0, 0], "max_m": [1, 1, 1], "gln": SLOT_A_SGLN},
                {"slot_id": "G-B", "min_m": [1, 0, 0], "max_m": [2, 1, 1]},
            ],
            "items": [
                {"item_id": item_id, "slot_id": "G-A", "tags": [{"epc": epc}]}
                for item_id, epc in EPCS.items()
            ],
        },
        source_name="gs1-layout.json",
    )
    with session_scope(engine) as s:
        p = Pass(
            pass_id="G-P1", source_sha256="g" * 64, source_name="g.csv", source_format="csv", started_at=T0
        )
        s.add(p)
        s.flush()
        intern_epcs(s.connection(), [STRAY])
        common = dict(
            pass_pk=p.id, plugin="mrl", plugin_version="1", params_hash="h", quality="good", observed_at=T0
        )
        items = {i.item_id: i for i in s.query(Item)}
        for n, item_id in enumerate(i for i in EPCS if i != "SHIRT-3"):
            x = 1.5 if item_id == "PUMP-1" else 0.1 + 0.1 * n
            s.add(
                ItemEstimate(
                    item_pk=items[item_id].id,
                    x_m=x,
                    y_m=0.5,
                    z_m=0.5,
                    sigma_x_m=0.02,
                    sigma_y_m=0.02,
                    sigma_z_m=0.02,
                    **common,
                )
            )
        s.add(
            TagEstimate(
                epc=STRAY, x_m=3.0, y_m=0.5, z_m=0.5, sigma_x_m=0.1, sigma_y_m=0.1, sigma_z_m=0.1, **common
            )
        )
        s.flush()
        refresh_positions(s, pass_pk=p.id)
    engine.dispose()
    return {"pass": "G-P1", "slot": "G-A"}
