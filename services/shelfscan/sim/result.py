"""A simulated pass held in memory: reads as the robot reports them, layout, truth, and transforms."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shelfscan.formats.mcap_pass import Transform, TransformSeries, antenna_frame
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

    def dynamic_transform_series(self) -> list[TransformSeries]:
        """For every tf sample: map -> base_link from odometry, and base_link -> lift if any."""
        reported = self.trajectory.reported
        n = reported.shape[0]
        series = [
            TransformSeries(
                MAP_FRAME,
                BASE_FRAME,
                np.column_stack([reported[:, 0], reported[:, 1], reported[:, 4]]),
                yaw_quaternion(reported[:, 2]),
            )
        ]
        lift_xy = self.rig.lift_xy_m
        if lift_xy is not None:
            series.append(
                TransformSeries(
                    BASE_FRAME,
                    LIFT_FRAME,
                    np.column_stack(
                        [np.full(n, float(lift_xy[0])), np.full(n, float(lift_xy[1])), reported[:, 3]]
                    ),
                    np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
                )
            )
        return series
