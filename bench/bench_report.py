"""The closed-loop report's speed (closed_loop/report.py): `simulate`'s tables and figures for
N episodes (default 1000), one core.

    .venv/bin/python bench/bench_report.py [--episodes 1000]
    .venv/bin/python bench/bench_report.py --baseline 64a64a4 [--repeats 3]
    .venv/bin/python bench/bench_report.py --baseline 64a64a4 --intervals   # old vs new figures

The episodes are synthetic records of the shape `simulate` writes (seeded: the same every run):
25 pairs x 5 variants x 2 objects (idm, level1) x seeds, metrics drawn per episode, a 15-s trace
for the figures. Timed: write_report (summary.json, README.md with the paired differences of
every variant against the first, the summary, outcome and three pairs' figures), and its
aggregate and Markdown parts. Target: <= 15 s for 1000 episodes. With --baseline
REV the code of REV runs beside today's (bench/beside.py); --intervals prints how far the
intervals of the two trees are apart (a changed resample scheme moves them by Monte Carlo noise).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import beside  # noqa: E402

VARIANTS = ('cmirl', 'mirl', 'no_pride', 'no_inquiry', 'cmirl_nogate')


def records(n: int, seed: int = 0) -> list[dict[str, Any]]:
    """n synthetic episode records (module doc)."""
    import numpy as np
    rng = np.random.default_rng(seed)
    pairs = [f'P{i:03d}' for i in range(25)]
    cells = [(p, v, o) for p in pairs for v in VARIANTS for o in ('idm', 'level1_thwf-2.50')]
    out = []
    t = np.arange(151) * 0.1
    for k in range(n):
        pair, var, obj = cells[k % len(cells)]
        seed_k = k // len(cells)
        skill = 0.1 * VARIANTS.index(var) + 0.02 * pairs.index(pair) % 0.3
        coll = bool(rng.random() < 0.05 + skill / 4)
        cross = None if rng.random() < 0.2 else float(rng.uniform(2, 12))
        human = float(rng.uniform(4, 10))
        m: dict[str, Any] = {
            'duration_s': 15.0, 'steps': 150, 'collision': coll,
            'collision_t_s': 7.0 if coll else None, 'collision_with': ['object'] if coll else [],
            'collision_cause': 'the ego ran into the back of object' if coll else None,
            'lane_change_completed': cross is not None,
            'lane_change_t_s': None if cross is None else cross + 1.0,
            'cross_t_s': cross, 'cross_gap': 'ahead', 'human_cross_t_s': human,
            'human_gap': 'ahead', 'cross_dt_s': None if cross is None else cross - human,
            'tactical_agreement': cross is not None and abs(cross - human) < 3,
            'same_gap': True, 'progress_m': float(rng.normal(300, 20)),
            'mean_speed_mps': float(rng.normal(20, 2)),
            'min_thw_s': float(rng.gamma(2, 0.5)), 'min_ttc_s': float(rng.gamma(3, 1)),
            'rms_jerk_mps3': float(rng.gamma(2, 0.3)),
            'max_abs_lat_accel_mps2': float(rng.gamma(2, 0.4)),
            'obj_min_accel_mps2': float(-rng.gamma(2, 0.8)),
            'obj_hard_brake': bool(rng.random() < 0.1), 'obj_hard_brake_s': 0.0,
            'fallback_steps': int(rng.integers(0, 3)), 'gated_steps': int(rng.integers(0, 20)),
            'mean_pruned': 1.0, 'mean_plan_s': 0.01, 'world_collisions': [],
            'world_collision_ego': False}
        if obj.startswith('level1'):
            p = float(rng.beta(2, 2))
            m.update({'true_thwf': -2.5, 'true_bin': 1, 'p_true_final': p,
                      'p_true_mean': p / 2, 'kl_truth_final_nats': float(-np.log(p)),
                      'info_cumulative_nats': float(rng.gamma(2, 1)),
                      'identified_t_s': None if p < 0.5 else float(rng.uniform(3, 15))})
        ego = np.stack([t * 20, 12.6 - 3.4 * np.clip(t / 8, 0, 1)] + [t * 0] * 4, 1)
        obj_tr = np.stack([t * 19 - 10, 9.2 + 0 * t] + [t * 0] * 4, 1)
        out.append({'pair_id': pair, 'variant': var, 'object': obj, 'flags': [],
                    'stop_reason': 'duration', 'world': {'name': 'pure'}, 'metrics': m,
                    'job': {'seed': seed_k},
                    'trace': {'ego': ego.tolist(), 'obj': obj_tr.tolist()}})
    return out


def measure(n: int, dump: str | None) -> dict[str, float]:
    from comm_planner.closed_loop import report
    recs = records(n)
    diffs = [(v, VARIANTS[0]) for v in VARIANTS[1:]]
    t0 = time.process_time()
    agg = report.aggregate(recs)
    t1 = time.process_time()
    report.markdown(agg, recs, 'bench', diffs)
    t2 = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        w0 = time.perf_counter()
        c0 = time.process_time()
        report.write_report(recs, Path(tmp), 'bench', diffs, 3)
        c1 = time.process_time()
        w1 = time.perf_counter()
    if dump:
        md_diffs = {f'{a}-{b}/{m}': report.paired_diff(recs, a, b, m)
                    for a, b in diffs for m, _, _ in report.METRICS}
        Path(dump).write_text(json.dumps({'aggregate': agg, 'diffs': md_diffs}))
    return {'report_s': w1 - w0, 'report_cpu_s': c1 - c0, 'aggregate_cpu_s': t1 - t0,
            'markdown_cpu_s': t2 - t1}


def _cells(d: dict[str, Any]) -> dict[str, dict[str, float]]:
    out = {}
    for v, objs in d['aggregate'].items():
        for o, cell in objs.items():
            for m, x in cell.items():
                if isinstance(x, dict):
                    out[f'{v}/{o}/{m}'] = x
    out.update({k: x for k, x in d['diffs'].items() if x})
    return out


def intervals(rev: str, n: int) -> None:
    """The intervals of REV's tree and today's on the same records, side by side."""
    import math
    import subprocess
    with tempfile.TemporaryDirectory(prefix='bench-old-') as tmp:
        beside.export(rev, Path(tmp))
        got = {}
        for which, tree in (('old', Path(tmp)), ('new', beside.REPO)):
            dump = Path(tmp) / f'{which}.json'
            env = {**__import__('os').environ, beside.TREE_ENV: str(tree),
                   'PYTHONPATH': str(tree)}
            subprocess.run([sys.executable, __file__, '--worker', '--episodes', str(n),
                            '--dump', str(dump)], env=env, check=True, capture_output=True)
            got[which] = _cells(json.loads(dump.read_text()))
    old, new = got['old'], got['new']
    keys = sorted(set(old) & set(new))
    mean_diff = max(abs(old[k]['mean'] - new[k]['mean']) for k in keys)
    rel = []
    for k in keys:
        w = old[k]['hi'] - old[k]['lo']
        if w > 0 and not math.isnan(w):
            rel.append((max(abs(old[k]['lo'] - new[k]['lo']),
                            abs(old[k]['hi'] - new[k]['hi'])) / w, k))
    rel.sort()
    print(f'{len(keys)} intervals ({n} episodes): means equal to {mean_diff:.1e}; the ends '
          'moved by (|change| / old width): median '
          f'{rel[len(rel) // 2][0]:.3f}, 90th percentile {rel[int(0.9 * len(rel))][0]:.3f}, '
          f'max {rel[-1][0]:.3f}')
    for r, k in rel[-3:] + rel[:1] + [rel[len(rel) // 2]]:
        print(f'  {k:48s} old {old[k]["mean"]:.4g} [{old[k]["lo"]:.4g}, {old[k]["hi"]:.4g}]  '
              f'new [{new[k]["lo"]:.4g}, {new[k]["hi"]:.4g}]  ({r:.3f})')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--episodes', type=int, default=1000)
    ap.add_argument('--baseline', metavar='REV', default=None)
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--intervals', action='store_true')
    ap.add_argument('--worker', action='store_true', help=argparse.SUPPRESS)
    ap.add_argument('--dump', default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.baseline and args.intervals:
        intervals(args.baseline, args.episodes)
        return 0
    if args.baseline:
        print(f'closed-loop report, {args.episodes} synthetic episodes')
        beside.compare(__file__, args.baseline, ['--episodes', str(args.episodes)],
                       args.repeats)
        return 0
    beside.tree_root()
    f = measure(args.episodes, args.dump)
    if args.worker:
        beside.emit(f)
        return 0
    print(f'closed-loop report, {args.episodes} synthetic episodes: write_report '
          f'{f["report_s"]:.2f} s wall ({f["report_cpu_s"]:.2f} s CPU; aggregate '
          f'{f["aggregate_cpu_s"]:.2f} s, Markdown with the paired differences '
          f'{f["markdown_cpu_s"]:.2f} s); target <= 15 s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
