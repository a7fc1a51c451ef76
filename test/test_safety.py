"""The safety gate (core/safety.py): hand-worked rules, golden scenes where the game's choice
collides and the gated one does not, and a property test against an explicit braking
simulation (an oracle that steps the braking case in time instead of using the RSS formula)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from comm_planner.config import from_mapping, to_mapping
from comm_planner.core.features import compute_features, feature_scales
from comm_planner.core.game import default_weights
from comm_planner.core.idm import IdmParams
from comm_planner.core.lattice import LatticeConfig, sample_ego, sample_object
from comm_planner.core.plan import CoreConfig, plan_scene
from comm_planner.io.model import load_core_config
from comm_planner.core.safety import (GATE_RULES, SafetyConfig, check, fallback_candidate,
                                      gate)
from comm_planner.core.scene import Road, VehicleState, snapshot_scene
from comm_planner.errors import ConfigError

ROAD = Road(origin_center_y_m=5.4, target_center_y_m=1.8, lane_width_m=3.6)
CFG = SafetyConfig(follower_model='idm')   # the IDM's b_safe cases by hand (acc: below)
LAT = LatticeConfig()
RULE = {r: i for i, r in enumerate(GATE_RULES)}


def scene(ego_v=15.0, obj=(-30.0, 1.8, 15.0), lead_target=None, lead_origin=None, others=None,
          road=ROAD, ego_y=5.4):
    """A straight two-lane scene: the ego at x = 0 in the origin lane (y 5.4), the object in the
    target lane (y 1.8); vehicles as (x front, y, vx, length[, width])."""
    ego = VehicleState(0.0, ego_y, ego_v, length_m=4.8, width_m=1.9)
    o = VehicleState(obj[0], obj[1], obj[2], length_m=4.8, width_m=1.9)
    return snapshot_scene('T', 0, 0.0, 'discretionary', ego, o, road, lead_target,
                          lead_origin, LAT.n_t, LAT.dt_s,
                          None if others is None else np.asarray(others, dtype=float))


def run_check(sc, p_obj=None, cfg=CFG):
    ego, obj = sample_ego(sc, LAT), sample_object(sc, LAT)
    if p_obj is None:
        p_obj = np.full((ego.n, obj.n), 1.0 / obj.n)
    return ego, obj, check(sc, ego, obj, p_obj, cfg)


# ---- configuration -------------------------------------------------------------------------

def test_core_yaml_safety_section_equals_the_defaults():
    assert load_core_config().safety == SafetyConfig()
    assert CoreConfig().safety.enabled


@pytest.mark.parametrize('key,value,match', [
    ('response_time_s', -0.1, 'response_time_s must be a finite number >= 0'),
    ('ego_brake_mps2', 0.0, 'ego_brake_mps2 must be a finite number > 0'),
    ('b_safe_mps2', math.inf, 'b_safe_mps2 must be a finite number > 0'),
    ('obj_min_prob', 1.0, r'obj_min_prob must be in \[0, 1\)'),
    ('enabled', 'yes', 'enabled must be true or false'),
])
def test_bad_settings_are_refused_with_the_key(key, value, match):
    with pytest.raises(ConfigError, match=match):
        from_mapping(SafetyConfig, {**to_mapping(SafetyConfig()), key: value}, 'core.yaml')


def test_unknown_safety_key_names_the_key():
    with pytest.raises(ConfigError, match=r'unknown key\(s\) b_saf'):
        from_mapping(CoreConfig, {'safety': {'b_saf': 4.0}}, 'core.yaml')


# ---- the rules, by hand --------------------------------------------------------------------

def test_rss_distance_by_hand():
    """A leader 10 m ahead (gap from the ego's front to its rear) at 10 m/s, the ego at 15 m/s:
    d_min = 15 * 0.5 + 15^2 / 16 - 10^2 / 16 = 7.5 + 14.06 - 6.25 = 15.3 m > 10 m, and no LK
    candidate can open the gap by 5 m within 0.1 s: every LK candidate fails. With the leader
    60 m ahead, the gap after 3 s is at least 60 - 3 * (18 - 10) = 36 m > d_min(18, 10) =
    9 + 20.25 - 6.25 = 23 m: none fails. A leader in the other lane concerns only the
    candidates that enter it."""
    assert (CFG.response_time_s, CFG.ego_brake_mps2, CFG.other_brake_max_mps2) == (0.5, 8, 8)
    lead = (10.0 + 4.8, 5.4, 10.0, 4.8)
    ego, _, failed = run_check(scene(lead_origin=lead))
    lk = np.flatnonzero(ego.lateral_target == 0.0)
    assert failed[lk, RULE['rss_front']].all()
    ego, _, failed = run_check(scene(lead_origin=(60.0 + 4.8, 5.4, 10.0, 4.8)))
    assert not failed[:, RULE['rss_front']].any()
    ego, _, failed = run_check(scene(lead_target=(10.0 + 4.8, 1.8, 10.0, 4.8),
                                     obj=(-200.0, 1.8, 15.0)))
    assert not failed[lk, RULE['rss_front']].any()
    assert failed[np.flatnonzero(ego.lateral_target == 1.0), RULE['rss_front']].any()


def test_rss_formula_threshold_is_exact():
    """A constant-speed ego (offset 0, LK) at 15 m/s behind a 15 m/s leader: d_min =
    v rho + v^2 / (2 b_ego) - v^2 / (2 b_V) at every t (7.5 m with the shipped b_ego = b_V);
    a gap 0.1 m above it passes, 0.1 m below fails."""
    ego_row = 0 * 7 + 3          # fraction 0, speed offset 0
    d = (15 * CFG.response_time_s + 15 ** 2 / (2 * CFG.ego_brake_mps2)
         - 15 ** 2 / (2 * CFG.other_brake_max_mps2))
    for gap, fails in ((d + 0.1, False), (d - 0.1, True)):
        _, _, failed = run_check(scene(lead_origin=(gap + 4.8, 5.4, 15.0, 4.8),
                                       obj=(-200.0, 1.8, 15.0)))
        assert bool(failed[ego_row, RULE['rss_front']]) is fails, gap


def test_b_safe_by_hand():
    """The new follower in the target lane at 20 m/s, 8 m behind the ego's rear, the ego at
    15 m/s entering its lane: IDM s* = 2 + 20 * 1.6 + 20 * 5 / (2 sqrt(0.73 * 1.67)) = 79.8 m,
    a = 0.73 (1 - (20/33.3)^4 - (79.8 / 8)^2) << -4: every candidate that enters fails b_safe,
    every LK candidate passes (the follower is not in its lane)."""
    idm = IdmParams()
    s_star = 2 + 20 * 1.6 + 20 * 5 / (2 * math.sqrt(0.73 * 1.67))
    a = 0.73 * (1 - (20 / idm.v0_mps) ** 4 - (s_star / 8.0) ** 2)
    assert idm.accel(20.0, 8.0, 15.0) == pytest.approx(max(a, -9.0))
    ego, _, failed = run_check(scene(obj=(-4.8 - 8.0, 1.8, 20.0)))
    lk = ego.lateral_target == 0.0
    assert not failed[lk, RULE['b_safe']].any()
    assert failed[ego.lateral_target == 1.0, RULE['b_safe']].all()
    # far behind (80 m) and slower: nothing imposed
    _, _, failed = run_check(scene(obj=(-80.0, 1.8, 14.0)))
    assert not failed[:, RULE['b_safe']].any()


def test_acc_model_by_hand():
    """The ACC model (Kesting, Treiber & Helbing 2010) by hand, IDM of Treiber et al. Table I.
    Cut-in at the follower's own speed (v = v_l = 25 m/s, s = 15 m, a_l = 0): the IDM brakes at
    a = 0.73 (1 - (25/33.3)^4 - (42/15)^2) = -5.22 m/s^2; the CAH is 0 (v_l (v - v_l) = 0 <= 0,
    a_CAH = v^2 * 0 / v_l^2); a_IDM < a_CAH, so a_ACC = 0.01 a_IDM + 0.99 (0 + 1.67
    tanh(a_IDM / 1.67)) = -1.70: a gentle response, within b_safe = 4. A faster follower
    (v = 30, v_l = 20, s = 15, a_l = 0): v_l (v - v_l) = 200 > 0, a_CAH = 0 - 10^2 / 30 =
    -3.33 (the deceleration that just avoids the collision); the IDM is at its -9 clip;
    a_ACC = -0.09 + 0.99 (-3.33 + 1.67 tanh(-5.67 / 1.67)) = -5.04 < -4. A braking leader
    (v = v_l = 20, s = 10, a_l = -2): v_l (v - v_l) = 0 <= 40, a_CAH = 400 (-2) / (400 + 40)
    = -1.82; a leader 30 m ahead: the IDM's -0.30 is above that CAH, and the ACC is the IDM."""
    idm = IdmParams()
    a_idm = 0.73 * (1 - (25 / idm.v0_mps) ** 4 - (42.0 / 15.0) ** 2)
    assert idm.accel(25.0, 15.0, 25.0) == pytest.approx(a_idm) and a_idm == pytest.approx(-5.224,
                                                                                          abs=1e-3)
    want = 0.01 * a_idm + 0.99 * 1.67 * math.tanh(a_idm / 1.67)
    assert float(idm.acc_accel_array(25.0, 15.0, 25.0, 0.0)) == pytest.approx(want, rel=1e-12)
    assert want == pytest.approx(-1.699, abs=1e-3)
    cah = -100.0 / 30.0
    want = 0.01 * -9.0 + 0.99 * (cah + 1.67 * math.tanh((-9.0 - cah) / 1.67))
    assert float(idm.acc_accel_array(30.0, 15.0, 20.0, 0.0)) == pytest.approx(want, rel=1e-12)
    assert want == pytest.approx(-5.04, abs=1e-2)
    cah = 400 * -2.0 / (400 + 40)
    a_idm = idm.accel(20.0, 10.0, 20.0)
    assert a_idm < cah
    want = 0.01 * a_idm + 0.99 * (cah + 1.67 * math.tanh((a_idm - cah) / 1.67))
    assert float(idm.acc_accel_array(20.0, 10.0, 20.0, -2.0)) == pytest.approx(want, rel=1e-12)
    a_idm = idm.accel(20.0, 30.0, 20.0)
    assert a_idm > 400 * -2.0 / (400 + 120)
    assert float(idm.acc_accel_array(20.0, 30.0, 20.0, -2.0)) == a_idm
    # where the IDM asks for less braking than the CAH, the ACC is the IDM (free road, far leader)
    assert float(idm.acc_accel_array(20.0, 200.0, 25.0, 0.0)) == idm.accel(20.0, 200.0, 25.0)
    # broadcast over arrays, and never below the physical limit
    a = idm.acc_accel_array(np.array([30.0, 40.0]), np.array([15.0, 0.0]), 0.0, -8.0)
    assert a.shape == (2,) and (a >= -idm.b_max_mps2).all()


def test_b_safe_with_the_acc_follower_admits_a_cut_in_at_its_speed():
    """The follower 12 m behind the ego's rear at the ego's speed (20 m/s): at that gap the
    IDM follower brakes at 0.73 (1 - (20/33.3)^4 - (34/12)^2) = -5.2 m/s^2, beyond b_safe, the
    ACC follower (no approach: a_CAH >= 0) at about -1.7: fewer entering candidates fail b_safe
    with it, and none that passes with the IDM; a follower 10 m/s faster fails with both."""
    sc = scene(ego_v=20.0, obj=(-4.8 - 12.0, 1.8, 20.0))
    acc = dataclasses.replace(CFG, follower_model='acc')
    ego, _, f_idm = run_check(sc)
    _, _, f_acc = run_check(sc, cfg=acc)
    enter = ego.lateral_target == 1.0
    assert f_idm[enter, RULE['b_safe']].sum() > f_acc[enter, RULE['b_safe']].sum()
    assert not (f_acc[:, RULE['b_safe']] & ~f_idm[:, RULE['b_safe']]).any()
    sc = scene(ego_v=20.0, obj=(-4.8 - 12.0, 1.8, 30.0))
    _, _, f_acc = run_check(sc, cfg=acc)
    assert f_acc[enter, RULE['b_safe']].all()
    with pytest.raises(ConfigError, match='follower_model must be one of idm, acc'):
        from_mapping(SafetyConfig, {**to_mapping(SafetyConfig()), 'follower_model': 'gipps'},
                     'core.yaml')


def test_overlap_with_others_and_plausible_object_responses():
    """A car of `others` standing in the target lane 35 m ahead: every candidate entering the
    target lane reaches it once inside the lane; the object beside the ego: every candidate
    entering overlaps it under its responses."""
    ego, _, failed = run_check(scene(others=[(35.0 + 4.8, 1.8, 0.0, 4.8, 1.9)],
                                     obj=(-200.0, 1.8, 15.0)))
    assert failed[ego.lateral_target == 1.0, RULE['overlap']].all()
    assert not failed[ego.lateral_target == 0.0, RULE['overlap']].any()
    # the object right beside the ego: entering overlaps it under its responses
    sc = scene(obj=(2.0, 1.8, 15.0))
    ego, obj = sample_ego(sc, LAT), sample_object(sc, LAT)
    p = np.full((ego.n, obj.n), 1.0 / obj.n)
    assert check(sc, ego, obj, p, CFG)[ego.lateral_target == 1.0, RULE['overlap']].all()


def test_object_responses_count_where_plausible():
    """The object 0.3 m behind the ego's rear at 12 m/s, the ego at 15 m/s slowing to 12 m/s
    into its lane (candidate 28: LC, -3 m/s). At constant speed the object falls back; its
    response +3 m/s (candidate 21: 12 -> 15 m/s) closes the gap back to 0.3 m < the 0.5 m
    clearance at 3 s (both quartics move 1.5 m/s * 3 s apart and back). The candidate fails
    `overlap` exactly when the game gives that response probability >= obj_min_prob."""
    sc = scene(obj=(-4.8 - 0.3, 1.8, 12.0))
    ego, obj = sample_ego(sc, LAT), sample_object(sc, LAT)
    assert ego.lateral_target[28] == 1.0 and ego.terminal_speed_mps[28] == 12.0
    assert obj.terminal_speed_mps[21] == 15.0 and obj.lateral_target[21] == 0.0
    for j, fails in ((21, True), (11, False)):          # +3 m/s, -5 m/s
        p = np.zeros((ego.n, obj.n))
        p[:, j] = 1.0
        assert bool(check(sc, ego, obj, p, CFG)[28, RULE['overlap']]) is fails
    p = np.full((ego.n, obj.n), 0.9e-3)                 # below obj_min_prob: ignored
    p[:, 11] = 1.0 - 0.9e-3 * (obj.n - 1)
    assert not check(sc, ego, obj, p, CFG)[28, RULE['overlap']]


def test_lane_end():
    """The origin lane ends 30 m ahead: every LK candidate is in it beyond 30 m (12 .. 18 m/s
    for 3 s); the slowest LC candidate reaches 30 m at about 2.2 s, when its lateral progress
    is 0.87 (y = 2.27 m, 3.1 m from the origin centre > (3.6 + 1.9) / 2): it passes; the
    fastest reaches 30 m at 1.9 s with its footprint still over the lane line: it fails."""
    road = dataclasses.replace(ROAD, origin_lane_end_x_m=30.0)
    ego, _, failed = run_check(scene(road=road, obj=(-200.0, 1.8, 15.0)))
    assert failed[ego.lateral_target == 0.0, RULE['lane_end']].all()
    lc = np.flatnonzero(ego.lateral_target == 1.0)
    v = ego.terminal_speed_mps[lc]
    slow, fast = lc[np.argmin(v)], lc[np.argmax(v)]
    assert not failed[slow, RULE['lane_end']] and failed[fast, RULE['lane_end']]


# ---- the choice and the fallback -----------------------------------------------------------

def test_renormalised_over_the_safe_set():
    sc = scene(others=[(15.0, 1.8, 0.0, 4.8, 1.9)], obj=(-200.0, 1.8, 15.0))
    ego, obj = sample_ego(sc, LAT), sample_object(sc, LAT)
    rng = np.random.default_rng(0)
    p = rng.dirichlet(np.ones(ego.n))
    g = gate(sc, ego, obj, p, np.full((ego.n, obj.n), 1.0 / obj.n), CFG)
    assert g.probs.sum() == pytest.approx(1.0)
    assert (g.probs[~g.safe] == 0).all()
    np.testing.assert_allclose(g.probs[g.safe], p[g.safe] / p[g.safe].sum())
    assert g.chosen == int(np.flatnonzero(g.safe)[np.argmax(p[g.safe])])
    assert g.fallback == '' and g.n_pruned == int((~g.safe).sum()) > 0


def test_fallback_when_nothing_is_safe_brakes_in_lane_or_aborts():
    """A stopped car 6 m ahead in the origin lane and the object right beside the ego in the
    target lane: nothing is safe, every lattice candidate overlaps a car within the horizon;
    the emergency stop overlaps the stopped car later than any of them: it is executed
    ('brake'), reported with the strongest braking LK candidate; once the lane change has
    started (y 4.8, a sixth of the way), it is 'abort'."""
    others = [(6.0 + 4.8, 5.4, 0.0, 4.8, 1.9)]
    for y, kind in ((5.4, 'brake'), (4.8, 'abort')):
        sc = scene(others=others, obj=(1.0, 1.8, 15.0), ego_y=y)
        ego, obj = sample_ego(sc, LAT), sample_object(sc, LAT)
        p = np.full(ego.n, 1.0 / ego.n)
        g = gate(sc, ego, obj, p, np.full((ego.n, obj.n), 1.0 / obj.n), CFG)
        assert not g.safe.any()
        assert g.fallback == kind and g.fallback_used
        assert ego.lateral_target[g.chosen] == 0.0
        assert ego.terminal_speed_mps[g.chosen] == ego.terminal_speed_mps.min()
        assert g.probs[g.chosen] == 1.0
        assert fallback_candidate(sc, ego) == (g.chosen, kind)
    # past the lane boundary (y 3.0): stay in the target lane and brake there
    sc = scene(others=others, obj=(1.0, 1.8, 15.0), ego_y=3.0)
    idx, kind = fallback_candidate(sc, sample_ego(sc, LAT))
    assert kind == 'brake' and sample_ego(sc, LAT).lateral_target[idx] == 1.0


def test_fallback_least_risk_is_the_most_probable_of_the_least_severe():
    """At 12 m/s, 3 m behind a car at 12 m/s in the origin lane (RSS d_min 6 m), the object
    10 m behind in the target lane at 16 m/s: every candidate fails the RSS distance (the car
    ahead overlaps laterally during each one's first samples), candidates that stay near the
    target lane also overlap the object or impose more than b_safe on it. The emergency stop
    fails the RSS distance as well (it cannot open 3 m in 0.1 s) and nothing else: a tie with
    the RSS-only lattice candidates, which goes to the lattice: the fallback is the most
    probable RSS-only candidate ('least_risk'), executed as it is."""
    sc = scene(ego_v=12.0, others=[(3.0 + 4.8, 5.4, 12.0, 4.8, 1.9)],
               obj=(-4.8 - 10.0, 1.8, 16.0))
    ego, obj = sample_ego(sc, LAT), sample_object(sc, LAT)
    p = np.random.default_rng(1).dirichlet(np.ones(ego.n))
    p_obj = np.full((ego.n, obj.n), 1.0 / obj.n)
    g = gate(sc, ego, obj, p, p_obj, CFG)
    assert not g.safe.any() and g.fallback == 'least_risk' and g.trajectory is None
    rss_only = g.failed[:, RULE['rss_front']] & (g.failed.sum(axis=1) == 1)
    assert rss_only.any() and g.failed[:, RULE['rss_front']].all()
    assert g.chosen == int(np.flatnonzero(rss_only)[np.argmax(p[rss_only])])
    # without the car ahead, the LK candidates are safe: no fallback
    sc2 = scene(ego_v=12.0, obj=(-4.8 - 10.0, 1.8, 16.0))
    g2 = gate(sc2, sample_ego(sc2, LAT), sample_object(sc2, LAT), p, p_obj, CFG)
    assert g2.safe.any() and not g2.fallback_used


# ---- golden scenes: the game's choice collides, the gated one does not ---------------------

def _golden(others, obj=(-60.0, 1.8, 15.0), lead_origin=None):
    sc = scene(others=others, obj=obj, lead_origin=lead_origin)
    core = CoreConfig()
    scales = feature_scales([compute_features(sc, core.lattice, core.features)])
    w = default_weights()
    gated = plan_scene(sc, w, core, scales)
    off = plan_scene(sc, w, dataclasses.replace(
        core, safety=dataclasses.replace(core.safety, enabled=False)), scales)
    return sc, gated, off


def _overlaps(sc, x, y, margin_long=0.0, margin_lat=0.0):
    """Whether the path (x, y) over the horizon overlaps any of the scene's `others`."""
    for v in np.asarray(sc.others):
        dy = np.abs(y - v[:, 1]) < 0.5 * (sc.ego.width_m + v[:, 4]) + margin_lat
        dx = (x - sc.ego.length_m - margin_long < v[:, 0]) & (v[:, 0] - v[:, 3] - margin_long < x)
        if (dx & dy).any():
            return True
    return False


def test_golden_stopped_car_the_game_cannot_see():
    """A car stopped 25 m ahead in the target lane that the game does not model (`others`):
    the game changes lanes at speed and runs into it within 3 s; the gated planner does not."""
    sc, gated, off = _golden([(25.0 + 4.8, 1.8, 0.0, 4.8, 1.9)])
    assert off.gate is None and off.chosen == off.game_chosen
    assert _overlaps(sc, off.path_x_m, off.path_y_m), 'the ungated choice should collide'
    assert gated.gate is not None and gated.gate.n_pruned > 0
    assert not _overlaps(sc, gated.path_x_m, gated.path_y_m)
    assert gated.game_chosen == off.chosen
    # beliefs and planes come from the full game, read at the executed candidate
    np.testing.assert_array_equal(gated.probs, off.probs)


def test_golden_both_lanes_blocked_the_fallback_stops():
    """Stopped cars 20 m ahead in the target lane and 35 m ahead in the ego's lane: every
    lattice candidate runs into one of them (the lattice's strongest brake loses 3 m/s in 3 s);
    of the fallback's stops (2, 4, 6, 8 m/s^2) the gentlest that stays behind both is the one
    at 4 m/s^2 (27 m in the 3-s horizon, 28.1 m to standstill; at 2 m/s^2 it would need 56 m),
    and the ungated choice
    does not stay behind."""
    sc, gated, off = _golden([(20.0 + 4.8, 1.8, 0.0, 4.8, 1.9), (35.0 + 4.8, 5.4, 0.0, 4.8, 1.9)])
    assert _overlaps(sc, off.path_x_m, off.path_y_m)
    assert gated.gate.fallback == 'brake' and not gated.gate.safe.any()
    assert gated.gate.stop_decel_mps2 == 4.0
    assert gated.path_x_m[-1] == pytest.approx(15.0 * 3.0 - 0.5 * 4.0 * 3.0 ** 2)   # at T = 3 s
    assert gated.path_vx_mps[-1] == pytest.approx(15.0 - 4.0 * 3.0)
    assert not _overlaps(sc, gated.path_x_m, gated.path_y_m)
    assert gated.lateral_target[gated.chosen] == 0.0


def test_golden_slow_car_in_the_target_lane():
    """A car at 3 m/s in the target lane 12 m ahead (`others`): candidates that change lanes
    run into it; whatever the game prefers, the executed candidate does not overlap it."""
    sc, gated, off = _golden([(12.0 + 4.8, 1.8, 3.0, 4.8, 1.9)], obj=(-80.0, 1.8, 15.0))
    assert not _overlaps(sc, gated.path_x_m, gated.path_y_m, 0.5, 0.2)
    lc = np.flatnonzero(off.lateral_target >= 0.5)
    assert all(not gated.gate.safe[i] for i in lc
               if _overlaps(sc, sample_ego(sc, LAT).x_m[i], sample_ego(sc, LAT).y_m[i]))


# ---- property: no gated choice collides with a vehicle ahead under its braking case ----------

def _braking_case_collides(e_x, e_v, e_a, v_x, v_v, v_len, cfg):
    """Explicit simulation (1 ms steps): from a sample where the vehicle is ahead in the ego's
    lane, the vehicle brakes at cfg.other_brake_max_mps2, the ego keeps its candidate's
    acceleration (if positive) for the response time and then brakes at cfg.ego_brake_mps2.
    True when the ego's front reaches the vehicle's rear before both stand still."""
    dt = 1e-3
    xe, ve, xv, vv = e_x, e_v, v_x, v_v
    t = 0.0
    a_resp = max(e_a, 0.0)
    while ve > 0 or vv > 0:
        if xe >= xv - v_len:
            return True
        ae = a_resp if t < cfg.response_time_s else -cfg.ego_brake_mps2
        ve_n = max(0.0, ve + ae * dt)
        vv_n = max(0.0, vv - cfg.other_brake_max_mps2 * dt)
        xe += 0.5 * (ve + ve_n) * dt
        xv += 0.5 * (vv + vv_n) * dt
        ve, vv, t = ve_n, vv_n, t + dt
        if t > 60:
            break
    return xe >= xv - v_len


vehicle = st.tuples(st.floats(-40, 60), st.sampled_from([1.8, 5.4, 3.6]), st.floats(0, 25))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ego_v=st.floats(2, 25), others=st.lists(vehicle, min_size=1, max_size=4),
       obj=st.tuples(st.floats(-60, 20), st.floats(0, 25)), seed=st.integers(0, 2**31))
