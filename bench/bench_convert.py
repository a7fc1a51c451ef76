"""Benchmark of NGSIM -> pair bags: rows per second and peak memory (printed, not asserted).

Every measurement runs in a fresh child process (peak RSS = the child's ru_maxrss):

1. a synthetic full-size official file: the 25-column combined CSV made by tiling the real
   fixture rows (test/fixtures/ngsim_official/combined_us101_i80.csv) into COPIES copies of its
   three 15-minute periods, each copy with its own Global_Time offset (so vehicle IDs recur
   across periods, as in NGSIM); default 7,400 copies = 10.0 M rows, 1.1 GB;
2. read + find pairs (everything before the pairs are built) with the columnar reader, and with
   the hand-written reader it replaced (test/ngsim_legacy.py) on the first LEGACY_COPIES copies
   (default COPIES // 4; it is slow): the ratio of rows per second;
3. the whole convert-ngsim (incl. building the pairs and writing the bags) on the first
   CONVERT_COPIES copies (default COPIES // 40), with both readers, and the split of its time
   (building the pairs and writing the bags dominate: about 1 pair per 340 rows here);
4. the pair-extract path on every shared/ngsim*/ folder, when present (all 44 real pairs).
   Shared folder: $COMM_PLANNER_SHARED, else ../shared next to the repository.

Usage: .venv/bin/python bench/bench_convert.py [--copies 7400] [--legacy-copies N]
       [--convert-copies N] [--skip-legacy] [--skip-shared] [--tmp DIR]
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


def shared_root() -> Path:
    env = os.environ.get('COMM_PLANNER_SHARED')
    return Path(env) if env else REPO.parent / 'shared'


def make_big_csv(path: Path, copies: int) -> int:
    """Write COPIES shifted copies of the fixture rows; returns the number of data rows."""
    lines = FIXTURE.read_text().splitlines()
    header, body = lines[0], lines[1:]
    j_t = header.split(',').index('Global_Time')
    split = [ln.split(',') for ln in body]
    pre = [','.join(c[:j_t]) + ',' for c in split]
    t0 = [int(c[j_t]) for c in split]
    post = [',' + ','.join(c[j_t + 1:]) + '\n' for c in split]
    with open(path, 'w') as fh:
        fh.write(header + '\n')
        for k in range(copies):
            shift = k * PERIOD_MS
            fh.write(''.join(f'{a}{t + shift}{b}' for a, t, b in zip(pre, t0, post)))
    return copies * len(body)


def child(mode: str, inputs: list[str], out: str) -> None:
    sys.path.insert(0, str(REPO))
    sys.path.insert(0, str(REPO / 'test'))
    import ngsim_legacy as legacy
    import polars  # noqa: F401  (imports are not timed)

    from comm_planner.cli import main as cli_main
    from comm_planner.io import bagio, extract, pair_building
    from comm_planner.io.ngsim import Rejects
    ru = resource.getrusage(resource.RUSAGE_SELF)
    res: dict = {'cpu0': ru.ru_utime + ru.ru_stime}
    t0 = time.perf_counter()
    if mode in ('parse', 'parse-legacy'):
        reader = extract if mode == 'parse' else legacy
        _tracks, specs, _ends, n_rows = reader.read_official([Path(p) for p in inputs],
                                                             'us-101', Rejects())
        res.update(rows=n_rows, pairs_found=len(specs))
    elif mode == 'convert':
        import contextlib
        import io
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = cli_main(['convert-ngsim', *inputs, '--out', out, '--force'])
        res.update(rc=rc, summary=buf.getvalue().splitlines()[0])
    else:   # convert-legacy: the old reader's plan, the same building and writing
        rej = Rejects()
        scan = legacy.scan_official_pairs([Path(p) for p in inputs], 'us-101', rej)
        tracks = legacy.collect_tracks(scan)
        index = pair_building.TrackIndex(tracks, rej)
        code = {n: i for i, n in enumerate(scan.periods)}
        n = 0
        Path(out).mkdir(parents=True, exist_ok=True)
        for spec in scan.specs:
            pd = pair_building.build_pair(spec, index, 0, rej, scan.ends.get(code[spec.period]))
            if pd is not None:
                bagio.write_pair_bag(pd, Path(out), 0, force=True)
                n += 1
        res.update(pairs=n)
    res['seconds'] = time.perf_counter() - t0
    ru = resource.getrusage(resource.RUSAGE_SELF)
    res['cpu_seconds'] = ru.ru_utime + ru.ru_stime - res.pop('cpu0')
    res['peak_rss_mb'] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(res))


def run_child(mode: str, inputs: list[str], out: str = '') -> dict:
    r = subprocess.run([sys.executable, __file__, '--child', mode, '--out', out, *inputs],
                       capture_output=True, text=True, cwd=REPO)
    if r.returncode != 0:
        raise SystemExit(f'{mode} failed:\n{r.stderr[-3000:]}')
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--copies', type=int, default=7400,
                    help='copies of the fixture periods (7,400 = 10.0 M rows)')
    ap.add_argument('--convert-copies', type=int, default=0,
                    help='copies for the whole conversion (default copies // 40)')
    ap.add_argument('--legacy-copies', type=int, default=0,
                    help='copies for the hand-written reader (default copies // 4: it is slow)')
    ap.add_argument('--skip-legacy', action='store_true',
                    help='do not run the hand-written reader (no ratio)')
    ap.add_argument('--skip-shared', action='store_true')
    ap.add_argument('--tmp', default=None, help='folder for the synthetic files')
    ap.add_argument('--child')
    ap.add_argument('--out', default='')
    ap.add_argument('inputs', nargs='*')
    a = ap.parse_args()
    if a.child:
        child(a.child, a.inputs, a.out)
        return
    print(f'cpus {os.cpu_count()}, load average {os.getloadavg()[0]:.1f} at start')
    with tempfile.TemporaryDirectory(dir=a.tmp) as tmp:
        tmp_p = Path(tmp)
        big = tmp_p / f'combined_{a.copies}.csv'
        t = time.perf_counter()
        n = make_big_csv(big, a.copies)
        print(f'synthetic official 25-col CSV: {n} rows, {big.stat().st_size / 1e6:.0f} MB, '
              f'{3 * a.copies} periods (written in {time.perf_counter() - t:.0f} s)')
        p = run_child('parse', [str(big)])
        print(f'  read + find pairs, columnar: {p["seconds"]:.1f} s = '
              f'{n / p["seconds"]:,.0f} rows/s, {p["pairs_found"]} pairs, '
              f'peak RSS {p["peak_rss_mb"]:.0f} MB; CPU {p["cpu_seconds"]:.1f} s = '
              f'{n / p["cpu_seconds"]:,.0f} rows per CPU-second')
        big.unlink()
        if not a.skip_legacy:
            lc = a.legacy_copies or max(1, a.copies // 4)
            mid = tmp_p / f'combined_{lc}.csv'
            ml = make_big_csv(mid, lc)
            q = run_child('parse-legacy', [str(mid)])
            print(f'  read + find pairs, hand-written (old) on {ml} rows ({lc} copies): '
                  f'{q["seconds"]:.1f} s = {ml / q["seconds"]:,.0f} rows/s, '
                  f'peak RSS {q["peak_rss_mb"]:.0f} MB; CPU {q["cpu_seconds"]:.1f} s = '
                  f'{ml / q["cpu_seconds"]:,.0f} rows per CPU-second')
            print(f'  ratio columnar / old: {(n / p["seconds"]) / (ml / q["seconds"]):.1f}x '
                  f'(rows/s), {(n / p["cpu_seconds"]) / (ml / q["cpu_seconds"]):.1f}x '
                  '(rows per CPU-second)')
            mid.unlink()
        cc = a.convert_copies or max(1, a.copies // 40)
        small = tmp_p / f'combined_{cc}.csv'
        m = make_big_csv(small, cc)
        c = run_child('convert', [str(small)], str(tmp_p / 'out'))
        print(f'whole convert-ngsim on {m} rows ({cc} copies), incl. writing the bags: '
              f'{c["seconds"]:.1f} s = {m / c["seconds"]:,.0f} rows/s, '
              f'peak RSS {c["peak_rss_mb"]:.0f} MB, CPU {c["cpu_seconds"]:.1f} s; '
              f'{c["summary"].split(" from ")[0]}')
        pc = run_child('parse', [str(small)])
        print(f'  of which read + find pairs {pc["seconds"]:.1f} s, building the pairs and '
              f'writing the bags {c["seconds"] - pc["seconds"]:.1f} s '
              f'({(c["seconds"] - pc["seconds"]) / max(1, pc["pairs_found"]) * 1e3:.0f} ms '
              'per pair)')
        if not a.skip_legacy:
            d = run_child('convert-legacy', [str(small)], str(tmp_p / 'out_old'))
            print(f'  the same with the hand-written reader: {d["seconds"]:.1f} s = '
                  f'{m / d["seconds"]:,.0f} rows/s, CPU {d["cpu_seconds"]:.1f} s '
                  f'(ratio {d["seconds"] / c["seconds"]:.2f}x)')
        shared = sorted(shared_root().glob('ngsim*/pairs.csv'))
        if shared and not a.skip_shared:
            ins = [str(p.parent) for p in shared]
            c = run_child('convert', ins, str(tmp_p / 'out_shared'))
            print(f'pair-extract ({", ".join(Path(i).name for i in ins)}): '
                  f'{c["seconds"]:.1f} s, peak RSS {c["peak_rss_mb"]:.0f} MB; {c["summary"]}')
    print(f'load average {os.getloadavg()[0]:.1f} at the end')


if __name__ == '__main__':
    main()
