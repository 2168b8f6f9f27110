"""A stored pass at a glance, from its raw reads: where the antennas went, and how often each tag
was read. Both are empty once retention pruned the reads."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from shelfscan.epcs.models import Epc
from shelfscan.passes.models import Pass, Read


def antenna_track(session: Session, stored: Pass, max_points: int = 2000) -> dict[int, np.ndarray]:
    """Per antenna port, ``(n, 4)`` rows ``t_s, x_m, y_m, z_m`` of its position in ``map`` at
    reads, in time order: every ``k``-th read of the pass (by file order), ``k`` chosen so that
    about ``max_points`` rows come back, so a pass of 10^7 reads costs one scan and little memory."""
    step = max(1, math.ceil((stored.reads_stored or 0) / max_points))
    rows = session.execute(
        select(Read.antenna_port, Read.t_s, Read.antenna_x_m, Read.antenna_y_m, Read.antenna_z_m).where(
            Read.pass_pk == stored.id, Read.seq % step == 0
        )
    ).all()
    if not rows:
        return {}
    table = np.array(rows, dtype=float)
    out = {}
    for port in np.unique(table[:, 0]).astype(int).tolist():
        mine = table[table[:, 0] == port, 1:]
        out[port] = mine[np.argsort(mine[:, 0], kind="stable")]
    return out


def reads_per_tag(session: Session, stored: Pass) -> list[dict[str, Any]]:
    """``{"epc", "reads", "antennas", "rssi_dbm_max"}`` per EPC the pass read, most read first."""
    rows = session.execute(
        select(
            Epc.epc,
            func.count().label("reads"),
            func.count(func.distinct(Read.antenna_port)).label("antennas"),
            func.max(Read.rssi_dbm).label("rssi_dbm_max"),
        )
        .select_from(Read)
        .join(Epc, Epc.id == Read.epc_pk)
        .where(Read.pass_pk == stored.id)
        .group_by(Epc.epc)
    ).all()
    out = [
        {"epc": epc, "reads": n, "antennas": antennas, "rssi_dbm_max": round(float(rssi), 1)}
        for epc, n, antennas, rssi in rows
    ]
    out.sort(key=lambda r: (-r["reads"], r["epc"]))
    return out
