"""Benchmark of NGSIM -> pair bags: rows per second and peak memory (printed, not asserted).

Runs each measurement in a fresh child process (peak RSS = the child's ru_maxrss):

1. the official-format path on a large 25-column combined CSV made by tiling the real fixture
   rows (test/fixtures/ngsim_official/combined_us101_i80.csv) into COPIES 15-minute periods,
   each copy with its own Global_Time offset (so vehicle IDs recur across periods, as in NGSIM):
   parse + pair finding (both passes), then the full conversion incl. writing the bags;
2. the pair-extract path on every shared/ngsim*/ folder, when present (all 44 real pairs).

Usage: .venv/bin/python bench/bench_convert.py [--copies 100] [--skip-shared]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FIXTURE = REPO / 'test' / 'fixtures' / 'ngsim_official' / 'combined_us101_i80.csv'
PERIOD_MS = 10_000_000   # shift of each copy's clock [ms] (> 15 min)


def make_big_csv(path: Path, copies: int) -> int:
    lines = FIXTURE.read_text().splitlines()
    header, body = lines[0], [ln.split(',') for ln in lines[1:]]
    j_t = header.split(',').index('Global_Time')
    n = 0
    with open(path, 'w') as fh:
        fh.write(header + '\n')
        for k in range(copies):
            for c in body:
                c2 = list(c)
                c2[j_t] = str(int(c[j_t]) + k * PERIOD_MS)
                fh.write(','.join(c2) + '\n')
                n += 1
    return n


def child(mode: str, inputs: list[str], out: str) -> None:
    sys.path.insert(0, str(REPO))
    from comm_planner.io import extract
    from comm_planner.io.ngsim import Rejects
    t0 = time.perf_counter()
    if mode == 'parse':
        rej = Rejects()
        _tracks, specs, _ends, n_rows = extract.read_official([Path(p) for p in inputs],
                                                              'us-101', rej)
        res = {'rows': n_rows, 'pairs_found': len(specs)}
    else:
        from comm_planner.cli import main
        import io
        import contextlib
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = main(['convert-ngsim', *inputs, '--out', out, '--force'])
        res = {'rc': rc, 'summary': buf.getvalue().splitlines()[0]}
    res['seconds'] = time.perf_counter() - t0
    res['peak_rss_mb'] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(res))


def run_child(mode: str, inputs: list[str], out: str) -> dict:
    r = subprocess.run([sys.executable, __file__, '--child', mode, '--out', out, *inputs],
                       capture_output=True, text=True, cwd=REPO, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--copies', type=int, default=100)
    ap.add_argument('--skip-shared', action='store_true')
    ap.add_argument('--child')
    ap.add_argument('--out', default='')
    ap.add_argument('inputs', nargs='*')
    a = ap.parse_args()
    if a.child:
        child(a.child, a.inputs, a.out)
        return
    with tempfile.TemporaryDirectory() as tmp:
        tmp_p = Path(tmp)
        base = run_child('parse', [str(FIXTURE)], '')
        print(f'baseline (fixture, {base["rows"]} rows): peak RSS {base["peak_rss_mb"]:.0f} MB')
        for copies in (a.copies // 4, a.copies):
            big = tmp_p / f'combined_{copies}.csv'
            n = make_big_csv(big, copies)
            size_mb = big.stat().st_size / 1e6
            p = run_child('parse', [str(big)], '')
            print(f'official 25-col CSV, {n} rows ({size_mb:.0f} MB, {copies} periods): '
                  f'read + find pairs {p["seconds"]:.1f} s = {n / p["seconds"]:.0f} rows/s, '
                  f'{p["pairs_found"]} pairs, peak RSS {p["peak_rss_mb"]:.0f} MB')
            c = run_child('convert', [str(big)], str(tmp_p / f'out_{copies}'))
            print(f'  full convert-ngsim (incl. writing the bags): {c["seconds"]:.1f} s = '
                  f'{n / c["seconds"]:.0f} rows/s, peak RSS {c["peak_rss_mb"]:.0f} MB; '
                  f'{c["summary"].split(" from ")[0]}')
        shared = sorted(Path(os.environ.get('COMM_PLANNER_SHARED', '/work/shared')).glob(
            'ngsim*/pairs.csv'))
        if shared and not a.skip_shared:
            ins = [str(p.parent) for p in shared]
            c = run_child('convert', ins, str(tmp_p / 'out_shared'))
            print(f'pair-extract ({", ".join(Path(i).name for i in ins)}): '
                  f'{c["seconds"]:.1f} s, peak RSS {c["peak_rss_mb"]:.0f} MB; {c["summary"]}')


if __name__ == '__main__':
    main()
