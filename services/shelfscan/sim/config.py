"""What a simulation run may vary: physics switches and the numbers behind them.

Every preset starts from :class:`SimConfig` defaults and sets its own values; ``simulate(preset,
seed, **overrides)`` then replaces fields by name. An unknown override name is an
:class:`~shelfscan.errors.InputError` that lists the valid ones, so a typo in a benchmark fails
instead of silently running the default.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields
from typing import Any

from shelfscan.errors import InputError


@dataclass
class SimConfig:
    """Switches and magnitudes of the simulated physics (see docs/simulator.md for sources)."""

    # --- physics switches: each part of the model can be turned off on its own ---
    phase_noise: bool = True  #: Gaussian phase noise growing as the signal weakens
    quantization: bool = True  #: 12-bit phase, 0.5 dB RSSI steps
    pi_ambiguity: bool = False  #: reader reports theta or theta + pi
    multipath: bool = True  #: image sources and scatterers (a preset may have none)
    polarization: bool = True  #: 2*psi phase of a linear tag under a CP antenna
    antenna_pattern: bool = True  #: reader antenna gain pattern (else isotropic at peak gain)
    tag_pattern: bool = True  #: half-wave dipole pattern of the tag (else isotropic)
    box_loss: bool = True  #: extra loss when the line of sight crosses the item
    reader_offsets: bool = True  #: per-antenna cable delay and per-channel jitter
    tag_offsets: bool = True  #: per-tag phase offset and its per-channel wobble
    motion_error: bool = True  #: true motion departs from the commanded route
    odometry_error: bool = True  #: reported odometry departs from the true motion
    rssi_noise: bool = True  #: Gaussian RSSI noise

    # --- measurement ---
    noise_rad: float = 0.1  #: phase noise sigma at strong signal (MRL Sec. 2.2)
    noise_knee_dbm: float = -70.0  #: RSSI at which the noise variance has doubled
    rssi_noise_db: float = 0.75
    pi_flip_prob: float = 0.5  #: chance per inventory round that the report is theta + pi
    phase_steps: int = 4096  #: ImpinjRFPhaseAngle resolution
    rssi_step_db: float = 0.5

    # --- reader and link budget (Impinj R420 class) ---
    tx_power_dbm: float = 30.0
    cable_loss_db: float = 1.0
    antenna_gain_dbi: float = 8.5  #: Laird S9028PCL, 8.5 dBic (MRL Sec. 4.1)
    beamwidth_deg: float = 70.0  #: half-power beamwidth
    front_to_back_db: float = 20.0
    tag_sensitivity_dbm: float = -18.0
    reader_sensitivity_dbm: float = -84.0
    backscatter_loss_db: float = 18.0  #: modulation and tag losses on the way back
    box_loss_db: float = 6.0  #: one way, through a filled cardboard box
    read_rate_hz: float = 400.0  #: singulations per second shared by the powered tags
    antenna_dwell_s: float = 0.2  #: time on one antenna before switching (one inventory round)
    frequency_plan: str = "fixed"  #: fixed | china | fcc | etsi
    fixed_frequency_hz: float = 920.625e6
    channel_dwell_s: float | None = None  #: None: the plan's default
    cable_delay_ns: tuple[float, float] = (20.0, 40.0)  #: range of per-antenna cable delays
    channel_jitter_rad: float = 0.3  #: per (antenna, channel) reader phase jitter
    tag_wobble_rad: float = 0.05  #: per (tag, channel) wobble of the tag's own offset

    # --- multipath magnitudes ---
    floor_gamma: float = -0.4  #: concrete floor reflection coefficient (amplitude)
    metal_gamma: float = -0.9  #: metal shelf back
    wall_gamma: float = -0.5
    scatterer_rho_m: float = 0.1  #: effective scattering length sqrt(RCS / 4 pi) of an upright
    tag_rcs_m2: float = 0.0  #: radar cross-section of a neighbouring tag as a scatterer (0: not modelled)

    # --- robot ---
    speed_m_s: float = 0.1
    lift_speed_m_s: float = 0.15
    speed_jitter: float = 0.03  #: relative sigma of the true speed
    wobble_m: float = 0.005  #: sigma of lateral and vertical wobble of the true path
    odometry_scale_error: float = 0.003  #: sigma of the relative distance error of calibrated wheel odometry
    gyro_drift_rad_s: float = 2e-4  #: sigma of the heading drift rate
    odometry_noise_m: float = 0.002  #: white noise on the reported position
    tf_rate_hz: float = 50.0
    #: aisle / warehouse: where the drive along each aisle turns back or stops, map x (m); None:
    #: 1.5 m past the last bay (a shorter value leaves the far bays unvisited)
    track_end_x_m: float | None = None
    #: the random stream of the reader's own phase offsets (cable delays, constants, per-channel
    #: jitter); None: the pass's seed. Passes of different seeds with one ``reader_seed`` are
    #: successive nights of one reader, whose calibration carries over from pass to pass.
    reader_seed: int | None = None
    #: the random stream of the scene (racks, items, their tags and each tag's own phase offsets,
    #: which items are misplaced); None: the pass's seed. Passes of different seeds with one
    #: ``scene_seed`` are successive nights over the same shelves: the robot's motion, the reads
    #: and their noise are each pass's own.
    scene_seed: int | None = None
    #: whole days after the simulator's epoch the pass starts: later nights of one scene
    start_day: int = 0

    # --- scene sizes (each preset reads the ones it uses) ---
    n_tags: int | None = None
    n_boxes: int | None = None
    n_bays: int | None = None
    n_levels: int | None = None
    n_aisles: int | None = None
    items_per_slot: int | None = None
    box_fraction: float | None = None
    n_misplaced: int | None = None
    #: aisle / warehouse: single-tag items, besides the misplaced ones, that stand in their
    #: assigned slot until ``moved_from_day`` and in another slot from that day on (drawn from a
    #: stream of their own: with 0 the scene does not change). Nights of one ``scene_seed``
    #: before that day see them in place, later nights moved: what a night's report must catch.
    n_moved: int = 0
    moved_from_day: int = 1
    array_spacing_m: float = 0.09
    tags_per_array: int = 4
    experiment: int | None = None  #: adarf: which AdaRF test experiment, 1-6 (None: from the seed)
    lab_wall_y_m: float | None = None  #: adarf: the wall behind the tags, y from the track (None: calibrated)
    lab_floor_z_m: float | None = None  #: adarf: the floor's z, the track at z = 0 (None: calibrated)
    lab_side_wall_x_m: float | str | None = (
        None  #: adarf: a wall across the track at this x ("none", None: calibrated)
    )
    lab_phase_centre_x_m: float | None = (
        None  #: adarf: phase centre minus reported antenna x (None: calibrated)
    )
    lab_phase_centre_y_m: float | None = (
        None  #: adarf: phase centre minus reported antenna y (None: calibrated)
    )

    extra: dict[str, Any] = field(default_factory=dict)


def parse_override(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` as given to ``--set``: ``true``/``false``, an int, a float, else the text."""
    if "=" not in text:
        raise InputError(f"--set {text!r}: expected KEY=VALUE")
    key, raw = text.split("=", 1)
    low = raw.strip().lower()
    if low in ("true", "false"):
        return key.strip(), low == "true"
    for cast in (int, float):
        try:
            return key.strip(), cast(raw)
        except ValueError:
            pass
    return key.strip(), raw


