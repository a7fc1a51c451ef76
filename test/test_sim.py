"""The pure closed-loop simulator (core/sim.py): object models, metrics, errors."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from comm_planner.closed_loop.inputs import load_sim_model
from comm_planner.core.game import play
from comm_planner.core.plan import prepare_scene
from comm_planner.core.priors import PriorConfig
from comm_planner.core.scene import Road, VehicleState
from comm_planner.core.sim import (Episode, EpisodeInput, IdmParams, SimConfig, Step,
                                   collisions, headways, level1_response, thwf_bin)
from comm_planner.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / 'bags' / 'S001'


# -- IDM (Treiber et al. 2000) ------------------------------------------------------------------

def test_idm_free_road_and_equilibrium():
    p = IdmParams()
    assert p.accel(0.0, None, None) == pytest.approx(p.a_max_mps2)
    assert p.accel(p.v0_mps, None, None) == pytest.approx(0.0, abs=1e-12)
    # equilibrium gap at speed v behind a leader at the same speed: s_e = s* / sqrt(1 - (v/v0)^4)
    v = 15.0
    s_star = p.s0_m + v * p.t_headway_s
    s_e = s_star / math.sqrt(1.0 - (v / p.v0_mps) ** 4)
    assert p.accel(v, s_e, v) == pytest.approx(0.0, abs=1e-12)
    assert p.accel(v, 0.5 * s_e, v) < 0.0 < p.accel(v, 2.0 * s_e, v)
    assert p.accel(v, 0.1, 0.0) == -p.b_max_mps2   # clipped at the physical limit


def test_idm_object_brakes_for_the_ego_only_once_it_is_in_the_target_lane(inp, model):
    # ego 10 m ahead of the object, slower: in the origin lane it is ignored, in the target lane
    # the object brakes for it
    r = inp.road
    base = dataclasses.replace(inp, lead_target=None, lead_target_valid=None)
    o = base.obj[0]
    far = dataclasses.replace(base, ego=VehicleState(o[0] + 10.0, r.origin_center_y_m, 5.0))
    near = dataclasses.replace(base, ego=VehicleState(o[0] + 10.0, r.target_center_y_m, 5.0))
    cfg = SimConfig(object_model='idm', duration_s=0.1)
    a_far = Episode(far, model, cfg)._idm_next(Episode(far, model, cfg).current)[4]
    a_near = Episode(near, model, cfg)._idm_next(Episode(near, model, cfg).current)[4]
    assert a_far > -0.5 and a_near < -3.0


# -- the level-1 object --------------------------------------------------------------------------

def test_level1_response_is_the_games_prediction_at_a_bin_centre(inp, model):
    ep = Episode(inp, model, SimConfig(object_model='level1', true_thwf=-1.5, duration_s=0.1))
    res = play(prepare_scene(ep.scene(), model.core, model.scales).tensors, model.weights,
               model.core.game)
    centers = model.core.game.thwf_centers
    q = 2
    belief = np.array([0.1, 0.2, 0.3, 0.2, 0.1, 0.1])
    e = 7
    p = level1_response(res, e, belief, float(centers[q]), centers)
    want = (belief[:, None] * torch.exp(res.log_p_l1[e, :, q, :]).numpy()).sum(0)
    np.testing.assert_allclose(p, want, atol=1e-12)
    # between the centres: a probability vector; moving theta changes the response smoothly
    for theta in (-3.9, -2.0, -0.1):
        pt = level1_response(res, e, belief, theta, centers)
        assert pt.min() >= 0 and abs(pt.sum() - 1.0) < 1e-12


def test_thwf_bin_and_out_of_range(model):
    edges = model.core.game.thwf_bins.edges
    assert thwf_bin(model.core, float(edges[0])) == 0
    assert thwf_bin(model.core, float(edges[-1])) == len(edges) - 2
    assert thwf_bin(model.core, -2.5) == 1
    with pytest.raises(ConfigError, match='outside the theta_THWF bins'):
        thwf_bin(model.core, 3.0)


def test_level1_episode_reproducible_with_its_seed(inp, model):
    cfg = SimConfig(object_model='level1', true_thwf=-0.5, duration_s=0.5, seed=3)
    a = Episode(inp, model, cfg).run()['trace']
    b = Episode(inp, model, cfg).run()['trace']
    assert a['obj'] == b['obj'] and a['obj_choice'] == b['obj_choice']
    assert all(0 <= o < model.lattice.n_obj for o in a['obj_choice'][:-1])


# -- episodes -----------------------------------------------------------------------------------

def test_log_object_follows_its_log_and_ego_executes_its_plan(inp, model):
    from comm_planner.core.lattice import sample_ego
    ep = Episode(inp, model, SimConfig(object_model='log', duration_s=0.3))
    ep.update_beliefs()
    p, _ = ep.plan()
    scene = ep.scene()
    ep.advance(p.chosen)
    np.testing.assert_allclose(ep.current.obj[:3], inp.obj[1][:3])
    cand = sample_ego(scene, model.lattice)
    assert ep.current.ego[0] == cand.x_m[p.chosen, 1]
    assert ep.current.ego[1] == cand.y_m[p.chosen, 1]
    np.testing.assert_allclose(ep.current.ego[:2], [p.path_x_m[1], p.path_y_m[1]])


def test_episode_record_metrics(inp, model):
    rec = Episode(inp, model, SimConfig(object_model='idm', duration_s=1.0)).run()
    m = rec['metrics']
    assert rec['stop_reason'] == 'duration' and not rec['flags']
    assert m['steps'] == 10 and len(rec['trace']['t_s']) == 11
    ego = np.array(rec['trace']['ego'])
    assert m['progress_m'] == pytest.approx(ego[-1, 0] - ego[0, 0])
    jerk = np.diff(ego[:, 4]) / 0.1
    assert m['rms_jerk_mps3'] == pytest.approx(float(np.sqrt(np.mean(jerk ** 2))))
    assert m['collision'] is False


def test_ego_leaving_the_road_is_flagged(inp, model):
    r = inp.road
    off = max(r.origin_center_y_m, r.target_center_y_m) + 0.5 * r.lane_width_m + 0.3
    bad = dataclasses.replace(inp, ego=dataclasses.replace(inp.ego, y_m=off))
    ep = Episode(bad, model, SimConfig(object_model='log', duration_s=1.0, road_margin_m=0.0))
    rec = ep.run()
    assert 'ego_left_road' in rec['flags'] and 'left the road' in rec['stop_reason']


def test_unknown_object_model_and_level1_without_truth():
    with pytest.raises(ConfigError, match='unknown object model .*known models: log, idm'):
        SimConfig(object_model='cyclist')
    with pytest.raises(ConfigError, match='true theta_THWF'):
        SimConfig(object_model='level1')
    with pytest.raises(ConfigError, match='only used by the level1'):
        SimConfig(object_model='idm', true_thwf=-1.0)


def test_weights_with_another_lattice_are_refused(tmp_path):
    text = (REPO / 'config' / 'default_weights.yaml').read_text()
    text = text.replace('ego_speed_offsets_mps: [-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0]',
                        'ego_speed_offsets_mps: [-2.0, 0.0, 2.0]')
    assert 'ego_speed_offsets_mps: [-2.0, 0.0, 2.0]' in text
    f = tmp_path / 'w.yaml'
    f.write_text(text)
    with pytest.raises(ConfigError, match="lattice differs from the simulator's .* "
                                          'ego_speed_offsets_mps'):
        load_sim_model(f)


# -- metric geometry (golden) -------------------------------------------------------------------

def _step(ego, obj, lead=None):
    return Step(k=0, t_s=0.0, ego=np.array(ego, float), obj=np.array(obj, float),
                lead_target=None if lead is None else np.array(lead, float), lead_origin=None)


def test_collision_and_headway_golden():
    size = (5.0, 2.0)
    # object 10 m behind the ego's rear bumper in the same lane, 5 m/s faster
    s = _step([100, 5, 10, 0, 0, 0], [85, 5, 15, 0, 0, 0])
    assert collisions(s, size, size, 2.0) == []
    thw, ttc = headways(s, size, size, 2.0)['object']
    assert thw == pytest.approx(10.0 / 15.0) and ttc == pytest.approx(10.0 / 5.0)
    # laterally apart by more than a width: not a follower
    assert headways(_step([100, 5, 10, 0, 0, 0], [85, 7.1, 15, 0, 0, 0]), size, size, 2.0) == {}
    # overlapping boxes: a collision
    hit = _step([100, 5, 10, 0, 0, 0], [97, 6.5, 10, 0, 0, 0])
    assert collisions(hit, size, size, 2.0) == ['object']
    # the leader ahead, slower: the ego follows it; closing speed 2 m/s
    s = _step([100, 5, 10, 0, 0, 0], [0, 9, 10, 0, 0, 0], lead=[120, 5.5, 8, 4.0])
    thw, ttc = headways(s, size, size, 2.0)['lead_target']
    assert thw == pytest.approx(16.0 / 10.0) and ttc == pytest.approx(8.0)


def test_episode_input_checks():
    from comm_planner.errors import SceneError
    road = Road(5.4, 9.0)
    with pytest.raises(SceneError, match='missing at the first frame'):
        EpisodeInput('X', 'discretionary', road, 0.0, 0, VehicleState(0, 5.4, 10), (4.8, 1.9),
                     np.zeros((3, 6)), np.array([False, True, True]))


# -- the simulate command -----------------------------------------------------------------------

def test_simulate_command_json_resume_report(tmp_path, caplog):
    import json
    import logging

    from comm_planner.cli import main
    out = tmp_path / 'sim'
    argv = ['simulate', str(BAG), '--object', 'log', 'level1', '--true-thwf', '-3.5',
            '--duration', '0.3', '--workers', '1', '--figures', '1', '--out', str(out)]
    assert main(argv) == 0
    files = sorted((out / 'episodes').rglob('*.json'))
    assert [f.parent.name for f in files] == ['level1_thwf-3.50', 'log']
    rec = json.loads(files[0].read_text())
    assert rec['metrics']['true_bin'] == 0 and rec['stop_reason'] == 'duration'
    readme = (out / 'README.md').read_text()
    assert '| default | log | 1 (0) |' in readme and 'P(true bin)' in readme
    for png in ('closed_loop_S001.png', 'summary.png', 'outcomes.png'):
        assert (out / 'figures' / png).read_bytes()[:4] == b'\x89PNG'
        assert f'](figures/{png})' in readme
    caplog.set_level(logging.INFO, logger='comm_planner.simulate')
    assert main(argv) == 0
    assert 'resume: 2 of 2 episodes already' in caplog.text


def test_outcome_codes_follow_the_metrics():
    # the outcome matrix's colours: a collision outranks everything; the human's tactics need
    # the tactical flag; a crossing without it is 'other gap or time'; no crossing where the
    # human crossed is 'no lane change'; no human crossing or a flagged episode is 'nothing to
    # compare'
    from comm_planner.closed_loop.report import OUTCOMES, outcome

    def rec(flags=(), **m):
        return {'flags': list(flags), 'metrics': {'human_cross_t_s': 4.0, 'cross_t_s': None, **m}}
    cases = [(rec(collision=True, tactical_agreement=True, cross_t_s=3.0), 'collision'),
             (rec(tactical_agreement=True, cross_t_s=3.0), "the human's tactics"),
             (rec(tactical_agreement=False, cross_t_s=9.0), 'lane change, other gap'),
             (rec(tactical_agreement=False), 'no lane change'),
             (rec(human_cross_t_s=None), 'no human crossing'),
             (rec(['off_road'], collision=True), 'no human crossing')]
    for r, want in cases:
        assert OUTCOMES[outcome(r)][1].startswith(want), (r, want)


def test_safe_agreement_is_an_agreement_without_a_collision():
    from comm_planner.closed_loop.report import value

    def rec(**m):
        return {'metrics': m}
    assert value(rec(tactical_agreement=True, collision=False), 'safe_agreement') == 1.0
    assert value(rec(tactical_agreement=True, collision=True), 'safe_agreement') == 0.0
    assert value(rec(tactical_agreement=False, collision=False), 'safe_agreement') == 0.0
    assert value(rec(collision=False), 'safe_agreement') is None


def test_simulate_command_errors(tmp_path, capsys):
    from comm_planner.cli import main
    assert main(['simulate', str(BAG), '--object', 'bicycle', '--out', str(tmp_path)]) == 2
    assert 'unknown object model(s) bicycle; known models: log, idm, level1' in \
        capsys.readouterr().err
    assert main(['simulate', str(BAG), '--object', 'level1', '--out', str(tmp_path)]) == 2
    assert '--true-thwf' in capsys.readouterr().err


def test_command_choices_are_the_cores():
    from comm_planner.cli import simulate as commands
    from comm_planner.core import sim
    assert commands.BELIEF_MODES == sim.BELIEF_MODES
    assert commands.LEVEL1_CHOICES == sim.LEVEL1_CHOICES


def test_level1_response_does_not_depend_on_the_priors(inp, model):
    # the ROS simulator plays the game itself with the weights file's priors, the offline loop
    # reuses the planner's game (priors from the beliefs): P_L1 must not depend on the priors
    from comm_planner.core.sim import custom_priors
    ep = Episode(inp, model, SimConfig(object_model='level1', true_thwf=-1.0, duration_s=0.1))
    prep = prepare_scene(ep.scene(), model.core, model.scales)
    skewed = custom_priors(model.core, np.array([0.5, 0.2, 0.1, 0.1, 0.05, 0.05]),
                           np.array([0.7, 0.1, 0.1, 0.1]))
    b = np.full(6, 1 / 6)
    centers = model.core.game.thwf_centers
    for e in (0, 17, 34):
        r0 = level1_response(play(prep.tensors, model.weights, model.core.game), e, b, -1.0,
                             centers)
        r1 = level1_response(play(prep.tensors, model.weights, skewed), e, b, -1.0, centers)
        np.testing.assert_allclose(r0, r1, rtol=0, atol=1e-12)


def test_every_step_equals_the_planner_and_belief_updater_computed_afresh(inp, model):
    # the episode reuses its planning cycle's work (the lattices in advance and in the belief
    # update of the window starting there, the priors' constants): each step must equal what
    # the planner and the belief updater compute from scratch on the same states, bit for bit
    from comm_planner.core.lattice import sample_ego, sample_object
    from comm_planner.core.plan import observed_beliefs, plan_prepared
    core = model.core
    ep = Episode(inp, model, SimConfig(object_model='level1', true_thwf=-2.5, duration_s=3.6,
                                       belief_mode='recursive', level1_choice='mode'))
    n_observed = 0
    while not ep.done:
        prior_md, prior_thwf = ep.prior_md.copy(), ep.prior_thwf.copy()
        window = ep.observed_scene()
        out = ep.update_beliefs()
        if window is not None:
            n_observed += 1
            want = observed_beliefs(window, model.weights, core, model.scales,
                                    _replaced_priors(core.game, prior_md, prior_thwf))
            for k in ('post_md', 'post_thwf', 'prejudice'):
                assert np.array_equal(out[k], want[k]), k
        s = ep.current
        scene = ep.scene()
        fresh = plan_prepared(prepare_scene(scene, core, model.scales), model.weights,
                              _replaced_priors(core.game, s.prior_md, s.prior_thwf), None, 5,
                              core.safety)
        p, res = ep.plan()
        assert np.array_equal(p.probs, fresh.probs) and p.chosen == fresh.chosen
        ep.advance(p.chosen, res)
        ego_c, obj_c = sample_ego(scene, model.lattice), sample_object(scene, model.lattice)
        assert ep.current.ego[0] == ego_c.x_m[p.chosen, 1]
        assert ep.current.ego[1] == ego_c.y_m[p.chosen, 1]
        assert ep.current.obj[0] == obj_c.x_m[s.obj_choice, 1]
    assert n_observed >= 6       # windows with a full horizon were updated


def _replaced_priors(game, prior_md, prior_thwf):
    """The game config with custom priors, built field by field (not GameConfig.with_priors)."""
    return dataclasses.replace(game, prior_md=PriorConfig('custom', probs=tuple(prior_md)),
                               prior_thwf=PriorConfig('custom', probs=tuple(prior_thwf)))


def test_game_config_with_priors_is_the_config_with_custom_priors(model):
    g = model.core.game
    before = {k: v.clone() for k, v in g._consts.items()}
    pm, pt = np.array([0.5, 0.2, 0.1, 0.1, 0.05, 0.05]), np.array([0.7, 0.1, 0.1, 0.1])
    fast = g.with_priors(pm, pt)
    slow = _replaced_priors(g, pm, pt)
    assert fast == slow
    assert np.array_equal(fast.p0_md, slow.p0_md) and np.array_equal(fast.p0_thwf, slow.p0_thwf)
    assert fast._consts.keys() == slow._consts.keys()
    for k, v in slow._consts.items():
        assert torch.equal(fast._consts[k], v), k
    for k, v in before.items():             # the base config keeps its own priors
        assert torch.equal(g._consts[k], v), k
    with pytest.raises(ConfigError, match='custom prior has 3 probabilities'):
        g.with_priors([0.2, 0.3, 0.5], pt)
    with pytest.raises(ConfigError, match='finite and >= 0'):
        g.with_priors(pm, [0.5, -0.1, 0.3, 0.3])
