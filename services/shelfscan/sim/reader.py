"""The reader: inventory rounds, antenna switching, which tags answer, and what each read reports.

Time is cut into inventory rounds of ``antenna_dwell_s`` on one antenna at a time (ports in turn)
and on the channel the frequency plan is dwelling on. In each round the tags whose forward
(reader -> tag) power on the direct path reaches ``tag_sensitivity_dbm`` are *powered*; the round
holds :math:`N \\sim \\mathrm{Poisson}(R\\,T)` singulations (``read_rate_hz`` R, dwell T), each of a
powered tag drawn uniformly, at a uniform time in the round. Each read is then evaluated exactly at
its own time, antenna pose and frequency with the full channel (multipath included); a read whose
exact forward power falls below the tag threshold, or whose RSSI is below the reader's
sensitivity, is lost (the slot stays empty).

Reported values (formats.md section 1):

.. math::

    \\theta = \\left(-\\arg h^2 + \\theta_R(p, c) + \\theta_T(k, c) + n + \\pi b\\right) \\bmod 2\\pi

with :math:`h` the one-way channel (:mod:`shelfscan.sim.propagation`) so that for the direct path
:math:`-\\arg h^2 = 4\\pi d/\\lambda + 2\\psi`; reader offset
:math:`\\theta_R(p, c) = 4\\pi f_c \\tau_p + \\phi_p + j_{p,c}` (cable delay both ways, a constant
and per-channel jitter); tag offset :math:`\\theta_T(k, c) = \\phi_k + w_{k,c}`; noise
:math:`n \\sim N(0, \\sigma^2)` with
:math:`\\sigma = \\sigma_0 \\sqrt{1 + 10^{(P_{knee} - P_{rx})/10}}` (the variance of a phase estimate
grows as 1/SNR); :math:`b \\in \\{0, 1\\}` the pi ambiguity, drawn once per (round, tag). Phase is
quantised to 4096 steps, RSSI :math:`P_{rx} = P_{tx} - 2L_c - L_{bs} + 20\\log_{10}|h|^2` to 0.5 dB.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from shelfscan.sim.config import SimConfig
from shelfscan.sim.frequency import channel_table_hz, default_dwell_s, hop_sequence
from shelfscan.sim.motion import Trajectory, interpolate_states
from shelfscan.sim.patterns import DIPOLE_PEAK_GAIN
from shelfscan.sim.propagation import PatternSwitches, Rig, TagRows, one_way_channel
from shelfscan.sim.scene import Scene

C_M_S = 299_792_458.0
_FACE_STRIDE = 1.0e6  # sort key = face_id * stride + x_m; sites are far smaller than this
BLOCKS_PER_CHUNK = 400


@dataclass(frozen=True)
class Offsets:
    """The hidden phase offsets of one simulated pass."""

    ports: np.ndarray
    channels_hz: np.ndarray
    cable_delay_s: np.ndarray  #: (ports,)
    reader_phase_rad: np.ndarray  #: (ports, channels): theta_R(p, c), not wrapped
    tag_phase_rad: np.ndarray  #: (tags, channels): theta_T(k, c), not wrapped


@dataclass
class RawReads:
    """Simulated reads before they become a ReadTable; ``tag`` indexes the scene's tags."""

    t_s: np.ndarray
    tag: np.ndarray
    antenna_port: np.ndarray
    channel: np.ndarray  #: 0-based index into the hop table
    frequency_hz: np.ndarray
    phase_rad: np.ndarray
    rssi_dbm: np.ndarray
    reported_xyz_m: np.ndarray
    reported_boresight: np.ndarray
    true_xyz_m: np.ndarray


