"""The rule-based ego drivers (core/ego_drivers.py) and their closed-loop episodes (core.sim)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
from comm_planner.core.ego_drivers import IdmMobil, MobilParams, min_jerk
from comm_planner.core.idm import IdmParams
from comm_planner.core.scene import Road
from comm_planner.core.sim import Episode, SimConfig
from comm_planner.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / 'bags' / 'S001'
ROAD = Road(origin_center_y_m=1.8, target_center_y_m=5.4, lane_width_m=3.6)


@pytest.fixture(scope='module')
def inp():
    return load_episode_input(BAG)


@pytest.fixture(scope='module')
def model():
    return load_sim_model(None)[0]


def test_min_jerk_profile_golden():
    assert min_jerk(0.0) == (0.0, 0.0, 0.0)
    s, ds, dds = min_jerk(0.5)
    assert (s, ds, dds) == pytest.approx((0.5, 1.875, 0.0))
    assert min_jerk(1.0) == pytest.approx((1.0, 0.0, 0.0))
    assert min_jerk(2.0) == min_jerk(1.0)      # clipped: the change is over


def _driver(kind: str = 'discretionary') -> IdmMobil:
    return IdmMobil(ROAD, kind, ego_length_m=4.5, obj_length_m=4.5)


def _row(x: float, y: float, v: float) -> np.ndarray:
    return np.array([x, y, v, 0.0, 0.0, 0.0])


def test_mobil_changes_into_a_faster_free_lane_and_completes_it():
    """Slow leader 15 m ahead in the origin lane, the object 40 m behind in the target lane,
    nothing ahead there: the incentive is large and the new follower barely brakes -> change,
    and the lateral move ends on the target lane's centre after lc_duration_s."""
    d = _driver()
    ego, obj = _row(100.0, ROAD.origin_center_y_m, 20.0), _row(60.0, ROAD.target_center_y_m, 20.0)
    lead_o = np.array([119.5, ROAD.origin_center_y_m, 12.0, 4.5])
    nxt = d.step(0.0, 0.1, ego, obj, None, lead_o)
    assert d.lc_start_t_s == 0.0
    assert ROAD.origin_center_y_m < nxt[1] < ROAD.target_center_y_m
    t, e = 0.1, nxt
    while t < d.mobil.lc_duration_s - 1e-9:
        e = d.step(t, 0.1, e, obj, None, lead_o)
        t += 0.1
    assert e[1] == pytest.approx(ROAD.target_center_y_m)
    assert d.decided == [0.0]                      # decided once, never turned back


def test_mobil_refuses_a_change_that_makes_the_new_follower_brake_harder_than_b_safe():
    d = _driver()
    ego = _row(100.0, ROAD.origin_center_y_m, 10.0)
    obj = _row(92.0, ROAD.target_center_y_m, 25.0)        # closing fast, 3.5 m gap
    lead_o = np.array([110.0, ROAD.origin_center_y_m, 5.0, 4.5])
    a_nf = IdmParams().accel(25.0, 100.0 - 4.5 - 92.0, 10.0)
    assert a_nf < -MobilParams().b_safe_mps2                # the case is the one named
    d.step(0.0, 0.1, ego, obj, None, lead_o)
    assert d.lc_start_t_s is None


def test_mobil_no_incentive_no_change_but_a_mandatory_change_needs_none():
    """Free origin lane, a slower leader ahead in the target lane: no incentive for a
    discretionary change; the mandatory one goes as soon as it is safe."""
    ego, obj = _row(100.0, ROAD.origin_center_y_m, 15.0), _row(50.0, ROAD.target_center_y_m, 15.0)
    lead_t = np.array([130.0, ROAD.target_center_y_m, 10.0, 4.5])
    disc, mand = _driver('discretionary'), _driver('mandatory')
    disc.step(0.0, 0.1, ego, obj, lead_t, None)
    mand.step(0.0, 0.1, ego, obj, lead_t, None)
    assert disc.lc_start_t_s is None and mand.lc_start_t_s == 0.0


def test_log_replay_is_the_human_and_constant_velocity_keeps_its_lane(inp, model):
    log = Episode(inp, model, SimConfig(object_model='log', ego='log_replay')).run()['metrics']
    assert log['cross_t_s'] == inp.human_cross_t_s and log['cross_gap'] == inp.human_gap
    assert log['tactical_agreement']
    ep = Episode(inp, model, SimConfig(object_model='log', ego='constant_velocity',
                                       duration_s=5.0))
    ep.run()
    ys = np.array([s.ego[1] for s in ep.steps])
    xs = np.array([s.ego[0] for s in ep.steps])
    assert np.all(ys == inp.ego.y_m)
    assert np.allclose(np.diff(xs), inp.ego.vx_mps * 0.1)


def test_idm_mobil_episode_runs_and_its_object_reacts(inp, model):
    rec = Episode(inp, model, SimConfig(object_model='idm', ego='idm_mobil')).run()
    assert rec['stop_reason'] in ('duration',) or rec['stop_reason'].startswith('collision')
    assert rec['metrics']['steps'] > 0


def test_ego_driver_settings_are_checked(inp, model):
    with pytest.raises(ConfigError, match='unknown ego driver'):
        SimConfig(ego='mobil')
    with pytest.raises(ConfigError, match='expressed plan'):
        SimConfig(object_model='level1', true_thwf=-1.0, ego='idm_mobil')
    with pytest.raises(ConfigError, match='logged ego'):
        Episode(dataclasses.replace(inp, ego_log=None), model,
                SimConfig(object_model='log', ego='log_replay'))
    with pytest.raises(ConfigError, match='politeness'):
        MobilParams(politeness=2.0)


def test_mobil_never_changes_into_a_vehicle_alongside():
    """lead_target alongside the ego (its front 1 m behind the ego's): a mandatory change,
    which needs no incentive, still waits. Kills: only the vehicles ahead and the object
    checked, so the ego moved into the side of lead_target (C006 of the shared extracts)."""
    d = _driver('mandatory')
    ego, obj = _row(100.0, ROAD.origin_center_y_m, 15.0), _row(40.0, ROAD.target_center_y_m, 15.0)
    lead_t = np.array([99.0, ROAD.target_center_y_m, 15.0, 4.5])
    d.step(0.0, 0.1, ego, obj, lead_t, None)
    assert d.lc_start_t_s is None
    d.step(0.0, 0.1, ego, obj, np.array([110.0, ROAD.target_center_y_m, 15.0, 4.5]), None)
    assert d.lc_start_t_s == 0.0


def test_idm_follows_whatever_is_ahead_in_its_lane():
    """A further vehicle (not the pair's logged leader) 12 m ahead in the ego's lane, slower:
    the IDM brakes for it. Kills: the IDM following only lead_origin, so that the ego ran into
    the back of a vehicle that had entered its lane (C017's other_672)."""
    # the object alongside in the target lane: no change, the ego stays behind the slow one
    ego, obj = _row(100.0, ROAD.origin_center_y_m, 15.0), _row(99.0, ROAD.target_center_y_m, 15.0)
    other = np.array([[116.5, ROAD.origin_center_y_m, 8.0, 4.5, 1.8]])
    free = _driver().step(0.0, 0.1, ego, obj, None, None)
    behind = _driver().step(0.0, 0.1, ego, obj, None, None, other)
    assert free[4] > 0.0 and behind[4] < -2.0
