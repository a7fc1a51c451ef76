"""Lattice sampler: sizes and ordering, polynomial boundary conditions, config validation."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comm_planner.config import from_mapping, load_yaml
from comm_planner.core.lattice import (LatticeConfig, end_states, quartic_longitudinal,
                                       quintic_lateral, sample_ego, sample_next,
                                       sample_next_rows, sample_object)
from comm_planner.core.scene import Road, Scene, VehicleState
from comm_planner.errors import ConfigError, SceneError

REPO = Path(__file__).resolve().parents[1]


def scene(ego: VehicleState | None = None, obj: VehicleState | None = None,
          road: Road | None = None) -> Scene:
    return Scene(pair_id='t', index=0, t0_s=0.0, kind='mandatory',
                 ego=ego or VehicleState(x_m=0.0, y_m=1.8, vx_mps=20.0),
                 obj=obj or VehicleState(x_m=-15.0, y_m=5.4, vx_mps=22.0),
                 road=road or Road(origin_center_y_m=1.8, target_center_y_m=5.4))


finite = st.floats(-50.0, 50.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(x0=finite, v0=st.floats(0.0, 40.0), a0=st.floats(-4.0, 4.0), v_T=st.floats(0.0, 40.0),
       T=st.floats(0.5, 8.0))
def test_quartic_meets_its_boundary_conditions(x0, v0, a0, v_T, T):
    t = np.array([0.0, T])
    x, v, a, j = quartic_longitudinal(np.array(x0), np.array(v0), np.array(a0), np.array(v_T),
                                      T, t)
    assert x[0] == pytest.approx(x0, abs=1e-9)
    assert v[0] == pytest.approx(v0, abs=1e-9)
    assert a[0] == pytest.approx(a0, abs=1e-9)
    assert v[1] == pytest.approx(v_T, abs=1e-9)
    assert a[1] == pytest.approx(0.0, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(y0=finite, vy0=st.floats(-2.0, 2.0), ay0=st.floats(-2.0, 2.0), y_T=finite,
       T=st.floats(0.5, 8.0))
def test_quintic_meets_its_boundary_conditions(y0, vy0, ay0, y_T, T):
    t = np.array([0.0, T])
    y, vy, ay = quintic_lateral(np.array(y0), np.array(vy0), np.array(ay0), np.array(y_T), T, t)
    assert (y[0], vy[0], ay[0]) == pytest.approx((y0, vy0, ay0), abs=1e-9)
    assert (y[1], vy[1], ay[1]) == pytest.approx((y_T, 0.0, 0.0), abs=1e-7)


def test_derivatives_are_consistent_with_positions():
    """v, a, j of the sampled polynomials are the time derivatives of x (central differences)."""
    t = np.linspace(0.0, 3.0, 3001)
    x, v, a, j = quartic_longitudinal(np.array([2.0]), np.array([18.0]), np.array([1.2]),
                                      np.array([15.0]), 3.0, t)
    h = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(x[0], h)[1:-1], v[0, 1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(v[0], h)[1:-1], a[0, 1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(a[0], h)[1:-1], j[0, 1:-1], atol=1e-5)
    y, vy, ay = quintic_lateral(np.array([1.8]), np.array([0.4]), np.array([-0.1]),
                                np.array([5.4]), 3.0, t)
    np.testing.assert_allclose(np.gradient(y[0], h)[1:-1], vy[0, 1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(vy[0], h)[1:-1], ay[0, 1:-1], atol=1e-5)


def test_default_sizes_and_ordering_follow_the_paper():
    cfg = LatticeConfig()
    sc = scene(ego=VehicleState(x_m=0.0, y_m=1.8, vx_mps=20.0, vy_mps=0.2, ax_mps2=0.5))
    ego, obj = sample_ego(sc, cfg), sample_object(sc, cfg)
    nxt = sample_next(ego, sc, cfg)
    assert (cfg.n_t, ego.n, obj.n, cfg.n_next, nxt.n) == (31, 35, 33, 33, 35 * 33)
    assert ego.x_m.shape == ego.jx_mps3.shape == (35, 31) and nxt.y_m.shape == (35 * 33, 31)
    np.testing.assert_allclose(ego.t_s, np.arange(31) * 0.1)
    np.testing.assert_allclose(nxt.t_s, 3.0 + np.arange(31) * 0.1)
    # row = i_lateral * n_speeds + i_speed
    np.testing.assert_array_equal(ego.lateral_target[::7], [0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(ego.terminal_speed_mps[:7], 20.0 + np.arange(-3, 4))
    np.testing.assert_allclose(ego.y_m[::7, -1], [1.8, 2.7, 3.6, 4.5, 5.4])
    np.testing.assert_allclose(ego.vx_mps[:, -1], ego.terminal_speed_mps)
    np.testing.assert_allclose(ego.ax_mps2[:, -1], 0.0, atol=1e-12)
    np.testing.assert_allclose(ego.vy_mps[:, -1], 0.0, atol=1e-12)
    np.testing.assert_allclose(obj.y_m[::11, -1], 5.4 + np.array([-0.3, 0.0, 0.3]))
    np.testing.assert_allclose(obj.lateral_target[::11], [-0.3, 0.0, 0.3])
    np.testing.assert_allclose(obj.vx_mps[:11, -1], 22.0 + np.linspace(-5.0, 3.0, 11))
    # next horizon starts where each ego candidate ends, LK / LC rows at fractions 0 / 1
    starts = nxt.x_m[:, 0].reshape(35, 33)
    np.testing.assert_allclose(starts, np.repeat(ego.x_m[:, -1:], 33, axis=1))
    np.testing.assert_allclose(nxt.y_m.reshape(35, 33, 31)[:, cfg.next_lk, -1], 1.8)
    np.testing.assert_allclose(nxt.y_m.reshape(35, 33, 31)[:, cfg.next_lc, -1], 5.4)
    np.testing.assert_array_equal(cfg.next_lk, np.arange(11))
    np.testing.assert_array_equal(cfg.next_lc, np.arange(22, 33))
    v_next = nxt.terminal_speed_mps.reshape(35, 33)
    np.testing.assert_allclose(v_next[:, :11], ego.terminal_speed_mps[:, None] + np.arange(-5, 6))
    # the same end states given as an array
    again = sample_next(end_states(ego), sc, cfg)
    np.testing.assert_array_equal(again.x_m, nxt.x_m)


def test_next_rows_equal_the_next_lattice_rows():
    cfg = LatticeConfig()
    sc = scene(ego=VehicleState(x_m=3.0, y_m=2.4, vx_mps=12.0, vy_mps=0.3, ax_mps2=-0.8))
    ego = sample_ego(sc, cfg)
    nxt = sample_next(ego, sc, cfg)
    shape = (ego.n, cfg.n_next, cfg.n_t)
    for frac, rows in ((0.0, cfg.next_lk), (1.0, cfg.next_lc)):
        x, vx, y_end = sample_next_rows(ego, sc, cfg, frac)
        np.testing.assert_allclose(x, nxt.x_m.reshape(shape)[:, rows], rtol=0, atol=1e-12)
        np.testing.assert_allclose(vx, nxt.vx_mps.reshape(shape)[:, rows], rtol=0, atol=1e-12)
        np.testing.assert_allclose(y_end, nxt.y_m.reshape(shape)[:, rows, -1], atol=1e-12)
    with pytest.raises(ConfigError, match='not in lattice.next_lateral_fractions'):
        sample_next_rows(ego, sc, cfg, 0.25)
    # the longitudinal rows of some candidates only: bit for bit those rows of all
    x, vx, y_end = sample_next_rows(ego, sc, cfg, 1.0)
    rows = np.array([4, 0, 30])
    xs, vs, ys = sample_next_rows(ego, sc, cfg, 1.0, rows)
    np.testing.assert_array_equal(xs, x[rows])
    np.testing.assert_array_equal(vs, vx[rows])
    np.testing.assert_array_equal(ys, y_end)


def test_lane_centre_reference_and_left_change():
    cfg = LatticeConfig(obj_lateral_reference='lane_centre')
    sc = scene(obj=VehicleState(x_m=-15.0, y_m=2.1, vx_mps=22.0),
               ego=VehicleState(x_m=0.0, y_m=5.4, vx_mps=20.0),
               road=Road(origin_center_y_m=5.4, target_center_y_m=1.8))
    obj = sample_object(sc, cfg)
    np.testing.assert_allclose(obj.y_m[::11, -1], 1.8 + np.array([-0.3, 0.0, 0.3]))
    np.testing.assert_allclose(obj.lateral_target[::11], obj.y_m[::11, -1] - 2.1)
    ego = sample_ego(sc, cfg)
    np.testing.assert_allclose(ego.y_m[::7, -1], [5.4, 4.5, 3.6, 2.7, 1.8])


@pytest.mark.parametrize('road', [Road(origin_center_y_m=1.8, target_center_y_m=5.4),
                                  Road(origin_center_y_m=5.4, target_center_y_m=1.8)])
def test_current_reference_places_partial_targets_on_what_remains(road):
    """Golden: a quarter of the lane change done (w0 = 0.25), the partial fractions 0.25, 0.5,
    0.75 of what remains end at progress 0.4375, 0.625, 0.8125; LK and LC stay the lane centres;
    from the origin centre both references give the same lattice."""
    span = road.target_center_y_m - road.origin_center_y_m
    at = road.origin_center_y_m + 0.25 * span
    sc = scene(ego=VehicleState(x_m=0.0, y_m=at, vx_mps=20.0), road=road)
    cur = sample_ego(sc, LatticeConfig(ego_lateral_reference='current'))
    progress = (cur.y_m[::7, -1] - road.origin_center_y_m) / span
    np.testing.assert_allclose(progress, [0.0, 0.4375, 0.625, 0.8125, 1.0], atol=1e-12)
    np.testing.assert_array_equal(cur.lateral_target[::7], [0.0, 0.25, 0.5, 0.75, 1.0])
    old = sample_ego(sc, LatticeConfig())
    np.testing.assert_allclose((old.y_m[::7, -1] - road.origin_center_y_m) / span,
                               [0.0, 0.25, 0.5, 0.75, 1.0], atol=1e-12)
    centred = scene(ego=VehicleState(x_m=0.0, y_m=road.origin_center_y_m, vx_mps=20.0),
                    road=road)
    np.testing.assert_array_equal(
        sample_ego(centred, LatticeConfig(ego_lateral_reference='current')).y_m,
        sample_ego(centred, LatticeConfig()).y_m)


@settings(max_examples=60, deadline=None)
@given(w0=st.floats(-0.5, 1.5))
def test_current_reference_partial_targets_lie_ahead_of_the_ego(w0):
    """Under 'current' every partial target is at or beyond the ego's clipped progress and short
    of the target centre, and the partial targets keep their order."""
    road = Road(origin_center_y_m=1.8, target_center_y_m=5.4)
    sc = scene(ego=VehicleState(x_m=0.0, y_m=1.8 + 3.6 * w0, vx_mps=20.0), road=road)
    prog = (sample_ego(sc, LatticeConfig(ego_lateral_reference='current')).y_m[::7, -1]
            - 1.8) / 3.6
    w = min(max(w0, 0.0), 1.0)
    assert prog[0] == pytest.approx(0.0, abs=1e-12) and prog[-1] == pytest.approx(1.0)
    assert np.all(prog[1:-1] >= w - 1e-12) and np.all(prog[1:-1] <= 1.0 + 1e-12)
    assert np.all(np.diff(prog[1:-1]) >= -1e-12)


def test_terminal_speeds_clip_at_the_minimum():
    sc = scene(ego=VehicleState(x_m=0.0, y_m=1.8, vx_mps=1.0),
               obj=VehicleState(x_m=-15.0, y_m=5.4, vx_mps=0.5))
    ego, obj = sample_ego(sc), sample_object(sc)
    assert ego.terminal_speed_mps.min() == 0.0 and obj.terminal_speed_mps.min() == 0.0
    np.testing.assert_allclose(ego.terminal_speed_mps[:7], [0, 0, 0, 1, 2, 3, 4])
    assert ego.n == 35                                   # duplicates kept: stable indices


def test_constant_speed_candidate_is_a_straight_line():
    sc = scene()
    ego = sample_ego(sc)
    k = 3                                                # fraction 0, offset 0
    np.testing.assert_allclose(ego.x_m[k], 20.0 * np.arange(31) * 0.1, atol=1e-12)
    np.testing.assert_allclose(ego.y_m[k], 1.8, atol=1e-12)
    for arr in (ego.ax_mps2, ego.ay_mps2, ego.jx_mps3, ego.vy_mps):
        np.testing.assert_allclose(arr[k], 0.0, atol=1e-12)


@pytest.mark.parametrize('kwargs, match', [
    ({'ego_lateral_fractions': ()}, 'ego_lateral_fractions is empty'),
    ({'obj_speed_offsets_mps': []}, 'obj_speed_offsets_mps is empty'),
    ({'next_speed_offsets_mps': ()}, 'next_speed_offsets_mps is empty'),
    ({'horizon_s': -3.0}, 'horizon_s must be > 0'),
    ({'dt_s': 0.0}, 'dt_s must be > 0'),
    ({'dt_s': 0.07}, 'whole multiple'),
    ({'min_speed_mps': -1.0}, 'min_speed_mps must be >= 0'),
    ({'ego_lateral_fractions': (0.0, 1.5)}, r'within \[0.0, 1.0\]'),
    ({'ego_speed_offsets_mps': (0.0, math.nan)}, 'finite'),
    ({'next_lateral_fractions': (0.0, 0.5)}, 'must contain 1.0'),
    ({'obj_lateral_reference': 'centre'}, 'obj_lateral_reference must be one of'),
    ({'ego_lateral_reference': 'start'}, 'ego_lateral_reference must be one of'),
    ({'ego_speed_offsets_mps': 'abc'}, 'list of numbers'),
])
def test_bad_lattice_config_says_what_is_wrong(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        LatticeConfig(**kwargs)


def test_nan_state_is_rejected():
    with pytest.raises(SceneError, match='finite'):
        VehicleState(x_m=math.nan, y_m=1.8, vx_mps=20.0)
    with pytest.raises(SceneError, match='finite'):
        sample_next(np.full((2, 6), math.nan), scene())
    with pytest.raises(SceneError, match=r'shape \(nE >= 1, 6\)'):
        sample_next(np.zeros((0, 6)), scene())


def test_yaml_lattice_section_equals_the_defaults():
    data = load_yaml(REPO / 'config' / 'core.yaml')
    assert from_mapping(LatticeConfig, data['lattice'], 'lattice') == LatticeConfig()
    with pytest.raises(ConfigError, match='unknown key'):
        from_mapping(LatticeConfig, {**data['lattice'], 'n_speeds': 7}, 'lattice')
