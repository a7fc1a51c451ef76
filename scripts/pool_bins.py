"""Pool a level-1 `comm-planner simulate` run over its θ_THWF bins.

Prints, per metric, the mean of each variant over every bin and seed, and the paired difference
of each other variant from the first, with the report's cluster bootstrap: pairs are the
clusters, and a pair's bins and seeds are inside its cluster (comm_planner/closed_loop/report.py).
docs/results/closed_loop.md quotes its lines ("all four").

    .venv/bin/python scripts/pool_bins.py RESULTS/ablations_l1 cmirl no_inquiry no_pride
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from comm_planner.closed_loop import report

METRICS = ('tactical_agreement', 'crossed', 'identified', 'identified_t_s',
           'info_cumulative_nats', 'lane_change_completed', 'collision', 'obj_hard_brake')


def load(run: Path) -> list[dict[str, Any]]:
    """The run's episode records, their bins folded into one object 'level1' (and into the
    seed, so that paired differences still match episode by episode)."""
    recs = []
    for f in sorted(run.glob('episodes/*/*/*.json')):
        r = json.loads(f.read_text())
        r['job'] = {**r['job'], 'seed': f"{r['object']}:{r['job']['seed']}"}
        r['object'] = 'level1'
        recs.append(r)
    return recs


def fmt(d: dict[str, Any] | None, how: str) -> str:
    if d is None:
        return '–'
    k = 100.0 if how == 'rate' else 1.0
    return f"{k * d['mean']:.3g} [{k * d['lo']:.3g}, {k * d['hi']:.3g}]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('run', type=Path, help='output folder of comm-planner simulate')
    ap.add_argument('variants', nargs='+', help='the base variant first, then the others')
    args = ap.parse_args(argv)
    recs = load(args.run)
    if not recs:
        print(f'{args.run}: no episode records under episodes/', file=sys.stderr)
        return 1
    agg = report.aggregate(recs)
    missing = [v for v in args.variants if v not in agg]
    if missing:
        print(f'{args.run}: no episodes of {missing}; it has {sorted(agg)}', file=sys.stderr)
        return 1
    how = {m: h for m, _, h in report.METRICS + report.LEVEL1_METRICS + report.TACTICS_METRICS}
    base, others = args.variants[0], args.variants[1:]
    print('episodes:', {v: agg[v]['level1']['episodes'] for v in args.variants})
    for m in METRICS:
        means = [fmt(agg[v]['level1'].get(m), how[m]) for v in args.variants]
        diffs = [f'{o} − {base} ' + fmt(report.paired_diff(recs, o, base, m), how[m])
                 for o in others]
        print(f"{m} ({'%' if how[m] == 'rate' else 'mean'}): " + ' | '.join(means)
              + ' || ' + ' | '.join(diffs))
    for v in args.variants:
        n = sum(1 for r in recs if r['variant'] == v and r['metrics']['collision'])
        print(f'{v}: {n} episodes with a collision')
    return 0


if __name__ == '__main__':
    sys.exit(main())
