"""Parameter recovery of MIRL: calibration recovers known theta_E, theta_O from demonstrations
the model itself generated on the real scenes of the shipped bags (their real lattices and
features); the theta_sc counterpart is test_calib_recovery.py.

Demonstrations: one per scene, (ego, object) drawn from the game's own
P(zeta_E | x0) P(zeta_O | zeta_E) at the true weights (theta_sc = [1, 0, 0, 0], MIRL's model;
the same as drawing the ego's choice, then the object's after it; seeded). Truth: 0.5 x the
default functional weights (collision fixed at -10; thwf_risk / social_impact below their cap).

Identification (measured at the truth on the 300 shipped scenes; docs/calibration.md,
"Parameter recovery"): of the 16 free weights, six are held at the truth (fit_mirl's `held`):
  * theta_O thwf_risk, theta_O md: Fisher information exactly 0 (the thwf slot of the level-1
    reward is the belief theta_THWF; the object's md feature is 0);
  * theta_E speed, theta_O speed, theta_O thwb_risk: eigenvalues 0.35, 0.84, 1.15 over 300
    scenes (< 0.004 per scene), standard errors above the weights themselves on all 300 scenes
    (on 60 scenes theta_O thwb_risk ran to -26: quasi-separation);
  * theta_E thwb_risk: well informed (diagonal 260) but the likelihood is not quadratic on the
    scale of its error bar: it enters p(LC) = Phi(theta_thwb next_rear + ...) with next_rear up
    to 17.5, and the expected log-likelihood along it is concave only on about [-0.34, -0.13]
    around the truth -0.25 on 150 scenes ([-0.375, -0.15] on 300: 1.5-2 s.e.); with it free
    (truth -1.5, where it is concave on +-0.4) its z-scores over 6 seeds spread about 3.8, not 1.
The 10 others (smallest eigenvalue 5.2 over 300 scenes) are fitted from MIRL's usual start
(0.1 x the default weights), L2 off, L-BFGS-B to its optimality test.

Error bars: sqrt(diag(I^-1)) of the 10 fitted weights, I the Fisher information of the draws,
sum over scenes of sum_(e,o) P(e, o) g g^T with g = d log P(e, o) / d theta, here by central
differences of the game's forward pass in numpy (no autograd, no calibration code). A fit passes
when every fitted weight lies within 4 standard errors of the truth, on 150 scenes and on 300
(2x the scenes: the bars shrink by about 1/sqrt(2)). On 75 scenes theta_O social_impact ran off
(z = -52, one seed in five: quasi-separation), hence 150 as the smaller size.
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
from comm_planner.core.features import FEATURE_NAMES

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
PAIRS = ('S001', 'S002', 'S008', 'S019', 'S022', 'S023')
HELD = ('theta_e.speed', 'theta_o.speed', 'theta_o.thwb_risk',   # near-zero information
        'theta_o.thwf_risk', 'theta_o.md',                         # zero information
        'theta_e.thwb_risk')                                       # not locally quadratic
Z_MAX = 4.0
FD_STEP = 1e-4


def _true_functional() -> tuple[np.ndarray, np.ndarray]:
    d = G.default_weights()
    te, to = 0.5 * d.theta_e.numpy(), 0.5 * d.theta_o.numpy()
    te[6] = to[6] = G.COLLISION_WEIGHT
    return te, to


def _slot(name: str) -> tuple[int, int]:
    """(agent 0 = E / 1 = O, feature index) of a weight name 'theta_e.<feature>'."""
    vec, feat = name.split('.')
    return ('theta_e', 'theta_o').index(vec), FEATURE_NAMES.index(feat)


def _free_slots() -> list[tuple[int, int]]:
    """(agent, feature index) of the fitted weights."""
    held = {_slot(h) for h in HELD}
    return [(a, i) for a in (0, 1) for i in range(9)
            if FEATURE_NAMES[i] != 'collision' and (a, i) not in held]


@pytest.fixture(scope='module')
def scenes() -> dict[int, list[M.CalibScene]]:
    """Every 2nd and every scene of each shipped pair (150 and 300 real scenes), features
    computed once, normalised with the scales of the 300."""
    torch.set_num_threads(1)
    items = []
    for pid in PAIRS:
        _, its = E.load_items(REPO / 'bags' / pid)
        items += [(s, 'train', k % 2 == 0) for k, (s, _) in enumerate(its)]
    core = E.core_config(E.EvalSettings())
    prep = M.prepare([(s, sp) for s, sp, _ in items], core.lattice, core.features).scenes
    return {150: [p for p, (_, _, small) in zip(prep, items) if small], 300: prep}


@pytest.fixture(scope='module')
def cfg() -> G.GameConfig:
    return E.game_cfg(E.EvalSettings(), 'uniform', {})


def _log_joint(tens, te: np.ndarray, to: np.ndarray, cfg: G.GameConfig) -> np.ndarray:
    """(S, E, O) log P(zeta_E = e, zeta_O = o) = log P(e | x0) + log P(o | e), MIRL's model."""
    w = M.make_weights(te, to, M.SC_MIRL)
    with torch.inference_mode():
        r = G.play(tens, w, cfg)
        return (r.log_p_ego.unsqueeze(-1) + r.log_p_obj_given_ego).numpy()


