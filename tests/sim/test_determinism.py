"""Same seed, same pass; another seed, another pass; overrides are checked by name."""

from __future__ import annotations

import json

import numpy as np
import pytest
from shelfscan.errors import InputError
from shelfscan.sim import PRESETS, simulate


def _same(a, b) -> bool:  # type: ignore[no-untyped-def]
    for name in a.reads:
        x, y = a.reads[name], b.reads[name]
        if x.dtype == object:
            if not np.array_equal(x, y):
                return False
        elif not np.array_equal(x, y, equal_nan=True):
            return False
    return json.dumps(a.truth, sort_keys=True) == json.dumps(b.truth, sort_keys=True) and a.layout == b.layout


@pytest.mark.parametrize("preset", ["mrl-3d", "3dloc-multipath", "aisle"])
def test_same_seed_same_pass(preset: str) -> None:
    assert _same(simulate(preset, 11), simulate(preset, 11))


def test_other_seed_other_pass() -> None:
    a, b = simulate("aisle", 1, n_bays=3), simulate("aisle", 2, n_bays=3)
    assert a.pass_id == "SIM-aisle-1" and b.pass_id == "SIM-aisle-2"
    assert not _same(a, b)


def test_switching_one_part_off_leaves_the_random_draws_alone() -> None:
    # turning multipath off must not reshuffle the scene, the route or the offsets
    a, b = simulate("3dloc-multipath", 5), simulate("3dloc-multipath", 5, multipath=False)
    assert a.truth["tags"] == b.truth["tags"]
    np.testing.assert_array_equal(a.offsets.reader_phase_rad, b.offsets.reader_phase_rad)
    np.testing.assert_array_equal(a.trajectory.reported, b.trajectory.reported)


def test_unknown_override_is_an_input_error_naming_it() -> None:
    with pytest.raises(InputError, match="n_boxs"):
        simulate("3dloc-free", 1, n_boxs=3)
    with pytest.raises(InputError, match="noise_rad"):
        simulate("3dloc-free", 1, noise_rad=-1)


def test_unknown_preset_lists_the_presets() -> None:
    with pytest.raises(InputError) as info:
        simulate("nowhere", 1)
    for name in PRESETS:
        assert name in str(info.value)


