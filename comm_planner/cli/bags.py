"""`comm-planner convert-ngsim` and `comm-planner bag-info` (registered by comm_planner/cli)."""
from __future__ import annotations

import argparse
import logging
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any, TextIO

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



class Progress:
    """Progress of a long conversion: a tqdm bar on a terminal (rows read, then pairs and bags
    with their ETA), plain log lines (every tenth) when the output is not a terminal."""

    def __init__(self, inputs: list[Path], stream: TextIO | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        files = [Path(p) for p in inputs if Path(p).is_file()]
        for d in [Path(p) for p in inputs if Path(p).is_dir()]:
            if not (d / 'pairs.csv').is_file():
                files += [f for pat in ('*.txt', '*.csv', '*.txt.gz', '*.csv.gz')
                          for f in d.glob(pat) if f.is_file()]
        self.total_bytes = sum(Path(p).stat().st_size for p in files)
        self._done: dict[str, int] = {}
        self._bar: Any = None   # tqdm bar (terminal only)
        self._next_line = 0.1
        self._t0 = time.perf_counter()

    def _tqdm(self, **kw: Any) -> Any:
        from tqdm import tqdm
        return tqdm(file=self.stream, dynamic_ncols=True, **kw)

    def read(self, path: str, lines: int, nbytes: int) -> None:
        """Callback of the reader: `lines` lines / `nbytes` bytes of `path` read so far."""
        self._done[path] = nbytes
        done = sum(self._done.values())
        if self.tty:
            if self._bar is None:
                self._bar = self._tqdm(total=self.total_bytes or None, unit='B',
                                       unit_scale=True, desc='read')
            self._bar.set_postfix_str(f'{Path(path).name}: {lines:,} rows', refresh=False)
            self._bar.update(done - self._bar.n)
        elif self.total_bytes and done >= self._next_line * self.total_bytes:
            log.info('read %.0f %% (%s: %d lines)', 100 * done / self.total_bytes,
                     Path(path).name, lines)
            while self._next_line * self.total_bytes <= done:
                self._next_line += 0.1

    def start_pairs(self, n: int) -> None:
        if self._bar is not None:
            self._bar.close()
        self._n, self._bags, self._next_line = n, 0, 0.1
        self._t1 = time.perf_counter()
        self._bar = self._tqdm(total=n, unit='pair', desc='pairs') if self.tty else None

    def pair(self, i: int, wrote: bool) -> None:
        self._bags += wrote
        if self._bar is not None:
            self._bar.set_postfix_str(f'{self._bags} bags', refresh=False)
            self._bar.update(1)
        elif self._n >= 20 and i >= self._next_line * self._n:
            el = time.perf_counter() - self._t1
            log.info('%d / %d pairs, %d bags, ETA %.0f s', i, self._n, self._bags,
                     el / i * (self._n - i))
            while self._next_line * self._n <= i:
                self._next_line += 0.1

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def summary_text(periods: list[dict]) -> str:
    """The per-site / period summary as printed lines."""
    out = []
    for s in periods:
        found = sum(s['pairs_found'].values())
        kept = s['pairs_kept']
        lc = s['lane_changes_found']
        rej = {**s['lane_changes_rejected'], **s['pairs_rejected']}
        out.append(
            f'{s["site"]} {s["period"]} ({s["source"]}): {s["rows"]} rows, '
            + (f'{lc} lane changes, ' if lc is not None else '')
            + f'{found} pairs found, {sum(kept.values())} kept ('
            + ', '.join(f'{n} {k}' for k, n in kept.items()) + '), '
            + f'{s["scenes"]["total"]} scenes (per pair {s["scenes"]["per_pair_min"]}..'
            + f'{s["scenes"]["per_pair_max"]})'
            + ''.join(f'\n    {n:6d}  {r}' for r, n in rej.items()))
    return '\n'.join(out)


def run_convert(args: argparse.Namespace) -> int:
    from comm_planner.io.conversion import convert_ngsim
    t0 = time.perf_counter()
    progress = Progress(args.inputs)
    try:
        c = convert_ngsim(args.inputs, args.out, progress, location=args.location,
                          seed=args.seed, pairs=args.pairs, force=args.force)
    finally:
        progress.close()
    records = c.records
    kinds = Counter(r.kind for r in records)
    n_sc = sum(r.n_scenes for r in records)
    short = sum(r.n_scenes < r.counts['scenes_wanted'] for r in records)
    print(f'{len(records)} pairs ({", ".join(f"{n} {k}" for k, n in sorted(kinds.items()))}), '
          f'{n_sc} scenes ({short} pairs with fewer than 50), '
          f'{sum(r.counts["messages"] for r in records)} messages, from {c.rows_read} rows '
          f'in {time.perf_counter() - t0:.1f} s -> {args.out}')
    for reason, n in c.rejects.items():
        print(f'  {n:8d}  {reason}')
    print(f'per site and period ({c.summary_path}):')
    print(summary_text(c.periods))
    return 0


def run_bag_info(args: argparse.Namespace) -> int:
    from comm_planner.io.conversion import survey_bags
    survey = survey_bags(args.path)
    bags, rows, damaged = survey.bags, survey.rows, survey.damaged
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
    data = survey.index
    if data is not None:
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
                         f'{",".join(survey.damaged_pairs[n] for n in damaged)} --force) or '
                         'restore them from a copy.\n')
        return 1
    w(f'all {len(bags)} bag(s) intact (MCAP records, CRCs and message counts checked)\n')
    return 0
