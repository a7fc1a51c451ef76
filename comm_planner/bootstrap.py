"""THE bootstrap of the project: percentile intervals of a mean from seeded resamples (numpy).

Two schemes, one engine (every interval of calib/, closed_loop/ and scripts/ comes from here):

- **one level** (`resample_index`, `mean_interval`; calib/stats.py's paired comparisons over
  pairs): n values drawn with replacement, n_boot times, indices
  `default_rng(seed).integers(0, n, (n_boot, n))`;
- **two levels** (`cluster_means`, `cluster_interval`; the closed-loop report, over pairs and
  their episodes): n_boot times, G clusters drawn with replacement out of G, then within each
  drawn cluster as many of its members as it has, with replacement; the statistic is the mean
  over every drawn member. Vectorised: the G cluster indices of all resamples are drawn first
  (`integers(0, G, (n_boot, G))`), then one uniform u per member slot (`random`, in blocks of
  resamples, which draws the same numbers as one call), member floor(u n_g) of cluster g.

Intervals are percentile intervals: the (1 - level) / 2 and (1 + level) / 2 quantiles of the
resampled statistics (np.quantile, linear).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

LEVEL = 0.95
BLOCK_ELEMENTS = 1 << 22    # member slots drawn at a time (resamples x clusters x members)


def resample_index(n: int, n_boot: int, seed: int) -> np.ndarray:
    """(n_boot, n) indices drawn with replacement (numpy PCG64, seeded)."""
    return np.random.default_rng(seed).integers(0, n, size=(n_boot, n))


def interval(stats: np.ndarray, level: float = LEVEL) -> tuple[float, float]:
    """The percentile interval of resampled statistics."""
    lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def mean_interval(values: ArrayLike, n_boot: int, seed: int, level: float = LEVEL
                  ) -> tuple[float, float]:
    """One-level percentile bootstrap interval of the mean of `values` (finite, 1-D); fewer
    than two values: (mean, mean), or NaNs for none."""
    a = np.asarray(values, dtype=np.float64).ravel()
    if len(a) < 2:
        return (float(a.mean()), float(a.mean())) if len(a) else (math.nan, math.nan)
    return interval(a[resample_index(len(a), n_boot, seed)].mean(axis=1), level)


def cluster_means(groups: Sequence[ArrayLike], n_boot: int, seed: int) -> np.ndarray:
    """(n_boot,) means of two-level resamples (module doc) of the non-empty `groups`."""
    gs = [np.asarray(g, dtype=np.float64).ravel() for g in groups]
    gs = [g for g in gs if len(g)]
    if not gs:
        raise ValueError('cluster_means: no values.')
    n_g = len(gs)
    sizes = np.array([len(g) for g in gs])
    width = int(sizes.max())
    padded = np.zeros((n_g, width))
    for i, g in enumerate(gs):
        padded[i, :len(g)] = g
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, n_g, size=(n_boot, n_g))                       # (B, G) clusters
    n_pick = sizes[pick]                                                  # (B, G) their sizes
    out = np.empty(n_boot)
    slot = np.arange(width)
    rows = max(1, BLOCK_ELEMENTS // (n_g * width))
    for b0 in range(0, n_boot, rows):
        p, n = pick[b0:b0 + rows], n_pick[b0:b0 + rows]
        u = rng.random((len(p), n_g, width))                              # (b, G, W)
        member = np.minimum((u * n[..., None]).astype(np.intp), n[..., None] - 1)
        vals = padded[p[..., None], member]                               # (b, G, W)
        s = np.where(slot < n[..., None], vals, 0.0).sum((1, 2))
        out[b0:b0 + len(p)] = s / n.sum(1)
    return out


def cluster_interval(groups: Sequence[ArrayLike], n_boot: int, seed: int = 0,
                     level: float = LEVEL) -> tuple[float, float, float]:
    """(mean over every value, lo, hi): the two-level percentile bootstrap interval (module
    doc); (NaN, NaN, NaN) without values, (value, NaN, NaN) for a single value."""
    gs = [np.asarray(g, dtype=np.float64).ravel() for g in groups]
    gs = [g for g in gs if len(g)]
    if not gs:
        return math.nan, math.nan, math.nan
    allv = np.concatenate(gs)
    if len(allv) == 1:
        return float(allv[0]), math.nan, math.nan
    lo, hi = interval(cluster_means(gs, n_boot, seed), level)
    return float(allv.mean()), lo, hi


__all__ = ['LEVEL', 'cluster_interval', 'cluster_means', 'interval', 'mean_interval',
           'resample_index']
