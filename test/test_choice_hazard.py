"""The 'hazard' choice rule (core.plan.TacticalState, choose(..., 'hazard')).

The lane change is decided when the game's P(change) >= 1/2 at a cycle, or when the survival
prod (1 - P(change))^(dt / T) of not having begun it falls to 1/2 (the median human's decision
time under the model); once decided, the most probable lane-changing candidate is executed.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comm_planner.config import from_mapping
from comm_planner.core.features import compute_features, feature_scales
from comm_planner.core.game import default_weights
from comm_planner.core.plan import (CoreConfig, PlannerConfig, TacticalState, choose,
                                    plan_prepared, plan_scene, prepare_scene)
from comm_planner.core.scene import Road, VehicleState, snapshot_scene
from comm_planner.errors import ConfigError, SceneError

# the shipped lattice's lateral targets: 5 fractions x 7 speeds, row = i_frac * 7 + i_speed
LATERAL = np.repeat([0.0, 0.25, 0.5, 0.75, 1.0], 7)


def _probs(p_change: float, best_keep: int = 3, best_change: int = 20) -> np.ndarray:
    """35 probabilities with total p_change on the changing rows, each manoeuvre's mass mostly
    on one candidate."""
    p = np.zeros(35)
    p[:7] = (1.0 - p_change) * 0.1 / 6
    p[best_keep] = (1.0 - p_change) * 0.9
    p[7:] = p_change * 0.1 / 27
    p[best_change] = p_change * 0.9
    return p


def test_golden_constant_hazard_decides_at_the_median_time():
    """P(change) = 0.3 at every cycle, dt 0.1 s, T = 3 s: S(k) = 0.7^(0.1 k / 3) first reaches
    1/2 at k = ceil(3 ln 0.5 / (0.1 ln 0.7)) = 59, i.e. 5.9 s after the first cycle; until
    then the manoeuvre rule keeps the lane, from then on the change is executed."""
    st_ = TacticalState(period_s=3.0)
    p = _probs(0.3)
    k_star = math.ceil(3.0 * math.log(0.5) / (0.1 * math.log(0.7)))
    assert k_star == 59
    for k in range(80):
        st_.update('P', 100.0 + 0.1 * k, p, LATERAL)
        assert st_.p_change == pytest.approx(0.3)
        assert st_.survival == pytest.approx(0.7 ** (0.1 * k / 3.0))
        assert st_.decided == (k >= k_star), k
        assert choose(p, LATERAL, 'hazard', st_) == (20 if k >= k_star else 3)
        assert choose(p, LATERAL, 'manoeuvre') == 3


def test_golden_a_probable_change_is_decided_at_once():
    st_ = TacticalState(period_s=3.0)
    p = _probs(0.55)
    st_.update('P', 0.0, p, LATERAL)
    assert st_.decided and st_.survival == 1.0
    assert choose(p, LATERAL, 'hazard', st_) == 20 == choose(p, LATERAL, 'manoeuvre')


def test_decided_change_is_kept_and_falls_back_when_every_change_is_pruned():
    st_ = TacticalState(period_s=3.0)
    st_.update('P', 0.0, _probs(0.6), LATERAL)
    st_.update('P', 0.1, _probs(0.01), LATERAL)          # the model hesitates: still decided
    assert st_.decided
    p = _probs(0.01)
    assert choose(p, LATERAL, 'hazard', st_) == 20       # the most probable change
    gated = p.copy()
    gated[7:] = 0.0                                      # the gate pruned every change
    assert choose(gated, LATERAL, 'hazard', st_) == 3    # the most probable safe candidate
    one_hot = np.zeros(35)
    one_hot[5] = 1.0                                     # a fallback is executed as it is
    assert choose(one_hot, LATERAL, 'hazard', st_) == 5


@pytest.mark.parametrize('second', [('Q', 0.1), ('P', -0.1), ('P', 1.2)])
def test_a_new_drive_starts_afresh(second):
    """Another pair, time going back, or a gap longer than max_gap_s (1 s) reset the state."""
    st_ = TacticalState(period_s=3.0)
    st_.update('P', 0.0, _probs(0.9), LATERAL)
    assert st_.decided
    st_.update(second[0], second[1], _probs(0.1), LATERAL)
    assert not st_.decided and st_.survival == 1.0 and st_.pair_id == second[0]


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 0.5)), min_size=1, max_size=60))
def test_survival_is_a_probability_that_only_falls_and_a_decision_stays(cycles):
    st_ = TacticalState(period_s=3.0)
    t, prev_s, was = 0.0, 1.0, False
    for pc, dt in cycles:
        t += dt
        st_.update('P', t, _probs(pc), LATERAL)
        assert 0.0 <= st_.survival <= prev_s <= 1.0
        assert st_.decided or not was
        assert st_.decided == (was or st_.p_change >= 0.5 or st_.survival <= 0.5)
        prev_s, was = st_.survival, st_.decided


def test_settings_are_checked():
    assert PlannerConfig('hazard').hazard_period_s is None
    core = from_mapping(CoreConfig, {'planner': {'choice': 'hazard', 'hazard_period_s': 1.5}})
    assert TacticalState.for_config(core).period_s == 1.5
    assert TacticalState.for_config(CoreConfig()).period_s == CoreConfig().lattice.horizon_s
    for bad in (0.0, -1.0, math.nan, math.inf, True, 'x'):
        with pytest.raises(ConfigError, match='hazard_period_s'):
            PlannerConfig('hazard', hazard_period_s=bad)      # type: ignore[arg-type]
    with pytest.raises(ConfigError, match='period_s'):
        TacticalState(period_s=0.0)
    with pytest.raises(ConfigError, match="needs the drive's TacticalState"):
        choose(_probs(0.3), LATERAL, 'hazard')
    with pytest.raises(SceneError, match='finite'):
        TacticalState(period_s=3.0).update('P', math.nan, _probs(0.3), LATERAL)


def _scene(t0_s: float = 0.0):
    road = Road(origin_center_y_m=5.4, target_center_y_m=1.8, lane_width_m=3.6)
    return snapshot_scene('T', 0, t0_s, 'discretionary', VehicleState(0.0, 5.4, 15.0),
                          VehicleState(-60.0, 1.8, 15.0), road, None, None)


def test_planning_with_the_hazard_rule():
    """A fresh state decides as the manoeuvre rule does at a drive's first cycle (plan_scene);
    a decided one executes the most probable safe lane-changing candidate, with the game's
    distribution unchanged."""
    sc = _scene()
    core = CoreConfig()
    scales = feature_scales([compute_features(sc, core.lattice, core.features)])
    w = default_weights()
    haz = dataclasses.replace(core, planner=PlannerConfig('hazard'))
    man = dataclasses.replace(core, planner=PlannerConfig('manoeuvre'))
    assert plan_scene(sc, w, haz, scales).chosen == plan_scene(sc, w, man, scales).chosen
    prep = prepare_scene(sc, haz, scales)
    st_ = TacticalState.for_config(haz)
    st_.decided, st_.pair_id, st_.t_s = True, 'T', -0.1
    p = plan_prepared(prep, w, haz.game, safety=haz.safety, choice='hazard', tactical=st_)
    assert st_.decided and st_.t_s == 0.0
    safe_change = p.gate.safe & (p.lateral_target > 0)
    assert safe_change.any()
    assert p.lateral_target[p.chosen] > 0 and p.gate.safe[p.chosen]
    assert p.chosen == int(np.argmax(np.where(p.lateral_target > 0, p.gate.probs, -np.inf)))
    np.testing.assert_array_equal(p.probs, plan_scene(sc, w, core, scales).probs)


def test_the_episode_and_the_planner_model_carry_the_rule():
    from comm_planner.closed_loop.inputs import load_sim_model, parse_planner_settings
    from comm_planner.nodes.planner_model import load_planner_model
    from comm_planner.resources import config_path
    assert parse_planner_settings('choice=hazard') == {'choice': 'hazard'}
    m, desc = load_sim_model(config_path('default_weights.yaml'), None, {'choice': 'hazard'})
    assert m.core.planner.choice == 'hazard' == desc['choice']
    assert load_planner_model(None, choice='hazard').core.planner.choice == 'hazard'


def test_an_episode_carries_its_state_over_its_steps(inp, model):
    """The closed loop keeps one TacticalState per episode: updated at every planning cycle
    with the step's time, its executed candidate the rule's choice of the gated distribution."""
    from comm_planner.core.sim import Episode, SimConfig
    haz = dataclasses.replace(model, core=dataclasses.replace(
        model.core, planner=PlannerConfig('hazard')))
    ep = Episode(inp, haz, SimConfig(object_model='log', duration_s=0.5))
    assert ep.tactical is not None and ep.tactical.t_s is None
    s_prev = 1.0
    for _ in range(5):
        ep.update_beliefs()
        p, _ = ep.plan()
        st_ = ep.tactical
        assert st_.pair_id == inp.pair_id
        assert st_.t_s == pytest.approx(float(inp.t0_s) + ep.current.t_s)
        assert st_.survival <= s_prev
        s_prev = st_.survival
        if p.gate.fallback == '':
            assert p.chosen == choose(p.gate.probs, p.lateral_target, 'hazard', st_)
        ep.advance(p.chosen)
    cand = dataclasses.replace(model, core=dataclasses.replace(
        model.core, planner=PlannerConfig('candidate')))
    plain = Episode(inp, cand, SimConfig(object_model='log', duration_s=0.5))
    assert plain.tactical is None


def test_a_drift_inside_the_lane_is_not_taken_for_the_change_with_change_min():
    """P = 0.6 on a quarter-lane drift (fraction 0.25), 0.1 on full changes: by the shipped
    definition (any lateral move) the change is decided at once; with change_min_fraction 0.5
    only the full changes count, P(change) = 0.1, nothing is decided and the executed candidate
    is the drift, the most probable of what now counts as keeping."""
    p = np.zeros(35)
    p[:7] = 0.3 / 7                       # keeping
    p[7:14] = 0.6 / 7                     # fraction 0.25
    p[28:35] = 0.1 / 7                    # fraction 1.0
    any_move = TacticalState(period_s=3.0)
    strict = TacticalState(period_s=3.0, change_min=0.5)
    for tac in (any_move, strict):
        tac.update('P', 0.0, p, tac.changing(LATERAL))
    assert any_move.decided and not strict.decided
    assert strict.p_change == pytest.approx(float(p[28:35].sum()))
    chosen = choose(p, strict.changing(LATERAL), 'hazard', strict)
    assert LATERAL[chosen] == 0.25
    core = CoreConfig(planner=PlannerConfig(change_min_fraction=0.5))
    assert TacticalState.for_config(core).change_min == 0.5
    with pytest.raises(ConfigError, match='change_min_fraction'):
        PlannerConfig(change_min_fraction=1.0)