def config_fields() -> list[str]:
    return sorted(f.name for f in fields(SimConfig) if f.name != "extra")


def apply_overrides(config: SimConfig, overrides: dict[str, Any]) -> SimConfig:
    """A copy of ``config`` with ``overrides`` applied; unknown names are an InputError.

    ``noiseless=True`` is a shorthand that turns off every random departure from the ideal
    free-space model (noise, quantisation, pi ambiguity, motion and odometry error) but keeps the
    deterministic offsets, so tests can compare phases with ``4*pi*d/lambda + offsets``.
    """
    overrides = dict(overrides)
    out = dataclasses.replace(config)
    if overrides.pop("noiseless", False):
        for name in (
            "phase_noise",
            "quantization",
            "pi_ambiguity",
            "motion_error",
            "odometry_error",
            "rssi_noise",
        ):
            setattr(out, name, False)
    valid = set(config_fields())
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise InputError(
            f"unknown simulator override(s) {', '.join(unknown)}; "
            f"valid: noiseless, {', '.join(sorted(valid))}"
        )
    for name, value in overrides.items():
        setattr(out, name, value)
    if out.noise_rad < 0:
        raise InputError(f"override noise_rad {out.noise_rad} must be >= 0")
    if out.speed_m_s <= 0:
        raise InputError(f"override speed_m_s {out.speed_m_s} must be > 0")
    if out.read_rate_hz <= 0:
        raise InputError(f"override read_rate_hz {out.read_rate_hz} must be > 0")
    for name, unit in (("start_day", " of days"), ("n_moved", ""), ("moved_from_day", "")):
        value = getattr(out, name)
        if isinstance(value, bool) or float(value) != int(value) or value < 0:
            raise InputError(f"override {name} {value} must be a whole number{unit} >= 0")
    for name in ("n_tags", "n_boxes", "n_bays", "n_levels", "n_aisles", "items_per_slot"):
        value = getattr(out, name)
        if value is not None and int(value) < 1:
            raise InputError(f"override {name} {value} must be >= 1")
    return out
