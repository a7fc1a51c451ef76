"""The choice rule (core.plan.choose, planner.choice): which candidate the planner executes.

'candidate' is the most probable candidate; 'manoeuvre' first chooses lane keeping or lane
changing by total probability, then the most probable candidate of that manoeuvre.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comm_planner.closed_loop.inputs import load_sim_model, parse_planner_settings
from comm_planner.config import from_mapping
from comm_planner.core.features import compute_features, feature_scales
from comm_planner.core.game import default_weights
from comm_planner.core.plan import CoreConfig, PlannerConfig, choose, plan_scene
from comm_planner.core.scene import Road, VehicleState, snapshot_scene
from comm_planner.errors import ConfigError
from comm_planner.io.model import load_core_config
from comm_planner.resources import config_path

# the shipped lattice's lateral targets: 5 fractions x 7 speeds, row = i_frac * 7 + i_speed
LATERAL = np.repeat([0.0, 0.25, 0.5, 0.75, 1.0], 7)


def test_golden_spread_change_beats_the_single_most_probable_keep():
    """Keeping: one candidate at 0.30, the rest of its speeds 0.01 each (0.36 in all); the
    change: 0.64 spread over 28 candidates, none above 0.05. The most probable candidate keeps
    the lane; the more probable manoeuvre is the change, and its best candidate is the 0.05."""
    p = np.full(35, 0.0)
    p[:7] = 0.01
    p[3] = 0.30
    p[7:] = (0.64 - 0.05) / 27
    p[20] = 0.05
    assert p.sum() == pytest.approx(1.0)
    assert choose(p, LATERAL, 'candidate') == 3
    assert choose(p, LATERAL, 'manoeuvre') == 20


def test_golden_ties_keep_the_lane_and_the_lowest_index():
    p = np.zeros(35)
    p[2], p[5] = 0.25, 0.25          # keeping: 0.5
    p[9], p[30] = 0.25, 0.25         # changing: 0.5
    assert choose(p, LATERAL, 'manoeuvre') == 2
    assert choose(p, LATERAL, 'candidate') == 2


def test_one_hot_is_chosen_by_both_rules():
    """The gate's fallback is a one-hot distribution: both rules execute it."""
    for k in (0, 6, 17, 34):
        p = np.zeros(35)
        p[k] = 1.0
        assert choose(p, LATERAL, 'candidate') == k == choose(p, LATERAL, 'manoeuvre')


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=35, max_size=35).filter(lambda v: sum(v) > 0))
def test_manoeuvre_choice_is_the_best_of_the_heavier_manoeuvre(values):
    p = np.asarray(values) / np.sum(values)
    k = choose(p, LATERAL, 'manoeuvre')
    change = LATERAL > 0
    mine = change if change[k] else ~change
    assert p[mine].sum() >= p[~mine].sum() - 1e-12          # the heavier manoeuvre
    assert p[k] == p[mine].max()                             # its most probable candidate
    assert choose(p, LATERAL, 'candidate') == int(np.argmax(p))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(0.01, 1.0), min_size=35, max_size=35), st.integers(7, 34))
def test_manoeuvre_choice_does_not_depend_on_how_a_change_is_split(values, row):
    """Splitting one change candidate's probability over two copies of it (a finer lattice)
    never turns the manoeuvre from changing to keeping: only the total counts."""
    p = np.asarray(values) / np.sum(values)
    lat2 = np.append(LATERAL, LATERAL[row])
    p2 = np.append(p, 0.5 * p[row])
    p2[row] *= 0.5
    assert (LATERAL[choose(p, LATERAL, 'manoeuvre')] > 0) \
        == (lat2[choose(p2, lat2, 'manoeuvre')] > 0)


def test_settings_are_checked_and_shipped_default_is_hazard():
    assert load_core_config().planner == PlannerConfig() == CoreConfig().planner
    assert PlannerConfig().choice == 'hazard'
    with pytest.raises(ConfigError, match='planner.choice must be one of candidate, manoeuvre'):
        PlannerConfig(choice='mode')
    with pytest.raises(ConfigError, match='choice rule must be one of'):
        choose(np.ones(35) / 35, LATERAL, 'mode')
    assert from_mapping(CoreConfig, {'planner': {'choice': 'manoeuvre'}}).planner.choice \
        == 'manoeuvre'
    assert parse_planner_settings('choice=manoeuvre,gate=off') == {'choice': 'manoeuvre',
                                                                  'gate': False}
    with pytest.raises(ConfigError, match='expected one of candidate, manoeuvre'):
        parse_planner_settings('choice=best')
    m, desc = load_sim_model(config_path('default_weights.yaml'), None, {'choice': 'manoeuvre'})
    assert m.core.planner.choice == 'manoeuvre' and desc['choice'] == 'manoeuvre'


def _scene(others):
    """A straight two-lane scene: the ego at x = 0 in the origin lane (y 5.4) at 15 m/s, the
    object 60 m behind in the target lane (y 1.8); `others` as (x front, y, vx)."""
    road = Road(origin_center_y_m=5.4, target_center_y_m=1.8, lane_width_m=3.6)
    ego = VehicleState(0.0, 5.4, 15.0)
    obj = VehicleState(-60.0, 1.8, 15.0)
    oth = np.asarray([(x, y, v, 4.8, 1.9) for x, y, v in others], dtype=float)
    return snapshot_scene('T', 0, 0.0, 'discretionary', ego, obj, road, None, None,
                          others=oth if len(oth) else None)


@pytest.mark.parametrize('others', [[], [(25.0 + 4.8, 1.8, 0.0)], [(30.0, 5.4, 5.0)]])
def test_plan_applies_the_rule_over_the_safe_set(others):
    """plan_scene with planner.choice: manoeuvre executes choose() of the gate's renormalised
    distribution, so a safe candidate whenever there is one; the game's distribution, and so
    the beliefs, are the same as under the candidate rule."""
    sc = _scene(others)
    core = CoreConfig()
    scales = feature_scales([compute_features(sc, core.lattice, core.features)])
    w = default_weights()
    cand = plan_scene(sc, w, core, scales)
    man = plan_scene(sc, w, dataclasses.replace(core, planner=PlannerConfig('manoeuvre')),
                     scales)
    np.testing.assert_array_equal(cand.probs, man.probs)
    assert man.chosen == choose(man.gate.probs, man.lateral_target, 'manoeuvre')
    assert man.game_chosen == choose(man.probs, man.lateral_target, 'manoeuvre')
    if man.gate.safe.any():
        assert man.gate.safe[man.chosen]
    assert cand.chosen == int(np.argmax(cand.gate.probs))


def test_the_planner_nodes_model_carries_the_rule():
    from comm_planner.nodes.planner_model import load_planner_model
    assert load_planner_model(None).core.planner.choice == 'hazard'
    assert load_planner_model(None, choice='candidate').core.planner.choice == 'candidate'
    with pytest.raises(ConfigError, match='planner.choice must be one of'):
        load_planner_model(None, choice='best')