def draw_offsets(scene: Scene, config: SimConfig, rng: np.random.Generator) -> Offsets:
    ports = np.array(sorted(m.port for m in scene.rig.mounts), dtype=np.int64)
    channels_hz = channel_table_hz(config.frequency_plan, config.fixed_frequency_hz)
    lo, hi = config.cable_delay_ns
    cable_delay_s = rng.uniform(lo, hi, ports.shape[0]) * 1e-9
    constant = rng.uniform(0.0, 2.0 * np.pi, ports.shape[0])
    jitter = rng.standard_normal((ports.shape[0], channels_hz.shape[0])) * config.channel_jitter_rad
    tag_constant = rng.uniform(0.0, 2.0 * np.pi, scene.n_tags)
    wobble = rng.standard_normal((scene.n_tags, channels_hz.shape[0])) * config.tag_wobble_rad
    if config.scene_seed is not None:
        # the tags' own offsets are the scene's: the same draws in the same order from its stream
        stream = np.random.default_rng([int(config.scene_seed), 3])
        stream.uniform(lo, hi, ports.shape[0])
        stream.uniform(0.0, 2.0 * np.pi, ports.shape[0])
        stream.standard_normal((ports.shape[0], channels_hz.shape[0]))
        tag_constant = stream.uniform(0.0, 2.0 * np.pi, scene.n_tags)
        wobble = stream.standard_normal((scene.n_tags, channels_hz.shape[0])) * config.tag_wobble_rad
    if config.reader_seed is not None:
        # the same draws in the same order from the reader's own stream; the tags' draws above
        # stay those of the pass, so a pass without reader_seed is unchanged
        own = np.random.default_rng([int(config.reader_seed), 3])
        cable_delay_s = own.uniform(lo, hi, ports.shape[0]) * 1e-9
        constant = own.uniform(0.0, 2.0 * np.pi, ports.shape[0])
        jitter = own.standard_normal((ports.shape[0], channels_hz.shape[0])) * config.channel_jitter_rad
    if config.reader_offsets:
        reader = 4.0 * np.pi * channels_hz[None, :] * cable_delay_s[:, None] + constant[:, None] + jitter
    else:
        reader = np.zeros((ports.shape[0], channels_hz.shape[0]))
    tag = (
        tag_constant[:, None] + wobble
        if config.tag_offsets
        else np.zeros((scene.n_tags, channels_hz.shape[0]))
    )
    return Offsets(ports, channels_hz, cable_delay_s, reader, tag)


def _switches(config: SimConfig) -> PatternSwitches:
    return PatternSwitches(
        antenna_pattern=config.antenna_pattern,
        tag_pattern=config.tag_pattern,
        polarization=config.polarization,
        box_loss=config.box_loss,
        peak_gain_dbi=config.antenna_gain_dbi,
        beamwidth_deg=config.beamwidth_deg,
        front_to_back_db=config.front_to_back_db,
        box_loss_db=config.box_loss_db,
    )


def _tag_rows(scene: Scene, tag: np.ndarray, multipath: bool) -> TagRows:
    """The scene's per-tag geometry for each row; without multipath the reflectors are left out."""
    n = tag.shape[0]
    if multipath:
        planes = (scene.plane_point_m[tag], scene.plane_normal[tag], scene.plane_gamma[tag])
        lines = (scene.line_xy_m[tag], scene.line_z_m[tag], scene.line_rho_m[tag])
    else:
        planes = (np.empty((n, 0, 3)), np.empty((n, 0, 3)), np.empty((n, 0)))
        lines = (np.empty((n, 0, 2)), np.empty((n, 0, 2)), np.empty((n, 0)))
    return TagRows(
        xyz_m=scene.tag_xyz_m[tag],
        dipole=scene.dipole[tag],
        face_normal=scene.face_normal[tag],
        back_point=scene.back_point_m[tag],
        back_normal=scene.back_normal[tag],
        plane_point=planes[0],
        plane_normal=planes[1],
        plane_gamma=planes[2],
        line_xy_m=lines[0],
        line_z_m=lines[1],
        line_rho_m=lines[2],
    )


def _within_reach(
    config: SimConfig,
    antenna_xyz_m: np.ndarray,
    boresight: np.ndarray,
    tag_xyz_m: np.ndarray,
    wavelength_m: np.ndarray,
) -> np.ndarray:
    """Cheap necessary condition for being powered: free space, best tag alignment, no box."""
    diff = tag_xyz_m - antenna_xyz_m
    d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    cos_theta = np.einsum("ij,ij->i", diff, boresight) / np.maximum(d, 1e-9)
    theta_deg = np.degrees(np.arccos(np.clip(cos_theta, -1.0, 1.0)))
    pattern_db = np.minimum(12.0 * (theta_deg / config.beamwidth_deg) ** 2, config.front_to_back_db)
    if not config.antenna_pattern:
        pattern_db = 0.0
    margin_db = (
        config.tx_power_dbm
        - config.cable_loss_db
        + config.antenna_gain_dbi
        + 10.0 * np.log10(DIPOLE_PEAK_GAIN)
        - 3.0
        - config.tag_sensitivity_dbm
    )
    return 20.0 * np.log10(4.0 * np.pi * np.maximum(d, 1e-9) / wavelength_m) + pattern_db <= margin_db


