"""Benchmark of the C-MIRL calibration (issue 5): prints its figures.

    .venv/bin/python bench/bench_epoch.py [--bag bags/S001] [--epochs 15] [--full 0]

Measures, on one pair bag:
  * feature precompute per scene (compute_features + to_tensors, once per scene);
  * one C-MIRL epoch: forward (game.play with every utility on) + backward (autograd w.r.t.
    theta_E, theta_O and theta_sc) over the pair's train scenes, features cached: median, p95;
  * one MIRL epoch likewise (pride / inquiry / beneficence switched off, theta_sc fixed);
  * the theta_sc stage of C-MIRL (500 Adam steps on cached utilities);
  * optionally (--full N) a whole calibration of the pair: MIRL with N iterations + C-MIRL;
  * peak resident memory of the process (psutil / resource).
torch runs with one thread (as each worker of the evaluate pool). The 1-minute load average is
printed: the machine is shared, so a loaded machine inflates every figure.
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from comm_planner.calib import evaluate as E  # noqa: E402
from comm_planner.calib import mirl as M  # noqa: E402
from comm_planner.core import game as G  # noqa: E402


def _epoch(train: list[M.CalibScene], cfg: G.GameConfig, sc: tuple[float, ...],
           grad_sc: bool) -> float:
    w = G.default_weights()
    te = (w.theta_e * 0.1).clone().requires_grad_(True)
    to = (w.theta_o * 0.1).clone().requires_grad_(True)
    tsc = torch.tensor(sc, dtype=torch.float64, requires_grad=grad_sc)
    t0 = time.perf_counter()
    wt = G.Weights(te, to, tsc)
    total = torch.zeros((), dtype=torch.float64)
    for s in train:
        a, b = M.scene_loglik(G.play(s.tensors, wt, cfg), s)
        total = total + a + b
    (-total / len(train)).backward()
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--bag', type=Path, default=REPO / 'bags' / 'S001')
    ap.add_argument('--epochs', type=int, default=15)
    ap.add_argument('--full', type=int, default=0,
                    help='also time a whole calibration with this many MIRL iterations')
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.optim.Adam([torch.zeros(1, requires_grad=True)])   # one-time import of torch.optim
    print(f'load average (1 min) at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs')
    rec, items = E.load_items(args.bag)
    settings = E.EvalSettings()
    core = E.core_config(settings)
    t0 = time.perf_counter()
    prep = M.prepare(items, core.lattice, core.features)
    t_prep = time.perf_counter() - t0
    f = np.asarray(prep.feature_s_per_scene)
    t = np.asarray(prep.tensor_s_per_scene)
    print(f'pair {rec.pair_id}: {len(prep.scenes)} scenes ({len(prep.train)} train)')
    print(f'feature precompute per scene: compute_features median {1e3 * np.median(f):.1f} ms '
          f'(p95 {1e3 * np.percentile(f, 95):.1f}), to_tensors median '
          f'{1e3 * np.median(t):.2f} ms; whole pair {t_prep:.2f} s')
    cfg = E._game_cfg(settings, 'bimodal', {})
    _epoch(prep.train, cfg, (1.0, 0.5, 0.5, 0.1), True)          # warm-up
    c = np.array([_epoch(prep.train, cfg, (1.0, 0.5, 0.5, 0.1), True)
                  for _ in range(args.epochs)])
    print(f'C-MIRL epoch (forward + backward, {len(prep.train)} train scenes, all weights): '
          f'median {np.median(c):.3f} s, '
          f'p95 {np.percentile(c, 95):.3f} s over {args.epochs} epochs (target <= 1 s)')
    cfg_m = M.mirl_game_config(cfg)
    m = np.array([_epoch(prep.train, cfg_m, M.SC_MIRL, False) for _ in range(args.epochs)])
    print(f'MIRL epoch: median {np.median(m):.3f} s, p95 {np.percentile(m, 95):.3f} s')
    print(f'500-iteration estimate: C-MIRL joint {500 * np.median(c) / 60:.1f} min, MIRL '
          f'{500 * np.median(m) / 60:.1f} min (paper: 18 s per epoch, 2.5 h per 500)')
    fit0 = M.FitResult(*(np.asarray(x) for x in E._init_weights(settings)), [], 0.0, 0.0)
    t0 = time.perf_counter()
    cm = M.fit_cmirl(prep.train, fit0, cfg, M.CalibConfig(sc_iterations=500, rel_tol=0.0),
                     check_nesting=False)
    print(f'C-MIRL theta_sc stage (utilities once + 500 Adam steps): '
          f'{time.perf_counter() - t0:.2f} s ({cm.logs[0].iterations} steps)')
    if args.full:
        t0 = time.perf_counter()
        ccfg = M.CalibConfig(iterations=args.full, sc_iterations=500)
        fit = M.fit_mirl(prep.train, E._init_weights(settings)[:2], cfg, ccfg)
        t_m = time.perf_counter() - t0
        cm = M.fit_cmirl(prep.train, fit, cfg, ccfg)
        print(f'full calibration of {rec.pair_id}: MIRL {fit.logs[0].iterations} iterations '
              f'{t_m:.1f} s ({fit.logs[0].stopped}), then C-MIRL; total '
              f'{time.perf_counter() - t0:.1f} s; train LL {fit.start_ll:.4f} -> '
              f'{fit.train_ll:.4f} (MIRL) -> {cm.train_ll:.4f} (C-MIRL)')
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(f'peak memory (max RSS): {peak_kib / 1024:.0f} MiB')
    print(f'load average (1 min) at end: {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
