"""Histogram bins of the belief parameters and the four priors over them (paper 5-1, 5-5).

Beliefs in the game are histograms: theta_md (object's belief about the ego's mandatory-lane-change
preference) over 6 equal bins on [0, 9], theta_THWF (ego's belief about the object's front-headway
preference) over 4 equal bins on [-4, 0] (paper 5-1). Each bin is represented by its centre.

Priors are probability vectors over the bin centres. They are defined on the unit interval
u = (centre - lo) / (hi - lo), so that one parameter set serves both beliefs; with n equal bins
u_k = (k + 1/2) / n, never 0 or 1. Each prior evaluates its density at u_k and normalises
(so `normal` is a discretised, truncated normal):

    uniform   P(k) = 1/n
    normal    P(k) ∝ N(u_k; mean, std)                                  defaults mean 0.5, std 0.25
    bimodal   P(k) ∝ (1-w) N(u_k; mode_lo, s) + w N(u_k; mode_hi, s), s = mode_std
                                          defaults mode_lo 0.2, mode_hi 0.8, mode_std 0.15, w 0.5
    beta      P(k) ∝ u_k^(a-1) (1-u_k)^(b-1)                            defaults a 2, b 5
    custom    P(k) = probs[k] (given, length n, non-negative, normalised here)

The paper uses uniform for mandatory and bimodal for discretionary lane changes (5-5) and compares
the four (Table "prior"); it does not give their parameters, the defaults above are ours.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from comm_planner.core.names import PRIOR_NAMES
from comm_planner.errors import ConfigError


@dataclass(frozen=True)
class BinsConfig:
    """n equal bins over [lo, hi] of one belief parameter [-]."""

    lo: float
    hi: float
    n: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lo) and math.isfinite(self.hi)) or not self.hi > self.lo:
            raise ConfigError(f'bins: need finite lo < hi, got lo={self.lo}, hi={self.hi}.')
        if isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 1:
            raise ConfigError(f'bins: n must be a positive integer, got {self.n!r}.')

    @property
    def edges(self) -> np.ndarray:
        """(n + 1,) bin edges."""
        return np.linspace(self.lo, self.hi, self.n + 1)

    @property
    def centers(self) -> np.ndarray:
        """(n,) bin centres: the parameter values the game evaluates."""
        e = self.edges
        return 0.5 * (e[:-1] + e[1:])

    @property
    def unit_centers(self) -> np.ndarray:
        """(n,) centres mapped to the unit interval, (k + 1/2) / n."""
        return (np.arange(self.n) + 0.5) / self.n


@dataclass(frozen=True)
class PriorConfig:
    """A prior over the bins of one belief (see the module docstring for the formulas).

    Shape parameters are on the unit interval of the bin range. `probs` is only for 'custom'.
    """

    name: str = 'uniform'
    mean: float = 0.5           # normal: mean on the unit interval
    std: float = 0.25           # normal: standard deviation on the unit interval
    mode_lo: float = 0.2        # bimodal: lower mode
    mode_hi: float = 0.8        # bimodal: upper mode
    mode_std: float = 0.15      # bimodal: standard deviation of each mode
    weight_hi: float = 0.5      # bimodal: mass of the upper mode
    a: float = 2.0              # beta: shape a
    b: float = 5.0              # beta: shape b
    probs: tuple[float, ...] | None = None   # custom: one probability per bin

    def __post_init__(self) -> None:
        if self.name not in PRIOR_NAMES:
            raise ConfigError(f'prior name must be one of {PRIOR_NAMES}, got {self.name!r}.')
        if not (self.std > 0 and self.mode_std > 0):
            raise ConfigError(f'prior std and mode_std must be positive, got std={self.std}, '
                              f'mode_std={self.mode_std}.')
        if not 0.0 <= self.weight_hi <= 1.0:
            raise ConfigError(f'bimodal weight_hi must be in [0, 1], got {self.weight_hi}.')
        if not (self.a > 0 and self.b > 0):
            raise ConfigError(f'beta shapes must be positive, got a={self.a}, b={self.b}.')
        if self.name == 'custom' and self.probs is None:
            raise ConfigError("prior 'custom' needs probs (one probability per bin).")
        if self.name != 'custom' and self.probs is not None:
            raise ConfigError(f"prior probs are only used with name 'custom', not {self.name!r}; "
                              'remove probs or set name: custom.')


def _normal(u: np.ndarray, mean: float, std: float) -> np.ndarray:
    return np.exp(-0.5 * ((u - mean) / std) ** 2)


def prior_probs(prior: PriorConfig, bins: BinsConfig, what: str = 'prior') -> np.ndarray:
    """(n,) prior probabilities over the bins, non-negative, summing to 1.

    Raises ConfigError when a custom prior's length does not match the bins, or the result has no
    mass; `what` names the belief in the message (e.g. 'prior_md').
    """
    u = bins.unit_centers
    if prior.name == 'uniform':
        w = np.ones(bins.n)
    elif prior.name == 'normal':
        w = _normal(u, prior.mean, prior.std)
    elif prior.name == 'bimodal':
        w = ((1.0 - prior.weight_hi) * _normal(u, prior.mode_lo, prior.mode_std)
             + prior.weight_hi * _normal(u, prior.mode_hi, prior.mode_std))
    elif prior.name == 'beta':
        w = u ** (prior.a - 1.0) * (1.0 - u) ** (prior.b - 1.0)
    else:  # custom
        w = np.asarray(prior.probs, dtype=float)
        if w.shape != (bins.n,):
            raise ConfigError(f'{what}: custom prior has {w.size} probabilities but there are '
                              f'{bins.n} bins; give one probability per bin.')
        if not np.isfinite(w).all() or (w < 0).any():
            raise ConfigError(f'{what}: custom prior probabilities must be finite and >= 0, '
                              f'got {w.tolist()}.')
    total = float(w.sum())
    if not (total > 0 and math.isfinite(total)):
        raise ConfigError(f'{what}: the prior has no mass over the {bins.n} bins.')
    return w / total


def validate_probs(p: np.ndarray, n_bins: int, what: str) -> np.ndarray:
    """Check an explicit probability vector against n_bins bins; returns it as float64."""
    arr = np.asarray(p, dtype=float)
    if arr.shape != (n_bins,):
        raise ConfigError(f'{what}: {arr.size} probabilities for {n_bins} bins; the prior must '
                          'have one probability per bin.')
    if not np.isfinite(arr).all() or (arr < 0).any() or abs(arr.sum() - 1.0) > 1e-9:
        raise ConfigError(f'{what}: probabilities must be finite, >= 0 and sum to 1, '
                          f'got {arr.tolist()}.')
    return arr
