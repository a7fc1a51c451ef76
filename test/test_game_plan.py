"""plan_scene, the planes and the plan-scene command on real scenes of the shipped bags."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from comm_planner.cli import main
from comm_planner.config import to_mapping
from comm_planner.core.features import compute_features, feature_scales
from comm_planner.core.game import GameConfig, default_weights, play
from comm_planner.core.planes import compute_planes
from comm_planner.core.plan import CoreConfig, plan_prepared, plan_scene, prepare_scene
from comm_planner.io.model import CORE_YAML, load_core_config
from comm_planner.core.priors import PriorConfig
from comm_planner.errors import ConfigError, SceneError

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / 'bags' / 'S001'


@pytest.fixture(scope='module')
def pair():
    from comm_planner.io.scenes import load_pair
    return load_pair(BAG)


@pytest.fixture(scope='module')
def scene(pair):
    return pair.scene(7)


@pytest.fixture(scope='module')
def scales(scene):
    return feature_scales([compute_features(scene)])


# ---- planes --------------------------------------------------------------------------------

def test_planes_by_hand():
    """pride 0.5 in [0, 1] -> 0.5, inquiry 0.3 in [0.1, 0.5] -> 0.5, prejudice 0.2 in
    [0, 0.8] -> 0.25: P-I tendency 0, intensity 1/sqrt 2; P-P tendency 0.25/sqrt 2,
    intensity 0.75/sqrt 2."""
    pl = compute_planes(np.array([0.0, 0.5, 1.0]), np.array([0.1, 0.3, 0.5]), 1,
                        np.array([0.0, 0.8, 0.4]), 0.2)
    s2 = math.sqrt(2)
    assert (pl.pride, pl.inquiry, pl.prejudice) == (0.5, 0.3, 0.2)
    assert (pl.prejudice_min, pl.prejudice_max) == (0.0, 0.8)
    assert pl.pi_tendency == pytest.approx(0.0, abs=1e-15)
    assert pl.pi_intensity == pytest.approx(1 / s2)
    assert pl.pp_tendency == pytest.approx(0.25 / s2)
    assert pl.pp_intensity == pytest.approx(0.75 / s2)


def test_planes_degenerate_bounds_and_errors():
    pl = compute_planes(np.array([0.2, 0.2]), np.array([0.0, 1.0]), 1, np.array([0.3]), 0.3)
    assert pl.pi_tendency == pytest.approx(-1 / math.sqrt(2))   # pride_n = 0, inquiry_n = 1
    with pytest.raises(SceneError, match='chosen index 2 outside'):
        compute_planes(np.zeros(2), np.zeros(2), 2, np.zeros(1), 0.0)
    with pytest.raises(SceneError, match='NaN'):
        compute_planes(np.array([np.nan]), np.zeros(1), 0, np.zeros(1), 0.0)


# ---- configuration -------------------------------------------------------------------------

def test_core_yaml_game_section_documents_the_defaults():
    assert load_core_config().game == GameConfig()
    assert CORE_YAML.is_file()


def test_core_yaml_is_strict(tmp_path):
    bad = tmp_path / 'core.yaml'
    bad.write_text('game:\n  use_pride: true\n  affordance: false\n')
    with pytest.raises(ConfigError, match=r'core.yaml.game: unknown key\(s\) affordance'):
        load_core_config(bad)
    bad.write_text('game:\n  prior_md: {name: custom, probs: [0.5, 0.5]}\n')
    with pytest.raises(ConfigError, match='2 probabilities but there are 6 bins'):
        load_core_config(bad)


# ---- plan_scene ----------------------------------------------------------------------------

def test_plan_scene_is_consistent_with_the_game(scene, scales):
    cfg = CoreConfig()
    w = default_weights()
    feats = compute_features(scene)
    plan = plan_scene(scene, w, cfg, scales, observed_obj=feats.human_obj, top_k=4)
    from comm_planner.core.game import to_tensors
    with torch.inference_mode():
        r = play(to_tensors(feats, scales), w, cfg.game)
    probs = torch.exp(r.log_p_ego).numpy()
    assert plan.probs == pytest.approx(probs, abs=1e-15)
    assert plan.probs.sum() == pytest.approx(1.0, abs=1e-12)
    assert plan.chosen == int(np.argmax(probs)) == plan.top_indices[0]
    assert (np.diff(plan.top_probs) <= 0).all() and plan.top_indices.size == 4
    assert plan.path_x_m == pytest.approx(feats.ego.x_m[plan.chosen])
    assert list(plan.chosen_utilities.values()) == pytest.approx(plan.utilities[plan.chosen])
    assert plan.functional.sum() == pytest.approx(plan.chosen_utilities['si'], abs=1e-12)
    assert plan.theta_md.posterior == pytest.approx(torch.exp(r.log_mu_md[plan.chosen]).numpy())
    assert plan.theta_md.posterior.sum() == pytest.approx(1.0)
    assert plan.prejudice_source == 'observed'
    assert plan.prejudice_nats == pytest.approx(plan.theta_thwf.kl_nats, abs=1e-14)
    assert plan.prejudice_nats == plan.obj_prejudice_nats[feats.human_obj]
    assert plan.planes.prejudice_min == plan.obj_prejudice_nats.min()
    pl = plan.planes
    assert pl.pride_min <= pl.pride <= pl.pride_max
    assert pl.inquiry_min <= pl.inquiry <= pl.inquiry_max
    assert pl.prejudice_min <= pl.prejudice <= pl.prejudice_max
    assert pl.pride == pytest.approx(plan.chosen_utilities['pride'])
    json.dumps(plan.as_dict())          # numpy-free, serialisable


def test_plan_without_observation_reports_the_expected_prejudice(scene, scales):
    """Kills: an expected prejudice weighted with another response distribution than the
    object's P(zeta_O | zeta_E*), or taken at another ego action; a theta_THWF posterior that is
    not the prior without an observation.

    Independent values: the posterior after each object action from the game's raw fields by
    the loop oracle (oracle_prejudice, not game.prejudice), the uniform prior 1/4 written out;
    the expected posterior sum_o P(o | e*) post_o is the prior (Bayes: the prior is the mean
    of the posteriors), so the reported posterior equals it."""
    from oracle import oracle_prejudice

    from comm_planner.core.game import to_tensors
    plan = plan_scene(scene, default_weights(), CoreConfig(), scales)
    assert plan.prejudice_source == 'expected' and plan.observed_obj is None
    with torch.inference_mode():
        r = play(to_tensors(compute_features(scene), scales), default_weights(), GameConfig())
    out = {'log_mu_md': r.log_mu_md.numpy(), 'log_p_l1': r.log_p_l1.numpy()}
    p0 = np.full(4, 0.25)
    e = plan.chosen
    p_obj = np.exp(r.log_p_obj_given_ego[e].numpy())
    posts, kls = zip(*(oracle_prejudice(out, p0, e, o) for o in range(p_obj.size)))
    assert plan.prejudice_nats == pytest.approx(float(p_obj @ np.array(kls)), abs=1e-12)
    np.testing.assert_allclose(p_obj @ np.array(posts), p0, atol=1e-12)
    np.testing.assert_allclose(plan.theta_thwf.posterior, p0, atol=1e-12)
    np.testing.assert_allclose(plan.theta_thwf.prior, p0, atol=0)


def test_split_api_reuses_the_features(scene, scales):
    cfg = CoreConfig()
    prep = prepare_scene(scene, cfg, scales)
    a = plan_prepared(prep, default_weights(), cfg.game)
    b = plan_scene(scene, default_weights(), cfg, scales)
    assert a.chosen == b.chosen and a.probs == pytest.approx(b.probs, abs=0)
    bimodal = plan_prepared(prep, default_weights(),
                            GameConfig(prior_md=PriorConfig('bimodal')))
    assert bimodal.theta_md.prior == pytest.approx(GameConfig(
        prior_md=PriorConfig('bimodal')).p0_md)
    with pytest.raises(SceneError, match='observed_obj 99 outside'):
        plan_prepared(prep, default_weights(), cfg.game, observed_obj=99)


def test_weights_file_to_core(scales):
    from comm_planner.io.weights import WeightsFile, to_core
    w = default_weights().to_mappings()
    wf = WeightsFile.from_arrays('cmirl', list(w['theta_e'].values()),
                                 list(w['theta_o'].values()), list(w['theta_sc'].values()),
                                 scales, game={'prior': 'bimodal', 'use_benef': False},
                                 lattice={'obj_lateral_offsets_m': [0.0]})
    weights, core, sc = to_core(wf)
    assert core.game.prior_md.name == 'bimodal' and not core.game.use_benef
    assert core.lattice.obj_lateral_offsets_m == (0.0,)
    assert to_mapping(core.features) == to_mapping(CoreConfig().features)
    assert sc == pytest.approx(scales)
    assert weights.theta_sc.tolist() == [1.0, 1.0, 1.0, 0.0]


# ---- the command ---------------------------------------------------------------------------

@pytest.fixture(scope='module')
def weights_file(tmp_path_factory, scales):
    from comm_planner.io.weights import WeightsFile, save_weights
    w = default_weights().to_mappings()
    wf = WeightsFile.from_arrays('default', list(w['theta_e'].values()),
                                 list(w['theta_o'].values()), list(w['theta_sc'].values()),
                                 scales, description='test: the built-in default weights')
    return save_weights(wf, tmp_path_factory.mktemp('w') / 'weights.yaml')


def test_plan_scene_command_prints_the_decision(capsys, weights_file):
    assert main(['plan-scene', str(BAG), '--scene', '7', '--weights', str(weights_file),
                 '--top', '3']) == 0
    out = capsys.readouterr().out
    for text in ('chosen trajectory: candidate', 'top 3 candidates', 'r_si', 'r_pride',
                 'r_inquiry', 'r_benef', 'belief theta_md', 'belief theta_thwf',
                 'P-I tendency', 'P-P tendency', 'prejudice'):
        assert text in out, text
    assert len([ln for ln in out.splitlines() if ln.startswith('     ')]) >= 3   # 3 top rows


def test_plan_scene_command_json_and_errors(capsys, weights_file):
    assert main(['plan-scene', str(BAG), '--scene', '7', '--weights', str(weights_file),
                 '--json']) == 0
    d = json.loads(capsys.readouterr().out)
    assert sum(d['probs']) == pytest.approx(1.0) and d['chosen'] == d['top_indices'][0]
    assert main(['plan-scene', str(BAG), '--scene', '500', '--weights', str(weights_file)]) == 2
    assert 'scene 500 does not exist' in capsys.readouterr().err
    assert main(['plan-scene', str(BAG), '--scene', '1', '--weights',
                 str(weights_file.parent / 'nope.yaml')]) == 2


def test_forget_is_geometric_flattening_towards_the_prior():
    from comm_planner.core.plan import forget
    post = np.array([0.7, 0.2, 0.1, 0.0])
    p0 = np.array([0.25, 0.25, 0.25, 0.25])
    np.testing.assert_allclose(forget(post, p0, 1.0), p0)
    np.testing.assert_allclose(forget(post, p0, 0.0), post)
    half = np.sqrt(post * p0)
    np.testing.assert_allclose(forget(post, p0, 0.5), half / half.sum(), atol=1e-15)


def test_observed_beliefs_are_the_games_posteriors_after_the_matched_motion(scene, scales):
    """The belief updater's core call: mu(. | zeta_E*) and the theta_THWF posterior after
    zeta_O*, for the candidates matched to the logged motion, as the game gives them."""
    import dataclasses

    from comm_planner.core.game import to_tensors
    from comm_planner.core.plan import observed_beliefs
    cfg, w = CoreConfig(), default_weights()
    out = observed_beliefs(scene, w, cfg, scales)
    feats = compute_features(scene)
    assert (out['human_ego'], out['human_obj']) == (feats.human_ego, feats.human_obj)
    res = play(to_tensors(feats, scales), w, cfg.game)
    # expected values by the loop oracle from the game's raw fields (not game.prejudice)
    from oracle import oracle_prejudice
    post, kl = oracle_prejudice({'log_mu_md': res.log_mu_md.numpy(),
                                 'log_p_l1': res.log_p_l1.numpy()}, np.full(4, 0.25),
                                feats.human_ego, feats.human_obj)
    np.testing.assert_allclose(out['post_md'], torch.exp(res.log_mu_md[feats.human_ego]),
                               atol=1e-12)
    np.testing.assert_allclose(out['post_thwf'], post, atol=1e-12)
    assert out['prejudice'] == pytest.approx(kl, abs=1e-12) and out['prejudice'] > 0
    for k in ('post_md', 'post_thwf'):
        assert out[k].min() >= 0 and out[k].sum() == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(SceneError, match='observed motion'):
        observed_beliefs(dataclasses.replace(scene, ego_future=None, obj_future=None), w, cfg,
                         scales)