def max_range_m(config: SimConfig, frequency_hz: float) -> float:
    """Free-space distance at which a tag on boresight, best aligned, is just powered."""
    margin_db = (
        config.tx_power_dbm
        - config.cable_loss_db
        + config.antenna_gain_dbi
        + 10.0 * np.log10(DIPOLE_PEAK_GAIN)
        - 3.0
        - config.tag_sensitivity_dbm
    )
    wavelength_m = C_M_S / frequency_hz
    return float(wavelength_m / (4.0 * np.pi) * 10.0 ** (margin_db / 20.0))


def _rounds(scene: Scene, config: SimConfig, duration_s: float, rng: np.random.Generator):
    """Start time, port and 0-based channel of every inventory round inside a reading segment."""
    dwell_s = config.antenna_dwell_s
    starts = np.arange(0.0, duration_s - dwell_s, dwell_s)
    mids = starts + 0.5 * dwell_s
    reading = np.zeros(starts.shape[0], dtype=bool)
    for t0, t1, _kind, on in scene.route.segments:
        if on:
            reading |= (mids >= t0) & (mids < t1)
    ports = np.array(sorted(m.port for m in scene.rig.mounts), dtype=np.int64)
    port = ports[np.arange(starts.shape[0]) % ports.shape[0]]
    channel_dwell_s = config.channel_dwell_s or default_dwell_s(config.frequency_plan)
    if np.isfinite(channel_dwell_s):
        dwell_index = np.floor(starts / channel_dwell_s).astype(np.int64)
        hops = hop_sequence(config.frequency_plan, int(dwell_index.max(initial=0)) + 1, rng)
        channel = hops[dwell_index]
    else:
        channel = np.zeros(starts.shape[0], dtype=np.int64)
    return starts[reading], port[reading], channel[reading]


