"""A stored pass at a glance, from its raw reads: where the antennas went, and how often each tag
was read. Both are empty once retention pruned the reads. Both stream the pass's blocks
(:func:`~shelfscan.passes.reads.iter_reads`), so a pass of 10^7 reads costs one scan and little memory."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from shelfscan.passes.models import Pass
from shelfscan.passes.reads import epc_names, iter_reads


def antenna_track(session: Session, stored: Pass, max_points: int = 2000) -> dict[int, np.ndarray]:
    """Per antenna port, ``(n, 4)`` rows ``t_s, x_m, y_m, z_m`` of its position in ``map`` at
    reads, in time order: every ``k``-th read of the pass (by file order), ``k`` chosen so that
    about ``max_points`` rows come back."""
    step = max(1, math.ceil((stored.reads_stored or 0) / max_points))
    parts = []
    for raw, _ in iter_reads(session.connection(), stored.id):
        keep = raw["seq"] % step == 0
        parts.append(
            np.column_stack(
                [
                    raw[name][keep]
                    for name in ("antenna_port", "t_s", "antenna_x_m", "antenna_y_m", "antenna_z_m")
                ]
            ).astype(float)
        )
    if not parts:
        return {}
    table = np.concatenate(parts)
    out = {}
    for port in np.unique(table[:, 0]).astype(int).tolist():
        mine = table[table[:, 0] == port, 1:]
        out[port] = mine[np.argsort(mine[:, 0], kind="stable")]
    return out


def reads_per_tag(session: Session, stored: Pass) -> list[dict[str, Any]]:
    """``{"epc", "reads", "antennas", "rssi_dbm_max"}`` per EPC the pass read, most read first."""
    reads: dict[int, int] = {}
    ports: dict[int, set[int]] = {}
    rssi_max: dict[int, float] = {}
    for raw, _ in iter_reads(session.connection(), stored.id):
        epc_pk = raw["epc_pk"]
        distinct, inverse, counts = np.unique(epc_pk, return_inverse=True, return_counts=True)
        peak = np.full(len(distinct), -np.inf)
        np.maximum.at(peak, inverse, raw["rssi_dbm"])
        pairs = np.unique(np.column_stack([epc_pk, raw["antenna_port"]]), axis=0)
        for pk, n, p in zip(distinct.tolist(), counts.tolist(), peak.tolist(), strict=True):
            reads[pk] = reads.get(pk, 0) + n
            rssi_max[pk] = max(rssi_max.get(pk, -math.inf), p)
        for pk, port in pairs.tolist():
            ports.setdefault(pk, set()).add(port)
    if not reads:
        return []
    names = epc_names(session.connection(), sorted(reads))
    out = [
        {
            "epc": names[pk],
            "reads": n,
            "antennas": len(ports[pk]),
            "rssi_dbm_max": round(float(rssi_max[pk]), 1),
        }
        for pk, n in reads.items()
    ]
    out.sort(key=lambda r: (-r["reads"], r["epc"]))
    return out
