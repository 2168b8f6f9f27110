"""Boxes whose 3dloc estimates carry orientation candidates, stored through the estimates service as a
localize run stores them, for the fetch answer's orientation fields."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import shelfscan.models  # noqa: F401
from scipy.spatial.transform import Rotation
from shelfscan.db.engine import create, session_scope
from shelfscan.epcs.models import Epc
from shelfscan.estimates.service import replace_results
from shelfscan.inventory.positions import refresh_positions
from shelfscan.localize.api import ItemEstimate, Orientation, OrientationCandidate
from shelfscan.passes.block_store import write_rows
from shelfscan.passes.models import Pass
from shelfscan.sites.models import Item, Site, Tag

T0 = datetime(2026, 12, 14, 2, 0, tzinfo=UTC)


def orientation(up_axis: str, rotation: Rotation) -> Orientation:
    q = rotation.as_quat()
    return Orientation(q if q[3] >= 0 else -q, float(rotation.as_euler("zyx")[0]), up_axis)


UPRIGHT = orientation("+z", Rotation.identity())
#: lying on its +y face, no yaw: its faces are still the map axes
ON_SIDE = orientation("-y", Rotation.from_euler("x", 90, degrees=True))
#: lying on its +x face, turned 35 degrees: its face toward the aisle looks elsewhere
TURNED = orientation(
    "-x", Rotation.from_euler("z", 35, degrees=True) * Rotation.from_euler("y", 90, degrees=True)
)


def seed(db_url: str, prefix: str = "OR") -> dict[str, str]:
    """Three boxes read from y = -1 (the aisle):

    - ``{p}-SURE``: upright with P 0.99 (orientation given, its candidates listed).
    - ``{p}-AMBIG``: upright 0.6 or turned 0.4: no orientation, no approach face (they disagree).
    - ``{p}-SIDE``: upright 0.55 or on its side 0.45: no orientation; both put the same face
      normal (-y) toward the aisle, so the approach normal stays.
    """
    engine = create(db_url)
    with session_scope(engine) as s:
        site = Site(site_id=f"{prefix}-site")
        s.add(site)
        s.flush()
        keys = ("SURE", "AMBIG", "SIDE")
        items = {
            k: Item(site_pk=site.id, item_id=f"{prefix}-{k}", dim_x_m=0.45, dim_y_m=0.4, dim_z_m=0.3)
            for k in keys
        }
        s.add_all(items.values())
        s.flush()
        p = Pass(
            pass_id=f"{prefix}-P1",
            source_sha256=(prefix * 64)[:64],
            source_name="seed.csv",
            source_format="csv",
            started_at=T0,
        )
        s.add(p)
        s.flush()
        for seq, (k, item) in enumerate(items.items()):
            epc = Epc(epc=f"{prefix}E{k}".upper())
            s.add_all([epc, Tag(epc=epc.epc, item_pk=item.id)])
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
                        frequency_hz=921e6,
                        antenna_x_m=float(seq),
                        antenna_y_m=-1.0,
                        antenna_z_m=0.5,
                    )
                ],
            )
        estimates = []
        for k, x_m, best, cands in (
            ("SURE", 0.0, UPRIGHT, [(UPRIGHT, 0.99), (ON_SIDE, 0.01)]),
            ("AMBIG", 1.0, None, [(UPRIGHT, 0.6), (TURNED, 0.4)]),
            ("SIDE", 2.0, None, [(UPRIGHT, 0.55), (ON_SIDE, 0.45)]),
        ):
            estimates.append(
                ItemEstimate(
                    items[k].item_id,
                    np.array([x_m, 0.5, 0.5]),
                    np.full(3, 0.02),
                    "good",
                    best,
                    orientation_candidates=tuple(OrientationCandidate(o, pr) for o, pr in cands),
                )
            )
        replace_results(
            s,
            pass_pk=p.id,
            plugin="3dloc",
            plugin_version="0.1.0",
            params_hash="h",
            tags=[],
            items=estimates,
            item_observed_at={e.item_id: T0 for e in estimates},
        )
        s.flush()
        refresh_positions(s, pass_pk=p.id)
    engine.dispose()
    return {k: v.item_id for k, v in items.items()}
