"""Weight-independent features: golden cases worked by hand, properties, the oracle, errors."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comm_planner.config import from_mapping, load_yaml
from comm_planner.core.features import (FEATURE_NAMES, I_ACCEL_X, I_ACCEL_Y, I_COLLISION,
                                        I_JERK, I_MD, I_SOCIAL, I_SPEED, I_THWB, I_THWF,
                                        FeatureConfig, SceneFeatures, compute_features,
                                        feature_scales)
from comm_planner.core.lattice import LatticeConfig
from comm_planner.core.scene import Road, Scene, VehicleState
from comm_planner.errors import ConfigError, SceneError
from features_oracle import oracle_features

REPO = Path(__file__).resolve().parents[1]
T_S = np.arange(31) * 0.1
Y_O, Y_C = 1.8, 5.4                     # origin / target lane centres [m]
# one object candidate at constant speed, five ego lateral targets at constant speed
ONE = LatticeConfig(ego_speed_offsets_mps=(0.0,), obj_lateral_offsets_m=(0.0,),
                    obj_speed_offsets_mps=(0.0,), next_speed_offsets_mps=(0.0,))
I_LK, I_LC = 0, 4                        # rows of fraction 0 / 1 in ONE's ego lattice
SMALL = LatticeConfig(ego_lateral_fractions=(0.0, 0.5, 1.0), ego_speed_offsets_mps=(-2.0, 1.0),
                      obj_lateral_offsets_m=(0.0, 0.27), obj_speed_offsets_mps=(-3.0, 0.0, 2.0),
                      next_speed_offsets_mps=(-2.0, 0.0, 3.0))
ECAP = math.exp(-10.0)


def lead(x0: float, v: float, y: float, length: float = 4.5) -> np.ndarray:
    """(31, 4) constant-speed leader: x, y, vx, length."""
    return np.stack([x0 + v * T_S, np.full(31, y), np.full(31, v), np.full(31, length)], axis=1)


def make_scene(ego: VehicleState | None = None, obj: VehicleState | None = None,
               kind: str = 'discretionary', lane_end: float = math.inf, **kw) -> Scene:
    return Scene(pair_id='t', index=0, t0_s=0.0, kind=kind,
                 ego=ego or VehicleState(x_m=0.0, y_m=Y_O, vx_mps=20.0),
                 obj=obj or VehicleState(x_m=-20.0, y_m=Y_C, vx_mps=20.0),
                 road=Road(origin_center_y_m=Y_O, target_center_y_m=Y_C,
                           origin_lane_end_x_m=lane_end), **kw)


# --------------------------------------------------------------------------------------------
# golden cases

def test_constant_speed_candidate_has_zero_comfort_features_and_speed_n_t_v():
    sf = compute_features(make_scene())
    k = 3                                       # lateral fraction 0, speed offset 0
    np.testing.assert_allclose(sf.f_ego[k, :, I_SPEED], 31 * 20.0)
    for i in (I_ACCEL_X, I_ACCEL_Y, I_JERK):
        np.testing.assert_allclose(sf.f_ego[k, :, i], 0.0, atol=1e-10)
    np.testing.assert_allclose(sf.f_ego_l0[k, :4], [620.0, 0.0, 0.0, 0.0], atol=1e-10)
    # a faster terminal speed: more speed, non-zero longitudinal comfort costs
    assert sf.f_ego[k + 1, 0, I_SPEED] > 620.0 and sf.f_ego[k + 1, 0, I_ACCEL_X] > 0.0


def test_time_headway_of_a_known_gap():
    # FV1 30 m ahead (front bumper), 5 m long, same speed: gap 25 m, THW 1.25 s every sample.
    # FV2 at 30 m in the target lane; the object 20 m behind the ego, 4.8 m long ego.
    sc = make_scene(lead_origin=lead(30.0, 20.0, Y_O, 5.0), lead_target=lead(30.0, 20.0, Y_C))
    sf = compute_features(sc, ONE)
    assert sf.f_ego[I_LK, 0, I_THWF] == pytest.approx(31 * math.exp(-1.25), rel=1e-12)
    assert sf.f_ego[I_LK, 0, I_THWB] == pytest.approx(31 * ECAP, rel=1e-12)  # nobody behind
    # object -> FV2: gap 30 - 4.5 + 20 = 45.5 m, THW 2.275 s (the ego stays in its lane)
    np.testing.assert_allclose(sf.thw_obj_lead[I_LK, 0], 45.5 / 20.0)
    assert sf.f_obj[I_LK, 0, I_THWF] == pytest.approx(31 * math.exp(-2.275), rel=1e-12)
    # virtual headway to the ego mapped into the target lane: (0 - 4.8 + 20) / 20 = 0.76 s
    np.testing.assert_allclose(sf.thw_obj_ego[:, 0], 15.2 / 20.0)
    # the changing ego: the object is behind it with weight w_t, FV2 ahead of it
    w = np.clip((sf.ego.y_m[I_LC] - Y_O) / (Y_C - Y_O), 0.0, 1.0)
    expect_b = np.sum((1 - w) * ECAP + w * math.exp(-0.76))
    expect_f = np.sum((1 - w) * math.exp(-1.25) + w * math.exp(-25.5 / 20.0))
    assert sf.f_ego[I_LC, 0, I_THWB] == pytest.approx(expect_b, rel=1e-12)
    assert sf.f_ego[I_LC, 0, I_THWF] == pytest.approx(expect_f, rel=1e-12)
    # the object's actual leader is the ego once w_t > 0.5 (and it is ahead), else FV2
    np.testing.assert_allclose(sf.thw_obj_lead[I_LC, 0], np.where(w > 0.5 + 1e-9, 0.76, 2.275))


def test_missing_or_far_vehicles_give_the_cap():
    sc = make_scene(obj=VehicleState(x_m=-900.0, y_m=Y_C, vx_mps=20.0),
                    lead_origin=lead(1000.0, 20.0, Y_O))
    sf = compute_features(sc, ONE)
    np.testing.assert_allclose(sf.f_ego[:, 0, I_THWF], 31 * ECAP, rtol=1e-12)
    np.testing.assert_allclose(sf.f_ego[:, 0, I_THWB], 31 * ECAP, rtol=1e-12)
    np.testing.assert_allclose(sf.thw_obj_lead, 10.0)          # no FV2: cap
    np.testing.assert_allclose(sf.thw_obj_ego, 10.0)           # 900 m away: capped
    np.testing.assert_allclose(sf.f_obj[..., I_THWB], 31 * ECAP)


@pytest.mark.parametrize('dx, dy, hit', [
    (-4.8 - 0.1, 0.0, False),   # object front 0.1 m behind the ego's rear
    (-4.8 + 0.1, 0.0, True),    # 0.1 m overlap
    (0.0, 1.95, False),         # side by side, 0.05 m lateral clearance (widths 1.9)
    (0.0, 1.85, True),          # 0.05 m lateral overlap
    (6.0, 0.0, False),          # object ahead, 1.2 m gap to its rear
])
def test_collision_is_counted_when_boxes_overlap_and_only_then(dx, dy, hit):
    fc = FeatureConfig(collision_margin_long_m=0.0, collision_margin_lat_m=0.0)
    lc = dataclasses.replace(ONE, obj_lateral_offsets_m=(0.0,))
    sc = make_scene(obj=VehicleState(x_m=dx, y_m=Y_O + dy, vx_mps=20.0))
    sf = compute_features(sc, lc, fc)
    expect = 31 if hit else 0
    assert sf.f_ego[I_LK, 0, I_COLLISION] == expect
    assert sf.f_obj[I_LK, 0, I_COLLISION] == expect
    # the margin widens the boxes: 0.1 m apart counts with a 0.5 m margin
    if dx == -4.9:
        sf_m = compute_features(sc, lc, FeatureConfig(collision_margin_long_m=0.5))
        assert sf_m.f_ego[I_LK, 0, I_COLLISION] == 31


def test_collision_with_a_leader_counts_for_the_ego():
    sc = make_scene(lead_origin=lead(3.0, 20.0, Y_O))        # FV1's rear 1.5 m inside the ego
    sf = compute_features(sc, ONE)
    assert sf.f_ego[I_LK, 0, I_COLLISION] == 31 and sf.f_obj[I_LK, 0, I_COLLISION] == 0


def test_social_impact_is_idm_braking_of_the_object_behind():
    # the ego already in the target lane (w = 1), 15 m/s; object 20 m behind at 20 m/s:
    # gap(t) = 0 - 4.8 + 20 - 5 t, braking 5^2 / (2 max(gap, 2))
    sc = make_scene(ego=VehicleState(x_m=0.0, y_m=Y_C, vx_mps=15.0))
    sf = compute_features(sc, ONE)
    gap = 15.2 - 5.0 * T_S
    expect = np.sum(25.0 / (2.0 * np.maximum(gap, 2.0)))
    assert sf.f_ego[I_LC, 0, I_SOCIAL] == pytest.approx(expect, rel=1e-12)
    assert sf.f_obj[I_LC, 0, I_SOCIAL] == 0.0                 # the ego is not behind it
    # an ego staying in its lane imposes nothing; a slower object is not braked
    keep = compute_features(make_scene(ego=VehicleState(x_m=0.0, y_m=Y_O, vx_mps=15.0)), ONE)
    assert keep.f_ego[I_LK, 0, I_SOCIAL] == 0.0
    slow = compute_features(make_scene(ego=VehicleState(x_m=0.0, y_m=Y_C, vx_mps=25.0)), ONE)
    assert slow.f_ego[I_LC, 0, I_SOCIAL] == 0.0


def test_incentive_condition_worked_values():
    sc = make_scene(lead_origin=lead(60.0, 15.0, Y_O), lead_target=lead(80.0, 25.0, Y_C))
    sf = compute_features(sc)
    # v_LK = min(v_E(T), 15) = 15, v_LC = min(20, 25) = 20
    np.testing.assert_allclose(sf.c_if, 0.75)
    sc = make_scene(lead_origin=lead(60.0, 30.0, Y_O), lead_target=lead(80.0, 25.0, Y_C))
    sf = compute_features(sc)
    np.testing.assert_allclose(sf.c_if, np.minimum(1.0, sf.ego.terminal_speed_mps / 20.0))
    assert sf.c_if.min() == pytest.approx(17.0 / 20.0)


def test_md_grows_as_the_ego_nears_the_lane_end():
    prev = None
    for end in (400.0, 300.0, 250.0, 200.0, 150.0, 100.0, 70.0):
        sf = compute_features(make_scene(kind='mandatory', lane_end=end), ONE)
        md = sf.f_ego[:, 0, I_MD]
        assert md[I_LK] == 0.0                                # no lateral progress, no reward
        x_T = sf.ego.x_m[I_LC, -1]
        u = min(max(1.0 - (end - x_T) / 200.0, 0.0), 1.0)
        assert md[I_LC] == pytest.approx(math.exp(sf.c_cf[I_LC, 0]) * u, rel=1e-12)
        if prev is not None:
            assert np.all(md >= prev) and md[I_LC] > prev[I_LC] or md[I_LC] == 0.0
        prev = md
    assert prev[I_LC] > 0.0
    # a through lane: L_C = x_E(0) + L_ref, u = distance covered / L_ref = 60 / 200
    sf = compute_features(make_scene(), ONE)
    assert sf.f_ego[I_LC, 0, I_MD] == pytest.approx(math.exp(sf.c_cf[I_LC, 0]) * 0.3)


def test_affordance_conditions_are_monotone_in_the_gaps():
    """Moving the object back (while it stays behind the ego) never lowers C_CF or C_LC;
    moving FV2 further ahead never lowers C_CF."""
    base = dict(lead_target=lead(40.0, 20.0, Y_C), lead_origin=lead(50.0, 18.0, Y_O))
    prev = None
    for x_obj in (-8.0, -10.0, -14.0, -20.0, -30.0, -45.0):
        sf = compute_features(make_scene(obj=VehicleState(x_m=x_obj, y_m=Y_C, vx_mps=20.0),
                                         **base))
        behind = sf.ego.x_m[:, None, -1] > sf.obj.x_m[None, :, -1]
        if prev is not None:
            keep = behind & prev[2]
            assert np.all(sf.c_cf[keep] >= prev[0][keep] - 1e-15)
            assert np.all(sf.c_lc >= prev[1] - 1e-15)
            assert np.any(sf.c_cf[keep] > prev[0][keep])
        prev = (sf.c_cf, sf.c_lc, behind)
    prev = None
    for x_lead in (12.0, 20.0, 30.0, 50.0, 80.0):
        sf = compute_features(make_scene(lead_target=lead(x_lead, 20.0, Y_C)))
        if prev is not None:
            assert np.all(sf.c_cf >= prev - 1e-15) and np.any(sf.c_cf > prev)
        prev = sf.c_cf


def test_next_horizon_worked_values():
    # FV2 24.5 + 20 t (4.5 m long), FV1 44.5 + 20 t, all at 20 m/s like the ego; the object far
    # behind. Over the next horizon (leaders continued at constant speed) the LC next move has
    # a 20 m gap (THW 1 s) to FV2, the LK next move a 40 m gap (2 s) to FV1.
    sc = make_scene(obj=VehicleState(x_m=-500.0, y_m=Y_C, vx_mps=20.0),
                    lead_target=lead(24.5, 20.0, Y_C), lead_origin=lead(44.5, 20.0, Y_O))
    sf = compute_features(sc, ONE)
    np.testing.assert_allclose(sf.next_d_front, 31 * (math.exp(-1.0) - math.exp(-2.0)))
    np.testing.assert_allclose(sf.next_rear, 31 * ECAP)       # (60 - 4.8 + 440) / 20 > cap
    # md of the LC next move: C_CF = sigmoid(big) * sigmoid((1 - 1) / 0.3) = 1/2, w = 1,
    # u = 1 - (200 - 120) / 200 = 0.6 (through lane, L_C = x_E(0) + 200)
    np.testing.assert_allclose(sf.next_md, math.exp(0.5) * 0.6, rtol=1e-9)


def test_human_matching_finds_the_candidate_the_human_drove():
    probe = compute_features(make_scene(lead_target=lead(40.0, 20.0, Y_C)))
    e, o = 17, 25
    ego_f = np.stack([probe.ego.x_m[e], probe.ego.y_m[e]], axis=1) + [0.3, -0.1]
    obj_f = np.stack([probe.obj.x_m[o], probe.obj.y_m[o]], axis=1)
    sf = compute_features(make_scene(lead_target=lead(40.0, 20.0, Y_C), ego_future=ego_f,
                                     obj_future=obj_f))
    assert (sf.human_ego, sf.human_obj) == (e, o)
    assert sf.human_ego_err_m == pytest.approx(math.hypot(0.3, 0.1))
    assert sf.human_obj_err_m == pytest.approx(0.0, abs=1e-12)
    assert probe.human_ego is None and probe.human_ego_err_m is None


def test_feature_scales_are_mean_absolute_values_over_both_agents():
    scenes = [make_scene(lead_target=lead(40.0, 20.0, Y_C)),
              make_scene(obj=VehicleState(x_m=-30.0, y_m=Y_C, vx_mps=24.0),
                         lead_origin=lead(30.0, 15.0, Y_O))]
    feats = [compute_features(s) for s in scenes]
    scales = feature_scales(feats)
    stacked = np.concatenate([np.abs(f).reshape(-1, 9) for sf in feats
                              for f in (sf.f_ego, sf.f_obj)])
    manual = stacked.mean(axis=0)
    assert scales.shape == (len(FEATURE_NAMES),)
    np.testing.assert_allclose(scales, np.where(manual > 0, manual, 1.0), rtol=1e-12)
    assert manual[I_COLLISION] == 0.0 and scales[I_COLLISION] == 1.0   # nothing collides
    with pytest.raises(SceneError, match='at least one'):
        feature_scales([])


def test_default_shapes_and_ranges():
    sc = make_scene(lead_target=lead(35.0, 21.0, Y_C), lead_origin=lead(25.0, 16.0, Y_O),
                    kind='mandatory', lane_end=180.0)
    sf = compute_features(sc)
    nE, nO, n_t = 35, 33, 31
    shapes = {'f_ego': (nE, nO, 9), 'f_ego_l0': (nE, 9), 'f_obj': (nE, nO, 9),
              'thw_obj_lead': (nE, nO, n_t), 'thw_obj_ego': (nE, nO, n_t),
              'next_d_front': (nE, nO), 'next_rear': (nE, nO), 'next_md': (nE, nO),
              'c_cf': (nE, nO), 'c_lc': (nE, nO), 'c_if': (nE,)}
    for name, shape in shapes.items():
        arr = getattr(sf, name)
        assert arr.shape == shape and arr.dtype == np.float64, name
        assert np.isfinite(arr).all(), name
    for name in ('thw_obj_lead', 'thw_obj_ego'):
        assert getattr(sf, name).min() >= 0.0 and getattr(sf, name).max() <= 10.0
    assert np.all(sf.f_obj[..., I_MD] == 0.0)


# --------------------------------------------------------------------------------------------
# properties and the oracle

@st.composite
def scenes(draw, kind=None):
    f = st.floats
    ego = VehicleState(x_m=0.0, y_m=Y_O + draw(f(-0.6, 1.2)), vx_mps=draw(f(0.0, 30.0)),
                       vy_mps=draw(f(-0.5, 0.8)), ax_mps2=draw(f(-3.0, 2.0)),
                       ay_mps2=draw(f(-0.3, 0.3)), length_m=draw(f(3.5, 6.0)))
    # bumpers exactly level (or within round-off) are a tie of the role rules ("ahead" means
    # strictly ahead); keep the generated positions away from such ties
    away = f(-40.0, 15.0).filter(lambda v: abs(v) > 1e-3)
    obj = VehicleState(x_m=draw(away), y_m=Y_C + draw(f(-0.4, 0.4)),
                       vx_mps=draw(f(0.0, 30.0)), ax_mps2=draw(f(-3.0, 2.0)),
                       length_m=draw(f(3.5, 6.0)))
    leads = {}
    if draw(st.booleans()):
        leads['lead_target'] = lead(draw(f(-10.0, 60.0).filter(lambda v: abs(v - obj.x_m) > 1e-3
                                                              and abs(v) > 1e-3)),
                                    draw(f(0.0, 30.0)), Y_C,
                                    draw(f(3.5, 12.0)))
    if draw(st.booleans()):
        leads['lead_origin'] = lead(draw(f(2.0, 60.0)), draw(f(0.0, 30.0)), Y_O)
    kind = kind or draw(st.sampled_from(['mandatory', 'discretionary']))
    end = draw(f(30.0, 300.0)) if kind == 'mandatory' else math.inf
    return make_scene(ego=ego, obj=obj, kind=kind, lane_end=end, **leads)


@settings(max_examples=12, deadline=None)
@given(sc=scenes())
def test_vectorised_features_equal_the_naive_oracle(sc):
    fc = FeatureConfig()
    sf = compute_features(sc, SMALL, fc)
    ref = oracle_features(sc, SMALL, fc)
    for name, expect in ref.items():
        np.testing.assert_allclose(getattr(sf, name), expect, rtol=1e-10, atol=1e-10,
                                   err_msg=name)


def test_a_leader_that_changes_mid_horizon_equals_the_oracle():
    # FV2 is replaced at t = 1.5 s by a longer vehicle further ahead (a new leader id)
    lt = lead(25.0, 18.0, Y_C)
    lt[15:] = lead(40.0, 22.0, Y_C, 12.0)[15:]
    sc = make_scene(obj=VehicleState(x_m=-12.0, y_m=Y_C, vx_mps=21.0), lead_target=lt,
                    lead_origin=lead(35.0, 16.0, Y_O))
    fc = FeatureConfig()
    sf, ref = compute_features(sc, SMALL, fc), oracle_features(sc, SMALL, fc)
    for name, expect in ref.items():
        np.testing.assert_allclose(getattr(sf, name), expect, rtol=1e-10, atol=1e-10,
                                   err_msg=name)


@settings(max_examples=25, deadline=None)
@given(sc=scenes())
def test_conditions_are_bounded(sc):
    sf = compute_features(sc)
    for name in ('c_cf', 'c_lc', 'c_if'):
        arr = getattr(sf, name)
        assert np.all((arr >= 0.0) & (arr <= 1.0)), name
    assert np.isfinite(sf.f_ego).all() and np.isfinite(sf.f_obj).all()
    assert np.all(sf.f_ego[..., I_MD] <= math.e + 1e-12)      # exp(C_SF) w_T u <= e


def _mirror(sc: Scene) -> Scene:
    """The same scene with the lanes mirrored (a change to the other side)."""
    def v(s: VehicleState) -> VehicleState:
        return dataclasses.replace(s, y_m=10.0 - s.y_m, vy_mps=-s.vy_mps, ay_mps2=-s.ay_mps2)

    def a(arr):
        if arr is None:
            return None
        arr = arr.copy()
        arr[:, 1] = 10.0 - arr[:, 1]
        return arr
    road = dataclasses.replace(sc.road, origin_center_y_m=10.0 - sc.road.origin_center_y_m,
                               target_center_y_m=10.0 - sc.road.target_center_y_m)
    return dataclasses.replace(sc, ego=v(sc.ego), obj=v(sc.obj), road=road,
                               lead_target=a(sc.lead_target), lead_origin=a(sc.lead_origin))


def _shift(sc: Scene, dx: float) -> Scene:
    def v(s: VehicleState) -> VehicleState:
        return dataclasses.replace(s, x_m=s.x_m + dx)

    def a(arr):
        if arr is None:
            return None
        arr = arr.copy()
        arr[:, 0] += dx
        return arr
    road = dataclasses.replace(sc.road, origin_lane_end_x_m=sc.road.origin_lane_end_x_m + dx)
    return dataclasses.replace(sc, ego=v(sc.ego), obj=v(sc.obj), road=road,
                               lead_target=a(sc.lead_target), lead_origin=a(sc.lead_origin))


FIELDS = ('f_ego', 'f_ego_l0', 'f_obj', 'thw_obj_lead', 'thw_obj_ego', 'next_d_front',
          'next_rear', 'next_md', 'c_cf', 'c_lc', 'c_if')


@settings(max_examples=15, deadline=None)
@given(sc=scenes(), dx=st.floats(-500.0, 500.0))
def test_features_do_not_depend_on_the_side_or_the_origin_of_x(sc, dx):
    # the object's lateral offsets are to its right/left, so mirror with the centred one only
    sym = dataclasses.replace(SMALL, obj_lateral_offsets_m=(0.0,))
    for other, lc in ((_mirror(sc), sym), (_shift(sc, dx), SMALL)):
        sf, sf2 = compute_features(sc, lc), compute_features(other, lc)
        for name in FIELDS:
            np.testing.assert_allclose(getattr(sf2, name), getattr(sf, name), rtol=1e-9,
                                       atol=1e-8, err_msg=name)


# --------------------------------------------------------------------------------------------
# bad input

def test_bad_scene_input_raises_clear_errors():
    with pytest.raises(SceneError, match='finite'):
        VehicleState(x_m=0.0, y_m=math.nan, vx_mps=20.0)
    with pytest.raises(SceneError, match='positive'):
        VehicleState(x_m=0.0, y_m=1.8, vx_mps=20.0, length_m=-4.0)
    with pytest.raises(SceneError, match='31 rows'):
        compute_features(make_scene(lead_target=lead(30.0, 20.0, Y_C)[:20]))
    with pytest.raises(SceneError, match='lengths'):
        compute_features(make_scene(lead_target=lead(30.0, 20.0, Y_C, length=-1.0)))
    with pytest.raises(SceneError, match='31 rows'):
        compute_features(make_scene(ego_future=np.zeros((5, 2))))
    with pytest.raises(SceneError, match='expected a core.scene.Scene'):
        compute_features({'ego': None})                        # type: ignore[arg-type]
    # a NaN smuggled past the dataclass check is still caught
    sc = make_scene()
    object.__setattr__(sc.ego, 'vx_mps', math.nan)
    with pytest.raises(SceneError, match='NaN'):
        compute_features(sc)


@pytest.mark.parametrize('kwargs, match', [
    ({'thw_cap_s': 0.0}, 'thw_cap_s must be a finite number > 0'),
    ({'collision_margin_long_m': -0.1}, 'collision_margin_long_m must be a finite number >= 0'),
    ({'l_ref_m': math.inf}, 'l_ref_m'),
    ({'s_thw_s': -1.0}, 's_thw_s'),
    ({'obj_lead_switch': 1.0}, r'obj_lead_switch must be in \[0, 1\)'),
    ({'leader_width_m': 'wide'}, 'leader_width_m'),
])
def test_bad_feature_config_says_what_is_wrong(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        FeatureConfig(**kwargs)


def test_empty_lattice_is_refused():
    with pytest.raises(ConfigError, match='empty'):
        compute_features(make_scene(), LatticeConfig(obj_speed_offsets_mps=()))


def test_yaml_features_section_equals_the_defaults():
    data = load_yaml(REPO / 'config' / 'core.yaml')
    assert from_mapping(FeatureConfig, data['features'], 'features') == FeatureConfig()


def test_scene_features_container_keeps_the_contract_fields():
    names = [f.name for f in dataclasses.fields(SceneFeatures)]
    assert names[:15] == ['ego', 'obj', 'f_ego', 'f_ego_l0', 'f_obj', 'thw_obj_lead',
                          'thw_obj_ego', 'next_d_front', 'next_rear', 'next_md', 'c_cf', 'c_lc',
                          'c_if', 'human_ego', 'human_obj']
