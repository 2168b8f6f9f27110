"""End to end: collect from the fake reader, ingest with the robot's poses, localize, find the tags.

The fake reader's phase and RSSI come from the scene's geometry; the poses MCAP is the robot's own
recording of the same sweep, on the same clock as the reads' FirstSeenTimestampUTC. Nothing here
knows the tag positions except the scene and the final comparison.
"""

from __future__ import annotations

import json
import math
import signal
from pathlib import Path

import pytest
from fakereader.scene import ETSI_HOP_TABLE_KHZ, Scene
from fakereader.server import FakeReader
from llrp_helpers import invoke, start_collect

TOLERANCE_M = 0.02  # noiseless but 12-bit phase: the recovered error is ~1e-5 m


def _core_commands() -> set[str]:
    import click
    from shelfscan.cli.main import cli

    # the names the group offers, whether it has loaded their modules yet or not
    return set(cli.list_commands(click.Context(cli)))


@pytest.mark.skipif(
    not {"ingest", "localize", "tags"} <= _core_commands(),
    reason="needs the core's ingest, localize and tags commands",
)
def test_collect_ingest_localize_recovers_the_tags(tmp_path: Path) -> None:
    # An ETSI reader: four channels, 2 s on each. (With FCC hopping, 50 channels at 0.4 s, every
    # per-channel phase profile is too short for MRL; that is the localizer's limit, not ours.)
    scene = Scene(hop_table_khz=list(ETSI_HOP_TABLE_KHZ), dwell_s=2.0)
    reads_mcap, poses_mcap = tmp_path / "reads.mcap", tmp_path / "robot.mcap"
    expected_reads = len(scene.all_reads())

    with FakeReader(scene, speedup=4) as reader:
        proc = start_collect(reader.address, reads_mcap, "--antennas", "1,2", "--pass-id", "P-E2E-LLRP")
        try:
            # Stop once the whole sweep has been streamed (bounded wait), as the robot would at the aisle end.
            assert reader.wait_for(lambda r: r.scene_done and len(r.sent_reads) == expected_reads, timeout=60)
            proc.send_signal(signal.SIGTERM)
            stdout, stderr = proc.communicate(timeout=30)
        finally:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert json.loads(stdout)["reads"] == expected_reads

    scene.write_poses(poses_mcap)
    db = ["--db", f"sqlite:///{tmp_path / 'shelfscan.db'}"]

    # The core's commands run in this process through the same main() (saves three interpreter starts).
    ingested = invoke(*db, "ingest", str(reads_mcap), "--poses", str(poses_mcap))
    assert ingested.code == 0, ingested.stderr
    ingest_summary = json.loads(ingested.stdout)
    assert ingest_summary["pass_id"] == "P-E2E-LLRP"
    assert ingest_summary["reads_stored"] == expected_reads
    assert ingest_summary["reads_rejected"] == 0

    localized = invoke(*db, "localize", "P-E2E-LLRP", "--plugin", "mrl")
    assert localized.code == 0, localized.stderr
    assert json.loads(localized.stdout)["status"] == "succeeded"

    listed = invoke(*db, "tags", "--pass-id", "P-E2E-LLRP", "--plugin", "mrl", "--format", "json")
    assert listed.code == 0, listed.stderr
    found = {row["epc"].upper(): row["position_m"] for row in json.loads(listed.stdout)}
    errors_m = {}
    for tag in scene.tags:
        assert tag.epc_hex in found, f"{tag.epc_hex} not located; got {sorted(found)}"
        errors_m[tag.epc_hex] = math.dist(found[tag.epc_hex], tag.position_m)
    assert max(errors_m.values()) < TOLERANCE_M, errors_m
