"""A simulated pass held in memory: reads as the robot reports them, layout, truth, and transforms."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shelfscan.formats.mcap_pass import Transform, antenna_frame
from shelfscan.passes.table import ReadTable
from shelfscan.sim.config import SimConfig
from shelfscan.sim.motion import Trajectory
from shelfscan.sim.reader import Offsets
from shelfscan.sim.rig import BASE_FRAME, LIFT_FRAME, RobotRig
from shelfscan.sim.rotation import yaw_quaternion
from shelfscan.sim.scene import Scene

MAP_FRAME = "map"


@dataclass
class SimulatedPass:
    """One simulated pass.

    ``reads`` holds antenna positions and boresights as the robot *reports* them (odometry, the same
    as pass.csv and as ingesting pass.mcap resolves them); the true ones are in
    ``true_antenna_xyz_m``. ``layout`` is exactly layout.json, ``truth`` exactly truth.json.
    ``tag_index`` maps each read to a row of ``scene`` arrays. Times in ``trajectory`` are relative
    to ``t0_s``; those in ``reads`` and ``truth`` absolute (s since the epoch).
    """

    preset: str
    seed: int
    pass_id: str
    reads: ReadTable
    layout: dict
    truth: dict
    config: SimConfig
    scene: Scene
    trajectory: Trajectory
    offsets: Offsets
    tag_index: np.ndarray
    true_antenna_xyz_m: np.ndarray
    t0_s: float

    @property
    def rig(self) -> RobotRig:
        return self.scene.rig

    @property
    def n_reads(self) -> int:
        return int(self.reads["t_s"].shape[0])

    def static_transforms(self) -> list[Transform]:
        """``base_link`` (or ``lift``) -> ``rfid_ant_<port>`` for every antenna, for /tf_static."""
        return [
            Transform(
                self.t0_s,
                m.parent,
                antenna_frame(m.port),
                tuple(float(v) for v in m.offset_m),
                m.rotation_xyzw(),
            )
            for m in self.rig.mounts
        ]

    def dynamic_transforms(self) -> list[list[Transform]]:
        """One batch per tf sample: map -> base_link from odometry, and base_link -> lift if any."""
        t_s = self.t0_s + self.trajectory.t_s
        reported = self.trajectory.reported
        q = yaw_quaternion(reported[:, 2])
        batches = []
        lift_xy = self.rig.lift_xy_m
        for i in range(t_s.shape[0]):
            batch = [
                Transform(
                    float(t_s[i]),
                    MAP_FRAME,
                    BASE_FRAME,
                    (float(reported[i, 0]), float(reported[i, 1]), float(reported[i, 4])),
                    tuple(float(v) for v in q[i]),
                )
            ]
            if lift_xy is not None:
                batch.append(
                    Transform(
                        float(t_s[i]),
                        BASE_FRAME,
                        LIFT_FRAME,
                        (float(lift_xy[0]), float(lift_xy[1]), float(reported[i, 3])),
                    )
                )
            batches.append(batch)
        return batches
