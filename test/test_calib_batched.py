"""Batched scenes and fits to convergence.

The game is written once over trailing axes: a batch of scenes (core.game.stack_tensors) must
give, scene by scene, the numbers of the single-scene path the planner uses, values and
gradients at 1e-9. The virtual-front-risk function's hand-written derivative is checked with
gradcheck. Every calibration stage must stop on its optimality test, and the result must satisfy
the optimality (KKT) conditions of the bounded problem when checked independently of the
optimiser: a free weight has zero gradient, a weight on its cap has a gradient pushing out.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from comm_planner.calib import evaluate as E
from comm_planner.calib import mirl as M
from comm_planner.core import game as G
from comm_planner.core.features import I_COLLISION, I_SOCIAL, I_THWF

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'
FIELDS = [f.name for f in dataclasses.fields(G.GameResult) if not f.name.startswith('log_p0')]


@pytest.fixture(scope='module')
def scenes() -> list[M.CalibScene]:
    """8 train + 3 test scenes of S001 and 4 scenes of S002 with its own scales."""
    torch.set_num_threads(1)
    core = E.core_config(E.EvalSettings())
    _, a = E.load_items(BAGS / 'S001')
    _, b = E.load_items(BAGS / 'S002')
    tr = [it for it in a if it[1] == 'train'][:8] + [it for it in a if it[1] == 'test'][:3]
    pa = M.prepare(tr, core.lattice, core.features)
    pb = M.prepare(b[:4], core.lattice, core.features)
    return pa.scenes + pb.scenes


@pytest.mark.parametrize('mode', ['mi', 'minkl', 'maxkl'])
def test_batch_equals_single_scene_values_and_gradients(scenes: list[M.CalibScene],
                                                        mode: str) -> None:
    cfg = E.game_cfg(E.EvalSettings(), 'bimodal', {'inquiry_mode': mode})
    rng = np.random.default_rng(3)
    w0 = G.default_weights()
    te = torch.tensor(w0.theta_e.numpy() * rng.uniform(0.3, 1.5, 9), requires_grad=True)
    to = torch.tensor(w0.theta_o.numpy() * rng.uniform(0.3, 1.5, 9), requires_grad=True)
    tsc = torch.tensor([1.2, -0.4, 0.7, 0.3], dtype=torch.float64, requires_grad=True)
    w = G.Weights(te, to, tsc)
    groups = G.group_by_shape([s.tensors for s in scenes])
    assert sorted(i for g in groups for i in g) == list(range(len(scenes)))
    total_b = torch.zeros((), dtype=torch.float64)
    for idx in groups:
        rb = G.play(G.stack_tensors([scenes[i].tensors for i in idx]), w, cfg)
        for k, i in enumerate(idx):
            r1 = G.play(scenes[i].tensors, w, cfg)
            for f in FIELDS:
                torch.testing.assert_close(getattr(rb, f)[k], getattr(r1, f), rtol=0,
                                           atol=1e-9, msg=f'{f} of scene {i}')
        he = torch.tensor([scenes[i].human_ego for i in idx])
        ho = torch.tensor([scenes[i].human_obj for i in idx])
        k = torch.arange(len(idx))
        total_b = total_b + rb.log_p_ego[k, he].sum() + rb.log_p_obj_given_ego[k, he, ho].sum()
    g_b = torch.autograd.grad(total_b, (te, to, tsc))
    total_1 = sum(sum(M.scene_loglik(G.play(s.tensors, w, cfg), s)) for s in scenes)
    g_1 = torch.autograd.grad(total_1, (te, to, tsc))
    assert float(total_b.detach()) == pytest.approx(float(total_1.detach()), abs=1e-9)
    for a, b in zip(g_b, g_1, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-9)


def test_stacking_refuses_mixed_lattice_sizes(scenes: list[M.CalibScene]) -> None:
    t = scenes[0].tensors
    small = dataclasses.replace(t, **{k: getattr(t, k)[:-1] for k in (
        'f_e0', 'f_e', 'f_o', 'neg_thw_lead', 'neg_thw_delta', 'next_front', 'next_rear',
        'next_md', 'c_ex', 'c_li')})
    assert G.group_by_shape([t, small, t]) == [[0, 2], [1]]
    with pytest.raises(Exception, match='different lattice sizes'):
        G.stack_tensors([t, small])


def test_virtual_front_derivative_gradcheck() -> None:
    g = torch.Generator().manual_seed(0)
    p = torch.rand(2, 3, 4, 5, dtype=torch.float64, generator=g).requires_grad_(True)
    a = -3 * torch.rand(2, 3, 5, 6, dtype=torch.float64, generator=g)
    d = torch.randn(2, 3, 5, 6, dtype=torch.float64, generator=g)
    assert torch.autograd.gradcheck(lambda x: G._VirtualFront.apply(x, a, d), (p,))
    # and the value against the formula written out
    ref = torch.exp(a.unsqueeze(-3) + p.detach().unsqueeze(-1) * d.unsqueeze(-3)).sum(-1)
    torch.testing.assert_close(G._VirtualFront.apply(p.detach(), a, d), ref, rtol=0,
                               atol=1e-12)


def _grad_j(train: list[M.CalibScene], te: np.ndarray, to: np.ndarray, cfg: G.GameConfig,
            l2: float) -> tuple[np.ndarray, np.ndarray]:
    """dJ/dtheta of MIRL's objective by plain per-scene autograd (no batch, no optimiser)."""
    a = torch.tensor(te, requires_grad=True)
    b = torch.tensor(to, requires_grad=True)
    w = G.Weights(a, b, torch.tensor(M.SC_MIRL, dtype=torch.float64))
    cm = M.mirl_game_config(cfg)
    j = sum(sum(M.scene_loglik(G.play(s.tensors, w, cm), s)) for s in train) / len(train)
    j = j - 0.5 * l2 * ((a ** 2).sum() + (b ** 2).sum())
    ga, gb = torch.autograd.grad(j, (a, b))
    return ga.numpy(), gb.numpy()


