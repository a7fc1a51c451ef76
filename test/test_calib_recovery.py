"""Parameter recovery: calibration recovers known weights from demonstrations the model itself
generated on the real scenes of the shipped bags (their real lattices and features).

Demonstrations: for each scene, the ego's choice is drawn from the game's own P(zeta_E | x0) at
the true weights and the object's from P(zeta_O | zeta_E) after that choice (seeded draws). The
error bars are the asymptotic standard errors of the maximum-likelihood estimate, sqrt(diag(I^-1))
with I the Fisher information of the draws, computed here from the utilities / features of the
real scenes (numpy, not the calibration code); they shrink as 1/sqrt(number of demonstrations).
A fit passes when every free weight lies within 4 standard errors of the truth, at both sizes.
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

REPO = Path(__file__).resolve().parents[1]
PAIRS = ('S001', 'S002', 'S008', 'S019', 'S022', 'S023')
THETA_SC_TRUE = np.array([1.0, 2.0, 3.0, 0.5])      # si, pride, inquiry, benef
Z_MAX = 4.0


def _true_functional() -> tuple[np.ndarray, np.ndarray]:
    d = G.default_weights()
    te, to = 0.5 * d.theta_e.numpy(), 0.5 * d.theta_o.numpy()
    te[6] = to[6] = G.COLLISION_WEIGHT
    return te, to


@pytest.fixture(scope='module')
def scenes() -> list[M.CalibScene]:
    """Every 5th scene of each shipped pair (60 real scenes), features computed once."""
    torch.set_num_threads(1)
    items = []
    for pid in PAIRS:
        _, its = E.load_items(REPO / 'bags' / pid)
        items += its[::5]
    core = E.core_config(E.EvalSettings())
    return M.prepare(items, core.lattice, core.features).scenes


@pytest.fixture(scope='module')
def cfg() -> G.GameConfig:
    return E.game_cfg(E.EvalSettings(), 'uniform', {})


def _draws(scenes, w: G.Weights, cfg: G.GameConfig, per_scene: int, seed: int):
    """(demonstrations, utilities F per demonstration): `per_scene` draws of (ego, object)."""
    rng = np.random.default_rng(seed)
    demos, utils = [], []
    with torch.inference_mode():
        for s in scenes:
            r = G.play(s.tensors, w, cfg)
            pe = np.exp(r.log_p_ego.numpy())
            for _ in range(per_scene):
                e = int(rng.choice(pe.size, p=pe / pe.sum()))
                po = np.exp(r.log_p_obj_given_ego[e].numpy())
                o = int(rng.choice(po.size, p=po / po.sum()))
                demos.append(dataclasses.replace(s, human_ego=e, human_obj=o, split='train'))
                utils.append(r.F.numpy())
    return demos, utils


def _fisher_sc(utils: list[np.ndarray], theta_sc: np.ndarray) -> np.ndarray:
    """Fisher information of theta_sc: sum over draws of Cov_p(F) with p = softmax(F theta_sc)
    (eq:probs-e is a multinomial logit in theta_sc)."""
    info = np.zeros((4, 4))
    for f in utils:
        z = f @ theta_sc
        p = np.exp(z - z.max())
        p /= p.sum()
        m = f.T @ p
        info += (f * p[:, None]).T @ f - np.outer(m, m)
    return info


def test_cmirl_recovers_theta_sc_within_shrinking_error_bars(scenes, cfg) -> None:
    """Kills: a C-MIRL stage that returns its start (the best iterate being iteration 0 makes
    "C-MIRL >= MIRL" true by construction; planted: 0 theta_sc iterations), and one that fits
    another objective than the demonstrations' likelihood (planted: the likelihood of ego
    candidate 0 instead of the demonstrated one). Both fail the 4-sigma bars and the margin.
    (A game that computes P(zeta_E) wrongly but consistently is not caught here: generation and
    fit share it; the game oracle test catches that.)

    The MIRL stage is given the true theta_E, theta_O (the theta_sc stage is what is tested);
    240 then 960 demonstrations on 60 real scenes, truth theta_sc = [1, 2, 3, 0.5]."""
    te, to = _true_functional()
    w_true = M.make_weights(te, to, THETA_SC_TRUE)
    ccfg = M.CalibConfig(sc_iterations=800, l2=0.0)   # L-BFGS-B to its optimality test
    se_prev = None
    for per_scene, seed in ((4, 11), (16, 12)):
        demos, utils = _draws(scenes, w_true, cfg, per_scene, seed)
        le, lo = M.train_loglik(demos, (te, to, M.SC_MIRL), cfg)
        mirl = M.FitResult(te, to, np.asarray(M.SC_MIRL), [], le + lo, le + lo)
        fit = M.fit_cmirl(demos, mirl, cfg, ccfg)
        se = np.sqrt(np.diag(np.linalg.inv(_fisher_sc(utils, THETA_SC_TRUE))))
        z = (fit.theta_sc - THETA_SC_TRUE) / se
        assert np.abs(z).max() <= Z_MAX, (fit.theta_sc, THETA_SC_TRUE, se, z)
        # C-MIRL gains over MIRL on data with communication: by a real margin, not iteration 0
        assert fit.logs[0].best_iteration > 0
        assert fit.train_ll > mirl.train_ll + 0.05, (fit.train_ll, mirl.train_ll)
        assert fit.logs[0].stopped == 'converged'          # optimality test held, not cut off
        assert fit.converged
        if se_prev is not None:                            # 4x the data: half the error bar
            np.testing.assert_allclose(se / se_prev, 0.5, rtol=0.15)
        se_prev = se
    # the bars are tight enough to matter, except inquiry's: the real scenes' R_inquiry varies
    # little between ego candidates, so the draws say little about its weight (stated, checked)
    assert se_prev[[0, 1, 3]].max() < 0.1 and se_prev[2] > 5 * se_prev[[0, 1, 3]].max()
