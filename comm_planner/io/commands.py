"""`comm-planner convert-ngsim` and `comm-planner bag-info` (registered by comm_planner/cli.py)."""
from __future__ import annotations

import argparse
import logging
import sys
import time
from collections import Counter
from pathlib import Path

import yaml

from comm_planner.errors import BagError, InputDataError
from comm_planner.io.sites import LOCATIONS

log = logging.getLogger('comm_planner.io')


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'convert-ngsim', help='convert NGSIM data into one rosbag2 MCAP bag per lane-change pair',
        description='Read official NGSIM trajectory files (25-column combined CSV, 18-column '
                    'per-period .txt/.csv) and/or pair-extract folders (pairs.csv + '
                    'tracks.csv.gz), find or take the lane-change pairs and write one rosbag2 '
                    'MCAP folder per pair (+ pair.yaml) and index.yaml into --out.')
    p.add_argument('inputs', nargs='+', metavar='INPUT', type=Path,
                   help='NGSIM trajectory file(s) or pair-extract folder(s)')
    p.add_argument('--out', required=True, type=Path, help='output folder of the pair bags')
    p.add_argument('--location', default='us-101', type=str.lower,
                   help=f'NGSIM location to take from official files ({", ".join(LOCATIONS)}; '
                        'default us-101)')
    p.add_argument('--seed', type=int, default=0, help='seed of the train/test split (0)')
    p.add_argument('--pairs', default='', help='comma-separated pair ids to write (default all)')
    p.add_argument('--force', action='store_true', help='replace existing pair bags')
    p.set_defaults(func=run_convert)

    q = subparsers.add_parser(
        'bag-info', help='summarise pair bags: pairs, scenes, kinds, message counts',
        description='Print the pairs of a folder of pair bags (or of one pair bag) with their '
                    'kind, messages, scenes and split, and the conversion counts of index.yaml.')
    q.add_argument('path', type=Path, metavar='DIR', help='folder of pair bags or one pair bag')
    q.set_defaults(func=run_bag_info)


def _progress(path: str, line: int) -> None:
    log.info('%s: %d lines read', path, line)