def test_no_gated_choice_overlaps_or_collides_in_the_braking_case(ego_v, others, obj, seed):
    oth = [(x, y, v, 4.8, 1.9) for x, y, v in others]
    sc = scene(ego_v=ego_v, others=oth, obj=(obj[0], 1.8, obj[1]))
    ego, objt = sample_ego(sc, LAT), sample_object(sc, LAT)
    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.ones(ego.n))
    p_obj = rng.dirichlet(np.ones(objt.n), size=ego.n)
    g = gate(sc, ego, objt, p, p_obj, CFG)
    assert g.probs.sum() == pytest.approx(1.0) and 0 <= g.chosen < ego.n
    if g.fallback_used:
        return
    e = g.chosen
    vehicles = [np.asarray(v) for v in np.asarray(sc.others)]
    o = sc.obj
    t = ego.t_s
    vehicles.append(np.column_stack([o.x_m + o.vx_mps * t, np.full_like(t, o.y_m),
                                     np.full_like(t, o.vx_mps), np.full_like(t, o.length_m),
                                     np.full_like(t, o.width_m)]))
    for v in vehicles:
        for k in range(1, len(t)):
            xe, ye = ego.x_m[e, k], ego.y_m[e, k]
            lat = abs(ye - v[k, 1]) < 0.5 * (sc.ego.width_m + v[k, 4]) + CFG.lat_margin_m
            if not lat:
                continue
            # the footprints never overlap (with the clearance margin)
            assert not (xe - 4.8 - CFG.long_margin_m < v[k, 0]
                        and v[k, 0] - v[k, 3] - CFG.long_margin_m < xe)
            ahead = v[k, 0] - 0.5 * v[k, 3] > xe - 0.5 * 4.8
            if ahead:
                assert not _braking_case_collides(xe, ego.vx_mps[e, k], ego.ax_mps2[e, k],
                                                  v[k, 0], v[k, 2], v[k, 3], CFG)
    # under each plausible object response too
    for j in np.flatnonzero(p_obj[e] >= CFG.obj_min_prob):
        dy = np.abs(ego.y_m[e, 1:] - objt.y_m[j, 1:]) < 0.5 * (1.9 + 1.9) + CFG.lat_margin_m
        dx = ((ego.x_m[e, 1:] - 4.8 - CFG.long_margin_m < objt.x_m[j, 1:])
              & (objt.x_m[j, 1:] - 4.8 - CFG.long_margin_m < ego.x_m[e, 1:]))
        assert not (dx & dy).any()