def test_mirl_and_cmirl_converge_to_a_kkt_point(scenes: list[M.CalibScene]) -> None:
    train = [s for s in scenes[:11] if s.split == 'train']
    cfg = E.game_cfg(E.EvalSettings(), 'bimodal', {})
    ccfg = M.CalibConfig()
    w0 = G.default_weights()
    fit = M.fit_mirl(train, (w0.theta_e.numpy(), w0.theta_o.numpy()), cfg, ccfg)
    lg = fit.logs[0]
    assert lg.converged and lg.stopped == 'converged', lg.stopped
    assert lg.grad_norm <= ccfg.gtol and lg.rel_change <= ccfg.rel_tol
    assert 0 < lg.iterations < ccfg.iterations
    assert fit.theta_e[I_COLLISION] == -10.0 and fit.theta_o[I_COLLISION] == -10.0
    ga, gb = _grad_j(train, fit.theta_e, fit.theta_o, cfg, ccfg.l2)
    n_active = 0
    for th, g in ((fit.theta_e, ga), (fit.theta_o, gb)):
        for i in range(9):
            if i == I_COLLISION:
                continue
            if i in (I_THWF, I_SOCIAL):
                assert th[i] <= G.RISK_WEIGHT_CAP
                if th[i] == G.RISK_WEIGHT_CAP:        # active: J would rise above the cap
                    n_active += 1
                    assert g[i] >= -1e-6
                    continue
            assert abs(g[i]) <= 1e-5, (i, g[i])
    c = M.fit_cmirl(train, fit, cfg, ccfg)
    assert c.logs[0].converged and c.converged
    assert c.train_ll >= fit.train_ll
    # theta_sc optimality by finite differences of the train log-likelihood + L2
    def jsc(tsc: np.ndarray) -> float:
        le, lo = M.train_loglik(train, (c.theta_e, c.theta_o, tsc), cfg)
        return le + lo - 0.5 * ccfg.l2 * float(((tsc - np.asarray(M.SC_MIRL)) ** 2).sum())
    h = 1e-5
    for k in range(4):
        e = np.zeros(4)
        e[k] = h
        assert abs((jsc(c.theta_sc + e) - jsc(c.theta_sc - e)) / (2 * h)) < 1e-5


def test_a_capped_fit_is_flagged_not_converged(scenes: list[M.CalibScene]) -> None:
    train = [s for s in scenes[:11] if s.split == 'train']
    cfg = E.game_cfg(E.EvalSettings(), 'bimodal', {})
    w0 = G.default_weights()
    fit = M.fit_mirl(train, (w0.theta_e.numpy(), w0.theta_o.numpy()), cfg,
                     M.CalibConfig(iterations=2))
    lg = fit.logs[0]
    assert not lg.converged and not fit.converged and lg.stopped == 'max_iterations'
    assert lg.iterations == 2 and lg.grad_norm > 1e-6
    assert lg.summary()['converged'] is False


def test_blocked_split_has_no_overlap() -> None:
    t0 = [0.2 * i for i in range(50)]
    lab = E.blocked_split(t0, 3.0)
    test = [t for t, x in zip(t0, lab, strict=True) if x == 'test']
    train = [t for t, x in zip(t0, lab, strict=True) if x == 'train']
    assert len(test) == 15 and min(test) == pytest.approx(7.0)
    assert max(train) + 3.0 <= min(test) + 1e-9          # no train window reaches a test one
    assert len(train) == 21                              # 0.0 .. 4.0 s
    # order of the input does not matter
    assert E.blocked_split(t0[::-1], 3.0) == lab[::-1]
    rec, items = E.load_items(BAGS / 'S001', 'blocked')
    tr = [s.t0_s for s, x in items if x == 'train']
    te = [s.t0_s for s, x in items if x == 'test']
    assert tr and te and max(tr) + 3.0 <= min(te) + 1e-6
