"""Benchmark of compute_features (the weight-independent part of a planning cycle).

Prints, over the scenes of the shipped bags (default lattice 35 ego x 33 object x 33 next):
  * compute_features per scene: median / p95 / min / max [ms] (target: well under 60 ms);
  * the split between its parts (lattice sampling, the first-horizon blocks, the next-horizon
    block) from cProfile cumulative times;
  * the peak memory of the process and the size of one SceneFeatures;
  * the load average of the machine (it is shared: read the figures with it) and the process
    CPU time per scene next to the wall time (numpy here is single-threaded, so CPU time is
    the figure least disturbed by other processes).

Usage: .venv/bin/python bench/bench_features.py [--bags DIR] [--scenes-per-pair N] [--repeat R]
"""
from __future__ import annotations

import argparse
import cProfile
import dataclasses
import os
import pstats
import resource
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from comm_planner.core import features as feat  # noqa: E402
from comm_planner.core.features import compute_features  # noqa: E402
from comm_planner.core.lattice import LatticeConfig  # noqa: E402


def scenes_from_bags(bags: Path, per_pair: int) -> list:
    from comm_planner.io.scenes import iter_pairs
    out = []
    for pair in iter_pairs(bags):
        idx = np.linspace(0, pair.n_scenes - 1, min(per_pair, pair.n_scenes)).astype(int)
        out += [pair.scene(int(i)) for i in idx]
    return out


def nbytes(sf: feat.SceneFeatures) -> int:
    total = 0
    for f in dataclasses.fields(sf):
        v = getattr(sf, f.name)
        if isinstance(v, np.ndarray):
            total += v.nbytes
        elif dataclasses.is_dataclass(v):
            total += sum(getattr(v, g.name).nbytes for g in dataclasses.fields(v))
    return total


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--bags', type=Path, default=REPO / 'bags')
    ap.add_argument('--scenes-per-pair', type=int, default=50)
    ap.add_argument('--repeat', type=int, default=3, help='timed passes over the scenes')
    args = ap.parse_args()
    scenes = scenes_from_bags(args.bags, args.scenes_per_pair)
    if not scenes:
        print(f'no scenes under {args.bags}', file=sys.stderr)
        return 1
    lc = LatticeConfig()
    print(f'compute_features, default lattice: {lc.n_ego} ego x {lc.n_obj} object x '
          f'{lc.n_next} next-horizon candidates, {lc.n_t} samples; {len(scenes)} scenes from '
          f'{args.bags}; {args.repeat} passes')
    print(f'load average before: {os.getloadavg()[0]:.2f} (2 cores, shared)')
    for sc in scenes[:5]:                                   # warm-up
        compute_features(sc)
    times, cpu = [], []
    for _ in range(args.repeat):
        for sc in scenes:
            c0, t0 = time.process_time(), time.perf_counter()
            compute_features(sc)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    for label, xs in (('wall', times), ('CPU ', cpu)):
        a = np.asarray(xs) * 1e3
        print(f'per scene, {label}: median {np.median(a):.2f} ms   p95 '
              f'{np.percentile(a, 95):.2f} ms   min {a.min():.2f} ms   max {a.max():.2f} ms   '
              f'(n = {a.size})')
    print(f'load average after: {os.getloadavg()[0]:.2f}')

    prof = cProfile.Profile()
    prof.enable()
    for sc in scenes:
        compute_features(sc)
    prof.disable()
    st = pstats.Stats(prof)
    total = sum(v[3] for k, v in st.stats.items() if k[2] == 'compute_features')
    print('where the time goes (cProfile cumulative, share of compute_features):')
    parts = {'_next_block': 'next horizon (LK/LC rows, risks, md)',
             '_ego_block': 'first horizon, ego vs object candidates and level-0 object',
             'sample_ego': 'ego lattice', 'sample_object': 'object lattice',
             'sample_next_rows': '  of which the next-horizon LK/LC rows'}
    for name, label in parts.items():
        cum = sum(v[3] for k, v in st.stats.items()
                  if k[2] == name and k[0].endswith(('features.py', 'lattice.py')))
        print(f'  {label:62s} {100 * cum / total:5.1f} %')
    sf = compute_features(scenes[0])
    print(f'one SceneFeatures: {nbytes(sf) / 2**20:.2f} MiB; peak RSS '
          f'{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