def run_convert(args: argparse.Namespace) -> int:
    from comm_planner.io import bagio, extract   # scipy: imported only when used
    if args.location not in LOCATIONS:
        raise InputDataError(f'unknown location {args.location!r}; NGSIM locations are '
                             f'{", ".join(LOCATIONS)}.')
    bagio.check_out_dir(args.out)
    t0 = time.perf_counter()
    plan = extract.plan_inputs(args.inputs, args.location, progress=_progress)
    jobs = plan.jobs
    if args.pairs:
        wanted = [s.strip() for s in args.pairs.split(',') if s.strip()]
        have = {j.spec.pair_id for j in jobs}
        unknown = [w for w in wanted if w not in have]
        if unknown:
            raise InputDataError(f'--pairs: {", ".join(unknown)} not among the converted pairs '
                                 f'({len(have)} pairs: {", ".join(sorted(have)[:8])}, ...).')
        jobs = [j for j in jobs if j.spec.pair_id in wanted]
    if not jobs:
        raise InputDataError('no lane-change pair found in the input; see the rejects: '
                             f'{plan.rejects.as_dict()}.')
    existing = [j.spec.pair_id for j in jobs if (args.out / j.spec.pair_id).exists()]
    if (args.out / bagio.INDEX_NAME).exists():
        existing.append(bagio.INDEX_NAME)
    if existing and not args.force:
        raise BagError(f'{args.out}: {", ".join(existing[:5])}'
                       f'{" ..." if len(existing) > 5 else ""} exist(s) already, not '
                       'overwriting (use --force to replace them).')
    records = []
    for i, (_job, pd) in enumerate(plan.build_all(args.seed, jobs), 1):
        if pd is not None:
            records.append(bagio.write_pair_bag(pd, args.out, args.seed, force=args.force))
        if len(jobs) >= 20 and i % max(10, len(jobs) // 10) == 0:
            log.info('%d / %d pairs done', i, len(jobs))
    if not records:
        raise InputDataError('no pair gave a full 3 s scene; see the rejects: '
                             f'{plan.rejects.as_dict()}.')
    bagio.write_index(args.out, records, plan.rejects.as_dict(), plan.rows_read,
                      [str(p) for p in args.inputs], args.seed)
    kinds = Counter(r.kind for r in records)
    n_sc = sum(r.n_scenes for r in records)
    short = sum(r.n_scenes < r.counts['scenes_wanted'] for r in records)
    print(f'{len(records)} pairs ({", ".join(f"{n} {k}" for k, n in sorted(kinds.items()))}), '
          f'{n_sc} scenes ({short} pairs with fewer than 50), '
          f'{sum(r.counts["messages"] for r in records)} messages, from {plan.rows_read} rows '
          f'in {time.perf_counter() - t0:.1f} s -> {args.out}')
    for reason, n in plan.rejects.as_dict().items():
        print(f'  {n:8d}  {reason}')
    return 0


def run_bag_info(args: argparse.Namespace) -> int:
    from comm_planner.io import bagio
    bags = bagio.find_pair_bags(args.path)
    rows = []
    damaged: dict[str, list[str]] = {}
    for bag in bags:
        problems = bagio.check_bag(bag)
        if problems:
            damaged[bag.name] = problems
            continue
        rec = bagio.load_record(bag)
        meta = bagio.load_yaml_text((bag / 'metadata.yaml').read_text(encoding='utf-8'))
        info = meta.get('rosbag2_bagfile_information', {})
        topics = {t['topic_metadata']['name']: t['message_count']
                  for t in info.get('topics_with_message_count', [])}
        rows.append((rec, topics.get(bagio.TOPIC, 0)))
    w = sys.stdout.write
    w(f'{"pair":<34} {"kind":<13} {"period":<20} {"msgs":>5} {"scenes":>6} {"train":>5} '
      f'{"test":>4} {"window_s":>8}\n')
    for rec, n_msg in rows:
        win = rec.window
        w(f'{rec.pair_id:<34} {rec.kind:<13} {str(rec.source["period"]):<20} {n_msg:>5} '
          f'{rec.n_scenes:>6} {rec.counts["train"]:>5} {rec.counts["test"]:>4} '
          f'{win["pre_s"] + win["post_s"]:>8.1f}\n')
    kinds = Counter(r.kind for r, _ in rows)
    w(f'{len(rows)} pairs ({", ".join(f"{n} {k}" for k, n in sorted(kinds.items()))}), '
      f'{sum(r.n_scenes for r, _ in rows)} scenes, {sum(n for _, n in rows)} messages\n')
    index = Path(args.path) / bagio.INDEX_NAME
    if index.is_file():
        data = yaml.safe_load(index.read_text(encoding='utf-8')) or {}
        rej = data.get('rejects') or {}
        w(f'conversion: {data.get("rows_read", "?")} rows read, seed {data.get("seed")}; '
          f'{"no rejects" if not rej else "rejects/repairs:"}\n')
        for reason, n in rej.items():
            w(f'  {n:8d}  {reason}\n')
    if damaged:
        for name, problems in damaged.items():
            sys.stderr.write(f'bag-info: {Path(args.path) / name if len(bags) > 1 else args.path}'
                             f' is DAMAGED: {"; ".join(problems)}\n')
        sys.stderr.write(f'bag-info: {len(damaged)} of {len(bags)} bag(s) damaged; convert them '
                         'again (comm-planner convert-ngsim SOURCES --out DIR --pairs '
                         f'{",".join(damaged)} --force) or restore them from a copy.\n')
        return 1
    w(f'all {len(bags)} bag(s) intact (MCAP records, CRCs and message counts checked)\n')
    return 0
