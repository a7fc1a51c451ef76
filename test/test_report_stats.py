"""The report's intervals, claims and choice decomposition (calib/report_stats.py).

Synthetic pair results with known differences (the verdicts are worked from them), and the
choice figures of real scenes of bags/ checked against the game's own probabilities."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from comm_planner.calib import evaluate as E
from comm_planner.calib import mirl as M
from comm_planner.calib import report_stats as RS
from comm_planner.calib.report import PAPER_ABLATION, PAPER_PRIOR, PAPER_SC
from comm_planner.core import game as G

REPO = Path(__file__).resolve().parents[1]


def _entry(fde: float, h: float, sc: dict | None = None) -> dict:
    return {'train': {'fde3': fde, 'h': h, 'n': 35}, 'test': {'fde3': fde, 'h': h, 'n': 15},
            'theta_sc': sc or {'si': 1.0, 'pride': 0.0, 'inquiry': 0.0, 'benef': 0.0}}


def synthetic_pairs(n: int = 12) -> list[dict]:
    """n discretionary pairs: C-MIRL 0.1 m / 0.2 nats below MIRL in every pair; no_inquiry
    equal to C-MIRL in FDE and +-0.01 nats alternately in H; no_pride 0.05 m above C-MIRL;
    theta_pride = +1 +- 0.1, theta_inquiry = +-2 (spread 2 against 0.1)."""
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        base = 1.0 + rng.uniform(0, 0.5)
        hb = 2.5 + rng.uniform(0, 0.3)
        sc = {'si': 1.0, 'pride': 1.0 + (0.1 if i % 2 else -0.1),
              'inquiry': 2.0 if i % 2 else -2.0, 'benef': 0.0}
        out.append({'pair_id': f'P{i:02d}', 'kind': 'discretionary', 'base_prior': 'bimodal',
                    'models': {
                        'mirl@bimodal': _entry(base, hb),
                        'cmirl@bimodal': _entry(base - 0.1, hb - 0.2, sc),
                        'no_inquiry@bimodal': _entry(base - 0.1,
                                                     hb - 0.2 + (0.01 if i % 2 else -0.01)),
                        'no_pride@bimodal': _entry(base - 0.05, hb - 0.1),
                        'no_listening@bimodal': _entry(base - 0.1, hb - 0.2),
                    }})
    return out


def _claim(rows: list[dict], text: str) -> dict:
    hit = [r for r in rows if r['claim'].startswith(text)]
    assert len(hit) == 1, [r['claim'] for r in rows]
    return hit[0]


def test_claims_verdicts_from_known_differences() -> None:
    rows = RS.claims(synthetic_pairs(), PAPER_ABLATION, PAPER_SC)
    assert {r['kind'] for r in rows} == {'discretionary'}
    c = _claim(rows, 'C-MIRL beats MIRL (test FDE3)')['result']
    assert c.verdict == 'holds' and (c.n_lower, c.n_equal, c.n_higher) == (12, 0, 0)
    assert c.mean_diff == pytest.approx(-0.1) and c.ci_low == pytest.approx(-0.1)
    assert c.p_sign == pytest.approx(2 / 4096)
    # no_inquiry - no_pride = -0.05 m in every pair: the paper's claim (higher) is contradicted
    assert _claim(rows, 'without inquiry is worse than without pride (test FDE3)')[
        'result'].verdict == 'does not hold'
    # no_inquiry - cmirl: 0 m in every pair; H +-0.01 alternately: no evidence either way
    r = _claim(rows, 'inquiry matters: without it the model is worse (test FDE3)')['result']
    assert (r.n_equal, r.verdict) == (12, 'no evidence')
    r = _claim(rows, 'inquiry matters: without it the model is worse (test H)')['result']
    assert (r.n_lower, r.n_higher, r.verdict) == (6, 6, 'no evidence')
    assert r.p_sign == pytest.approx(1.0)
    s = _claim(rows, 'θ_inquiry varies more')['result']
    assert s.sd_x == pytest.approx(2.0) and s.sd_y == pytest.approx(0.1)
    assert s.ratio == pytest.approx(20.0) and s.verdict == 'holds'
    assert _claim(rows, 'θ_pride is negative')['result'].verdict == 'does not hold'
    md = RS.claims_md(rows)
    assert md.count('\n') == len(rows) + 2 and '**does not hold**' in md


def test_comparisons_have_the_papers_direction() -> None:
    rows = RS.comparisons(synthetic_pairs(), 'discretionary', PAPER_ABLATION, PAPER_PRIOR)
    by = {(r['label'], r['metric']): r for r in rows}
    r = by[('C-MIRL − MIRL', 'FDE3')]
    # paper: C-MIRL 1.068 vs MIRL 1.132 m test -> 'lower'; ours 0.1 lower everywhere
    assert r['paper_diff'] == pytest.approx(1.068 - 1.132) and r['result'].verdict == 'holds'
    r = by[('W/o Pride − C-MIRL', 'FDE3')]
    # paper: no_pride 1.057 < C-MIRL 1.068 -> 'lower'; ours +0.05 everywhere -> contradicted
    assert r['result'].direction == 'lower' and r['result'].verdict == 'does not hold'
    assert ('W/o Inquiry − C-MIRL', 'H') in by
    assert not any(r['section'] == 'priors' for r in rows)     # no prior entries given
    assert RS.comparisons_md(rows).startswith('| comparison |')


def test_pair_values_pair_by_id_and_skip_missing() -> None:
    pairs = synthetic_pairs(4)
    del pairs[2]['models']['mirl@bimodal']
    pairs.append({'pair_id': 'X', 'error': 'too short'})
    ids, x, y = RS.pair_values(pairs, 'discretionary', lambda p: 'cmirl@bimodal',
                               lambda p: 'mirl@bimodal', 'fde3')
    assert ids == ['P00', 'P01', 'P03']
    assert np.allclose(np.asarray(x) - np.asarray(y), -0.1)


@pytest.fixture(scope='module')
def played() -> tuple[list[M.CalibScene], tuple, G.GameConfig]:
    torch.set_num_threads(1)
    _, items = E.load_items(REPO / 'bags' / 'S001')
    core = E.core_config(E.EvalSettings())
    prep = M.prepare(items[:6], core.lattice, core.features,
                     feature_scales=core.game.feature_scales)
    cfg = E.game_cfg(E.EvalSettings(), 'bimodal', {})
    d = G.default_weights()
    return prep.scenes, (d.theta_e.numpy(), d.theta_o.numpy(),
                         np.array([1.3, 0.8, -0.6, 0.2])), cfg


def test_choice_figures_decompose_the_log_odds(played: tuple) -> None:
    """The covariance shares add up to the variance of log P(e | x0) (equal and P-weighted),
    computed here from the probabilities themselves; I(chosen) <= max I.
    Kills: the shares taken from unweighted F, a P-weighted mean that is not P's."""
    scenes, w, cfg = played
    _, per = E.evaluate_model(scenes, w, cfg)
    wt = M.make_weights(*w)
    with torch.inference_mode():
        for s, m in zip(scenes, per, strict=True):
            res = G.play(s.tensors, wt, cfg)
            lp = res.log_p_ego.numpy()
            c = m['choice']
            assert c['var'] == pytest.approx(np.var(lp), rel=1e-9)
            assert sum(c['cov']) == pytest.approx(c['var'], rel=1e-9)
            p = np.exp(lp)
            mu = (p * lp).sum()
            assert c['pvar'] == pytest.approx((p * (lp - mu) ** 2).sum(), rel=1e-9)
            assert sum(c['pcov']) == pytest.approx(c['pvar'], rel=1e-9)
            u = res.F.numpy() * w[2]
            assert c['sd'][2] == pytest.approx(np.std(u[:, 2]), rel=1e-9)
            assert 0 <= c['mi_chosen'] <= c['mi_best'] + 1e-12


def test_choice_of_mirl_is_all_functional(played: tuple) -> None:
    scenes, w, cfg = played
    w_m = (w[0], w[1], np.asarray(M.SC_MIRL))
    _, per = E.evaluate_model(scenes, w_m, M.mirl_game_config(cfg))
    pair = {'pair_id': 'S001', 'kind': 'discretionary', 'base_prior': 'bimodal',
            'models': {'mirl@bimodal': {'scenes': E.compact_scenes(per)}}}
    ch = RS.choice_by_model([pair])
    assert ch['mirl']['share'] == pytest.approx([1.0, 0.0, 0.0, 0.0], abs=1e-5)
    assert ch['mirl']['pshare'] == pytest.approx([1.0, 0.0, 0.0, 0.0], abs=1e-5)
    assert ch['mirl']['scenes'] == len(scenes)
