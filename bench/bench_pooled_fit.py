"""A pooled C-MIRL calibration in one process against the same fit data-parallel on a Dask
LocalCluster (calib.shards): seconds, the train log-likelihood, and peak memory of the process
that fits, of the client and of each worker.

    .venv/bin/python bench/bench_pooled_fit.py BAGS [--pairs N] [--workers 2] [--chunk 64]

BAGS: a folder of pair bags (default bags/, the shipped ones; `comm-planner convert-ngsim`
makes more); the first N pairs are fitted (default all). Each run is `comm-planner calibrate
--model cmirl` in a fresh process (its peak RSS is the fit's); the cluster run sends its pairs
to a LocalCluster of --workers single-threaded workers on 127.0.0.1 started here, whose peak
RSS each worker reports at the end. Prints one line per run and the two fits' differences.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

RUN = ('import json, resource, sys; from comm_planner.cli import main; rc = main(sys.argv[1:]); '
       'print("BENCH " + json.dumps({"rc": rc, "maxrss_mb": '
       'resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))')


def calibrate(args: list[str]) -> dict:
    t = time.perf_counter()
    p = subprocess.run([sys.executable, '-c', RUN, 'calibrate', *args], capture_output=True,
                       text=True, cwd=REPO)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith('BENCH ')]
    if p.returncode or not lines:
        raise SystemExit(f'calibrate failed ({p.returncode}):\n{p.stderr[-3000:]}')
    out = json.loads(lines[-1][6:])
    out['seconds'] = time.perf_counter() - t
    return out


def worker_peak_mb() -> float:
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('bags', type=Path, nargs='?', default=REPO / 'bags')
    ap.add_argument('--pairs', type=int, default=0, help='the first N pairs (default all)')
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--chunk', type=int, default=64)
    a = ap.parse_args()
    from distributed import Client, LocalCluster

    from comm_planner.io.bagio import find_pair_bags
    from comm_planner.io.weights import load_weights
    bags = find_pair_bags(a.bags)
    if a.pairs:
        bags = bags[:a.pairs]
    pairs = [b.name for b in bags]
    with tempfile.TemporaryDirectory() as tmp:
        common = [str(a.bags), '--pairs', *pairs, '--model', 'cmirl', '--chunk', str(a.chunk)]
        local = calibrate([*common, '--out', f'{tmp}/local.yaml'])
        cluster = LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True,
                               host='127.0.0.1', dashboard_address=None)
        client = Client(cluster)
        try:
            dist = calibrate([*common, '--out', f'{tmp}/dask.yaml', '--scheduler',
                              cluster.scheduler_address])
            peaks = sorted(client.run(worker_peak_mb).values())
        finally:
            client.close()
            cluster.close()
        w1, w2 = load_weights(Path(f'{tmp}/local.yaml')), load_weights(Path(f'{tmp}/dask.yaml'))
    n = w1.provenance['scenes']['train']
    print(f'{len(pairs)} pairs, {n} train scenes, chunk {a.chunk}')
    print(f'one process : {local["seconds"]:7.1f} s, peak RSS {local["maxrss_mb"]:7.0f} MB')
    print(f'{a.workers} workers   : {dist["seconds"]:7.1f} s, client peak RSS '
          f'{dist["maxrss_mb"]:7.0f} MB, workers ' +
          ', '.join(f'{p:.0f}' for p in peaks) + ' MB')
    import numpy as np
    d = max(float(np.max(np.abs(getattr(w1, k) - getattr(w2, k))))
            for k in ('theta_e_array', 'theta_o_array', 'theta_sc_array'))
    print(f'train log-likelihood {w1.log["train_ll"]:.10f} vs {w2.log["train_ll"]:.10f} '
          f'(|diff| {abs(w1.log["train_ll"] - w2.log["train_ll"]):.1e}); max |weight diff| '
          f'{d:.1e}')


if __name__ == '__main__':
    main()
