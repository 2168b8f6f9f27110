"""The robot: commanded route, true motion (speed jitter, wobble) and reported odometry (drift, noise).

A route is a table of waypoints of the robot state ``(x_m, y_m, yaw_rad, lift_z_m)`` at commanded
times; the commanded state in between is linear in time (straight drives at constant speed, turns in
place, lift moves). States are sampled on the transform grid (``tf_rate_hz``):

- true motion: the route followed with a jittered clock
  :math:`\\tau(t) = \\int_0^t (1 + \\epsilon(t'))\\,dt'`, :math:`\\epsilon` a unit-variance AR(1)
  process scaled by ``speed_jitter``, plus lateral/vertical wobble of sigma ``wobble_m``;
- odometry: the true displacements rotated by a drifting heading error
  :math:`\\delta\\psi(t) = b\\,t` (:math:`b \\sim N(0, \\sigma_{gyro})`) and scaled by
  :math:`1 + e_s` (:math:`e_s \\sim N(0, \\sigma_{scale})`), integrated from the true start, plus white
  noise. The lift encoder gets the same scale error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter

from shelfscan.sim.config import SimConfig


@dataclass
class Route:
    """Commanded waypoints and which segments the reader is inventorying on."""

    t_s: list[float] = field(default_factory=list)
    state: list[tuple[float, float, float, float]] = field(default_factory=list)
    #: (t_start_s, t_end_s, kind, reading) per segment; kind: horizontal | vertical | turn | wait
    segments: list[tuple[float, float, str, bool]] = field(default_factory=list)

    @classmethod
    def start(cls, x_m: float, y_m: float, yaw_rad: float = 0.0, lift_z_m: float = 0.0) -> Route:
        return cls(t_s=[0.0], state=[(x_m, y_m, yaw_rad, lift_z_m)])

    def _to(
        self, state: tuple[float, float, float, float], duration_s: float, kind: str, reading: bool
    ) -> Route:
        t0 = self.t_s[-1]
        duration_s = max(duration_s, 1e-3)
        self.t_s.append(t0 + duration_s)
        self.state.append(state)
        self.segments.append((t0, t0 + duration_s, kind, reading))
        return self

    def drive_to(self, x_m: float, y_m: float, speed_m_s: float, reading: bool = True) -> Route:
        x, y, yaw, lift = self.state[-1]
        distance = float(np.hypot(x_m - x, y_m - y))
        return self._to((x_m, y_m, yaw, lift), distance / speed_m_s, "horizontal", reading)

    def lift_to(self, z_m: float, speed_m_s: float, reading: bool = True) -> Route:
        x, y, yaw, lift = self.state[-1]
        return self._to((x, y, yaw, z_m), abs(z_m - lift) / speed_m_s, "vertical", reading)

    def turn_to(self, yaw_rad: float, rate_rad_s: float = 0.5, reading: bool = True) -> Route:
        x, y, yaw, lift = self.state[-1]
        return self._to((x, y, yaw_rad, lift), abs(yaw_rad - yaw) / rate_rad_s, "turn", reading)

    def wait(self, duration_s: float, reading: bool = True) -> Route:
        """Stand still for ``duration_s`` (a stop of a stepping stage, reading or not)."""
        return self._to(self.state[-1], duration_s, "wait", reading)

    @property
    def duration_s(self) -> float:
        return self.t_s[-1]


@dataclass(frozen=True)
class Trajectory:
    """Robot states on the transform grid: columns x_m, y_m, yaw_rad (unwrapped), lift_z_m, z_m."""

    t_s: np.ndarray
    commanded: np.ndarray
    true: np.ndarray
    reported: np.ndarray


def _ar1(rng: np.random.Generator, n: int, dt_s: float, tau_s: float) -> np.ndarray:
    """Unit-variance AR(1) noise with correlation time ``tau_s``."""
    a = np.exp(-dt_s / tau_s)
    w = rng.standard_normal(n) * np.sqrt(1.0 - a * a)
    w[0] = rng.standard_normal()
    return lfilter([1.0], [1.0, -a], w)


def commanded_state(route: Route, t_s: np.ndarray) -> np.ndarray:
    """The commanded (x, y, yaw, lift) at times ``t_s``, linear between waypoints."""
    table = np.asarray(route.state, dtype=float)
    times = np.asarray(route.t_s, dtype=float)
    return np.column_stack([np.interp(t_s, times, table[:, k]) for k in range(4)])


def sample_trajectory(route: Route, config: SimConfig, rng: np.random.Generator) -> Trajectory:
    """Commanded, true and reported robot states on the ``tf_rate_hz`` grid covering the route."""
    dt_s = 1.0 / config.tf_rate_hz
    n = int(np.ceil(route.duration_s / dt_s)) + 1
    t_s = np.arange(n) * dt_s
    commanded = commanded_state(route, t_s)
    # every random draw happens whatever the switches, so turning one part off leaves the rest alone
    jitter = _ar1(rng, n, dt_s, 2.0)
    lateral = _ar1(rng, n, dt_s, 0.7)
    vertical = _ar1(rng, n, dt_s, 0.3)
    scale_error = rng.standard_normal() * config.odometry_scale_error
    drift_rate = rng.standard_normal() * config.gyro_drift_rad_s
    white = rng.standard_normal((n, 3)) * config.odometry_noise_m

    if config.motion_error:
        clock = np.concatenate([[0.0], np.cumsum(1.0 + config.speed_jitter * jitter[1:]) * dt_s])
        true = commanded_state(route, clock)
        heading = true[:, 2]
        true[:, 0] += -np.sin(heading) * lateral * config.wobble_m
        true[:, 1] += np.cos(heading) * lateral * config.wobble_m
        z = vertical * config.wobble_m * 0.5
    else:
        true = commanded.copy()
        z = np.zeros(n)
    true = np.column_stack([true, z])

    if config.odometry_error:
        heading_error = drift_rate * t_s
        step = np.diff(true[:, :2], axis=0) * (1.0 + scale_error)
        c, s = np.cos(heading_error[1:]), np.sin(heading_error[1:])
        step = np.column_stack([c * step[:, 0] - s * step[:, 1], s * step[:, 0] + c * step[:, 1]])
        xy = true[0, :2] + np.vstack([[0.0, 0.0], np.cumsum(step, axis=0)]) + white[:, :2]
        yaw = true[:, 2] + heading_error
        lift = true[0, 3] + (true[:, 3] - true[0, 3]) * (1.0 + scale_error) + white[:, 2] * 0.25
        reported = np.column_stack([xy, yaw, lift, np.zeros(n)])
    else:
        reported = true.copy()
        reported[:, 4] = 0.0  # odometry knows nothing of the floor's bumps
    return Trajectory(t_s=t_s, commanded=commanded, true=true, reported=reported)


def interpolate_states(trajectory_t_s: np.ndarray, states: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """States at ``t_s``, linear between grid samples (yaw is unwrapped, so this equals slerp).

    Only the samples from the last one at or before ``min(t_s)`` to the first one at or after
    ``max(t_s)`` go to ``np.interp``: each value depends on its two neighbouring samples alone, so
    the result is the same, and a chunk of a long pass no longer copies the whole track.
    """
    t_s = np.asarray(t_s, dtype=float)
    lo, hi = 0, trajectory_t_s.shape[0]
    if t_s.size:
        lo = max(int(np.searchsorted(trajectory_t_s, t_s.min(), side="right")) - 1, 0)
        hi = min(int(np.searchsorted(trajectory_t_s, t_s.max(), side="left")) + 1, hi)
    grid, window = trajectory_t_s[lo:hi], states[lo:hi]
    return np.column_stack([np.interp(t_s, grid, window[:, k]) for k in range(states.shape[1])])
