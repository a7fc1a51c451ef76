"""Paired comparisons over pairs with their uncertainty. Pure numpy / scipy.

A comparison of two models is over pairs (drivers): d_i = x_i - y_i, one value per pair (e.g.
the pair's mean test FDE3 under each model). It reports
    mean d, a 95 % percentile bootstrap interval of the mean (pairs resampled with replacement,
    seeded: the same inputs give the same interval; comm_planner/bootstrap.py, the project's
    one bootstrap), the counts of pairs with d < 0, d = 0
    (|d| <= EQUAL_TOL) and d > 0, and the exact two-sided sign-test p-value (binomial, p = 1/2,
    over the pairs that are not equal).
A claim has a direction ('lower': x below y, 'higher'); its verdict is
    'holds'          the interval excludes 0 on the claim's side,
    'no evidence'    the interval contains 0, or it rests on fewer than MIN_PAIRS pairs,
    'does not hold'  the interval excludes 0 on the other side.
Below MIN_PAIRS = 6 pairs no verdict but 'no evidence' is given: the bootstrap of n values has
only C(2n-1, n) distinct resamples (10 for n = 3), its interval is then about the range of the
values, and the sign test cannot reach 0.05 (its smallest p is 2 / 2^n: 0.25 for 3 pairs,
0.031 for 6).
The spread of weights across drivers (a claim about two standard deviations) is bootstrapped the
same way: pairs resampled jointly, intervals of both standard deviations and of their ratio.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from comm_planner.bootstrap import mean_interval, resample_index
from comm_planner.errors import CalibrationError

N_BOOT = 10_000
SEED = 0
LEVEL = 0.95
EQUAL_TOL = 1e-9
MIN_PAIRS = 6
DIRECTIONS = ('lower', 'higher')
VERDICTS = ('holds', 'no evidence', 'does not hold')


def sign_test_p(n_lower: int, n_higher: int) -> float:
    """Exact two-sided sign test: P(a count at least as far from n/2 as observed) under
    Binomial(n, 1/2), n = n_lower + n_higher (ties left out before). 1.0 when n = 0."""
    if n_lower < 0 or n_higher < 0:
        raise CalibrationError(f'sign test: counts must be >= 0, got {n_lower}, {n_higher}.')
    n = n_lower + n_higher
    if n == 0:
        return 1.0
    k = min(n_lower, n_higher)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


def bootstrap_mean_ci(d: ArrayLike, n_boot: int = N_BOOT, seed: int = SEED,
                      level: float = LEVEL) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of d (pairs resampled with replacement:
    comm_planner.bootstrap.mean_interval)."""
    return mean_interval(_checked_finite(d, 'bootstrap'), n_boot, seed, level)


def _checked_finite(values: ArrayLike, what: str) -> np.ndarray:
    """`values` as a flat float64 array; CalibrationError naming `what` when a value is not
    finite."""
    a = np.asarray(values, dtype=np.float64).ravel()
    if not np.all(np.isfinite(a)):
        raise CalibrationError(f'{what}: values must be finite (a pair without a value must be '
                               'left out before the comparison).')
    return a


@dataclass(frozen=True)
class Paired:
    """A paired comparison x - y over n pairs (module doc)."""

    n: int
    mean_x: float
    mean_y: float
    mean_diff: float
    ci_low: float
    ci_high: float
    n_lower: int          # pairs with x < y
    n_equal: int
    n_higher: int         # pairs with x > y
    p_sign: float
    direction: str = ''   # the claim's: 'lower' | 'higher' | '' (none)
    verdict: str = ''     # VERDICTS, or '' without a direction

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def verdict(ci_low: float, ci_high: float, direction: str, n: int = MIN_PAIRS) -> str:
    """'holds' / 'no evidence' / 'does not hold' of a claim that x - y is `direction` of 0,
    from its interval over n pairs (fewer than MIN_PAIRS: 'no evidence')."""
    if direction not in DIRECTIONS:
        raise CalibrationError(f'direction must be one of {DIRECTIONS}, got {direction!r}.')
    if math.isnan(ci_low) or math.isnan(ci_high) or n < MIN_PAIRS:
        return 'no evidence'
    below, above = ci_high < 0, ci_low > 0
    if not (below or above):
        return 'no evidence'
    return 'holds' if (below if direction == 'lower' else above) else 'does not hold'


