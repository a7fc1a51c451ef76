"""The channel readings (core/readings.py, docs/core.md "Channel readings"), worked by hand.

A one-ego, two-object, two-sample case whose next-move prediction p(zeta'_LC) and virtual front
risk vf are computed here with numpy from the equations as documented, for every combination of
next_move, next_md_weight, virtual_mix, missing_leader and thwf_feature; plus the per-scene
normalisation, the structural property of next_md_weight 'own', gradients through every branch,
and the weights-file round trip of a reading. Kills: any branch computing another formula (a
sign, a missing clip, p and 1 - p swapped, the leader term kept under 'none', the scale applied
under 'raw'), a reading lost between the weights file and the game.
"""
from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
import torch

from comm_planner.core.features import FEATURE_NAMES, I_MD, N_FEATURES, SceneFeatures
from comm_planner.core.game import GameConfig, Weights, play, scene_scales, to_tensors
from comm_planner.core.readings import LEGACY_READING, READINGS
from comm_planner.errors import ConfigError, WeightsError
from game_cases import dummy_trajectories

CAP = 10.0
THW_LEAD = np.array([[[2.0, CAP], [3.0, CAP]]])        # (E=1, O=2, T=2): no leader at t = 1
THW_EGO = np.array([[[1.0, 1.0], [0.5, 2.0]]])
NEXT_MD = np.array([[0.4, 1.3]])
SCALES = np.ones(N_FEATURES)
SCALES[FEATURE_NAMES.index('thwf_risk')] = 2.0
THETA_E_MD = 0.3


def _features() -> SceneFeatures:
    z3 = np.zeros((1, 2, N_FEATURES))
    return SceneFeatures(
        ego=dummy_trajectories(1, 2), obj=dummy_trajectories(2, 2), f_ego=z3,
        f_ego_l0=np.zeros((1, N_FEATURES)), f_obj=z3.copy(), thw_obj_lead=THW_LEAD,
        thw_obj_ego=THW_EGO, next_d_front=np.zeros((1, 2)), next_rear=np.zeros((1, 2)),
        next_md=NEXT_MD, c_cf=np.zeros((1, 2)), c_lc=np.zeros((1, 2)), c_if=np.zeros(1))


def _weights() -> Weights:
    th = dict.fromkeys(FEATURE_NAMES, 0.0)
    th.update(thwf_risk=-0.01, social_impact=-0.01, collision=-10.0)
    return Weights(dict(th, md=THETA_E_MD), th, {'si': 1.0, 'pride': 1.0, 'inquiry': 1.0,
                                                   'benef': 0.0})


def _phi(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.vectorize(math.erf)(x / math.sqrt(2.0)))


def _by_hand(cfg: GameConfig) -> tuple[np.ndarray, np.ndarray]:
    """(p_LC, vf), shape (M, O), for the one ego candidate (docs/core.md step 2 and 3)."""
    md = cfg.md_centers[:, None]                                          # (M, 1)
    w_md = md if cfg.next_md_weight == 'belief' else np.full_like(md, THETA_E_MD)
    d = w_md * NEXT_MD[0][None, :] / cfg.sigma_next                       # (M, O)
    p = _phi(d) if cfg.next_move == 'gaussian' else np.clip((1.0 + d) / 2.0, 0.0, 1.0)
    lead, virt = THW_LEAD[0][None], THW_EGO[0][None]                      # (1, O, T)
    pt = p[..., None]
    has = lead < CAP
    if cfg.virtual_mix == 'headway':
        per_t = np.exp(-((1.0 - pt) * lead + pt * virt))
    else:
        per_t = (1.0 - pt) * np.exp(-lead) + pt * np.exp(-virt)
    if cfg.missing_leader == 'none':
        per_t = np.where(has, per_t, pt * np.exp(-virt))
    vf = per_t.sum(-1)
    if cfg.thwf_feature == 'normalised':
        vf = vf / SCALES[FEATURE_NAMES.index('thwf_risk')]
    return p, vf


