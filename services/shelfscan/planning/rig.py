"""The ``rig.json`` schema (formats.md section 6): the robot's antennas, reader, frequency plan, speed
and route, as ``shelfscan plan`` takes them.

Every problem is reported as ``<file>: <json path>: <what is wrong>``, the way ``layout.json`` is
(``shelfscan.sites.layout``). Every radio number has a default: the simulator's own
(:class:`shelfscan.sim.SimConfig`, an Impinj R420-class reader with Laird S9028PCL antennas and
tags of -18 dBm sensitivity; docs/simulator.md gives their sources), so that a plan and a simulated
pass of the same rig model the same reader.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from shelfscan.errors import InputError
from shelfscan.sim.config import SimConfig
from shelfscan.sites.layout import first_error, json_object

_SIM = SimConfig()
FrequencyPlanName = Literal["fixed", "fcc", "etsi", "china", "china-8"]


class _Model(BaseModel):
    # readers ignore unknown fields (formats.md: writers may add fields)
    model_config = ConfigDict(extra="ignore", frozen=True)


def _finite(values: tuple[float, ...]) -> tuple[float, ...]:
    for value in values:
        if not math.isfinite(value):
            raise ValueError(f"must be finite numbers, got {value}")
    return values


class AntennaSpec(_Model):
    """One reader antenna on the robot, in ``base_link`` (``x`` forward, ``y`` left, ``z`` up from the floor)."""

    port: int = Field(ge=1)
    offset_m: tuple[float, float, float]
    boresight: tuple[float, float, float]
    gain_dbi: float = _SIM.antenna_gain_dbi
    beamwidth_deg: float = Field(default=_SIM.beamwidth_deg, gt=0.0, le=360.0)
    front_to_back_db: float = Field(default=_SIM.front_to_back_db, ge=0.0)

    @field_validator("offset_m")
    @classmethod
    def _offset(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        return _finite(value)  # type: ignore[return-value]

    @field_validator("boresight")
    @classmethod
    def _unit(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        _finite(value)
        norm = math.sqrt(sum(v * v for v in value))
        if norm < 1e-9:
            raise ValueError("must not be the zero vector")
        return tuple(v / norm for v in value)  # type: ignore[return-value]


class ReaderSpec(_Model):
    read_rate_hz: float = Field(default=_SIM.read_rate_hz, gt=0.0)
    antenna_dwell_s: float = Field(default=_SIM.antenna_dwell_s, gt=0.0)
    tx_power_dbm: float = _SIM.tx_power_dbm
    cable_loss_db: float = Field(default=_SIM.cable_loss_db, ge=0.0)
    reader_sensitivity_dbm: float = _SIM.reader_sensitivity_dbm
    backscatter_loss_db: float = Field(default=_SIM.backscatter_loss_db, ge=0.0)
    noise_rad: float = Field(default=_SIM.noise_rad, gt=0.0)
    noise_knee_dbm: float = _SIM.noise_knee_dbm
    #: the reader reports theta or theta + pi, drawn per inventory round (Impinj's phase report)
    pi_ambiguity: bool = _SIM.pi_ambiguity


class FrequencyPlanSpec(_Model):
    plan: FrequencyPlanName = "fixed"
    #: time on one channel before hopping (default: the plan's, 0.4 s for FCC)
    channel_dwell_s: float | None = Field(default=None, gt=0.0)
    fixed_frequency_hz: float = Field(default=_SIM.fixed_frequency_hz, gt=0.0)


class TagSpec(_Model):
    sensitivity_dbm: float = _SIM.tag_sensitivity_dbm


class LegSpec(_Model):
    """One straight drive with the reader on, in ``map``; the robot faces ``end_m`` from ``start_m``."""

    start_m: tuple[float, float]
    end_m: tuple[float, float]
    #: the slots this leg passes (their ``aisle_id`` in layout.json); None: every slot of the site
    aisle_id: str | None = None

    @model_validator(mode="after")
    def _length(self) -> LegSpec:
        _finite((*self.start_m, *self.end_m))
        if math.dist(self.start_m, self.end_m) < 1e-3:
            raise ValueError("start_m and end_m must be at least 1 mm apart")
        return self


class RobotSpec(_Model):
    speed_m_s: float = Field(gt=0.0)


class RigSpec(_Model):
    rig_id: str | None = None
    antennas: list[AntennaSpec] = Field(min_length=1)
    reader: ReaderSpec = ReaderSpec()
    frequency_plan: FrequencyPlanSpec = FrequencyPlanSpec()
    tags: TagSpec = TagSpec()
    robot: RobotSpec
    route: list[LegSpec] = Field(min_length=1)


def _cross_check(rig: RigSpec) -> list[tuple[str, str]]:
    problems = []
    seen: dict[int, int] = {}
    for i, antenna in enumerate(rig.antennas):
        if antenna.port in seen:
            problems.append(
                (
                    f"antennas[{i}].port",
                    f"duplicate antenna port {antenna.port} (also antennas[{seen[antenna.port]}])",
                )
            )
        seen.setdefault(antenna.port, i)
    return problems


def parse_rig(source: Path | dict[str, Any], *, source_name: str = "rig.json") -> RigSpec:
    """A validated rig from a file or a decoded JSON object.

    Raises InputError ``<source_name>: <json path>: <problem>`` for the first problem found.
    """
    data = json_object(source, source_name)
    try:
        rig = RigSpec.model_validate(data)
    except ValidationError as exc:
        path, message = first_error(exc)
        raise InputError(f"{source_name}: {path}: {message}") from exc
    problems = _cross_check(rig)
    if problems:
        path, message = problems[0]
        raise InputError(f"{source_name}: {path}: {message}")
    return rig