def paired(x: ArrayLike, y: ArrayLike, direction: str = '', n_boot: int = N_BOOT,
           seed: int = SEED, level: float = LEVEL) -> Paired:
    """The paired comparison of x and y (one value of each per pair, in the same order)."""
    a, b = _checked_finite(x, 'paired comparison'), _checked_finite(y, 'paired comparison')
    if a.shape != b.shape:
        raise CalibrationError(f'paired comparison: {len(a)} against {len(b)} values; both '
                               'need one value per pair, in the same order.')
    if len(a) == 0:
        raise CalibrationError('paired comparison: no pairs.')
    d = a - b
    lo, hi = bootstrap_mean_ci(d, n_boot, seed, level)
    n_lo = int((d < -EQUAL_TOL).sum())
    n_hi = int((d > EQUAL_TOL).sum())
    return Paired(n=len(d), mean_x=float(a.mean()), mean_y=float(b.mean()),
                  mean_diff=float(d.mean()), ci_low=lo, ci_high=hi, n_lower=n_lo,
                  n_equal=len(d) - n_lo - n_hi, n_higher=n_hi, p_sign=sign_test_p(n_lo, n_hi),
                  direction=direction,
                  verdict=verdict(lo, hi, direction, len(d)) if direction else '')


@dataclass(frozen=True)
class SpreadRatio:
    """Standard deviations over pairs of two weights and their ratio sd_x / sd_y, each with
    its bootstrap interval (pairs resampled jointly)."""

    n: int
    sd_x: float
    sd_x_ci: tuple[float, float]
    sd_y: float
    sd_y_ci: tuple[float, float]
    ratio: float
    ratio_ci: tuple[float, float]
    verdict: str          # of the claim sd_x > sd_y: the ratio's interval against 1

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def spread_ratio(x: ArrayLike, y: ArrayLike, n_boot: int = N_BOOT, seed: int = SEED,
                 level: float = LEVEL) -> SpreadRatio:
    """sd(x), sd(y) (population, ddof 0) and sd(x) / sd(y), with percentile bootstrap intervals;
    the verdict of the claim sd(x) > sd(y) is that of log(ratio) against 0."""
    a, b = _checked_finite(x, 'spread ratio'), _checked_finite(y, 'spread ratio')
    if a.shape != b.shape or len(a) < 2:
        raise CalibrationError('spread ratio: needs the two weights of the same >= 2 pairs.')
    idx = resample_index(len(a), n_boot, seed)
    sx, sy = a[idx].std(axis=1), b[idx].std(axis=1)
    with np.errstate(divide='ignore', invalid='ignore'):
        r = sx / sy                 # inf where a resample has sd_y = 0; nan (0 / 0) left out
    q = [(1 - level) / 2, (1 + level) / 2]

    def ci(v: np.ndarray) -> tuple[float, float]:
        # no interpolation: an infinite ratio stays infinite instead of becoming nan
        lo, hi = np.nanquantile(v, q, method='inverted_cdf')
        return float(lo), float(hi)

    r_ci = ci(r)
    ratio = float(a.std() / b.std()) if b.std() > 0 else math.inf
    return SpreadRatio(n=len(a), sd_x=float(a.std()), sd_x_ci=ci(sx), sd_y=float(b.std()),
                       sd_y_ci=ci(sy), ratio=ratio, ratio_ci=r_ci,
                       verdict=verdict(math.log(r_ci[0]) if r_ci[0] > 0 else -math.inf,
                                       math.log(r_ci[1]) if r_ci[1] > 0 else -math.inf,
                                       'higher', len(a)))


def mean_sign(x: ArrayLike, direction: str, n_boot: int = N_BOOT, seed: int = SEED,
              level: float = LEVEL) -> Paired:
    """A claim about the sign of a mean over pairs (e.g. theta_pride < 0): x against 0."""
    a = _checked_finite(x, 'mean sign')
    return paired(a, np.zeros_like(a), direction, n_boot, seed, level)


__all__ = ['MIN_PAIRS', 'Paired', 'SpreadRatio', 'paired', 'spread_ratio', 'mean_sign',
           'sign_test_p', 'bootstrap_mean_ci', 'verdict', 'N_BOOT', 'SEED', 'LEVEL', 'VERDICTS']
