"""Property tests of the game (core/game.py): probability invariants of paper 3-1 .. 3-4."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings

from comm_planner.core import info
from comm_planner.core.features import FEATURE_NAMES, I_MD, I_THWF
from comm_planner.core.game import Weights, play, prejudice, prejudice_md, to_tensors
from game_strategies import cases

SETTINGS = settings(max_examples=40, deadline=None)
TOL = 1e-10


def _play(case):
    return play(to_tensors(case.feat, case.scales), case.weights, case.cfg)


def _assert_dist(log_p: torch.Tensor, dim: int) -> None:
    p = torch.exp(log_p)
    assert bool((p >= 0).all())
    assert torch.allclose(p.sum(dim), torch.ones((), dtype=p.dtype), atol=TOL, rtol=0)


@SETTINGS
@given(cases())
def test_distributions_are_normalised(case):
    r = _play(case)
    _assert_dist(r.log_p_l0, 1)            # P_L0(. | theta_md) over ego candidates
    _assert_dist(r.log_mu_md, 1)           # mu(. | zeta_E) over theta_md bins
    _assert_dist(r.log_p_l1, 3)            # P_L1(. | zeta_E, m, q) over object candidates
    _assert_dist(r.log_p_obj_given_ego_md, 2)
    _assert_dist(r.log_p_obj_given_ego, 1)
    _assert_dist(r.log_p_ego, 0)
    assert bool(((r.p_lc >= 0) & (r.p_lc <= 1)).all())
    assert bool(torch.isfinite(r.F).all())


@SETTINGS
@given(cases())
def test_invariance_to_constant_reward_shifts(case):
    """Adding a constant to a feature of every member of a softmax group shifts that group's
    rewards by a constant: no distribution changes (eq:probs, eq:probs-e)."""
    rng = np.random.default_rng(case.seed + 1)
    n_e, n_o = case.feat.f_ego.shape[:2]
    f_ego = case.feat.f_ego.copy()
    f_ego[..., rng.integers(9)] += rng.normal() * 3.0        # R_SI + const for every zeta_E
    f_ego_l0 = case.feat.f_ego_l0.copy()
    k = rng.choice([i for i in range(9) if i != I_MD])       # level-0 reward + const per bin m
    f_ego_l0[:, k] += rng.normal() * 3.0
    f_obj = case.feat.f_obj.copy()
    k = rng.choice([i for i in range(9) if i != I_THWF])     # R_O + const per zeta_E group
    f_obj[..., k] += rng.normal(size=(n_e, 1)) * 3.0
    shifted = dataclasses.replace(case.feat, f_ego=f_ego, f_ego_l0=f_ego_l0, f_obj=f_obj)
    cfg = dataclasses.replace(case.cfg, use_benef=False)    # R_benef shifts by per-e constants
    r = play(to_tensors(case.feat, case.scales), case.weights, cfg)
    s = play(to_tensors(shifted, case.scales), case.weights, cfg)
    for name in ('log_p_l0', 'log_mu_md', 'log_p_l1', 'log_p_obj_given_ego', 'log_p_ego'):
        assert torch.allclose(getattr(r, name), getattr(s, name), atol=1e-9, rtol=0), name
    for j in (1, 2):                                         # pride, inquiry unchanged
        assert torch.allclose(r.F[:, j], s.F[:, j], atol=1e-9, rtol=0)


@SETTINGS
@given(cases())
def test_benef_shift_with_a_common_constant_keeps_the_choice(case):
    """A constant added to an object feature for every (zeta_E, zeta_O) shifts R_benef equally
    for all ego candidates: P(zeta_E | x0) is unchanged."""
    f_obj = case.feat.f_obj.copy()
    f_obj[..., 0] += 2.5
    shifted = dataclasses.replace(case.feat, f_obj=f_obj)
    r = _play(case)
    s = play(to_tensors(shifted, case.scales), case.weights, case.cfg)
    assert torch.allclose(r.log_p_ego, s.log_p_ego, atol=1e-9, rtol=0)


@SETTINGS
@given(cases())
def test_kl_quantities_non_negative(case):
    r = _play(case)
    assert bool((r.kl_md >= 0).all())
    assert bool((r.inquiry_md >= 0).all())
    e = int(np.random.default_rng(case.seed).integers(case.feat.f_ego.shape[0]))
    _, kls = prejudice(r, e)
    assert bool((kls >= 0).all())
    assert float(info.kl(r.log_mu_md[e], r.log_mu_md[e])) == pytest.approx(0.0, abs=1e-14)


@SETTINGS
@given(cases(switches=False, modes=False))
def test_inquiry_bounded_by_prior_entropy(case):
    """0 <= I_m(zeta_E) <= H(theta_THWF) for the mutual-information inquiry."""
    r = _play(case)
    h = float(info.entropy(r.log_p0_thwf))
    assert bool((r.inquiry_md >= -1e-12).all())
    assert bool((r.inquiry_md <= h + 1e-12).all())


@SETTINGS
@given(cases(switches=False))
def test_bayesian_plausibility(case):
    """The expected posterior over signals equals the prior (sec 3-methods), both channels:
    sum_e P_L0(e) mu(. | e) = P0(theta_md); sum_o P(o | e) post(. | e, o) = P0(theta_THWF)."""
    r = _play(case)
    p0_md = torch.exp(r.log_p0_md)
    p_l0_marg = torch.exp(r.log_p_l0).T @ p0_md                             # (E,)
    assert torch.allclose(p_l0_marg @ torch.exp(r.log_mu_md), p0_md, atol=TOL, rtol=0)
    p0_q = torch.exp(r.log_p0_thwf)
    for e in range(r.log_p_ego.shape[0]):
        log_post, _ = prejudice(r, e)
        expected = torch.exp(r.log_p_obj_given_ego[e]) @ torch.exp(log_post)
        assert torch.allclose(expected, p0_q, atol=TOL, rtol=0)


@SETTINGS
@given(cases(switches=False, modes=False))
def test_appendix_identity_inquiry_is_expected_prejudice(case):
    """eq:in as clar: I_m(zeta_E) = sum_o P(o | zeta_E, m) KL(post_m(. | o) || P0)."""
    r = _play(case)
    for e in range(r.log_p_ego.shape[0]):
        _, kl_mo = prejudice_md(r, e)                                         # (M, O)
        expected = (torch.exp(r.log_p_obj_given_ego_md[e]) * kl_mo).sum(-1)
        assert torch.allclose(expected, r.inquiry_md[e], atol=TOL, rtol=0)


@SETTINGS
@given(cases())
def test_pride_in_unit_interval_without_affordances(case):
    cfg = dataclasses.replace(case.cfg, expression_affordance=False, listening_affordance=False,
                              use_pride=True)
    r = play(to_tensors(case.feat, case.scales), case.weights, cfg)
    pride = r.F[:, 1]
    assert bool(((pride >= 0) & (pride <= 1)).all())
    # and 1 - 1/M is the largest possible value: KL(mu || uniform) <= log M
    if case.cfg.prior_md.name == 'uniform':
        assert bool((pride <= 1 - 1 / r.log_p0_md.numel() + 1e-12).all())


@SETTINGS
@given(cases())
def test_switches_zero_their_utility(case):
    r = _play(case)
    for j, name in enumerate(('use_si', 'use_pride', 'use_inquiry', 'use_benef')):
        if not getattr(case.cfg, name):
            assert bool((r.F[:, j] == 0).all())


@settings(max_examples=15, deadline=None)
@given(cases(max_e=3, max_o=3))
def test_gradients_match_finite_differences(case):
    """play() is differentiable w.r.t. all weights (calibration backpropagates through it)."""
    t = to_tensors(case.feat, case.scales)
    e = int(np.random.default_rng(case.seed).integers(case.feat.f_ego.shape[0]))

    def loglik(th_e, th_o, th_sc):
        r = play(t, Weights(th_e, th_o, th_sc), case.cfg)
        return r.log_p_ego[e] + r.log_p_obj_given_ego[e, 0]

    # keep away from the kinks of the caps (thwf, social) so that finite differences agree
    th_e = case.weights.theta_e.clone()
    th_o = case.weights.theta_o.clone()
    for th in (th_e, th_o):
        th[[4, 7]] = -0.5 - th[[4, 7]].abs()
    args = tuple(x.detach().clone().requires_grad_(True) for x in
                 (th_e, th_o, case.weights.theta_sc))
    assert torch.autograd.gradcheck(loglik, args, eps=1e-6, atol=1e-5, rtol=1e-4)


def test_fixed_weights_get_no_gradient():
    from game_cases import random_features
    rng = np.random.default_rng(3)
    feat = random_features(rng, 4, 3, 2)
    from comm_planner.core.game import GameConfig
    w = Weights(*(torch.tensor(x, requires_grad=True) for x in
                  (rng.normal(size=9), rng.normal(size=9), rng.normal(size=4))))
    with torch.no_grad():
        w.theta_e[4] = 0.5                     # above the cap: clamped to -0.01
        w.theta_o[7] = 0.2
    r = play(to_tensors(feat, np.ones(9)), w, GameConfig())
    (r.log_p_ego[0] + r.log_p_obj_given_ego[0, 0]).backward()
    i_coll = FEATURE_NAMES.index('collision')
    assert w.theta_e.grad[i_coll] == 0 and w.theta_o.grad[i_coll] == 0
    assert w.theta_e.grad[4] == 0 and w.theta_o.grad[7] == 0
    assert torch.isfinite(w.theta_e.grad).all() and math.isfinite(float(w.theta_sc.grad.sum()))


def test_planner_then_calibration_on_the_same_config_and_tensors():
    """Constants and scene tensors first built under inference_mode (the planner) must still
    serve autograd afterwards (calibration): no 'inference tensors' error, finite gradients."""
    from comm_planner.core.game import GameConfig
    from game_cases import random_features
    feat = random_features(np.random.default_rng(5), 3, 2, 2)
    cfg = GameConfig()
    with torch.inference_mode():
        t = to_tensors(feat, np.ones(9))
        play(t, Weights(np.zeros(9), np.zeros(9), np.ones(4)), cfg)
    w = Weights(*(torch.zeros(n, dtype=torch.float64, requires_grad=True) for n in (9, 9, 4)))
    r = play(t, w, cfg)
    r.log_p_ego[0].backward()
    assert torch.isfinite(w.theta_sc.grad).all()
