"""Pair bags -> core Scenes: logged motion, leader extrapolation, clear errors."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from comm_planner.core.scene import Road, Scene, VehicleState
from comm_planner.errors import BagError
from comm_planner.io import bagio, scenes

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'


def test_shipped_pairs_give_valid_scenes():
    n = 0
    for pair in scenes.iter_pairs(BAGS):
        msgs = bagio.read_messages_mcap(pair.bag_dir)   # the independent reader as reference
        by_frame = {m.frame: m for _, m in msgs}
        assert len(pair.frames) == len(msgs)
        for i in (0, pair.n_scenes // 2, pair.n_scenes - 1):
            sc = pair.scene(i)
            assert isinstance(sc, Scene) and sc.index == i and sc.kind == pair.kind
            start = pair.record.scenes[i]['start_frame']
            m = by_frame[start]
            assert sc.ego.x_m == m.ego.x_m and sc.ego.vx_mps == m.ego.vx_mps
            assert sc.obj.y_m == m.object.y_m and sc.obj.length_m == m.object.length_m
            assert sc.t0_s == pytest.approx(pair.record.scenes[i]['start_stamp_ns'] * 1e-9)
            assert sc.ego_future.shape == sc.obj_future.shape == (31, 2)
            future = [by_frame[start + j] for j in range(31)]
            np.testing.assert_array_equal(sc.ego_future[:, 0], [f.ego.x_m for f in future])
            np.testing.assert_array_equal(sc.obj_future[:, 1], [f.object.y_m for f in future])
            for name, attr in (('lead_target', 'lead_target'), ('lead_origin', 'lead_origin')):
                track = getattr(sc, name)
                valid = [getattr(f, attr).valid for f in future]
                if track is None:
                    assert not any(getattr(by_frame[f], attr).valid
                                   for f in pair.frames if f <= start + 30)
                    continue
                assert track.shape == (31, 4)
                for j, f in enumerate(future):
                    if valid[j]:
                        assert track[j, 0] == getattr(f, attr).x_m
            assert sc.road.origin_center_y_m == m.origin_center_y_m
        n += pair.n_scenes
    assert n == sum(1 for _ in scenes.iter_scenes(BAGS))
    assert sum(1 for _ in scenes.iter_scenes(BAGS, 'test')) == 15 * len(list(BAGS.glob('S*')))


def test_a_leader_in_the_shipped_sample():
    pair = scenes.load_pair(BAGS / 'S002')   # lead_origin 116 is in the copy
    assert pair.roles['lead_origin'].valid.any()
    sc = pair.scene(0)
    assert sc.lead_origin is not None and sc.lead_target is None   # lead_target -1: unknown
    assert np.all(sc.lead_origin[:, 0] > sc.ego.x_m)


def test_fill_track_extrapolates_at_constant_speed():
    frames = np.arange(10, 50)
    valid = np.zeros(40, bool)
    valid[5:12] = True
    x = np.where(valid, 100.0 + 2.0 * np.arange(40), np.nan)
    y = np.where(valid, 3.5, np.nan)
    vx = np.where(valid, 20.0, np.nan)
    length = np.where(valid, 4.5, np.nan)
    tr = scenes.fill_track(frames, valid, x, y, vx, length, 8, 31)   # horizon 8..38
    assert tr.shape == (31, 4)
    np.testing.assert_array_equal(tr[:4, 0], x[8:12])                # logged part
    # from the last valid state (index 11, x = 122 m, 20 m/s): x = 122 + 20 * (k - 11) * 0.1
    k = np.arange(12, 39)
    np.testing.assert_allclose(tr[4:, 0], 122.0 + 2.0 * (k - 11))
    assert np.all(tr[:, 1] == 3.5) and np.all(tr[:, 2] == 20.0) and np.all(tr[:, 3] == 4.5)
    # backwards from the first valid state when the leader appears later in the horizon
    tb = scenes.fill_track(frames, valid, x, y, vx, length, 0, 31)
    np.testing.assert_allclose(tb[:5, 0], 110.0 - 2.0 * (5 - np.arange(5)))
    # never present up to the horizon end: None
    late = np.zeros(40, bool)
    late[39] = True
    assert scenes.fill_track(frames, late, x, y, vx, length, 0, 31) is None


def test_scene_from_snapshot_is_constant_speed():
    ego = VehicleState(x_m=50.0, y_m=9.0, vx_mps=12.0)
    obj = VehicleState(x_m=30.0, y_m=5.6, vx_mps=14.0)
    road = Road(origin_center_y_m=9.16, target_center_y_m=5.77, lane_width_m=3.5)
    sc = scenes.scene_from_snapshot('live', 0, 12.5, 'discretionary', ego, obj, road,
                                    (70.0, 5.7, 10.0, 4.8), None)
    np.testing.assert_allclose(sc.lead_target[:, 0], 70.0 + 10.0 * 0.1 * np.arange(31))
    assert sc.lead_origin is None and sc.ego_future is None and sc.direction == -1.0


def _copy(tmp: Path, name: str = 'S001') -> Path:
    dst = tmp / name
    shutil.copytree(BAGS / name, dst)
    return dst


def test_truncated_bag_is_a_bag_error(tmp_path):
    bag = _copy(tmp_path)
    mcap = bag / 'S001.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match='S001'):
        scenes.load_pair(bag)
    with pytest.raises(BagError, match='truncated or damaged'):
        bagio.read_messages_mcap(bag)


def test_missing_record_and_no_scenes(tmp_path):
    bag = _copy(tmp_path)
    rec = yaml.safe_load((bag / 'pair.yaml').read_text())
    (bag / 'pair.yaml').unlink()
    with pytest.raises(BagError, match='no pair.yaml'):
        scenes.load_pair(bag)
    rec['scenes'] = []
    (bag / 'pair.yaml').write_text(yaml.safe_dump(rec))
    with pytest.raises(BagError, match='lists no scenes'):
        scenes.load_pair(bag)
    rec['format'] = 'something/else'
    (bag / 'pair.yaml').write_text(yaml.safe_dump(rec))
    with pytest.raises(BagError, match='not a comm_planner pair record'):
        scenes.load_pair(bag)


def test_record_that_does_not_match_the_bag(tmp_path):
    bag = _copy(tmp_path)
    rec = yaml.safe_load((bag / 'pair.yaml').read_text())
    rec['counts']['messages'] += 3
    (bag / 'pair.yaml').write_text(yaml.safe_dump(rec))
    with pytest.raises(BagError, match='truncated'):
        scenes.load_pair(bag)


def test_scene_index_out_of_range_and_empty_folder(tmp_path):
    pair = scenes.load_pair(BAGS / 'S001')
    with pytest.raises(BagError, match='scene 50 does not exist'):
        pair.scene(50)
    with pytest.raises(BagError, match='no pair bags here'):
        list(scenes.iter_pairs(tmp_path))