COMBOS = list(itertools.product(('gaussian', 'linear'), ('belief', 'own'), ('headway', 'risk'),
                                ('cap', 'none'), ('normalised', 'raw'), (1.0, 4.0)))


@pytest.mark.parametrize('next_move,weight,mix,leader,thwf,sigma', COMBOS)
def test_next_move_and_virtual_front_match_the_equations(next_move, weight, mix, leader, thwf,
                                                         sigma):
    cfg = GameConfig(next_move=next_move, next_md_weight=weight, virtual_mix=mix,
                     missing_leader=leader, thwf_feature=thwf, sigma_next=sigma)
    p, vf = _by_hand(cfg)
    for for_game in (None, cfg):    # every reading's tensors, or only those cfg reads
        r = play(to_tensors(_features(), SCALES, thw_cap_s=CAP, for_game=for_game), _weights(),
                 cfg)
        np.testing.assert_allclose(r.p_lc[0].numpy(), p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(r.vf[0].numpy(), vf, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize('mix,leader', list(itertools.product(('headway', 'risk'),
                                                               ('cap', 'none'))))
def test_tensors_built_for_a_reading_play_it_bitwise_and_refuse_the_others(mix, leader):
    """to_tensors(for_game=cfg) skips the reading tensors cfg does not read: the game of cfg
    is bitwise the same; a game of a reading that needs them is refused, and so is a batch
    mixing both kinds."""
    from comm_planner.core.game import READING_FIELDS, needs_reading_tensors, stack_tensors
    from comm_planner.errors import SceneError
    cfg = GameConfig(virtual_mix=mix, missing_leader=leader)
    full = to_tensors(_features(), SCALES, thw_cap_s=CAP)
    lean = to_tensors(_features(), SCALES, thw_cap_s=CAP, for_game=cfg)
    a, b = play(full, _weights(), cfg), play(lean, _weights(), cfg)
    for name in ('vf', 'log_p_l1', 'F', 'log_p_ego'):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    skipped = [k for k in READING_FIELDS if getattr(lean, k) is None]
    assert skipped == ([] if needs_reading_tensors(cfg) else list(READING_FIELDS))
    assert needs_reading_tensors(cfg) == ((mix, leader) != ('headway', 'cap'))
    if skipped:
        for other in (GameConfig(virtual_mix='risk'), GameConfig(missing_leader='none')):
            with pytest.raises(ConfigError, match='rebuild them with to_tensors'):
                play(lean, _weights(), other)
        with pytest.raises(SceneError, match='build them alike'):
            stack_tensors([full, lean])
        assert stack_tensors([lean, lean]).risk_virt is None


def test_the_combinations_differ_where_the_equations_do():
    """Guards the hand computation itself: each option changes (p, vf) in this case."""
    base = GameConfig(**{**LEGACY_READING, 'sigma_next': 4.0})
    p0, v0 = _by_hand(base)
    for k, v in (('next_move', 'linear'), ('next_md_weight', 'own'), ('virtual_mix', 'risk'),
                 ('missing_leader', 'none'), ('thwf_feature', 'raw')):
        p1, v1 = _by_hand(dataclasses.replace(base, **{k: v}))
        assert not (np.allclose(p0, p1) and np.allclose(v0, v1)), k


def test_own_md_weight_makes_the_object_blind_to_its_belief_and_belief_does_not():
    """next_md_weight 'own': the belief bins enter nowhere in the object's reward, so its
    response is the same under every theta_md bin (the reason the reading fails check 2)."""
    f = _features()
    t = to_tensors(f, SCALES, thw_cap_s=CAP)
    for weight, same in (('own', True), ('belief', False)):
        r = play(t, _weights(), GameConfig(next_md_weight=weight, sigma_next=4.0))
        lp = r.log_p_obj_given_ego_md[0]                                  # (M, O)
        assert bool(torch.allclose(lp[0], lp[-1], atol=1e-14)) is same


def test_scene_scales_are_the_scene_mean_abs_with_the_data_set_scale_where_zero():
    rng = np.random.default_rng(3)
    f = dataclasses.replace(_features(), f_ego=rng.normal(size=(1, 2, N_FEATURES)),
                            f_obj=rng.normal(size=(1, 2, N_FEATURES)))
    f.f_ego[..., I_MD] = 0.0
    f.f_obj[..., I_MD] = 0.0
    fallback = np.arange(1.0, N_FEATURES + 1.0)
    want = np.concatenate([np.abs(f.f_ego).reshape(-1, N_FEATURES),
                           np.abs(f.f_obj).reshape(-1, N_FEATURES)]).mean(0)
    want[I_MD] = fallback[I_MD]
    np.testing.assert_allclose(scene_scales(f, fallback), want, rtol=1e-14)
    t = to_tensors(f, fallback, 'scene', thw_cap_s=CAP)
    np.testing.assert_allclose(t.f_e.numpy(), f.f_ego / want, rtol=1e-14)
    assert t.feature_scales == 'scene'
    with pytest.raises(ConfigError, match='feature_scales'):
        play(t, _weights(), GameConfig())                  # tensors of another reading


@pytest.mark.parametrize('mix,leader,move', [('headway', 'none', 'gaussian'),
                                             ('risk', 'none', 'linear'),
                                             ('risk', 'cap', 'gaussian')])
def test_gradients_flow_through_every_branch(mix, leader, move):
    cfg = GameConfig(virtual_mix=mix, missing_leader=leader, next_move=move, sigma_next=4.0,
                     thwf_feature='raw')
    t = to_tensors(_features(), SCALES, thw_cap_s=CAP)
    w0 = _weights()

    def f(th_md: torch.Tensor) -> torch.Tensor:
        te = torch.cat([w0.theta_e[:I_MD], th_md, w0.theta_e[I_MD + 1:]])
        r = play(t, Weights(te, w0.theta_o, w0.theta_sc), cfg)
        return (r.vf * torch.arange(1.0, 13.0, dtype=torch.float64).reshape(r.vf.shape)).sum() \
            + r.F.sum()

    x = torch.tensor([THETA_E_MD], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(f, (x,), eps=1e-6, atol=1e-7)


def test_every_option_rejects_unknown_values_and_the_legacy_reading_is_listed_first():
    from comm_planner.config import load_yaml
    from comm_planner.io.model import CORE_YAML, load_core_config
    assert load_core_config().game == GameConfig()      # config/core.yaml = the code default
    assert 'sigma_next' in load_yaml(CORE_YAML)['game']
    for k, allowed in READINGS.items():
        assert allowed[0] == LEGACY_READING[k]
        with pytest.raises(ConfigError, match=k):
            GameConfig(**{k: 'nonsense'})


def test_a_weights_file_carries_its_reading_and_an_old_file_gets_the_legacy_one(tmp_path):
    from comm_planner.io.weights import (WeightsFile, file_game_settings, game_settings,
                                         load_weights, parse_weights, save_weights, to_core)
    cfg = GameConfig(sigma_next=10.0, thwf_feature='raw', feature_scales='scene')
    th = {n: 0.0 for n in FEATURE_NAMES}
    wf = WeightsFile(model='cmirl', description='t', theta_e=th, theta_o=th,
                     theta_sc={'si': 1.0, 'pride': 0.0, 'inquiry': 0.0, 'benef': 0.0},
                     scales={n: 1.0 for n in FEATURE_NAMES}, game=game_settings(cfg),
                     lattice={}, features={}, provenance={}, log={})
    p = save_weights(wf, tmp_path / 'w.yaml')
    g = to_core(load_weights(p))[1].game
    assert (g.sigma_next, g.thwf_feature, g.feature_scales) == (10.0, 'raw', 'scene')
    old = dataclasses.replace(wf, game={'prior': 'uniform'})
    assert file_game_settings(old)['thwf_feature'] == 'normalised'
    assert file_game_settings(old)['sigma_next'] == 1.0
    data = {**load_weights(p).to_mapping(), 'game': {'thwf_feature': 'log'}}
    with pytest.raises(WeightsError, match='thwf_feature'):
        parse_weights(data)
