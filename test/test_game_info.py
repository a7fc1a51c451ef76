"""Properties of the information measures (core/info.py) and the priors (core/priors.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from comm_planner.core import info
from comm_planner.core.priors import (PRIOR_NAMES, BinsConfig, PriorConfig, prior_probs,
                                      validate_probs)
from comm_planner.errors import ConfigError

SETTINGS = settings(max_examples=60, deadline=None)


@st.composite
def log_dists(draw, n_min=1, n_max=7, zeros=True):
    """A pair of log-probability vectors of one length (optionally with zero-mass entries)."""
    n = draw(st.integers(n_min, n_max))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.full(n, 0.7))
    q = rng.dirichlet(np.full(n, 0.7))
    if zeros and n > 1 and draw(st.booleans()):
        p[rng.integers(n)] = 0.0
        p /= p.sum()
    with np.errstate(divide='ignore'):
        return torch.tensor(np.log(p)), torch.tensor(np.log(q))


@SETTINGS
@given(log_dists())
def test_kl_non_negative_and_zero_on_itself(pq):
    log_p, log_q = pq
    assert float(info.kl(log_p, log_q)) >= 0.0
    assert float(info.kl(log_p, log_p)) == pytest.approx(0.0, abs=1e-12)


@SETTINGS
@given(log_dists())
def test_kl_matches_definition_with_zero_mass(pq):
    log_p, log_q = pq
    p, q = np.exp(log_p.numpy()), np.exp(log_q.numpy())
    want = sum(pi * math.log(pi / qi) for pi, qi in zip(p, q) if pi > 0)
    assert float(info.kl(log_p, log_q)) == pytest.approx(want, abs=1e-12)


def test_kl_infinite_when_q_lacks_support_and_no_nan_gradient():
    log_p = torch.log(torch.tensor([0.5, 0.5, 0.0], dtype=torch.float64))
    log_q = torch.log(torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64))
    assert math.isinf(float(info.kl(log_p, log_q)))
    # zero-mass entries of P must not poison gradients
    x = torch.tensor([0.3, -0.2, 0.1], dtype=torch.float64, requires_grad=True)
    log_p2 = torch.log_softmax(x, 0) + torch.tensor([0.0, 0.0, -math.inf], dtype=torch.float64)
    val = info.kl(log_p2, torch.log(torch.full((3,), 1 / 3, dtype=torch.float64)))
    val.backward()
    assert torch.isfinite(x.grad).all()


@SETTINGS
@given(log_dists(n_min=1))
def test_entropy_bounds(pq):
    log_p, _ = pq
    h = float(info.entropy(log_p))
    assert -1e-12 <= h <= math.log(log_p.numel()) + 1e-12


@SETTINGS
@given(st.integers(1, 5), st.integers(1, 6), st.integers(0, 2**32 - 1))
def test_mutual_information_bounds(n_x, n_y, seed):
    rng = np.random.default_rng(seed)
    px = rng.dirichlet(np.ones(n_x))
    py_x = rng.dirichlet(np.ones(n_y), size=n_x)
    mi = float(info.mutual_information(torch.tensor(np.log(py_x)), torch.tensor(np.log(px))))
    h = -float(np.sum(px * np.log(px)))
    assert -1e-12 <= mi <= h + 1e-12
    # I = H(X) - H(X | Y)  (eq:anxiety)
    joint = px[:, None] * py_x
    py = joint.sum(0)
    h_x_given_y = -float(np.sum(joint * np.log(joint / py)))
    assert mi == pytest.approx(h - h_x_given_y, abs=1e-12)


def test_mutual_information_of_a_perfect_channel_is_the_entropy():
    px = torch.tensor([0.2, 0.3, 0.5], dtype=torch.float64)
    eye = torch.log(torch.eye(3, dtype=torch.float64))
    assert float(info.mutual_information(eye, torch.log(px))) == pytest.approx(
        float(info.entropy(torch.log(px))), abs=1e-14)


# ---- priors ------------------------------------------------------------------------------

@pytest.mark.parametrize('name', [n for n in PRIOR_NAMES if n != 'custom'])
@pytest.mark.parametrize('n', [1, 4, 6, 9])
def test_priors_are_distributions(name, n):
    p = prior_probs(PriorConfig(name), BinsConfig(0.0, 9.0, n))
    assert p.shape == (n,)
    assert (p > 0).all() and p.sum() == pytest.approx(1.0, abs=1e-15)


def test_bins_centres_match_the_paper_grids():
    assert BinsConfig(0.0, 9.0, 6).centers.tolist() == [0.75, 2.25, 3.75, 5.25, 6.75, 8.25]
    assert BinsConfig(-4.0, 0.0, 4).centers.tolist() == [-3.5, -2.5, -1.5, -0.5]


def test_prior_shapes_worked_by_hand():
    bins = BinsConfig(0.0, 1.0, 4)                  # unit centres 1/8, 3/8, 5/8, 7/8
    u = np.array([1, 3, 5, 7]) / 8
    beta = u * (1 - u) ** 4                         # a = 2, b = 5
    assert prior_probs(PriorConfig('beta'), bins) == pytest.approx(beta / beta.sum())
    bim = prior_probs(PriorConfig('bimodal'), BinsConfig(0.0, 1.0, 6))
    assert bim[0] < bim[1] > bim[2] and bim[3] < bim[4] > bim[5]   # two modes
    assert bim == pytest.approx(bim[::-1])          # symmetric with weight 0.5
    nrm = prior_probs(PriorConfig('normal'), BinsConfig(0.0, 1.0, 6))
    assert nrm == pytest.approx(nrm[::-1]) and nrm[2] > nrm[1] > nrm[0]
    custom = prior_probs(PriorConfig('custom', probs=(1.0, 3.0, 0.0, 0.0)), bins)
    assert custom.tolist() == [0.25, 0.75, 0.0, 0.0]


def test_prior_validation_errors():
    with pytest.raises(ConfigError, match='3 probabilities but there are 4 bins'):
        prior_probs(PriorConfig('custom', probs=(0.2, 0.3, 0.5)), BinsConfig(-4, 0, 4))
    with pytest.raises(ConfigError, match='one of'):
        PriorConfig('cauchy')
    with pytest.raises(ConfigError, match='only used with'):
        PriorConfig('uniform', probs=(0.5, 0.5))
    with pytest.raises(ConfigError, match='no mass'):
        prior_probs(PriorConfig('custom', probs=(0.0, 0.0)), BinsConfig(0, 1, 2))
    with pytest.raises(ConfigError, match='>= 0'):
        prior_probs(PriorConfig('custom', probs=(-0.5, 1.5)), BinsConfig(0, 1, 2))
    with pytest.raises(ConfigError, match='positive integer'):
        BinsConfig(0, 1, 0)
    with pytest.raises(ConfigError, match='lo < hi'):
        BinsConfig(1, 0, 3)
    with pytest.raises(ConfigError, match='one probability per bin'):
        validate_probs([0.5, 0.5], 3, 'prior_md')
    with pytest.raises(ConfigError, match='sum to 1'):
        validate_probs([0.5, 0.6], 2, 'prior_md')
