"""The four priors (core/priors.py) against densities computed independently with scipy.stats,
at the bin centres the paper gives (5-1: theta_md 6 bins on [0, 9], theta_THWF 4 bins on [-4, 0]),
with the shape parameters docs/core.md documents; and the priors the game actually plays with.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import stats

from comm_planner.core.priors import BinsConfig, PriorConfig, prior_probs

REPO = Path(__file__).resolve().parents[1]
# unit-interval bin centres (k + 1/2) / n, written out: 6 theta_md bins, 4 theta_THWF bins
U_MD = np.array([0.75, 2.25, 3.75, 5.25, 6.75, 8.25]) / 9.0
U_THWF = (np.array([-3.5, -2.5, -1.5, -0.5]) + 4.0) / 4.0


def _norm(p: np.ndarray) -> np.ndarray:
    return p / p.sum()


def expected(name: str, u: np.ndarray, **kw: float) -> np.ndarray:
    """The documented density at u, normalised over the bins (scipy, not core/priors.py)."""
    if name == 'uniform':
        return np.full(u.size, 1.0 / u.size)
    if name == 'normal':
        return _norm(stats.norm.pdf(u, kw.get('mean', 0.5), kw.get('std', 0.25)))
    if name == 'bimodal':
        s, w = kw.get('mode_std', 0.15), kw.get('weight_hi', 0.5)
        return _norm((1 - w) * stats.norm.pdf(u, kw.get('mode_lo', 0.2), s)
                     + w * stats.norm.pdf(u, kw.get('mode_hi', 0.8), s))
    if name == 'beta':
        return _norm(stats.beta.pdf(u, kw.get('a', 2.0), kw.get('b', 5.0)))
    raise AssertionError(name)


@pytest.mark.parametrize('name', ['uniform', 'normal', 'bimodal', 'beta'])
@pytest.mark.parametrize('bins,u', [(BinsConfig(0.0, 9.0, 6), U_MD),
                                    (BinsConfig(-4.0, 0.0, 4), U_THWF)])
def test_default_priors_equal_the_documented_densities(name, bins, u):
    """Kills: the normal prior's std doubled, the bimodal mode std scaled x1.5, modes moved,
    the beta shapes swapped (a <-> b), the bins' unit centres shifted."""
    np.testing.assert_allclose(prior_probs(PriorConfig(name), bins), expected(name, u),
                               rtol=1e-12, atol=0)


@pytest.mark.parametrize('kw', [dict(weight_hi=0.8), dict(weight_hi=0.1, mode_std=0.3),
                                dict(mode_lo=0.1, mode_hi=0.6, weight_hi=0.3)])
def test_bimodal_weight_and_modes(kw):
    """Kills: the bimodal weight ignored (a 50/50 mixture whatever weight_hi says) or applied to
    the wrong mode. At the default weight 0.5 the two are the same; here they are not."""
    got = prior_probs(PriorConfig('bimodal', **kw), BinsConfig(0.0, 9.0, 6))
    np.testing.assert_allclose(got, expected('bimodal', U_MD, **kw), rtol=1e-12, atol=0)
    if kw['weight_hi'] > 0.5:
        assert got[-1] > got[0]


@pytest.mark.parametrize('kw', [dict(mean=0.3, std=0.1), dict(mean=0.9, std=0.5)])
def test_normal_and_beta_parameters(kw):
    np.testing.assert_allclose(prior_probs(PriorConfig('normal', **kw), BinsConfig(-4, 0, 4)),
                               expected('normal', U_THWF, **kw), rtol=1e-12, atol=0)
    got = prior_probs(PriorConfig('beta', a=5.0, b=1.5), BinsConfig(0.0, 9.0, 6))
    np.testing.assert_allclose(got, expected('beta', U_MD, a=5.0, b=1.5), rtol=1e-12, atol=0)


@pytest.mark.parametrize('prior', ['uniform', 'normal', 'bimodal', 'beta'])
def test_the_game_plays_with_the_documented_priors(prior):
    """Kills: a game / weights-file path that builds its priors from other parameters than the
    documented ones (the game oracle reads its priors from the same config, so it cannot).
    The prior a weights file names (game: prior) is what a real scene's game uses as P0."""
    from comm_planner.core.features import compute_features, feature_scales
    from comm_planner.core.game import default_weights, play, to_tensors
    from comm_planner.io.model import load_core_config
    from comm_planner.io.scenes import load_pair
    from comm_planner.io.weights import apply_game_settings
    core = load_core_config()
    cfg = apply_game_settings(core.game, {'prior': prior})
    feats = compute_features(load_pair(REPO / 'bags' / 'S001').scene(0), core.lattice,
                             core.features)
    with torch.inference_mode():
        r = play(to_tensors(feats, feature_scales([feats])), default_weights(), cfg)
    np.testing.assert_allclose(np.exp(r.log_p0_md.numpy()), expected(prior, U_MD), rtol=1e-12)
    np.testing.assert_allclose(np.exp(r.log_p0_thwf.numpy()), expected(prior, U_THWF),
                               rtol=1e-12)


def test_custom_prior_is_normalised_and_its_errors_are_named():
    """Kills (mutation survivors of prior_probs): a custom prior not read from `probs`, not
    normalised, its length check inverted, its finite / non-negative check or the no-mass check
    weakened ('or' for 'and', '>=' for '>'), error messages without the belief's name."""
    from comm_planner.errors import ConfigError
    four = BinsConfig(-4.0, 0.0, 4)
    got = prior_probs(PriorConfig('custom', probs=(1.0, 2.0, 3.0, 4.0)), four)
    np.testing.assert_allclose(got, [0.1, 0.2, 0.3, 0.4], rtol=1e-15, atol=0)
    with pytest.raises(ConfigError, match=r'^prior_thwf: custom prior has 3 probabilities but '
                                          r'there are 4 bins'):
        prior_probs(PriorConfig('custom', probs=(0.2, 0.3, 0.5)), four, 'prior_thwf')
    for bad in ((0.5, -0.1, 0.3, 0.3), (0.5, float('nan'), 0.3, 0.2),
                (0.5, float('inf'), 0.3, 0.2)):
        with pytest.raises(ConfigError, match=r'^prior_md: custom prior probabilities must be '
                                              r'finite and >= 0, got \['):
            prior_probs(PriorConfig('custom', probs=bad), four, 'prior_md')
    with pytest.raises(ConfigError, match=r'^prior: the prior has no mass over the 4 bins'):
        prior_probs(PriorConfig('custom', probs=(0.0, 0.0, 0.0, 0.0)), four)
