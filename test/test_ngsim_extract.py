"""Pair extraction, smoothing, scene cutting and the split."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comm_planner.io import extract, pair_building
from comm_planner.io.ngsim import Rejects
from comm_planner.io.sites import SITES, layout_for

FIX = Path(__file__).resolve().parent / 'fixtures'
COMBINED = FIX / 'ngsim_official' / 'combined_us101_i80.csv'
EXTRACT = FIX / 'ngsim_extract'


def test_official_pair_finding_recovers_the_extract_pairs():
    """The fixture holds the rows of S001, S002, S022, S023: the same egos, objects, crossing
    frames and lanes come out of NGSIM's Lane_ID / Following / Preceding."""
    rej = Rejects()
    _tracks, specs, _ends, _n = extract.read_official([COMBINED], 'us-101', rej)
    ref = {}
    with open(EXTRACT / 'pairs.csv') as fh:
        ref.update({r['pair_id']: r for r in csv.DictReader(fh)})
    known = {  # from shared/ngsim/pairs.csv (S022/S023 are not in the extract fixture)
        'S001': ('0750am-0805am', 124, 125, 465, 4, 3),
        'S002': ('0750am-0805am', 115, 104, 656, 2, 1),
        'S022': ('0805am-0820am', 509, 516, 2421, 5, 4),
        'S023': ('0820am-0835am', 1377, 1380, 6830, 4, 3),
    }
    got = {(s.period, s.ego_id, s.object_id, s.cross_frame, s.origin_lane, s.target_lane)
           for s in specs}
    assert set(known.values()) <= got
    s002 = next(s for s in specs if s.ego_id == 115)
    assert s002.lead_origin_id == int(ref['S002']['lead_origin_id']) == 116
    assert s002.kind == 'discretionary' and s002.direction == 'left'
    assert (s002.start_frame, s002.end_frame) == (556, 706)


def test_kind_from_the_site_layout():
    us101, i80 = SITES['us-101'], SITES['i-80']
    assert us101.kind_of(6) == us101.kind_of(7) == 'mandatory'
    assert all(us101.kind_of(lane) == 'discretionary' for lane in range(1, 6))
    assert i80.kind_of(7) == 'mandatory' and i80.kind_of(6) == 'discretionary'
    cr = layout_for('us-101', 'USA_US101-9_1_T-1')
    assert cr.lane_end(6) == 410.9 and math.isinf(cr.lane_end(5))
    assert us101.lane_end(6, {6: 600.0}) == 600.0 and math.isinf(us101.lane_end(6))


def test_lateral_lanes_of_us101_ramps_are_one_lane():
    lanes = np.array([5, 6, 7, 8])
    assert pair_building.lateral_lane(SITES['us-101'], lanes).tolist() == [5, 6, 6, 6]
    assert pair_building.lateral_lane(SITES['i-80'], lanes).tolist() == [5, 6, 7, 8]


def test_savitzky_golay_is_exact_on_cubics_and_splits_at_gaps():
    t = np.arange(60) * 0.1
    x = 3.0 + 12.0 * t + 0.4 * t**2 - 0.05 * t**3
    y = 2.0 - 0.3 * t**2
    frames = np.arange(100, 160)
    s = pair_building.smooth_track(frames, x, y)
    np.testing.assert_allclose(s['x_m'], x, atol=1e-9)
    np.testing.assert_allclose(s['vx_mps'], 12.0 + 0.8 * t - 0.15 * t**2, atol=1e-8)
    np.testing.assert_allclose(s['ax_mps2'], 0.8 - 0.3 * t, atol=1e-7)
    np.testing.assert_allclose(s['vy_mps'], -0.6 * t, atol=1e-8)
    # a gap: the two segments are smoothed separately (a jump across the gap stays a jump)
    frames_gap = np.concatenate([np.arange(0, 30), np.arange(40, 70)])
    xg = np.concatenate([np.full(30, 10.0), np.full(30, 50.0)])
    rej = Rejects()
    sg = pair_building.smooth_track(frames_gap, xg, np.zeros(60), rej, 'v1')
    np.testing.assert_allclose(sg['x_m'], xg, atol=1e-9)
    np.testing.assert_allclose(sg['vx_mps'], 0.0, atol=1e-9)
    assert rej.counts['repaired: frame gap (track smoothed in separate segments)'] == 1
    # tiny segments keep their raw values
    s2 = pair_building.smooth_track(np.array([5, 6]), np.array([1.0, 2.0]), np.array([0.0, 0.0]))
    np.testing.assert_allclose(s2['x_m'], [1.0, 2.0])
    np.testing.assert_allclose(s2['vx_mps'], [10.0, 10.0])


