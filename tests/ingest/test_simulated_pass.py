"""Ingesting a simulated pass's MCAP reproduces the simulator's own antenna geometry.

The simulator resolves antenna poses from its robot rig in its own code (shelfscan.sim.rig) and
writes only the raw transforms to the MCAP; ingestion must compose and interpolate them back to
the same positions and boresights (to the 4-byte floats ``reads`` stores).
"""

from __future__ import annotations

import numpy as np
from shelfscan.ingest.pipeline import ingest_file
from shelfscan.passes.reads import load_reads
from shelfscan.sim.run import simulate
from shelfscan.sim.writer import write_mcap


def test_simulated_mcap_round_trips_the_simulators_geometry(engine, tmp_path):
    sim = simulate("aisle", 1)
    result = ingest_file(engine, write_mcap(sim, tmp_path / "pass.mcap"))
    assert (result.pass_id, result.reads_rejected) == (sim.pass_id, 0)
    got = load_reads(engine, result.pass_pk)
    want = sim.reads
    order = np.lexsort((want["t_s"], want["antenna_port"], want["epc"].astype(str)))
    assert len(got["t_s"]) == len(order) > 1000
    np.testing.assert_array_equal(got["epc"], want["epc"][order])
    np.testing.assert_allclose(got["t_s"], want["t_s"][order], rtol=0, atol=1e-6)
    for name in ("antenna_x_m", "antenna_y_m", "antenna_z_m", "boresight_x", "boresight_y", "boresight_z"):
        np.testing.assert_allclose(got[name], want[name][order], rtol=0, atol=1e-5, err_msg=name)


def test_a_warehouse_slice_written_in_bulk_ingests_every_read(engine, tmp_path):
    # both faces of two aisles driven out and back, generated in two processes, written in bulk:
    # every read comes back with the values the simulator gave it
    sim = simulate("warehouse", 2, workers=2, n_aisles=2, n_bays=4)
    result = ingest_file(engine, write_mcap(sim, tmp_path / "pass.mcap"))
    assert (result.pass_id, result.reads_rejected) == (sim.pass_id, 0)
    got = load_reads(engine, result.pass_pk)
    want = sim.reads
    order = np.lexsort((want["t_s"], want["antenna_port"], want["epc"].astype(str)))
    assert len(got["t_s"]) == sim.n_reads > 10_000
    np.testing.assert_array_equal(got["epc"], want["epc"][order])
    for name in ("antenna_port", "channel_index", "phase_rad", "rssi_dbm", "frequency_hz"):
        np.testing.assert_allclose(got[name], want[name][order], rtol=1e-7, atol=0, err_msg=name)
