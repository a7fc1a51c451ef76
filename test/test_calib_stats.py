"""calib.stats: paired bootstrap intervals, the sign test and the verdicts.

Golden values are worked by hand (binomial sums written out below); coverage is checked on
distributions whose mean is known; the intervals are seeded, so reruns give the same numbers."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from comm_planner.calib import stats as S
from comm_planner.errors import CalibrationError


@pytest.mark.parametrize('n_lower, n_higher, p', [
    # 2 * (C(15,0) + ... + C(15,5)) / 2^15 = 2 * (1 + 15 + 105 + 455 + 1365 + 3003) / 32768
    (10, 5, 2 * 4944 / 32768),
    # 2 * (C(17,0) + C(17,1)) / 2^17
    (16, 1, 2 * 18 / 131072),
    (1, 16, 2 * 18 / 131072),
    (5, 0, 2 / 32),                      # all five on one side
    (3, 0, 0.25),                        # three pairs can never reach 0.05
    (4, 4, 1.0),                         # 2 * 163 / 256 > 1: capped at 1
    (0, 0, 1.0),
    (7, 3, 2 * (1 + 10 + 45 + 120) / 1024),
])
def test_sign_test_against_hand_worked_binomial(n_lower: int, n_higher: int, p: float) -> None:
    """Kills: a one-sided p (no factor 2), the ties counted in n, a tail that stops at k - 1."""
    assert S.sign_test_p(n_lower, n_higher) == pytest.approx(p, rel=1e-12)


def test_sign_test_matches_scipy_binomtest() -> None:
    from scipy.stats import binomtest
    for n in range(1, 30):
        for k in range(n + 1):
            assert S.sign_test_p(k, n - k) == pytest.approx(binomtest(k, n, 0.5).pvalue,
                                                            rel=1e-9, abs=1e-15)


def test_paired_counts_ties_and_mean() -> None:
    x = [1.0, 2.0, 3.0, 4.0, 5.0]
    y = [1.5, 2.0, 2.0, 4.0 + 1e-12, 6.0]        # d = -0.5, 0, +1, ~0 (tie), -1
    r = S.paired(x, y, 'lower')
    assert (r.n, r.n_lower, r.n_equal, r.n_higher) == (5, 2, 2, 1)
    assert r.mean_diff == pytest.approx(-0.1)
    assert r.mean_x == pytest.approx(3.0) and r.mean_y == pytest.approx(3.1)
    assert r.p_sign == pytest.approx(S.sign_test_p(2, 1))
    assert r.ci_low <= r.mean_diff <= r.ci_high


def test_bootstrap_golden_two_points() -> None:
    """d = [0, 1]: the resampled mean is 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4, so the
    95 % percentile interval is [0, 1]; a constant d gives a zero-width interval."""
    assert S.bootstrap_mean_ci([0.0, 1.0]) == (0.0, 1.0)
    assert S.bootstrap_mean_ci([0.25] * 9) == (pytest.approx(0.25), pytest.approx(0.25))


def test_bootstrap_is_seeded() -> None:
    d = np.random.default_rng(3).normal(0.1, 1.0, 25)
    a = S.paired(d, np.zeros(25))
    b = S.paired(d, np.zeros(25))
    assert (a.ci_low, a.ci_high) == (b.ci_low, b.ci_high)
    c = S.paired(d, np.zeros(25), seed=1)
    assert (c.ci_low, c.ci_high) != (a.ci_low, a.ci_high)
    assert abs(c.ci_low - a.ci_low) < 0.05 and abs(c.ci_high - a.ci_high) < 0.05


@pytest.mark.parametrize('draw, mean', [
    (lambda r, n: r.normal(0.3, 1.0, n), 0.3),
    (lambda r, n: r.exponential(0.5, n), 0.5),      # skewed
])
def test_bootstrap_interval_covers_the_true_mean(draw: object, mean: float) -> None:
    """Over 300 samples of 40 pairs from a known distribution the 95 % interval holds the true
    mean in 90-99 % of them (the percentile bootstrap undercovers a little at n = 40).
    Kills: quantiles at 5/95 % (coverage ~0.9 -> 0.85), an interval of the sd not the mean."""
    rng = np.random.default_rng(11)
    hit = 0
    reps = 300
    for i in range(reps):
        d = draw(rng, 40)                                    # type: ignore[operator]
        lo, hi = S.bootstrap_mean_ci(d, n_boot=2000, seed=i)
        hit += lo <= mean <= hi
    assert 0.90 <= hit / reps <= 0.99


@pytest.mark.parametrize('lo, hi, direction, expect', [
    (-0.3, -0.1, 'lower', 'holds'),
    (-0.3, -0.1, 'higher', 'does not hold'),
    (0.1, 0.3, 'higher', 'holds'),
    (0.1, 0.3, 'lower', 'does not hold'),
    (-0.1, 0.2, 'lower', 'no evidence'),
    (-0.1, 0.2, 'higher', 'no evidence'),
    (0.0, 0.2, 'higher', 'no evidence'),       # touching 0 is not excluding it
    (-0.2, 0.0, 'lower', 'no evidence'),
])
def test_verdicts(lo: float, hi: float, direction: str, expect: str) -> None:
    assert S.verdict(lo, hi, direction) == expect


def test_paired_verdict_follows_the_interval() -> None:
    rng = np.random.default_rng(5)
    y = rng.normal(2.0, 0.5, 30)
    better = S.paired(y - 0.2 + rng.normal(0, 0.05, 30), y, 'lower')
    assert better.verdict == 'holds' and better.n_lower > 25
    worse = S.paired(y + 0.2 + rng.normal(0, 0.05, 30), y, 'lower')
    assert worse.verdict == 'does not hold'
    even = S.paired(y + np.tile([0.3, -0.3], 15), y, 'lower')    # 15 lower, 15 higher
    assert even.verdict == 'no evidence' and even.ci_low < 0 < even.ci_high
    assert even.p_sign == pytest.approx(1.0)
    assert S.paired(y, y + 0.1).verdict == ''                 # no direction, no verdict


def test_spread_ratio_golden_and_verdict() -> None:
    y = np.array([-1.0, 0.0, 1.0, 2.0, -2.0, 0.5])
    r = S.spread_ratio(2.0 * y + 3.0, y)          # sd scales, the shift does not matter
    assert r.sd_x == pytest.approx(2.0 * np.std(y)) and r.sd_y == pytest.approx(np.std(y))
    assert r.ratio == pytest.approx(2.0)
    assert r.ratio_ci[0] == pytest.approx(2.0) and r.ratio_ci[1] == pytest.approx(2.0)
    assert r.verdict == 'holds'
    assert S.spread_ratio(y, 2.0 * y).verdict == 'does not hold'


def test_spread_ratio_interval_covers_known_ratio() -> None:
    """Two independent normals with sd 1 and 2: the ratio's interval holds 0.5 in most of 200
    samples of 40 pairs; with equal sds the verdict is mostly 'no evidence'."""
    rng = np.random.default_rng(2)
    hit = no_ev = 0
    for i in range(200):
        a, b = rng.normal(0, 1, 40), rng.normal(0, 2, 40)
        r = S.spread_ratio(a, b, n_boot=1000, seed=i)
        hit += r.ratio_ci[0] <= 0.5 <= r.ratio_ci[1]
        no_ev += S.spread_ratio(a, rng.normal(0, 1, 40), n_boot=1000,
                                seed=i).verdict == 'no evidence'
    assert hit / 200 >= 0.88
    assert no_ev / 200 >= 0.88


def test_mean_sign() -> None:
    r = S.mean_sign([0.7, 0.5, 1.2, 0.9, 0.3, 0.8], 'lower')
    assert r.verdict == 'does not hold' and r.n_higher == 6
    assert r.p_sign == pytest.approx(2 / 64)


@given(st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=30))
def test_interval_is_inside_the_range_of_d(d: list[float]) -> None:
    lo, hi = S.bootstrap_mean_ci(d, n_boot=200)
    assert min(d) - 1e-9 <= lo <= hi <= max(d) + 1e-9


@given(st.lists(st.tuples(st.floats(-10, 10), st.floats(-10, 10)), min_size=1, max_size=25))
def test_counts_add_up_and_swap(xy: list[tuple[float, float]]) -> None:
    x, y = [a for a, _ in xy], [b for _, b in xy]
    r, s = S.paired(x, y, n_boot=100), S.paired(y, x, n_boot=100)
    assert r.n_lower + r.n_equal + r.n_higher == len(xy)
    assert (r.n_lower, r.n_equal, r.n_higher) == (s.n_higher, s.n_equal, s.n_lower)
    assert r.p_sign == s.p_sign
    assert r.mean_diff == pytest.approx(-s.mean_diff, abs=1e-9)


def test_bad_input() -> None:
    with pytest.raises(CalibrationError, match='same order'):
        S.paired([1.0, 2.0], [1.0])
    with pytest.raises(CalibrationError, match='finite'):
        S.paired([1.0, math.nan], [1.0, 2.0])
    with pytest.raises(CalibrationError, match='no pairs'):
        S.paired([], [])
    with pytest.raises(CalibrationError, match='direction'):
        S.verdict(0.1, 0.2, 'better')


def test_too_few_pairs_give_no_evidence() -> None:
    """Three pairs all lower: the bootstrap interval is inside [min, max] < 0, but three values
    are no evidence (sign p 0.25); six all lower are (p 0.031).
    Kills: a verdict from the interval alone at n = 3 (the mandatory rows)."""
    r3 = S.paired([1.0, 2.0, 3.0], [1.5, 2.4, 3.3], 'lower')
    assert r3.ci_high < 0 and r3.verdict == 'no evidence' and r3.p_sign == pytest.approx(0.25)
    r6 = S.paired([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], [1.5, 2.4, 3.3, 4.2, 5.6, 6.1], 'lower')
    assert r6.verdict == 'holds' and r6.p_sign == pytest.approx(2 / 64)
    assert S.spread_ratio([0.0, 5.0], [0.0, 1.0]).verdict == 'no evidence'


def test_spread_ratio_with_a_degenerate_resample() -> None:
    """Two pairs: a resample of one pair twice has sd 0; the ratio interval stays finite at
    the low end and the verdict is still given (no nan)."""
    r = S.spread_ratio([0.0, 1.0, 0.5, 2.0, 1.0, 3.0, 2.5], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    assert not math.isnan(r.ratio_ci[0]) and not math.isnan(r.ratio_ci[1])
    assert r.verdict in S.VERDICTS
