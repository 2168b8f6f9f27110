"""The flow "calibrate a stored pass": load the reader's prior, calibrate, store, log what jumped.

Called by the flow that localizes a stored pass, once per pass, before any plugin runs.
"""

from __future__ import annotations

import logging
from dataclasses import replace

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from shelfscan.calibration.service import last_good_calibration, store_calibration
from shelfscan.localize.api import PassCalibration, PassData
from shelfscan.localize.calibration import CalibrationParams, calibrate
from shelfscan.localize.track_correction import corrected_pass

log = logging.getLogger("shelfscan.calibration")


def calibrate_stored_pass(
    engine: Engine, pass_pk: int, data: PassData, params: CalibrationParams | None = None
) -> PassData:
    """``data`` with its ``calibration`` set (estimated with the robot's last good one as prior,
    stored) and its antennas moved by the calibration's track correction, if it made one.

    Every warning (an antenna whose offsets jumped since the prior) is also logged.
    """
    with Session(engine) as session:
        prior = last_good_calibration(session, data.robot_id, before_pass_pk=pass_pk)
    cal: PassCalibration = calibrate(data, prior=prior, params=params)
    with Session(engine) as session, session.begin():
        store_calibration(session, pass_pk=pass_pk, robot_id=data.robot_id, cal=cal)
    for warning in cal.warnings:
        log.warning(
            "calibration: %s",
            warning,
            extra={
                "pass_id": data.pass_id,
                "robot_id": data.robot_id,
                "prior_pass_id": prior and prior.pass_id,
            },
        )
    # the localizers see the track as the calibration corrected it
    return corrected_pass(replace(data, calibration=cal))