def _candidates(scene: Scene, antenna_xyz_m: np.ndarray, range_m: float, face_key: np.ndarray):
    """(round, tag) pairs whose tag is on a face visible to the round's antenna and within range in x."""
    rounds, tags = [], []
    for f, face in enumerate(scene.faces):
        visible = np.all((antenna_xyz_m >= face.view_min_m) & (antenna_xyz_m <= face.view_max_m), axis=1)
        idx = np.flatnonzero(visible)
        if idx.size == 0:
            continue
        lo = np.searchsorted(face_key, f * _FACE_STRIDE + antenna_xyz_m[idx, 0] - range_m)
        hi = np.searchsorted(face_key, f * _FACE_STRIDE + antenna_xyz_m[idx, 0] + range_m)
        counts = hi - lo
        total = int(counts.sum())
        if total == 0:
            continue
        # ranges [lo, hi) expanded into one flat index array
        start = np.repeat(lo - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
        tags.append(start + np.arange(total))
        rounds.append(np.repeat(idx, counts))
    if not rounds:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    r, t = np.concatenate(rounds), np.concatenate(tags)
    order = np.argsort(r, kind="stable")
    return r[order], t[order]


def _power_dbm(config: SimConfig, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward power at the tag and RSSI at the reader from the one-way channel ``h``."""
    with np.errstate(divide="ignore"):
        gain_db = 20.0 * np.log10(np.abs(h))
    forward = config.tx_power_dbm - config.cable_loss_db + gain_db
    rssi = config.tx_power_dbm - 2.0 * config.cable_loss_db - config.backscatter_loss_db + 2.0 * gain_db
    return forward, rssi


@dataclass(frozen=True)
class _Pass:
    """Everything a chunk of inventory rounds needs: the same for every chunk of one pass."""

    scene: Scene
    config: SimConfig
    trajectory: Trajectory
    offsets: Offsets
    seed: int
    starts: np.ndarray
    ports: np.ndarray
    channels: np.ndarray
    wavelengths: np.ndarray
    range_m: float
    face_key: np.ndarray
    switches: PatternSwitches

    @property
    def n_chunks(self) -> int:
        return -(-self.starts.shape[0] // BLOCKS_PER_CHUNK)


def simulate_reads(
    scene: Scene,
    config: SimConfig,
    trajectory: Trajectory,
    offsets: Offsets,
    seed: int,
    progress: Callable[[int, int], None] | None = None,
    workers: int = 1,
) -> RawReads:
    """All reads of the pass, in time order (see the module docstring for the model).

    The rounds are simulated in chunks of ``BLOCKS_PER_CHUNK``, each with its own random stream
    (``[seed, 202, chunk]``), so a chunk's reads depend on nothing but the pass and the chunk's
    number: ``workers`` > 1 simulates chunks in that many processes at once and gives the same
    reads, bit for bit, as one process.
    """
    rng_rounds = np.random.default_rng([seed, 101])
    duration_s = float(trajectory.t_s[-1])
    starts, ports, channels = _rounds(scene, config, duration_s, rng_rounds)
    ctx = _Pass(
        scene=scene,
        config=config,
        trajectory=trajectory,
        offsets=offsets,
        seed=seed,
        starts=starts,
        ports=ports,
        channels=channels,
        wavelengths=C_M_S / offsets.channels_hz,
        range_m=max_range_m(config, float(offsets.channels_hz.min())),
        face_key=scene.face_id * _FACE_STRIDE + scene.tag_xyz_m[:, 0],
        switches=_switches(config),
    )
    n_chunks = ctx.n_chunks
    out: list[RawReads] = []
    with contextlib.closing(_chunks(ctx, workers)) as chunks:  # an error here stops the pool now
        for chunk, reads in enumerate(chunks):
            out.append(reads)
            if progress is not None:
                progress(chunk + 1, n_chunks)
    if not out:
        z = np.zeros(0)
        return RawReads(
            z,
            z.astype(np.int64),
            z.astype(np.int64),
            z.astype(np.int64),
            z,
            z,
            z,
            np.zeros((0, 3)),
            np.zeros((0, 3)),
            np.zeros((0, 3)),
        )
    return RawReads(
        **{name: np.concatenate([getattr(r, name) for r in out]) for name in RawReads.__dataclass_fields__}
    )


#: The pass a worker process simulates chunks of (set before the pool forks, so it is inherited,
#: not pickled: the scene of a warehouse is large).
_WORKER_PASS: _Pass | None = None


def _chunk_in_worker(chunk: int) -> RawReads:
    assert _WORKER_PASS is not None
    return _simulate_chunk(_WORKER_PASS, chunk)


def _chunks(ctx: _Pass, workers: int) -> Iterator[RawReads]:
    """The chunks' reads in chunk order, from this process or from a pool of ``workers``."""
    n_chunks = ctx.n_chunks
    # a pool pays for itself only with a few chunks per worker; fork shares the pass's memory
    if workers <= 1 or n_chunks < 2 * workers or "fork" not in mp.get_all_start_methods():
        for chunk in range(n_chunks):
            yield _simulate_chunk(ctx, chunk)
        return
    global _WORKER_PASS
    _WORKER_PASS = ctx
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork"))
    try:
        yield from pool.map(_chunk_in_worker, range(n_chunks))
    finally:
        pool.shutdown(cancel_futures=True)  # after an error, the chunks not started are dropped
        _WORKER_PASS = None


def _simulate_chunk(ctx: _Pass, chunk: int) -> RawReads:
    """The reads of rounds ``chunk * BLOCKS_PER_CHUNK`` up to the next chunk's first round."""
    scene, config, trajectory, offsets = ctx.scene, ctx.config, ctx.trajectory, ctx.offsets
    wavelengths, range_m, face_key, sw = ctx.wavelengths, ctx.range_m, ctx.face_key, ctx.switches
    rng = np.random.default_rng([ctx.seed, 202, chunk])
    sl = slice(chunk * BLOCKS_PER_CHUNK, (chunk + 1) * BLOCKS_PER_CHUNK)
    c_start, c_port, c_channel = ctx.starts[sl], ctx.ports[sl], ctx.channels[sl]
    mid_states = interpolate_states(trajectory.t_s, trajectory.true, c_start + 0.5 * config.antenna_dwell_s)
    a_xyz, a_bore, a_up = scene.rig.antenna_pose(c_port, mid_states)
    pr, pt = _candidates(scene, a_xyz, range_m, face_key)
    # powered in this round: direct-path forward power (the exact, multipath check is per read)
    if pr.size:
        reach = _within_reach(config, a_xyz[pr], a_bore[pr], scene.tag_xyz_m[pt], wavelengths[c_channel[pr]])
        pr, pt = pr[reach], pt[reach]
        h = one_way_channel(
            Rig(a_xyz[pr], a_bore[pr], a_up[pr]),
            _tag_rows(scene, pt, False),
            wavelengths[c_channel[pr]],
            sw,
            multipath=False,
        )
        powered = _power_dbm(config, h)[0] >= config.tag_sensitivity_dbm
        pr, pt = pr[powered], pt[powered]
    n_rounds = c_start.shape[0]
    m = np.bincount(pr, minlength=n_rounds)
    first = np.concatenate([[0], np.cumsum(m)[:-1]])
    flips = rng.random(pr.shape[0]) < config.pi_flip_prob
    n_reads = np.where(m > 0, rng.poisson(config.read_rate_hz * config.antenna_dwell_s, n_rounds), 0)
    read_round = np.repeat(np.arange(n_rounds), n_reads)
    pick = first[read_round] + np.floor(rng.random(read_round.shape[0]) * m[read_round]).astype(np.int64)
    t_s = c_start[read_round] + rng.random(read_round.shape[0]) * config.antenna_dwell_s
    noise = rng.standard_normal(read_round.shape[0])
    rssi_noise = rng.standard_normal(read_round.shape[0])
    order = np.argsort(t_s, kind="stable")
    read_round, pick, t_s, noise, rssi_noise = (v[order] for v in (read_round, pick, t_s, noise, rssi_noise))
    tag = pt[pick]
    port = c_port[read_round]
    channel = c_channel[read_round]
    wavelength = wavelengths[channel]

    true_states = interpolate_states(trajectory.t_s, trajectory.true, t_s)
    t_xyz, t_bore, t_up = scene.rig.antenna_pose(port, true_states)
    h = one_way_channel(
        Rig(t_xyz, t_bore, t_up),
        _tag_rows(scene, tag, config.multipath),
        wavelength,
        sw,
        config.multipath,
    )
    forward_dbm, rssi_dbm = _power_dbm(config, h)
    keep = forward_dbm >= config.tag_sensitivity_dbm

    port_index = np.searchsorted(offsets.ports, port)  # ports are sorted
    phase = (
        -np.angle(h * h) + offsets.reader_phase_rad[port_index, channel] + offsets.tag_phase_rad[tag, channel]
    )
    if config.phase_noise:
        sigma = config.noise_rad * np.sqrt(1.0 + 10.0 ** ((config.noise_knee_dbm - rssi_dbm) / 10.0))
        phase = phase + sigma * noise
    if config.pi_ambiguity:
        phase = phase + np.pi * flips[pick]
    phase = np.mod(phase, 2.0 * np.pi)
    rssi = rssi_dbm + (config.rssi_noise_db * rssi_noise if config.rssi_noise else 0.0)
    if config.quantization:
        step = 2.0 * np.pi / config.phase_steps
        phase = np.mod(np.round(phase / step), config.phase_steps) * step
        rssi = np.round(rssi / config.rssi_step_db) * config.rssi_step_db
    keep &= rssi >= config.reader_sensitivity_dbm  # the reader reports nothing below its floor

    reported_states = interpolate_states(trajectory.t_s, trajectory.reported, t_s[keep])
    r_xyz, r_bore, _ = scene.rig.antenna_pose(port[keep], reported_states, phase_centre=False)
    return RawReads(
        t_s=t_s[keep],
        tag=tag[keep],
        antenna_port=port[keep],
        channel=channel[keep],
        frequency_hz=offsets.channels_hz[channel[keep]],
        phase_rad=phase[keep],
        rssi_dbm=rssi[keep],
        reported_xyz_m=r_xyz,
        reported_boresight=r_bore,
        true_xyz_m=t_xyz[keep],
    )