def _cut(n: int, seed: int = 0, pair: str = 'P', gap: tuple[int, int] | None = None):
    frames = np.arange(1000, 1000 + n)
    valid = np.ones(n, bool)
    if gap:
        valid[gap[0]:gap[1]] = False
    return pair_building.cut_scenes(pair, frames, frames * 100_000_000, valid, np.ones(n, bool),
                                    seed)


def test_full_window_gives_50_evenly_spread_scenes_split_35_15():
    scenes, n_starts = _cut(151)
    assert n_starts == 121 and len(scenes) == 50
    starts = np.array([s.start_frame for s in scenes]) - 1000
    assert starts[0] == 0 and starts[-1] == 120
    assert np.all(np.diff(starts) >= 2) and np.all(np.diff(starts) <= 3)
    assert sum(s.split == 'train' for s in scenes) == 35
    assert [s.index for s in scenes] == list(range(50))
    assert scenes[3].start_stamp_ns == scenes[3].start_frame * 100_000_000


def test_short_windows_cut_as_many_as_fit():
    scenes, n_starts = _cut(51)
    assert n_starts == len(scenes) == 21
    assert sum(s.split == 'train' for s in scenes) == round(0.7 * 21)
    assert _cut(30) == ([], 0)
    scenes, _ = _cut(31)
    assert len(scenes) == 1


def test_split_is_seeded_per_pair():
    a = [s.split for s in _cut(151, seed=0, pair='S001')[0]]
    assert a == [s.split for s in _cut(151, seed=0, pair='S001')[0]]
    assert a != [s.split for s in _cut(151, seed=1, pair='S001')[0]]
    assert a != [s.split for s in _cut(151, seed=0, pair='S002')[0]]


@settings(max_examples=60, deadline=None)
@given(n=st.integers(0, 220), g0=st.integers(0, 220), glen=st.integers(0, 40))
def test_every_scene_has_a_full_valid_horizon(n, g0, glen):
    scenes, n_starts = _cut(n, gap=(g0, g0 + glen))
    valid = np.ones(n, bool)
    valid[g0:g0 + glen] = False
    assert len(scenes) == min(pair_building.MAX_SCENES, n_starts)
    for s in scenes:
        k = s.start_frame - 1000
        assert valid[k:k + 31].all() and k + 31 <= n
    starts = [s.start_frame for s in scenes]
    assert starts == sorted(set(starts))


def test_pair_extract_pairs_build_with_their_rows():
    rej = Rejects()
    conv = extract.convert_inputs([EXTRACT], 'us-101', 0, rej)
    assert [p.spec.pair_id for p in conv.pairs] == ['S001', 'S002']
    s002 = conv.pairs[1]
    assert s002.roles['lead_origin'].valid.sum() > 0
    assert not s002.roles['lead_target'].valid.any()   # -1: exists, not in the copy
    assert s002.road['origin_center_y_m'] == 5.77 and s002.road['target_center_y_m'] == 2.10
    assert s002.roles['ego'].size_assumed and s002.roles['ego'].values['length_m'][0] == 4.8


@pytest.mark.shared_data
def test_all_shared_pairs_convert(shared_dir):
    folders = sorted(p for p in shared_dir.glob('ngsim*') if (p / 'pairs.csv').is_file())
    rej = Rejects()
    conv = extract.convert_inputs(folders, 'us-101', 0, rej)
    n_given = sum(sum(1 for _ in open(f / 'pairs.csv')) - 1 for f in folders)
    assert len(conv.pairs) == n_given
    assert not [k for k in rej.counts if k.startswith('rejected pair')]
    kinds = {p.spec.pair_id: p.spec.kind for p in conv.pairs}
    for p in conv.pairs:
        assert 1 <= len(p.scenes) <= 50
        if p.spec.kind == 'mandatory':
            assert p.road['origin_lane_end_x_m'] == 410.9
    if 'C009' in kinds:
        assert kinds['C009'] == 'mandatory'
