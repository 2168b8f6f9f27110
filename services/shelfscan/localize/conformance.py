"""The checks every localization plugin must pass, in the spirit of scikit-learn's ``check_estimator``.

``check_localizer(MyLocalizer)`` raises ``AssertionError`` naming the first check that failed and
returns the names of the checks that passed. A plugin chooses the noiseless scene that suits its
method (``scene=``): ``stacked`` (two stacked antennas, 3D), ``single`` (one antenna, 2D in the
antenna's horizontal plane), or ``raster-arrays`` (a tag-array box under a vertical then a
horizontal sweep). The checks:

- the class declares ``name``, ``version`` and ``Params`` (the ``Localizer`` protocol) and its
  default parameters validate; a class that declares ``auto_order`` has ``accepts``, which
  returns a frozenset of the scene's EPCs;
- noiseless recovery: every tag (and, for ``raster-arrays``, the box) is located within
  ``tolerance_m``, with finite positive sigma and a valid quality;
- translating the whole scene translates the estimates (same tolerance/10, at least 5 mm);
- reordering the reads changes nothing;
- the plugin does not modify its input;
- degenerate input gets an honest "not located" for every tag, never an exception or a guess:
  too few reads, a stationary antenna, and every read on its own channel.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from shelfscan.localize.api import LocalizationResult, PassData
from shelfscan.localize.prepare import build_pass_data
from shelfscan.localize.registry import check_plugin_class
from shelfscan.localize.scenes import Scene, SceneName, make_scene
from shelfscan.passes.table import ReadTable, size, take

QUALITIES = {"good", "fair", "poor"}
SHIFT_M = np.array([12.5, -7.25, 0.4])


def _run(plugin_cls: type, data: PassData) -> LocalizationResult:
    plugin = plugin_cls()
    params = plugin_cls.Params()
    result = plugin.localize(data, params)
    assert isinstance(result, LocalizationResult), (
        f"{plugin_cls.name}.localize returned {type(result).__name__}, not LocalizationResult"
    )
    return result


def _positions(result: LocalizationResult) -> dict[str, np.ndarray]:
    return {t.epc: np.asarray(t.position_m, dtype=float) for t in result.tags}


def _assert_estimates_well_formed(result: LocalizationResult, data: PassData) -> None:
    known = {g.epc for g in data.groups}
    for t in result.tags:
        assert t.epc in known, f"estimate for EPC {t.epc} that has no reads"
        p, s = np.asarray(t.position_m, float), np.asarray(t.sigma_m, float)
        assert p.shape == (3,) and np.all(np.isfinite(p)), (
            f"tag {t.epc}: position_m {p} is not 3 finite numbers"
        )
        assert s.shape == (3,) and np.all(s > 0) and not np.any(np.isnan(s)), (
            f"tag {t.epc}: sigma_m {s} must be positive"
        )
        assert t.quality in QUALITIES, f"tag {t.epc}: quality {t.quality!r} not in {sorted(QUALITIES)}"
    for it in result.items:
        p = np.asarray(it.position_m, float)
        assert it.item_id in data.items, f"estimate for unknown item {it.item_id}"
        assert p.shape == (3,) and np.all(np.isfinite(p)), f"item {it.item_id}: position_m {p} is not finite"
        if it.orientation is not None:
            q = np.asarray(it.orientation.quaternion_xyzw, float)
            assert abs(np.linalg.norm(q) - 1) < 1e-6, f"item {it.item_id}: quaternion {q} is not unit"
        probs = [float(c.probability) for c in it.orientation_candidates]
        assert all(0.0 <= v <= 1.0 for v in probs) and sum(probs) <= 1.0 + 1e-6, (
            f"item {it.item_id}: orientation candidate probabilities {probs} are not a distribution"
        )
        assert probs == sorted(probs, reverse=True), f"item {it.item_id}: candidates not most probable first"
        if it.orientation is not None and it.orientation_candidates:
            first = np.asarray(it.orientation_candidates[0].orientation.quaternion_xyzw, float)
            q = np.asarray(it.orientation.quaternion_xyzw, float)
            assert min(np.linalg.norm(first - q), np.linalg.norm(first + q)) < 1e-6, (
                f"item {it.item_id}: the orientation is not the most probable candidate"
            )
    for nl in result.not_located:
        assert nl.reason and isinstance(nl.reason, str), f"not-located {nl.key} gives no reason"


def check_contract(plugin_cls: type, data: PassData | None = None) -> None:
    check_plugin_class(plugin_cls)
    plugin_cls.Params()  # defaults must validate on their own
    plugin_cls.Params.model_json_schema()
    if data is not None and hasattr(plugin_cls, "auto_order"):
        accepted = plugin_cls().accepts(data)
        assert isinstance(accepted, frozenset), (
            f"{plugin_cls.name}.accepts returned {type(accepted).__name__}, not frozenset"
        )
        strays = sorted(accepted - set(data.epcs()))
        assert not strays, f"{plugin_cls.name}.accepts returned EPCs the pass does not have: {strays}"


def check_noiseless_recovery(
    plugin_cls: type, scene: Scene, data: PassData, tolerance_m: float
) -> LocalizationResult:
    result = _run(plugin_cls, data)
    _assert_estimates_well_formed(result, data)
    found = _positions(result)
    for epc, truth in scene.tags_m.items():
        assert epc in found, f"noiseless recovery: tag {epc} not located ({_reason(result, epc)})"
        error = np.linalg.norm(found[epc] - truth)
        assert error <= tolerance_m, f"noiseless recovery: tag {epc} off by {error:.3f} m (> {tolerance_m} m)"
    if any(item.has_arrays for item in data.items.values()):
        items = {it.item_id: np.asarray(it.position_m, float) for it in result.items}
        for item_id, truth in scene.items_m.items():
            assert item_id in items, (
                f"noiseless recovery: item {item_id} not located ({_reason(result, item_id)})"
            )
            error = np.linalg.norm(items[item_id] - truth)
            assert error <= tolerance_m, (
                f"noiseless recovery: item {item_id} off by {error:.3f} m (> {tolerance_m} m)"
            )
    return result


def _reason(result: LocalizationResult, key: str) -> str:
    reasons = [nl.reason for nl in result.not_located if nl.key == key]
    return reasons[0] if reasons else "no reason given"


def check_translation(
    plugin_cls: type, scene_name: SceneName, baseline: LocalizationResult, tolerance_m: float
) -> None:
    moved = make_scene(scene_name, shift_m=SHIFT_M)
    result = _run(plugin_cls, build_pass_data("conformance-shifted", moved.reads, moved.layout))
    before, after = _positions(baseline), _positions(result)
    assert before.keys() == after.keys(), (
        f"translation changed which tags were located: {sorted(before.keys() ^ after.keys())}"
    )
    limit = max(tolerance_m / 10, 0.005)
    for epc in before:
        error = np.linalg.norm(after[epc] - (before[epc] + SHIFT_M))
        assert error <= limit, (
            f"translation invariance: tag {epc} moved {error:.4f} m more than the scene (> {limit} m)"
        )


def check_reordering(plugin_cls: type, scene: Scene, baseline: LocalizationResult) -> None:
    order = np.random.default_rng(1).permutation(size(scene.reads))
    result = _run(plugin_cls, build_pass_data("conformance", take(scene.reads, order), scene.layout))
    before, after = _positions(baseline), _positions(result)
    assert before.keys() == after.keys(), "reordering the reads changed which tags were located"
    for epc in before:
        assert np.allclose(before[epc], after[epc], atol=1e-6), f"reordering the reads moved tag {epc}"


def _snapshot(data: PassData) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    return [(g.phase_rad.copy(), g.t_s.copy(), g.antenna_xyz_m.copy()) for g in data.groups]


def check_input_untouched(
    plugin_cls: type,
    data: PassData,
    before: list[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
) -> None:
    """The reads of ``data`` are as they were before the plugin saw them.

    ``before`` is a ``_snapshot`` of ``data`` taken before earlier checks ran the plugin on it
    (``check_localizer`` passes the one from before its contract and noiseless checks, so that
    no extra localization is needed); without it the plugin is run on ``data`` here.
    """
    if before is None:
        before = _snapshot(data)
        _run(plugin_cls, data)
    for g, (phase, t, xyz) in zip(data.groups, before, strict=True):
        assert (
            np.array_equal(g.phase_rad, phase)
            and np.array_equal(g.t_s, t)
            and np.array_equal(g.antenna_xyz_m, xyz)
        ), f"the plugin modified the reads of {g.epc} in place"


def _degenerate_tables(scene: Scene) -> Iterable[tuple[str, ReadTable]]:
    reads = scene.reads
    # too few reads: three per (tag, antenna)
    keys = np.char.add(reads["epc"].astype(str), reads["antenna_port"].astype(str))
    _, first = np.unique(keys, return_index=True)
    few = np.concatenate([first, first + 1, first + 2])
    yield "too few reads", take(reads, np.sort(few))
    # a stationary antenna: every read taken where the antenna started
    still = {k: v.copy() for k, v in reads.items()}
    for axis in ("antenna_x_m", "antenna_y_m", "antenna_z_m"):
        for port in np.unique(reads["antenna_port"]):
            mask = reads["antenna_port"] == port
            still[axis][mask] = reads[axis][mask][0]
    yield "a stationary antenna", still
    # one read per channel: a subset where no two reads of a (tag, antenna) share a channel
    sparse = take(reads, np.arange(0, size(reads), 97))
    sparse["frequency_hz"] = 902.75e6 + 0.5e6 * (np.arange(size(sparse)) % 50) + 1e3 * np.arange(size(sparse))
    sparse["channel_index"] = np.arange(size(sparse)) + 1
    yield "one read per channel", sparse


def check_degenerate(plugin_cls: type, scene: Scene) -> None:
    for label, table in _degenerate_tables(scene):
        data = build_pass_data("conformance-degenerate", table, scene.layout)
        try:
            result = _run(plugin_cls, data)
        except Exception as exc:  # noqa: BLE001 - the point is that it must not raise
            raise AssertionError(
                f"degenerate input ({label}): localize raised {type(exc).__name__}: {exc}"
            ) from exc
        _assert_estimates_well_formed(result, data)
        located = sorted(_positions(result))
        assert not located, (
            f"degenerate input ({label}): located {located} instead of answering 'not located'"
        )
        missing = {g.epc for g in data.groups} - {nl.key for nl in result.not_located}
        assert not missing, f"degenerate input ({label}): no 'not located' reason for {sorted(missing)}"


def check_localizer(
    plugin_cls: type, *, scene: SceneName | None = None, tolerance_m: float = 0.03
) -> list[str]:
    """Run every check on ``plugin_cls``; return the names of those passed (all, or it raises).

    ``scene`` defaults to the plugin's ``conformance_scene`` attribute, else ``stacked``.
    """
    scene = scene or getattr(plugin_cls, "conformance_scene", "stacked")
    passed = []
    clean = make_scene(scene)
    data = build_pass_data("conformance", clean.reads, clean.layout)
    # the contract's ``accepts`` and the noiseless run get ``data`` itself: whether they changed it
    # is checked below against this copy, not by localizing once more only for that (a quarter
    # of the suite's time for a slow plugin)
    untouched = _snapshot(data)
    check_contract(plugin_cls, data)
    passed.append("contract")
    baseline = check_noiseless_recovery(plugin_cls, clean, data, tolerance_m)
    passed.append("noiseless recovery")
    check_translation(plugin_cls, scene, baseline, tolerance_m)
    passed.append("translation invariance")
    check_reordering(plugin_cls, clean, baseline)
    passed.append("read order invariance")
    check_input_untouched(plugin_cls, data, untouched)
    passed.append("input untouched")
    check_degenerate(plugin_cls, clean)
    passed.append("degenerate input")
    return passed