def test_worker_processes_give_the_same_pass_bit_for_bit(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import shelfscan.sim.reader as reader

    monkeypatch.setattr(reader, "BLOCKS_PER_CHUNK", 10)  # many chunks on a small aisle
    one = simulate("aisle", 7, n_bays=4)
    chunks: list[tuple[int, int]] = []
    two = simulate("aisle", 7, lambda done, total: chunks.append((done, total)), workers=2, n_bays=4)
    assert _same(one, two)
    np.testing.assert_array_equal(one.tag_index, two.tag_index)
    np.testing.assert_array_equal(one.true_antenna_xyz_m, two.true_antenna_xyz_m)
    # progress came chunk by chunk, in order, from the pool
    total = chunks[-1][1]
    assert total >= 8 and chunks == [(k, total) for k in range(1, total + 1)]


def test_an_error_while_the_pool_runs_stops_it_and_leaves_no_worker(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import multiprocessing

    import shelfscan.sim.reader as reader

    monkeypatch.setattr(reader, "BLOCKS_PER_CHUNK", 10)

    def progress(done: int, total: int) -> None:
        if done == 2:
            raise RuntimeError("stop at chunk 2")

    with pytest.raises(RuntimeError, match="chunk 2"):
        simulate("aisle", 7, progress, workers=2, n_bays=4)
    assert multiprocessing.active_children() == []


def test_one_reader_seed_is_one_reader_over_successive_passes() -> None:
    night_1 = simulate("aisle", 3, n_bays=2, reader_seed=77)
    night_2 = simulate("aisle", 4, n_bays=2, reader_seed=77)
    own_2 = simulate("aisle", 4, n_bays=2)
    # the reader's offsets are those of its own stream, whatever the pass's seed...
    np.testing.assert_array_equal(night_1.offsets.reader_phase_rad, night_2.offsets.reader_phase_rad)
    np.testing.assert_array_equal(night_1.offsets.cable_delay_s, night_2.offsets.cable_delay_s)
    assert not np.array_equal(night_2.offsets.reader_phase_rad, own_2.offsets.reader_phase_rad)
    # ...while the tags' offsets, the scene and the route stay the pass's own
    np.testing.assert_array_equal(night_2.offsets.tag_phase_rad, own_2.offsets.tag_phase_rad)
    assert night_2.truth["tags"] == own_2.truth["tags"]
    np.testing.assert_array_equal(night_2.trajectory.reported, own_2.trajectory.reported)
    assert night_2.truth["reader"]["phase_offset_rad"] == night_1.truth["reader"]["phase_offset_rad"]


def test_without_a_reader_seed_the_pass_is_unchanged() -> None:
    assert _same(simulate("aisle", 5, n_bays=2), simulate("aisle", 5, n_bays=2, reader_seed=None))


def _without_config(truth: dict) -> str:
    return json.dumps({k: v for k, v in truth.items() if k != "config"}, sort_keys=True)


def test_one_scene_seed_is_one_scene_over_successive_nights() -> None:
    night_1 = simulate("aisle", 3, n_bays=2, scene_seed=3)
    night_2 = simulate("aisle", 40, n_bays=2, scene_seed=3, start_day=1)
    own_2 = simulate("aisle", 40, n_bays=2)
    # the shelves, the items, who is misplaced and the tags' own offsets are the scene's...
    assert night_2.truth["items"] == night_1.truth["items"]
    assert night_2.truth["misplaced"] == night_1.truth["misplaced"]
    assert night_2.truth["tags"] == night_1.truth["tags"]
    assert night_2.layout == night_1.layout
    np.testing.assert_array_equal(night_2.offsets.tag_phase_rad, night_1.offsets.tag_phase_rad)
    assert night_2.truth["tags"] != own_2.truth["tags"]
    # ...while the robot's motion, the reader and the reads are the night's own
    np.testing.assert_array_equal(night_2.trajectory.reported, own_2.trajectory.reported)
    np.testing.assert_array_equal(night_2.offsets.reader_phase_rad, own_2.offsets.reader_phase_rad)
    assert night_2.pass_id == "SIM-aisle-40"
    # a day later, to the second
    assert night_2.reads["t_s"].min() - night_1.reads["t_s"].min() == pytest.approx(86400.0, abs=1.0)
    assert night_2.truth["sweeps"][0]["t_start_s"] - night_1.truth["sweeps"][0]["t_start_s"] == 86400.0


def test_a_scene_seed_equal_to_the_pass_seed_changes_nothing() -> None:
    plain, same = simulate("aisle", 5, n_bays=2), simulate("aisle", 5, n_bays=2, scene_seed=5)
    assert _without_config(plain.truth) == _without_config(same.truth)
    for name in plain.reads:
        np.testing.assert_array_equal(plain.reads[name], same.reads[name])


@pytest.mark.parametrize("day", [-1, 1.5])
def test_a_start_day_that_is_not_a_whole_day_ahead_is_refused(day: float) -> None:
    with pytest.raises(InputError, match="start_day .* must be a whole number of days >= 0"):
        simulate("aisle", 1, n_bays=2, start_day=day)


def test_items_moved_from_a_day_stand_in_place_before_it_and_elsewhere_from_it() -> None:
    # the whole default aisle: a smaller one has too few empty places to move items to
    before = simulate("aisle", 3, scene_seed=3, n_moved=2, moved_from_day=1)
    plain = simulate("aisle", 3, scene_seed=3)
    after = simulate("aisle", 40, scene_seed=3, start_day=1, n_moved=2, moved_from_day=1)
    # before the day the scene is the one without movers, read for read
    assert _without_config(before.truth) == _without_config(plain.truth)
    for name in plain.reads:
        np.testing.assert_array_equal(before.reads[name], plain.reads[name])
    # from the day on, two more items stand in another slot, and say since when
    moved = sorted(set(after.truth["misplaced"]) - set(plain.truth["misplaced"]))
    assert len(moved) == 2
    assert set(plain.truth["misplaced"]) < set(after.truth["misplaced"])
    assigned = {item["item_id"]: item["slot_id"] for item in after.layout["items"]}
    for item_id in moved:
        assert after.truth["items"][item_id]["moved_on_day"] == 1
        assert after.truth["items"][item_id]["slot_id"] != assigned[item_id]
        assert plain.truth["items"][item_id]["slot_id"] == assigned[item_id]
        assert "moved_on_day" not in plain.truth["items"][item_id]
    # the items misplaced from the start stay where they were
    for item_id in plain.truth["misplaced"]:
        assert after.truth["items"][item_id]["position_m"] == plain.truth["items"][item_id]["position_m"]


@pytest.mark.parametrize(("name", "value"), [("n_moved", -1), ("moved_from_day", 0.5)])
def test_a_bad_move_override_is_refused_naming_it(name: str, value: float) -> None:
    with pytest.raises(InputError, match=f"override {name} .* must be a whole number >= 0"):
        simulate("aisle", 1, n_bays=2, **{name: value})
