"""The vectorised game equals the naive loop oracle (test/oracle.py) to 1e-9."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings

from comm_planner.core.game import Weights, play, prejudice, scene_scales, to_tensors
from game_cases import random_features
from game_strategies import cases
from oracle import oracle_play, oracle_prejudice

FIELDS = ('log_p_l0', 'log_mu_md', 'p_lc', 'vf', 'log_p_l1', 'log_p_obj_given_ego_md',
          'log_p_obj_given_ego', 'F', 'log_p_ego', 'functional', 'kl_md', 'inquiry_md',
          'affordance_ex', 'affordance_li')


def _oracle(case_feat, scales, w: Weights, cfg):
    return oracle_play(
        case_feat, scales, w.theta_e.numpy(), w.theta_o.numpy(), w.theta_sc.numpy(),
        cfg.md_centers, cfg.thwf_centers, cfg.p0_md, cfg.p0_thwf, use_si=cfg.use_si,
        use_pride=cfg.use_pride, use_inquiry=cfg.use_inquiry, use_benef=cfg.use_benef,
        expression_affordance=cfg.expression_affordance,
        listening_affordance=cfg.listening_affordance, inquiry_mode=cfg.inquiry_mode,
        sigma_next=cfg.sigma_next, next_move=cfg.next_move, next_md_weight=cfg.next_md_weight,
        virtual_mix=cfg.virtual_mix, missing_leader=cfg.missing_leader,
        thwf_feature=cfg.thwf_feature)


def assert_matches_oracle(feat, scales, w, cfg, atol=1e-9):
    with torch.inference_mode():
        r = play(to_tensors(feat, scales, cfg.feature_scales), w, cfg)
    o = _oracle(feat, scene_scales(feat, np.asarray(scales, float))
                if cfg.feature_scales == 'scene' else scales, w, cfg)
    n_e = feat.f_ego.shape[0]
    for name in FIELDS:
        got = getattr(r, name).numpy()
        np.testing.assert_allclose(got, o[name], atol=atol, rtol=0, err_msg=name)
    for e in {0, n_e - 1}:
        with torch.inference_mode():
            log_post, kl = prejudice(r, e, 0)
        post, kl_o = oracle_prejudice(o, cfg.p0_thwf, e, 0)
        np.testing.assert_allclose(np.exp(log_post.numpy()), post, atol=atol, rtol=0)
        assert float(kl) == pytest.approx(kl_o, abs=atol)


@settings(max_examples=40, deadline=None)
@given(cases())
def test_game_equals_oracle_on_random_scenes(case):
    assert_matches_oracle(case.feat, case.scales, case.weights, case.cfg)


def test_game_equals_oracle_at_default_sizes():
    """Paper sizes 35 x 33, 31 samples, 6 x 4 bins, random features and weights."""
    from comm_planner.core.game import GameConfig
    rng = np.random.default_rng(20261213)
    feat = random_features(rng, 35, 33, 31)
    w = Weights(rng.normal(size=9), rng.normal(size=9), rng.normal(size=4))
    assert_matches_oracle(feat, rng.uniform(0.5, 2, 9), w, GameConfig())


REPO_BAGS = Path(__file__).resolve().parents[1] / 'bags'
SHIPPED = sorted(p.name for p in REPO_BAGS.iterdir() if (p / 'pair.yaml').is_file()) \
    if REPO_BAGS.is_dir() else []
VARIANTS = [{}, {'prior_md': 'bimodal', 'inquiry_mode': 'maxkl'},
            {'prior_thwf': 'beta', 'inquiry_mode': 'minkl', 'expression_affordance': False}]


@pytest.mark.skipif(not SHIPPED, reason='no shipped bags under bags/')
@pytest.mark.parametrize('k, pair_id', list(enumerate(SHIPPED)))
def test_game_equals_oracle_on_shipped_scenes(k, pair_id):
    """One scene per shipped pair (spread over the pair), real features, the scene's own
    scales, default weights for even pairs and random weights for odd ones, config variants."""
    import dataclasses

    from comm_planner.core.features import compute_features, feature_scales
    from comm_planner.core.game import GameConfig, default_weights
    from comm_planner.core.priors import PriorConfig
    from comm_planner.io.scenes import load_pair
    pair = load_pair(REPO_BAGS / pair_id)
    feat = compute_features(pair.scene((17 * k + 5) % pair.n_scenes))
    rng = np.random.default_rng(k)
    w = default_weights() if k % 2 == 0 else Weights(
        rng.normal(size=9), rng.normal(size=9), rng.normal(size=4))
    var = dict(VARIANTS[k % len(VARIANTS)])
    for name in ('prior_md', 'prior_thwf'):
        if name in var:
            var[name] = PriorConfig(var[name])
    cfg = dataclasses.replace(GameConfig(), **var)
    assert_matches_oracle(feat, feature_scales([feat]), w, cfg)


READINGS_CASES = [
    {'sigma_next': 10.0, 'thwf_feature': 'raw'},
    {'sigma_next': 30.0, 'feature_scales': 'scene'},
    {'sigma_next': 3.0, 'next_move': 'linear', 'virtual_mix': 'risk'},
    {'sigma_next': 3.0, 'next_md_weight': 'own', 'missing_leader': 'none'},
    {'sigma_next': 3.0, 'virtual_mix': 'risk', 'missing_leader': 'none', 'thwf_feature': 'raw'},
]


@pytest.mark.parametrize('reading', READINGS_CASES)
def test_game_equals_oracle_under_the_channel_readings(reading):
    """Every channel reading (core/readings.py) against the loop oracle; some headways at the
    cap so that missing_leader 'none' has samples without a leader."""
    import dataclasses

    from comm_planner.core.game import GameConfig
    rng = np.random.default_rng(11)
    feat = random_features(rng, 7, 5, 6)
    lead = np.asarray(feat.thw_obj_lead, float).copy()
    lead[rng.uniform(size=lead.shape) < 0.3] = 10.0
    feat = dataclasses.replace(feat, thw_obj_lead=lead)
    w = Weights(rng.normal(size=9), rng.normal(size=9), rng.normal(size=4))
    assert_matches_oracle(feat, rng.uniform(0.5, 2, 9), w, GameConfig(**reading))
