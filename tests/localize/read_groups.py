"""A read group built from antenna positions and RSSI alone, for the tests of what read power says."""

from __future__ import annotations

import numpy as np
from shelfscan.localize.api import ReadGroup


def power_group(epc: str, port: int, antenna_xyz_m: np.ndarray, rssi_dbm: np.ndarray) -> ReadGroup:
    """Reads of ``epc`` through antenna ``port`` at these positions (n, 3) and powers (n,); the
    phase, boresight and channel carry nothing."""
    rssi = np.asarray(rssi_dbm, dtype=float)
    n = rssi.shape[0]
    z = np.zeros(n)
    return ReadGroup(
        epc=epc,
        antenna_port=port,
        reader_id=None,
        t_s=np.arange(n, dtype=float),
        antenna_xyz_m=np.asarray(antenna_xyz_m, dtype=float),
        boresight_xyz=np.tile([0.0, 1.0, 0.0], (n, 1)),
        phase_rad=z,
        rssi_dbm=rssi,
        frequency_hz=np.full(n, 915e6),
        channel_index=np.zeros(n, dtype=np.int64),
        doppler_hz=z,
    )
