"""A small, exactly known inventory written straight to the database, so the API's answers can be
checked against numbers worked out by hand."""

from __future__ import annotations

from datetime import UTC, datetime

import shelfscan.models  # noqa: F401
from shelfscan.config import Settings
from shelfscan.coverage.service import store_pass_coverage
from shelfscan.db.engine import create, session_scope
from shelfscan.epcs.models import Epc
from shelfscan.estimates.models import ItemEstimate, TagEstimate
from shelfscan.inventory.positions import refresh_positions
from shelfscan.passes.block_store import write_rows
from shelfscan.passes.models import Pass
from shelfscan.sites.models import Item, Site, Slot, Tag

T0 = datetime(2026, 12, 13, 2, 0, tzinfo=UTC)


def seed(db_url: str, prefix: str = "S") -> dict[str, str]:
    """Slots ``{p}-A`` [0,1]^3 and ``{p}-B`` [1,2]x[0,1]x[0,1]; items:

    - ``{p}-IN``: box in A, seen at (0.5, 0.5, 0.5) from y = -1 (the aisle) -> not misplaced,
      approach normal -y.
    - ``{p}-OUT``: assigned A, seen at (1.5, 0.5, 0.5) in B, sigma 0.02 -> misplaced by 0.5 m.
    - ``{p}-EDGE``: assigned A, seen 0.06 m outside it with sigma 0.05 -> within margin + 2 sigma.
    - ``{p}-GONE``: assigned B, not read by the pass, which covered B (the antenna at (0.5, -1,
      0.5), no boresight, is 1.8 m from B's centre): unread after one pass, not yet missing.
    - EPC ``{p}FFFF`` read by the pass but not in the layout (unexpected), located at (3, 0.5, 0.5).
    """
    engine = create(db_url)
    with session_scope(engine) as s:
        site = Site(site_id=f"{prefix}-site")
        s.add(site)
        s.flush()
        a = Slot(
            site_pk=site.id,
            slot_id=f"{prefix}-A",
            min_x_m=0,
            min_y_m=0,
            min_z_m=0,
            max_x_m=1,
            max_y_m=1,
            max_z_m=1,
        )
        b = Slot(
            site_pk=site.id,
            slot_id=f"{prefix}-B",
            min_x_m=1,
            min_y_m=0,
            min_z_m=0,
            max_x_m=2,
            max_y_m=1,
            max_z_m=1,
        )
        s.add_all([a, b])
        s.flush()
        items = {
            "IN": Item(
                site_pk=site.id, item_id=f"{prefix}-IN", slot_pk=a.id, dim_x_m=0.3, dim_y_m=0.2, dim_z_m=0.2
            ),
            "OUT": Item(site_pk=site.id, item_id=f"{prefix}-OUT", slot_pk=a.id),
            "EDGE": Item(site_pk=site.id, item_id=f"{prefix}-EDGE", slot_pk=a.id),
            "GONE": Item(site_pk=site.id, item_id=f"{prefix}-GONE", slot_pk=b.id),
        }
        s.add_all(items.values())
        s.flush()
        for key, item in items.items():
            s.add(Tag(epc=f"{prefix}E{key}".upper(), item_pk=item.id))
        p = Pass(
            pass_id=f"{prefix}-P1",
            source_sha256=(prefix * 64)[:64],
            source_name="seed.csv",
            source_format="csv",
            started_at=T0,
        )
        s.add(p)
        s.flush()
        # the pass read the tags of the items it located (IN, OUT, EDGE) and the unknown EPC
        read = [Epc(epc=f"{prefix}E{key}".upper()) for key in ("IN", "OUT", "EDGE")]
        epc_x = Epc(epc=f"{prefix}FFFF".upper())
        s.add_all([*read, epc_x])
        s.flush()
        write_rows(
            s.connection(),
            p.id,
            [
                dict(
                    epc_pk=epc.id,
                    seq=seq,
                    t_s=T0.timestamp(),
                    antenna_port=1,
                    phase_rad=1.0,
                    rssi_dbm=-60,
                    frequency_hz=915000000,
                    antenna_x_m=0.5,
                    antenna_y_m=-1.0,
                    antenna_z_m=0.5,
                )
                for seq, epc in enumerate((*read, epc_x))
            ],
        )
        common = dict(
            pass_pk=p.id, plugin="mrl", plugin_version="1", params_hash="h", quality="good", observed_at=T0
        )
        for key, xyz, sigma in (
            ("IN", (0.5, 0.5, 0.5), 0.02),
            ("OUT", (1.5, 0.5, 0.5), 0.02),
            ("EDGE", (1.06, 0.5, 0.5), 0.05),
        ):
            s.add(
                ItemEstimate(
                    item_pk=items[key].id,
                    x_m=xyz[0],
                    y_m=xyz[1],
                    z_m=xyz[2],
                    sigma_x_m=sigma,
                    sigma_y_m=sigma,
                    sigma_z_m=sigma,
                    **common,
                )
            )
        s.add(
            TagEstimate(
                epc=epc_x.epc,
                x_m=3.0,
                y_m=0.5,
                z_m=0.5,
                sigma_x_m=0.1,
                sigma_y_m=0.1,
                sigma_z_m=0.1,
                **common,
            )
        )
        s.flush()
        refresh_positions(s, pass_pk=p.id)
        # as the localize flow does after the estimates
        store_pass_coverage(s, p.id, Settings())
    engine.dispose()
    return {k: v.item_id for k, v in items.items()} | {
        "A": f"{prefix}-A",
        "B": f"{prefix}-B",
        "pass": f"{prefix}-P1",
        "unexpected": f"{prefix}FFFF".upper(),
    }
