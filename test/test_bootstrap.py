"""THE bootstrap (comm_planner/bootstrap.py): the one-level scheme's numbers kept, the
two-level (cluster) scheme against a loop oracle that draws the same numbers."""
from __future__ import annotations

import math

import numpy as np
import pytest

from comm_planner import bootstrap
from comm_planner.calib import stats
from comm_planner.closed_loop import report


def test_the_pairs_bootstrap_gives_the_numbers_of_64a64a4():
    """calib/stats.py's intervals, through the engine, equal those of revision 64a64a4 (its own
    resampling code, printed by that revision's tree), bit for bit."""
    d = [0.3, -0.1, 0.25, 0.4, -0.05, 0.12, 0.33, 0.07]
    assert stats.bootstrap_mean_ci(d) == (0.042499999999999996, 0.2825)
    assert stats.bootstrap_mean_ci(d, n_boot=500, seed=3, level=0.9) == \
        (0.05368749999999999, 0.2650625)
    r = stats.spread_ratio([1.0, 2.5, 0.3, 4.0, 1.1, 2.2], [0.5, 0.7, 0.4, 0.9, 0.6, 0.65])
    assert (r.sd_x_ci, r.sd_y_ci, r.ratio_ci) == (
        (0.4821825380496478, 1.589549202342182), (0.060667582410670974, 0.21147629234082532),
        (6.4836514287133475, 9.969270968148253))
    p = stats.paired([1, 2, 3, 4, 5, 6, 7], [1.5, 1.9, 3.6, 4.1, 5.8, 6.2, 7.9], 'lower')
    assert (p.ci_low, p.ci_high, p.verdict) == (-0.6714285714285716, -0.18535714285714786,
                                               'holds')


def _oracle_cluster_means(groups, n_boot, seed):
    """The two-level resample as loops over resamples, clusters and members, drawing the
    module doc's numbers: all cluster picks first, then one uniform per (resample, cluster,
    member slot) up to the largest cluster's size."""
    rng = np.random.default_rng(seed)
    n_g = len(groups)
    width = max(len(g) for g in groups)
    pick = rng.integers(0, n_g, size=(n_boot, n_g))
    u = rng.random((n_boot, n_g, width))
    out = []
    for b in range(n_boot):
        total, count = 0.0, 0
        for j in range(n_g):
            g = groups[pick[b, j]]
            for w in range(len(g)):
                total += g[math.floor(u[b, j, w] * len(g))]
                count += 1
        out.append(total / count)
    return np.array(out)


@pytest.mark.parametrize('sizes', [(3, 1, 5), (1, 1, 1, 1), (7,), (2, 9, 4, 4, 1, 6)])
def test_cluster_means_are_the_loops_resamples(sizes):
    rng = np.random.default_rng(len(sizes))
    groups = [rng.normal(size=n) for n in sizes]
    got = bootstrap.cluster_means(groups, 300, 5)
    want = _oracle_cluster_means(groups, 300, 5)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_cluster_means_do_not_depend_on_the_block_size(monkeypatch):
    groups = [np.arange(5.0), np.array([10.0]), np.arange(3.0) * 2]
    whole = bootstrap.cluster_means(groups, 400, 1)
    monkeypatch.setattr(bootstrap, 'BLOCK_ELEMENTS', 7)      # one resample per block
    assert np.array_equal(bootstrap.cluster_means(groups, 400, 1), whole)


def test_cluster_interval_golden_cases():
    # every value equal: every resample's mean is that value
    assert bootstrap.cluster_interval([np.full(3, 0.25), np.full(5, 0.25)], 200) == \
        (0.25, 0.25, 0.25)
    # one value: no interval; no values: nothing
    m, lo, hi = bootstrap.cluster_interval([np.array([2.0])], 200)
    assert m == 2.0 and math.isnan(lo) and math.isnan(hi)
    assert all(math.isnan(x) for x in bootstrap.cluster_interval([np.zeros(0)], 200))
    # the mean is over every value (not over the clusters' means), within the interval
    g = [np.array([1.0, 0.0, 1.0]), np.array([0.0]), np.array([1.0, 1.0, 0.0, 0.0, 1.0])]
    mean, lo, hi = bootstrap.cluster_interval(g, 2000)
    assert mean == pytest.approx(5 / 9) and 0.0 <= lo < mean < hi <= 1.0


def test_the_report_and_its_differences_use_the_engine():
    """report.aggregate's interval of a metric is the engine's over the pairs' episodes."""
    recs = []
    rng = np.random.default_rng(0)
    for pair, n in (('A', 3), ('B', 1), ('C', 4), ('D', 2)):
        for s in range(n):
            for var, shift in (('x', 0.0), ('y', 0.5)):
                recs.append({'pair_id': pair, 'variant': var, 'object': 'idm', 'flags': [],
                             'job': {'seed': s}, 'world': {'name': 'pure'},
                             'metrics': {'progress_m': float(rng.normal()) + shift}})
    agg = report.aggregate(recs)['x']['idm']['progress_m']
    groups = [np.array([r['metrics']['progress_m'] for r in recs
                        if r['pair_id'] == p and r['variant'] == 'x']) for p in 'ABCD']
    assert (agg['mean'], agg['lo'], agg['hi']) == bootstrap.cluster_interval(groups,
                                                                             report.N_BOOT)
    d = report.paired_diff(recs, 'y', 'x', 'progress_m')
    assert d is not None and d['n'] == 10 and d['lo'] < d['mean'] < d['hi']
