"""Golden cases of the game built by hand, with the answers worked out here."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from comm_planner.core.features import FEATURE_NAMES, I_MD, N_FEATURES, SceneFeatures
from comm_planner.core.game import (GameConfig, Weights, default_weights, effective_weights,
                                    play, prejudice, to_tensors)
from comm_planner.core.priors import BinsConfig, PriorConfig
from comm_planner.core.readings import LEGACY_READING
from game_cases import dummy_trajectories

# the hand-worked answers below are written for the legacy channel reading (sigma_next 1,
# thwf_feature normalised, ...); the readings themselves: test_game_readings.py
LEGACY = dict(LEGACY_READING)
I_SPEED = FEATURE_NAMES.index('speed')
I_COLL = FEATURE_NAMES.index('collision')


def _features(n_e: int, n_o: int, n_t: int = 2, **over) -> SceneFeatures:
    z3 = np.zeros((n_e, n_o, N_FEATURES))
    base = dict(ego=dummy_trajectories(n_e, n_t), obj=dummy_trajectories(n_o, n_t),
                f_ego=z3, f_ego_l0=np.zeros((n_e, N_FEATURES)), f_obj=z3.copy(),
                thw_obj_lead=np.full((n_e, n_o, n_t), 10.0),
                thw_obj_ego=np.full((n_e, n_o, n_t), 10.0),
                next_d_front=np.zeros((n_e, n_o)), next_rear=np.zeros((n_e, n_o)),
                next_md=np.zeros((n_e, n_o)), c_cf=np.zeros((n_e, n_o)),
                c_lc=np.zeros((n_e, n_o)), c_if=np.zeros(n_e))
    base.update(over)
    return SceneFeatures(**base)


def _weights(sc=(1.0, 0.0, 0.0, 0.0), **e_over) -> Weights:
    th = dict.fromkeys(FEATURE_NAMES, 0.0)
    th.update(thwf_risk=-0.01, social_impact=-0.01, collision=-10.0)
    the = dict(th, **e_over)
    return Weights(the, th, dict(zip(('si', 'pride', 'inquiry', 'benef'), sc)))


def test_perfectly_informative_signal_gives_pride_one_minus_one_over_n():
    """M ego candidates; candidate j maximises the level-0 reward exactly when theta_md = c_j:
    R0(m, j) = K (c_m g_j - g_j^2 / 2) with g_j = c_j. For large K, P_L0(j | m) -> delta_jm,
    so mu(. | j) is one-hot, KL(mu || uniform) = log M and pride = 1 - 1/M (eq:sc pride, no
    affordance). The neighbouring-bin margin is K (1.5)^2 / 2 = 33.75 nats for K = 30."""
    cfg = GameConfig(**LEGACY, expression_affordance=False, listening_affordance=False)
    c = cfg.md_centers                                  # 0.75, 2.25, ..., 8.25
    n = len(c)
    k_big = 30.0
    f_l0 = np.zeros((n, N_FEATURES))
    f_l0[:, I_MD] = k_big * c                           # theta_md[m] * K c_j
    f_l0[:, I_SPEED] = -k_big * c ** 2 / 2              # speed weight 1 -> -K c_j^2 / 2
    feat = _features(n, 2, f_ego_l0=f_l0)
    r = play(to_tensors(feat, np.ones(9)), _weights(speed=1.0), cfg)
    mu = torch.exp(r.log_mu_md)
    assert torch.allclose(mu, torch.eye(n, dtype=torch.float64), atol=1e-12, rtol=0)
    assert r.F[:, 1].numpy() == pytest.approx(np.full(n, 1 - 1 / n), abs=1e-12)
    assert r.kl_md.numpy() == pytest.approx(np.full(n, math.log(n)), abs=1e-12)


def test_uninformative_signal_gives_zero_pride():
    """All ego candidates identical at level-0: mu = prior, KL = 0, pride = 0 for any prior."""
    cfg = GameConfig(**LEGACY, prior_md=PriorConfig('beta'), expression_affordance=False)
    f_l0 = np.tile(np.arange(N_FEATURES, dtype=float), (3, 1))
    r = play(to_tensors(_features(3, 2, f_ego_l0=f_l0), np.ones(9)), _weights(), cfg)
    assert torch.allclose(torch.exp(r.log_mu_md), torch.tensor(cfg.p0_md).expand(3, -1))
    assert r.F[:, 1].abs().max() < 1e-15


def test_dominated_lane_change_gets_low_probability():
    """Two ego candidates identical except that candidate 1 (the lane change) collides against
    every object response in one sample: R_SI(1) = R_SI(0) - 10 (fixed weight), so with
    theta_sc = [1, 0, 0, 0] P(1) = 1 / (1 + e^10) = 4.54e-5 (eq:probs-e)."""
    f_e = np.zeros((2, 3, N_FEATURES))
    f_e[1, :, I_COLL] = 1.0
    f_e[:, :, I_SPEED] = [[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]]
    r = play(to_tensors(_features(2, 3, f_ego=f_e), np.ones(9)), _weights(speed=0.7),
             GameConfig(**LEGACY))
    p = torch.exp(r.log_p_ego).numpy()
    assert p[1] == pytest.approx(1 / (1 + math.exp(10.0)), rel=1e-12)
    assert p[1] < 1e-4


def test_level1_and_virtual_feature_by_hand():
    """One ego candidate, two object candidates, one time sample, one bin each.
    next-move diff = theta_md * next_md = 0.75 * 1 -> p_LC = Phi(0.75) (sigma 1);
    vf(o) = exp(-((1 - p) thw_lead + p thw_ego)); R_O(o) = theta_thwf * vf(o) = -2 vf(o)."""
    cfg = GameConfig(**LEGACY, md_bins=BinsConfig(0, 1.5, 1), thwf_bins=BinsConfig(-3, -1, 1))
    lead = np.array([[[1.0], [3.0]]])
    ego = np.array([[[0.5], [2.0]]])
    feat = _features(1, 2, n_t=1, thw_obj_lead=lead, thw_obj_ego=ego,
                     next_md=np.ones((1, 2)))
    r = play(to_tensors(feat, np.ones(9)), _weights(), cfg)
    p = 0.5 * math.erfc(-0.75 / math.sqrt(2))
    vf = np.exp(-((1 - p) * lead[0, :, 0] + p * ego[0, :, 0]))
    assert r.p_lc[0, 0].numpy() == pytest.approx([p, p], rel=1e-14)
    assert r.vf[0, 0].numpy() == pytest.approx(vf, rel=1e-14)
    logits = -2.0 * vf
    want = logits - np.log(np.exp(logits).sum())
    assert r.log_p_l1[0, 0, 0].numpy() == pytest.approx(want, rel=1e-13)


def test_inquiry_and_prejudice_by_hand():
    """One ego candidate, one md bin, two thwf bins (-3, -1) with a uniform prior, two object
    candidates with vf = (1, 0): P_L1(. | q) = softmax(theta_q * (1, 0)).
    I = sum_q 1/2 KL(P_q || P_mix); observing o = 0 gives post ∝ P_q(0),
    prejudice = KL(post || P0)."""
    cfg = GameConfig(**LEGACY, md_bins=BinsConfig(0, 1, 1), thwf_bins=BinsConfig(-4, 0, 2),
                     expression_affordance=False, listening_affordance=False)
    lead = np.array([[[0.0], [50.0]]])                  # exp(-0) = 1, exp(-50) ~ 0
    feat = _features(1, 2, n_t=1, thw_obj_lead=lead, thw_obj_ego=lead.copy())
    r = play(to_tensors(feat, np.ones(9)), _weights(sc=(0, 0, 1, 0)), cfg)
    p_q = []
    for th in (-3.0, -1.0):
        z = math.exp(th * 1.0) + math.exp(th * math.exp(-50.0))
        p_q.append(np.array([math.exp(th) / z, math.exp(th * math.exp(-50.0)) / z]))
    mix = 0.5 * (p_q[0] + p_q[1])
    want_i = sum(0.5 * float(np.sum(p * np.log(p / mix))) for p in p_q)
    assert float(r.F[0, 2]) == pytest.approx(want_i, rel=1e-12)
    post = np.array([p_q[0][0], p_q[1][0]]) * 0.5
    post /= post.sum()
    log_post, kl = prejudice(r, 0, 0)
    assert torch.exp(log_post).numpy() == pytest.approx(post, rel=1e-12)
    assert float(kl) == pytest.approx(float(np.sum(post * np.log(post / 0.5))), rel=1e-12)


def test_affordance_factors_by_hand():
    """C_EX = C_CF + C_LC and C_LI = C_IF (C_CF - C_LC), expected over P(o | e)."""
    c_cf = np.array([[0.2, 0.8]])
    c_lc = np.array([[0.5, 0.1]])
    feat = _features(1, 2, c_cf=c_cf, c_lc=c_lc, c_if=np.array([0.6]))
    r = play(to_tensors(feat, np.ones(9)), _weights(), GameConfig(**LEGACY))
    # all object rewards equal -> P(o | e) = 1/2
    assert float(r.affordance_ex[0]) == pytest.approx(math.exp(0.5 * (0.7 + 0.9)), rel=1e-14)
    assert float(r.affordance_li[0]) == pytest.approx(
        math.exp(0.5 * 0.6 * (-0.3 + 0.7)), rel=1e-14)
    off = play(to_tensors(feat, np.ones(9)), _weights(),
               GameConfig(**LEGACY, expression_affordance=False, listening_affordance=False))
    assert float(off.affordance_ex[0]) == 1.0 and float(off.affordance_li[0]) == 1.0


def test_effective_weights_fix_and_cap():
    w = default_weights()
    w = dataclasses.replace(w, theta_e=w.theta_e.clone())
    w.theta_e[FEATURE_NAMES.index('thwf_risk')] = 3.0
    w.theta_e[I_COLL] = 1.0
    th_e, th_o = effective_weights(w)
    assert th_e[FEATURE_NAMES.index('thwf_risk')] == -0.01
    assert th_e[I_COLL] == -10.0 and th_o[I_COLL] == -10.0
    assert th_e[FEATURE_NAMES.index('social_impact')] == -0.5     # below the cap: kept
