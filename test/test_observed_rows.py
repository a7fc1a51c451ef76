"""The belief update on the rows it needs (core.features.observed_features,
core.game.observed_posteriors, core.plan.observed_beliefs) against the loop oracles.

The belief update (the belief-updater node, core/sim.py) reads mu(theta_md | zeta_E*) and the
theta_THWF posterior after zeta_O* only. It computes the level-0 features of every ego candidate
and everything else of the matched ego candidate alone; the expected values here come from the
naive oracles of the whole lattice (test/features_oracle.py, test/oracle.py).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings

from comm_planner.core.features import FeatureConfig, compute_features, observed_features
from comm_planner.core.game import GameConfig, Weights, default_weights
from comm_planner.core.plan import CoreConfig, observed_beliefs
from comm_planner.core.priors import PriorConfig
from comm_planner.errors import SceneError
from features_oracle import oracle_features
from oracle import oracle_play, oracle_prejudice
from test_features import SMALL, scenes

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / 'bags' / 'S001'
ROW_FIELDS = ('f_ego', 'f_obj', 'thw_obj_lead', 'thw_obj_ego', 'next_d_front', 'next_rear',
              'next_md', 'c_cf', 'c_lc', 'c_if')


def _observed(sc):
    """The scene with futures: the human ends where the last ego / object candidate ends."""
    f = compute_features(sc, SMALL)
    ego, obj = f.ego, f.obj
    return dataclasses.replace(
        sc, ego_future=np.stack([ego.x_m[-2], ego.y_m[-2]], 1) + 0.01,
        obj_future=np.stack([obj.x_m[1], obj.y_m[1]], 1) - 0.01)


@settings(max_examples=12, deadline=None)
@given(sc=scenes())
def test_observed_features_are_the_oracle_row_of_the_matched_candidate(sc):
    """Kills: a row computed against the wrong ego candidate, the level-0 features of the row
    only (the decoder needs all), a distinct-state grouping that mixes candidates."""
    sc = _observed(sc)
    fc = FeatureConfig()
    obs = observed_features(sc, SMALL, fc)
    ref = oracle_features(sc, SMALL, fc)
    full = compute_features(sc, SMALL, fc)
    he = obs.human_ego
    assert (he, obs.human_obj) == (full.human_ego, full.human_obj)
    assert obs.row.human_ego == 0 and obs.row.ego.n == 1
    np.testing.assert_allclose(obs.f_ego_l0, ref['f_ego_l0'], rtol=1e-10, atol=1e-10)
    for name in ROW_FIELDS:
        np.testing.assert_allclose(getattr(obs.row, name), ref[name][he:he + 1], rtol=1e-10,
                                   atol=1e-10, err_msg=name)


def _oracle_beliefs(scene, w: Weights, cfg: GameConfig, scales):
    feat = compute_features(scene)
    o = oracle_play(feat, scales, w.theta_e.numpy(), w.theta_o.numpy(), w.theta_sc.numpy(),
                    cfg.md_centers, cfg.thwf_centers, cfg.p0_md, cfg.p0_thwf,
                    sigma_next=cfg.sigma_next, next_move=cfg.next_move,
                    next_md_weight=cfg.next_md_weight, virtual_mix=cfg.virtual_mix,
                    missing_leader=cfg.missing_leader, thwf_feature=cfg.thwf_feature)
    he, ho = feat.human_ego, feat.human_obj
    post, kl = oracle_prejudice(o, cfg.p0_thwf, he, ho)
    return he, ho, np.exp(o['log_mu_md'][he]), post, kl


def _closed_loop_window():
    from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
    from comm_planner.core.sim import Episode, SimConfig
    model, _ = load_sim_model(None)
    ep = Episode(load_episode_input(BAG), model, SimConfig(object_model='idm', duration_s=3.3))
    ep.run()
    return ep.observed_scene(), model


@pytest.mark.skipif(not BAG.is_dir(), reason='no shipped bags under bags/')
def test_observed_beliefs_equal_the_game_oracle_on_a_closed_loop_window():
    """The closed loop's window (simulated motion, observed leader tracks), the shipped
    weights and reading, non-uniform priors: the two posteriors and the prejudice of the loop
    oracle over the whole lattice, to 1e-9. Kills: mu taken over the matched row only, the
    posterior of another ego row, the priors of the weights file instead of the given ones."""
    scene, model = _closed_loop_window()
    assert scene is not None
    game = dataclasses.replace(
        model.core.game, prior_md=PriorConfig('custom', probs=(0.3, 0.1, 0.1, 0.2, 0.2, 0.1)),
        prior_thwf=PriorConfig('custom', probs=(0.1, 0.2, 0.3, 0.4)))
    out = observed_beliefs(scene, model.weights, model.core, model.scales, game)
    he, ho, post_md, post_thwf, kl = _oracle_beliefs(scene, model.weights, game, model.scales)
    assert (out['human_ego'], out['human_obj']) == (he, ho)
    np.testing.assert_allclose(out['post_md'], post_md, atol=1e-9, rtol=0)
    np.testing.assert_allclose(out['post_thwf'], post_thwf, atol=1e-9, rtol=0)
    assert out['prejudice'] == pytest.approx(kl, abs=1e-9) and out['prejudice'] > 0


@pytest.mark.skipif(not BAG.is_dir(), reason='no shipped bags under bags/')
def test_observed_beliefs_equal_the_game_oracle_on_a_logged_scene_with_random_weights():
    from comm_planner.core.features import feature_scales
    from comm_planner.io.scenes import load_pair
    pair = load_pair(BAG)
    scene = pair.scene(pair.n_scenes - 3)
    rng = np.random.default_rng(22)
    w = Weights(rng.normal(size=9), rng.normal(size=9), rng.normal(size=4))
    cfg = CoreConfig(game=GameConfig(sigma_next=3.0, thwf_feature='normalised'))
    scales = feature_scales([compute_features(pair.scene(i)) for i in (0, 5, 9)])
    out = observed_beliefs(scene, w, cfg, scales)
    he, ho, post_md, post_thwf, kl = _oracle_beliefs(scene, w, cfg.game, scales)
    assert (out['human_ego'], out['human_obj']) == (he, ho)
    np.testing.assert_allclose(out['post_md'], post_md, atol=1e-9, rtol=0)
    np.testing.assert_allclose(out['post_thwf'], post_thwf, atol=1e-9, rtol=0)
    assert out['prejudice'] == pytest.approx(kl, abs=1e-9)


def test_observed_features_need_the_observed_motion():
    from test_features import make_scene
    with pytest.raises(SceneError, match='observed motion'):
        observed_features(make_scene(), SMALL)
    with pytest.raises(SceneError, match='observed motion'):
        observed_beliefs(make_scene(), default_weights(), CoreConfig(), np.ones(9))


@settings(max_examples=6, deadline=None)
@given(sc=scenes())
def test_given_lattices_give_the_same_features_and_wrong_ones_are_refused(sc):
    """The closed loop hands the belief update the lattices of its planning cycle: with the
    scene's own lattices the features are bitwise those sampled inside; lattices of another
    start state (a window one step off) or of another size are a SceneError."""
    from comm_planner.core.lattice import sample_ego, sample_object
    sc = _observed(sc)
    fc = FeatureConfig()
    lat = (sample_ego(sc, SMALL), sample_object(sc, SMALL))
    a, b = observed_features(sc, SMALL, fc), observed_features(sc, SMALL, fc, lat)
    assert np.array_equal(a.f_ego_l0, b.f_ego_l0) and (a.human_ego, a.human_obj) == \
        (b.human_ego, b.human_obj)
    for name in ROW_FIELDS:
        assert np.array_equal(getattr(a.row, name), getattr(b.row, name)), name
    full_a, full_b = compute_features(sc, SMALL, fc), compute_features(sc, SMALL, fc, lat)
    for name in ROW_FIELDS:
        assert np.array_equal(getattr(full_a, name), getattr(full_b, name)), name
    moved = dataclasses.replace(sc, ego=dataclasses.replace(sc.ego, x_m=sc.ego.x_m + 0.1))
    with pytest.raises(SceneError, match='does not start at the scene'):
        observed_features(moved, SMALL, fc, lat)
    with pytest.raises(SceneError, match='does not start at the scene'):
        compute_features(sc, SMALL, fc, (sample_ego(moved, SMALL), lat[1]))
    with pytest.raises(SceneError, match='has shape'):
        observed_features(sc, SMALL, fc, (sample_ego(sc), lat[1]))   # 35 rows, not 6
