"""Benchmark of the calibration: prints its figures.

    .venv/bin/python bench/bench_epoch.py [--bag bags/S001] [--epochs 15]
    .venv/bin/python bench/bench_epoch.py --baseline bec3369 [--repeats 3] [--full]
    .venv/bin/python bench/bench_epoch.py --profile       # where one C-MIRL epoch's time goes

Measures, on one pair bag, with torch on one thread (as each worker of evaluate):
  * feature precompute per scene (compute_features + to_tensors, once per scene);
  * one C-MIRL epoch: forward (game.play, every utility on) + backward (autograd w.r.t. theta_E,
    theta_O and theta_sc) over the pair's train scenes in ONE batched call of the game, and the
    same over a Python loop of single-scene calls (the planner's path): median, p95 (target
    <= 40 ms);
  * one MIRL epoch likewise (pride / inquiry / beneficence off, theta_sc fixed);
  * the pair calibrated to convergence: MIRL (L-BFGS-B to the optimality test) + C-MIRL's
    theta_sc stage; iterations, evaluations, final gradient norm, seconds (target <= 5 s);
  * with --baseline REV: the code of git revision REV beside today's in the same process tree,
    interleaved (bench/beside.py): the epochs (and with --full the calibration to convergence),
    medians over --repeats runs per tree, and their ratios;
  * peak resident memory of the process.
Wall times (perf_counter) and this process's CPU times (process_time) are both printed: the
machine is shared, and a loaded machine inflates wall time; the 1-minute load average is
printed at start and end.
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
sys.path.insert(0, str(REPO / 'bench'))
import beside  # noqa: E402

beside.tree_root()        # today's tree, or the one the --baseline driver names

from comm_planner.calib import evaluate as E  # noqa: E402
from comm_planner.calib import mirl as M  # noqa: E402
from comm_planner.core import game as G  # noqa: E402


def _epoch(train: list[M.CalibScene], batch: M.SceneBatch | None, cfg: G.GameConfig,
           sc: tuple[float, ...], grad_sc: bool) -> tuple[float, float]:
    w = G.default_weights()
    te = (w.theta_e * 0.1).clone().requires_grad_(True)
    to = (w.theta_o * 0.1).clone().requires_grad_(True)
    tsc = torch.tensor(sc, dtype=torch.float64, requires_grad=grad_sc)
    t0, c0 = time.perf_counter(), time.process_time()
    wt = G.Weights(te, to, tsc)
    if batch is not None:
        le, lo = M.batch_loglik(batch, wt, cfg)
        total = le + lo
    else:
        total = torch.zeros((), dtype=torch.float64)
        for s in train:
            a, b = M.scene_loglik(G.play(s.tensors, wt, cfg), s)
            total = total + a + b
        total = total / len(train)
    (-total).backward()
    return time.perf_counter() - t0, time.process_time() - c0


def _stats(x: list[tuple[float, float]]) -> str:
    a = np.asarray(x)
    return (f'median {1e3 * np.median(a[:, 0]):.1f} ms (p95 {1e3 * np.percentile(a[:, 0], 95):.1f}'
            f'), CPU {1e3 * np.median(a[:, 1]):.1f} ms')


def _game_cfg(settings: E.EvalSettings) -> G.GameConfig:
    """The bimodal prior's game config; trees before evaluate.game_cfg and init_weights were
    public (bec3369) named them _game_cfg, _init_weights."""
    make = getattr(E, 'game_cfg', None) or getattr(E, '_game_cfg')  # noqa: B009 (old trees)
    return make(settings, 'bimodal', {})


def _init_weights(settings: E.EvalSettings) -> tuple:
    make = getattr(E, 'init_weights', None) or getattr(E, '_init_weights')  # noqa: B009
    return make(settings)


def worker(bag: Path, epochs: int, full: bool) -> dict[str, float]:
    """The epoch's figures with the API both trees have (medians over `epochs`)."""
    beside.one_core()
    rec, items = E.load_items(bag)
    settings = E.EvalSettings()
    core = E.core_config(settings)
    prep = M.prepare(items, core.lattice, core.features)
    train = prep.train
    batch = M.scene_batch(train)
    cfg = _game_cfg(settings)
    sc = (1.0, 0.5, 0.5, 0.1)
    _epoch(train, batch, cfg, sc, True)
    cb = np.asarray([_epoch(train, batch, cfg, sc, True) for _ in range(epochs)])
    cfg_m = M.mirl_game_config(cfg)
    mb = np.asarray([_epoch(train, batch, cfg_m, M.SC_MIRL, False) for _ in range(epochs)])
    # the virtual front risk alone (its forward, with the derivative a gradient needs) on the
    # batch's tensors: the largest tensor of the epoch
    tens = batch.groups[0][0]
    shape = tens.neg_thw_lead.shape[:-2] + (cfg.md_bins.n, tens.neg_thw_lead.shape[-2])
    p_lc = torch.rand(shape, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    p_lc.requires_grad_(True)
    vf = []
    for _ in range(epochs):
        t0 = time.process_time()
        G._VirtualFront.apply(p_lc, tens.neg_thw_lead, tens.neg_thw_delta)
        vf.append(time.process_time() - t0)
    out = {'virtual_front_cpu_s': float(np.median(vf)),
           'cmirl_epoch_s': float(np.median(cb[:, 0])),
           'cmirl_epoch_cpu_s': float(np.median(cb[:, 1])),
           'mirl_epoch_s': float(np.median(mb[:, 0])),
           'mirl_epoch_cpu_s': float(np.median(mb[:, 1])),
           'features_per_scene_s': float(np.median(prep.feature_s_per_scene))}
    if full:
        ccfg = M.CalibConfig()
        t0, c0 = time.perf_counter(), time.process_time()
        fit = M.fit_mirl(train, _init_weights(settings)[:2], cfg, ccfg)
        M.fit_cmirl(train, fit, cfg, ccfg)
        out['calibrate_pair_s'] = time.perf_counter() - t0
        out['calibrate_pair_cpu_s'] = time.process_time() - c0
    return out


def profile(bag: Path) -> int:
    """torch profiler of 2 batched C-MIRL epochs, top operations by self CPU with their input
    shapes (docs/performance.md, "The C-MIRL epoch")."""
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile
    beside.one_core()
    rec, items = E.load_items(bag)
    settings = E.EvalSettings()
    core = E.core_config(settings)
    prep = M.prepare(items, core.lattice, core.features)
    batch = M.scene_batch(prep.train)
    cfg = E.game_cfg(settings, 'bimodal', {})
    sc = (1.0, 0.5, 0.5, 0.1)
    _epoch(prep.train, batch, cfg, sc, True)
    with torch_profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        for _ in range(2):
            _epoch(prep.train, batch, cfg, sc, True)
    print(f'C-MIRL epoch x 2, {len(prep.train)} train scenes of {rec.pair_id}, one core, load '
          f'average {os.getloadavg()[0]:.1f}')
    print(prof.key_averages(group_by_input_shape=True).table(sort_by='self_cpu_time_total',
                                                             row_limit=16))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--bag', type=Path, default=REPO / 'bags' / 'S001')
    ap.add_argument('--epochs', type=int, default=15)
    ap.add_argument('--baseline', default=None, metavar='REV',
                    help="run the code of git revision REV beside today's and print ratios")
    ap.add_argument('--repeats', type=int, default=3, help='runs per tree with --baseline')
    ap.add_argument('--full', action='store_true',
                    help='with --baseline: also calibrate the pair to convergence')
    ap.add_argument('--profile', action='store_true', help='torch profile of the epoch only')
    ap.add_argument('--worker', action='store_true', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.profile:
        return profile(args.bag)
    if args.worker:
        beside.emit(worker(args.bag, args.epochs, args.full))
        return 0
    if args.baseline:
        print(f'C-MIRL / MIRL epochs on {args.bag.name} ({args.epochs} epochs per run)')
        beside.compare(__file__, args.baseline,
                       ['--bag', str(args.bag.resolve()), '--epochs', str(args.epochs)]
                       + (['--full'] if args.full else []), args.repeats)
        return 0
    torch.set_num_threads(1)
    print(f'load average (1 min) at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs')
    rec, items = E.load_items(args.bag)
    settings = E.EvalSettings()
    core = E.core_config(settings)
    t0 = time.perf_counter()
    prep = M.prepare(items, core.lattice, core.features)
    t_prep = time.perf_counter() - t0
    f = np.asarray(prep.feature_s_per_scene)
    t = np.asarray(prep.tensor_s_per_scene)
    train = prep.train
    print(f'pair {rec.pair_id}: {len(prep.scenes)} scenes ({len(train)} train)')
    print(f'feature precompute per scene: compute_features median {1e3 * np.median(f):.1f} ms '
          f'(p95 {1e3 * np.percentile(f, 95):.1f}), to_tensors median '
          f'{1e3 * np.median(t):.2f} ms; whole pair {t_prep:.2f} s')
    t0 = time.perf_counter()
    batch = M.scene_batch(train)
    print(f'stacking the train scenes ({len(batch.groups)} lattice size(s)): '
          f'{1e3 * (time.perf_counter() - t0):.1f} ms')
    cfg = E.game_cfg(settings, 'bimodal', {})
    sc = (1.0, 0.5, 0.5, 0.1)
    _epoch(train, batch, cfg, sc, True)          # warm-up
    cb = [_epoch(train, batch, cfg, sc, True) for _ in range(args.epochs)]
    cl = [_epoch(train, None, cfg, sc, True) for _ in range(args.epochs)]
    print(f'C-MIRL epoch, batched (forward + backward, {len(train)} train scenes, all 22 '
          f'weights): {_stats(cb)} over {args.epochs} epochs (target <= 40 ms)')
    print(f'C-MIRL epoch, loop of single-scene calls: {_stats(cl)}')
    cfg_m = M.mirl_game_config(cfg)
    mb = [_epoch(train, batch, cfg_m, M.SC_MIRL, False) for _ in range(args.epochs)]
    print(f'MIRL epoch, batched: {_stats(mb)}')
    ccfg = M.CalibConfig()
    t0, c0 = time.perf_counter(), time.process_time()
    fit = M.fit_mirl(train, E.init_weights(settings)[:2], cfg, ccfg)
    t_m = time.perf_counter() - t0
    cm = M.fit_cmirl(train, fit, cfg, ccfg)
    t_all, c_all = time.perf_counter() - t0, time.process_time() - c0
    for lg in fit.logs + cm.logs:
        print(f'  {lg.stage}: {lg.optimizer} {lg.iterations} iterations, {lg.evaluations} '
              f'evaluations, {lg.seconds:.2f} s, |grad|_inf {lg.grad_norm:.1e} (gtol '
              f'{lg.gtol:g}), rel. change {lg.rel_change:.1e} (tol {lg.rel_tol:g}): '
              f'{lg.stopped}')
    print(f'pair {rec.pair_id} calibrated to convergence (MIRL + C-MIRL theta_sc): '
          f'{t_all:.2f} s wall, {c_all:.2f} s CPU (MIRL {t_m:.2f} s; target <= 5 s); train LL '
          f'{fit.start_ll:.4f} -> {fit.train_ll:.4f} (MIRL) -> {cm.train_ll:.4f} (C-MIRL); '
          f'converged: {fit.converged and cm.converged}')
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(f'peak memory (max RSS): {peak_kib / 1024:.0f} MiB')
    print(f'load average (1 min) at end: {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