def _draws(scenes, te, to, cfg, seed: int) -> list[M.CalibScene]:
    rng = np.random.default_rng(seed)
    lj = _log_joint(G.stack_tensors([s.tensors for s in scenes]), te, to, cfg)
    demos = []
    for s, lp in zip(scenes, lj, strict=True):
        p = np.exp(lp).ravel()
        k = int(rng.choice(p.size, p=p / p.sum()))
        e, o = divmod(k, lp.shape[1])
        demos.append(dataclasses.replace(s, human_ego=e, human_obj=o, split='train'))
    return demos


def _fisher(scenes, te, to, cfg, free) -> np.ndarray:
    """Fisher information of the draws in the free weights: sum_s E_P[g g^T], g by central
    differences of log P(e, o) (the game's forward pass, no autograd)."""
    tens = G.stack_tensors([s.tensors for s in scenes])
    p = np.exp(_log_joint(tens, te, to, cfg))
    grads = []
    for a, i in free:
        lo_hi = []
        for sign in (-1.0, 1.0):
            th = [te.copy(), to.copy()]
            th[a][i] += sign * FD_STEP
            lo_hi.append(_log_joint(tens, th[0], th[1], cfg))
        grads.append((lo_hi[1] - lo_hi[0]) / (2 * FD_STEP))
    g = np.stack(grads, axis=-1)                                   # (S, E, O, k)
    return np.einsum('seo,seoj,seok->jk', p, g, g)


def test_mirl_recovers_theta_e_theta_o_within_shrinking_error_bars(scenes, cfg) -> None:
    """Kills: a MIRL fit that mixes up the agents (planted: theta_E and theta_O swapped in the
    game call of the fit), one that drops the object's demonstrations (planted: L_O left out of
    J), and one that stops short of the optimum (the fit's likelihood must reach the truth's
    and the stage must stop by its optimality test, not by the iteration cap). Planted, the swap
    fails the likelihood check (-6.17 < -5.07 at the truth), the missing L_O the 4-sigma bars
    (theta_O social_impact, jerk, accel_x at z = -7.9, -7.4, 5.3 on 150 scenes). (A game that
    computes P(zeta_E), P(zeta_O | zeta_E) wrongly but consistently is not caught here:
    generation and fit share it; the game oracle test catches that.)"""
    te, to = _true_functional()
    free = _free_slots()
    truth = np.array([(te, to)[a][i] for a, i in free])
    d = G.default_weights()
    init = (d.theta_e.numpy().copy(), d.theta_o.numpy().copy())
    for a, i in map(_slot, HELD):          # held weights keep their init value: the truth
        init[a][i] = (te, to)[a][i]
    ccfg = M.CalibConfig(iterations=1000, l2=0.0)
    se_prev = None
    for n, seed in ((150, 31), (300, 32)):
        demos = _draws(scenes[n], te, to, cfg, seed)
        fit = M.fit_mirl(demos, init, cfg, ccfg, held=HELD)
        lg = fit.logs[0]
        # stopped by its optimality test, not by the cap or a failed line search
        assert lg.stopped == 'converged' and fit.converged, (lg.stopped, lg.iterations)
        assert 0 < lg.iterations < ccfg.iterations
        fitted = (fit.theta_e, fit.theta_o)
        got = np.array([fitted[a][i] for a, i in free])
        assert [fitted[a][i] for a, i in map(_slot, HELD)] \
            == [(te, to)[a][i] for a, i in map(_slot, HELD)]
        # the maximum of the likelihood is at least the truth's (the truth is a feasible point)
        le, lo = M.train_loglik(demos, (te, to, M.SC_MIRL), M.mirl_game_config(cfg))
        assert fit.train_ll >= le + lo - 1e-9, (fit.train_ll, le + lo)
        se = np.sqrt(np.diag(np.linalg.inv(_fisher(scenes[n], te, to, cfg, free))))
        z = (got - truth) / se
        assert np.abs(z).max() <= Z_MAX, (n, got, truth, se, z)
        if se_prev is not None:                # 2x the scenes: the bars shrink by ~1/sqrt(2)
            np.testing.assert_allclose(se / se_prev, np.sqrt(0.5), rtol=0.15)
        se_prev = se
