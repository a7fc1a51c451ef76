"""Seconds and peak memory of a pooled MIRL fit against the number of scenes, one batch against
the chunked gradient (calib.mirl.CalibConfig.chunk, what `comm-planner finetune` uses).

    .venv/bin/python bench/bench_finetune_fit.py [--scenes 100 200 400] [--chunk 64]

Each (number of scenes, chunk) is fitted in a fresh process (its peak RSS is that fit's: the
scenes' features and tensors, the stacked batch and the autograd graph), MIRL from the core
default weights to the optimality test, on the logged scenes of the shipped bags (bags/),
repeated with fresh copies of their tensors where more scenes are asked for than the bags hold.
Prints per run: scenes, chunk, fit seconds, evaluations, converged, peak RSS [MB], and the
memory per scene above the 100-scene run's.
"""
from __future__ import annotations

import argparse
import copy
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def one(n: int, chunk: int) -> dict:
    import torch

    from comm_planner.calib import evaluate as evaluation
    from comm_planner.calib import mirl
    from comm_planner.core.game import default_weights
    from comm_planner.io.bagio import find_pair_bags
    from comm_planner.io.model import load_core_config
    torch.set_num_threads(1)
    core = load_core_config(None)
    items = []
    for b in find_pair_bags(REPO / 'bags'):
        items += [it for it in evaluation.load_items(b)[1] if it[1] == 'train']
    base = mirl.prepare(items, core.lattice, core.features).train
    scenes = []
    while len(scenes) < n:
        for s in base[:n - len(scenes)]:
            c = copy.copy(s)
            c.tensors = copy.deepcopy(s.tensors)     # the memory of a scene of its own
            scenes.append(c)
    d = default_weights()
    t = time.perf_counter()
    fit = mirl.fit_mirl(scenes, (d.theta_e.numpy(), d.theta_o.numpy()), core.game,
                        mirl.CalibConfig(chunk=chunk))
    sec = time.perf_counter() - t
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {'scenes': n, 'chunk': chunk, 'seconds': round(sec, 1),
            'evaluations': fit.logs[0].evaluations, 'converged': fit.converged,
            'peak_rss_mb': round(rss_mb)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--scenes', nargs='+', type=int, default=[100, 200, 400])
    ap.add_argument('--chunk', type=int, default=64)
    ap.add_argument('--one', nargs=2, type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        print(json.dumps(one(*args.one)))
        return 0
    rows = []
    for n in args.scenes:
        for c in (0, args.chunk):
            out = subprocess.run([sys.executable, __file__, '--one', str(n), str(c)],
                                 capture_output=True, text=True, check=True).stdout
            rows.append(json.loads(out.strip().splitlines()[-1]))
            r = rows[-1]
            print(f'{r["scenes"]:5d} scenes, chunk {r["chunk"] or "none":>4}: '
                  f'{r["seconds"]:7.1f} s, {r["evaluations"]:3d} evaluations, converged '
                  f'{r["converged"]}, peak RSS {r["peak_rss_mb"]:6d} MB', flush=True)
    for c in (0, args.chunk):
        rs = [r for r in rows if r['chunk'] == c]
        if len(rs) > 1:
            per = (rs[-1]['peak_rss_mb'] - rs[0]['peak_rss_mb']) / (rs[-1]['scenes']
                                                                    - rs[0]['scenes'])
            print(f'chunk {c or "none"}: {per:.2f} MB per scene above {rs[0]["scenes"]} scenes')
    return 0


if __name__ == '__main__':
    sys.exit(main())
