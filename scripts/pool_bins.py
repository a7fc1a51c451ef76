"""Pool a level-1 `comm-planner simulate` run over its θ_THWF bins.

Prints, per metric, the mean of each variant over every bin and seed, and the paired difference
of each other variant from the first, with the report's cluster bootstrap: pairs are the
clusters, and a pair's bins and seeds are inside its cluster (comm_planner/closed_loop/report.py).
docs/results/closed_loop.md quotes its lines ("all four").

    .venv/bin/python scripts/pool_bins.py RESULTS/ablations_l1 cmirl no_inquiry no_pride

Variants of different runs (e.g. two lattices, which one run cannot hold) are paired with
--variant NAME=RUN:VARIANT, repeated, the base first; episodes are matched by pair, object and
seed as within one run:

    .venv/bin/python scripts/pool_bins.py --variant cand=RESULTS/ablations_l1:cmirl \
        haz=RESULTS/l1haz:cmirl_haz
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


def load(run: Path, variant: str = '*', name: str | None = None) -> list[dict[str, Any]]:
    """The episode records of `variant` ('*': all) of a run, renamed `name` if given; level-1
    bins are folded into one object 'level1' (and into the seed, so that paired differences
    still match episode by episode)."""
    recs = []
    for f in sorted(run.glob(f'episodes/{variant}/*/*.json')):
        r = json.loads(f.read_text())
        if r['object'].startswith('level1'):
            r['job'] = {**r['job'], 'seed': f"{r['object']}:{r['job']['seed']}"}
            r['object'] = 'level1'
        if name is not None:
            r['variant'] = name
        recs.append(r)
    return recs


def parse_variant(spec: str) -> tuple[str, Path, str]:
    """'NAME=RUN:VARIANT' -> (NAME, RUN, VARIANT)."""
    name, sep, rest = spec.partition('=')
    run, sep2, variant = rest.rpartition(':')
    if not (sep and sep2 and name and run and variant):
        raise SystemExit(f'--variant {spec!r}: expected NAME=RUN:VARIANT')
    return name, Path(run), variant


def fmt(d: dict[str, Any] | None, how: str) -> str:
    if d is None:
        return '–'
    k = 100.0 if how == 'rate' else 1.0
    return f"{k * d['mean']:.3g} [{k * d['lo']:.3g}, {k * d['hi']:.3g}]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('run', type=Path, nargs='?', help='output folder of comm-planner simulate')
    ap.add_argument('variants', nargs='*', help='the base variant first, then the others')
    ap.add_argument('--variant', dest='specs', nargs='+', default=[], metavar='NAME=RUN:VARIANT',
                    help='variants of several runs, the base first (instead of RUN VARIANTS)')
    args = ap.parse_args(argv)
    if args.specs:
        if args.run is not None:
            ap.error('give RUN VARIANT... or --variant NAME=RUN:VARIANT..., not both')
        specs = [parse_variant(s) for s in args.specs]
        recs = [r for name, run, v in specs for r in load(run, v, name)]
        names = [name for name, _, _ in specs]
        where = ', '.join(args.specs)
    else:
        if args.run is None or not args.variants:
            ap.error('give RUN and its variants, or --variant NAME=RUN:VARIANT...')
        recs, names, where = load(args.run), args.variants, str(args.run)
    if not recs:
        print(f'{where}: no episode records under episodes/', file=sys.stderr)
        return 1
    agg = report.aggregate(recs)
    missing = [v for v in names if v not in agg]
    if missing:
        print(f'{where}: no episodes of {missing}; found {sorted(agg)}', file=sys.stderr)
        return 1
    objects = {r['object'] for r in recs}
    if len(objects) != 1:
        print(f'{where}: episodes of several objects {sorted(objects)}; pool one at a time',
              file=sys.stderr)
        return 1
    obj = objects.pop()
    how = {m: h for m, _, h in report.METRICS + report.LEVEL1_METRICS + report.TACTICS_METRICS}
    base, others = names[0], names[1:]
    print('episodes:', {v: agg[v][obj]['episodes'] for v in names})
    for m in METRICS:
        if agg[base][obj].get(m) is None:     # level-1 metrics of a run without level-1
            continue
        means = [fmt(agg[v][obj].get(m), how[m]) for v in names]
        diffs = [f'{o} − {base} ' + fmt(report.paired_diff(recs, o, base, m), how[m])
                 for o in others]
        print(f"{m} ({'%' if how[m] == 'rate' else 'mean'}): " + ' | '.join(means)
              + ' || ' + ' | '.join(diffs))
    for v in names:
        n = sum(1 for r in recs if r['variant'] == v and r['metrics']['collision'])
        print(f'{v}: {n} episodes with a collision')
    return 0


if __name__ == '__main__':
    sys.exit(main())
