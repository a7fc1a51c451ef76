"""Benchmark of the core planning cycle: features + level-2 game + planes.

Prints, over the scenes of the shipped bags (bags/*/pair.yaml, default lattice 35 x 33 x 33):
  * one full planning cycle (core.plan.prepare_scene + plan_prepared): median / p95 [ms]
    (target <= 100 ms median);
  * the weight-dependent game alone, features cached (core.game.play, inference mode):
    median / p95 [ms] (target <= 10 ms median), with 1 and with the default torch threads;
    also play + summarise (beliefs, planes) and forward + backward (what calibration pays);
  * the naive loop oracle (test/oracle.py) on a few scenes and the speed-up of play() over it,
    measured in the same run;
  * peak memory (max RSS of the process, and the growth during the timed loops);
  * where the time goes: torch profiler table of play(), cProfile of a full cycle, and the
    per-op dispatch floor (number of torch ops in play() x the cost of a trivial op).

Usage: .venv/bin/python bench/bench_game.py [--bags DIR] [--scenes-per-pair N] [--repeat R]
       .venv/bin/python bench/bench_game.py --stages            # per-stage profile only
       .venv/bin/python bench/bench_game.py --baseline bec3369 [--repeats 3] [--scenes-per-pair 8]

--stages times each stage of today's cycle on one core (wall and CPU medians): the lattices,
the features by family (first horizon ego x object, level-0, object, next horizon), the tensors,
the game, the beliefs and planes (summarise), and the belief update of an observed window.
--baseline REV runs the code of git revision REV beside today's in the same process tree,
interleaved (bench/beside.py), and prints the medians and their ratios: the full cycle, the
features + tensors, play and summarise, wall and CPU.
"""
from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'bench'))
sys.path.insert(0, str(REPO / 'test'))
import beside  # noqa: E402

beside.tree_root()        # today's tree, or the one the --baseline driver names

from comm_planner.core.features import compute_features, feature_scales  # noqa: E402
from comm_planner.core.game import default_weights, play  # noqa: E402
from comm_planner.core.plan import (CoreConfig, plan_prepared,  # noqa: E402
                                    prepare_scene, summarise)
from comm_planner.io.model import load_core_config  # noqa: E402
from comm_planner.io.scenes import load_pair  # noqa: E402


def _scenes(bags: Path, per_pair: int, cfg: CoreConfig) -> list:
    """(scene, scales of its pair) over the pairs of `bags`, per_pair spread scenes each."""
    out = []
    for d in sorted(p.parent for p in bags.glob('*/pair.yaml')):
        pair = load_pair(d)
        idx = range(pair.n_scenes) if per_pair <= 0 else \
            np.linspace(0, pair.n_scenes - 1, per_pair).round().astype(int)
        scales = feature_scales([compute_features(pair.scene(i), cfg.lattice, cfg.features)
                                 for i in range(0, pair.n_scenes, 5)])
        out += [(pair.scene(int(i)), scales) for i in idx]
    return out


def _both(fn, repeat: int) -> tuple[float, float]:
    """min over `repeat` calls of (wall, CPU) [s] (the least disturbed call)."""
    best_w = best_c = float('inf')
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        best_w = min(best_w, time.perf_counter() - t0)
        best_c = min(best_c, time.process_time() - c0)
    return best_w, best_c


def _cycle_times(s, sc, cfg: CoreConfig, w, repeat: int) -> dict[str, tuple[float, float]]:
    out = {'cycle': _both(lambda: plan_prepared(prepare_scene(s, cfg, sc), w, cfg.game),
                          repeat),
           'features_tensors': _both(lambda: prepare_scene(s, cfg, sc), repeat)}
    prep = prepare_scene(s, cfg, sc)
    with torch.inference_mode():
        out['play'] = _both(lambda: play(prep.tensors, w, cfg.game), repeat)
        res = play(prep.tensors, w, cfg.game)
        out['summarise'] = _both(lambda: summarise(prep, res, w, cfg.game), repeat)
    return out


def worker(bags: Path, per_pair: int, repeat: int) -> dict[str, float]:
    """The cycle's figures with the public API both trees have: medians over the scenes of
    the min over `repeat` calls, wall (_s) and CPU (_cpu_s)."""
    beside.one_core()
    cfg = load_core_config()
    w = default_weights()
    scenes = _scenes(bags, per_pair, cfg)
    for s, sc in scenes[:3]:
        plan_prepared(prepare_scene(s, cfg, sc), w, cfg.game)
    rows: dict[str, list[float]] = {}
    for s, sc in scenes:
        for name, fig in _cycle_times(s, sc, cfg, w, repeat).items():
            rows.setdefault(name + '_s', []).append(fig[0])
            rows.setdefault(name + '_cpu_s', []).append(fig[1])
    return {k: float(np.median(v)) for k, v in rows.items()}


def _stage_times(s, sc, cfg: CoreConfig, w, repeat: int) -> dict[str, tuple[float, float]]:
    from comm_planner.core import features as F
    from comm_planner.core import game as G
    from comm_planner.core import lattice as L
    from comm_planner.core.plan import observed_beliefs
    lc, fc = cfg.lattice, cfg.features
    ego, obj = L.sample_ego(s, lc), L.sample_object(s, lc)
    lt, lo = F._leader(s.lead_target, fc), F._leader(s.lead_origin, fc)
    ev, wt = F._ego_agent(ego, s)
    kin = F._kinematic_features(ego)
    l_c = F._lane_end(s, fc)
    ge = F.distinct_rows(ego.x_m, ego.vx_mps, ego.ax_mps2)
    go = F.distinct_rows(obj.x_m, obj.vx_mps)
    ov = F._Agent(obj.x_m[None], obj.y_m[None], obj.vx_mps[None], s.obj.length_m,
                  s.obj.width_m)
    f = compute_features(s, lc, fc)
    sv = G.scales_vector(sc)
    tens = G.to_tensors(f, sv)
    prep = prepare_scene(s, cfg, sc)
    with torch.inference_mode():
        res = play(tens, w, cfg.game)
    parts = {
        'lattices (ego 35 + object 33)': lambda: (L.sample_ego(s, lc),
                                                  L.sample_object(s, lc)),
        'distinct longitudinal rows': lambda: (
            F.distinct_rows(ego.x_m, ego.vx_mps, ego.ax_mps2),
            F.distinct_rows(obj.x_m, obj.vx_mps)),
        'first horizon, ego x object': lambda: F._ego_block(ev, wt, kin, ov, lt, lo, l_c,
                                                            fc, ge, go),
        'level-0 (ego x constant-speed object)': lambda: F._level0_features(
            ev, wt, kin, s, lc, lt, lo, l_c, fc, ge),
        # its LC rows sampled in the call (the lattice's memo would keep them otherwise)
        'next horizon': lambda: F._next_block(
            ego, s, lc, s.ego.length_m, ov, lt, lo, l_c, fc, ge, go,
            L.sample_next_rows(ego, s, lc, 1.0, ge[0])),
        'compute_features (all of the above + object)': lambda: compute_features(s, lc, fc),
        'to_tensors': lambda: G.to_tensors(f, sv),
        'play (the game)': lambda: play(tens, w, cfg.game),
        'summarise (beliefs, prejudice, planes)': lambda: summarise(prep, res, w,
                                                                    cfg.game),
        'full cycle (prepare_scene + plan_prepared)': lambda: plan_prepared(
            prepare_scene(s, cfg, sc), w, cfg.game),
    }
    if s.ego_future is not None and s.obj_future is not None:
        parts['belief update of a window (observed_beliefs)'] = lambda: observed_beliefs(
            s, w, cfg, sc)
    with torch.inference_mode():
        return {name: _both(fn, repeat) for name, fn in parts.items()}

def stages(bags: Path, repeat: int) -> int:
    """Per-stage profile of today's cycle (private functions of today's tree: not for the
    old-beside-new comparison)."""
    beside.one_core()
    cfg = load_core_config()
    w = default_weights()
    scenes = _scenes(bags, 8, cfg)
    acc: dict[str, list[tuple[float, float]]] = {}
    for s, sc in scenes:
        for name, fig in _stage_times(s, sc, cfg, w, repeat).items():
            acc.setdefault(name, []).append(fig)
    print(f'per-stage profile of one planning cycle, {len(scenes)} scenes, one core, min of '
          f'{repeat} calls per scene, medians over the scenes; load average '
          f'{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs')
    print(f'  {"stage":48s} {"wall ms":>8s} {"CPU ms":>8s}')
    for name, v in acc.items():
        a = np.asarray(v) * 1e3
        print(f'  {name:48s} {np.median(a[:, 0]):8.3f} {np.median(a[:, 1]):8.3f}')
    return 0


def rss_mib() -> float:
    """Peak resident set size of this process so far [MiB]: VmHWM of /proc/self/status (reset by
    exec, unlike ru_maxrss, which a spawned child inherits from its parent), else ru_maxrss."""
    try:
        for line in Path('/proc/self/status').read_text().splitlines():
            if line.startswith('VmHWM:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def stats_ms(xs: list[float]) -> str:
    a = np.asarray(xs) * 1e3
    return (f'median {np.median(a):7.2f} ms   p95 {np.percentile(a, 95):7.2f} ms   '
            f'min {a.min():6.2f}   max {a.max():7.2f}   (n = {a.size})')


def timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def memory_probe(bag_dir: Path) -> int:
    """One fresh process, one scene planned 20 times: peak RSS growth of the planning cycle."""
    torch.set_num_threads(1)
    cfg = load_core_config()
    w = default_weights()
    pair = load_pair(bag_dir)
    scene = pair.scene(pair.n_scenes // 2)
    scales = feature_scales([compute_features(scene, cfg.lattice, cfg.features)])
    before = rss_mib()
    for _ in range(20):
        prep = prepare_scene(scene, cfg, scales)
        plan_prepared(prep, w, cfg.game, observed_obj=prep.features.human_obj)
    after = rss_mib()
    print(f'one planning cycle at a time (fresh process, 20 cycles): max RSS {after:.0f} MiB, '
          f'of which {after - before:.1f} MiB above the loaded process ({before:.0f} MiB: '
          'python, torch, numpy, one pair)')
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--bags', type=Path, default=REPO / 'bags')
    ap.add_argument('--scenes-per-pair', type=int, default=0, help='0 = all scenes')
    ap.add_argument('--repeat', type=int, default=5, help='game timings per scene')
    ap.add_argument('--oracle-scenes', type=int, default=3)
    ap.add_argument('--memory-probe', type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument('--stages', action='store_true', help='per-stage profile only')
    ap.add_argument('--baseline', metavar='REV', default=None,
                    help="run the code of git revision REV beside today's and print ratios")
    ap.add_argument('--repeats', type=int, default=3, help='runs per tree with --baseline')
    ap.add_argument('--worker', action='store_true', help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.memory_probe is not None:
        return memory_probe(args.memory_probe)
    if args.stages:
        return stages(args.bags, args.repeat)
    if args.worker:
        beside.emit(worker(args.bags, args.scenes_per_pair or 8, args.repeat))
        return 0
    if args.baseline:
        print(f'planning cycle, {args.scenes_per_pair or 8} scenes per pair of {args.bags}, '
              f'min of {args.repeat} calls per scene, medians over the scenes')
        beside.compare(__file__, args.baseline,
                       ['--bags', str(args.bags.resolve()), '--scenes-per-pair',
                        str(args.scenes_per_pair or 8), '--repeat', str(args.repeat)],
                       args.repeats)
        return 0

    torch.set_num_threads(1)
    cfg: CoreConfig = load_core_config()
    w = default_weights()
    bag_dirs = sorted(p.parent for p in args.bags.glob('*/pair.yaml'))
    if not bag_dirs:
        print(f'no pair bags under {args.bags}', file=sys.stderr)
        return 2
    print(f'machine: {torch.get_num_threads()} torch thread(s) used of '
          f'{torch.get_num_interop_threads()} interop, torch {torch.__version__}, '
          f'numpy {np.__version__}, python {sys.version.split()[0]}, {os.cpu_count()} CPUs, '
          f'load average {os.getloadavg()[0]:.1f} (shared machine: medians include contention, '
          'min is the uncontended figure)')
    scenes = load_scenes(bag_dirs, args.scenes_per_pair, cfg)
    rss0 = rss_mib()
    preps = time_full_cycle(scenes, cfg, w)
    time_game(preps, cfg, w, args.repeat)
    rss1 = rss_mib()
    time_oracle(preps, cfg, w, args.oracle_scenes, args.repeat)
    print(f'load average now {os.getloadavg()[0]:.1f}')
    report_memory(preps, bag_dirs[0], rss0, rss1)
    profile_cycle(preps[len(preps) // 2], cfg, w)
    return 0


def load_scenes(bag_dirs: list[Path], per_pair: int, cfg: CoreConfig) -> list[tuple[Any, Any]]:
    """(scene, the pair's feature scales) of `per_pair` evenly spread scenes of each pair (0:
    all), the scales over all the pair's scenes, as a calibration set would fix them."""
    scenes = []
    for d in bag_dirs:
        pair = load_pair(d)
        idx = range(pair.n_scenes) if per_pair <= 0 else \
            np.linspace(0, pair.n_scenes - 1, per_pair).round().astype(int)
        sc = [pair.scene(int(i)) for i in idx]
        scales = feature_scales([compute_features(s, cfg.lattice, cfg.features)
                                 for s in (pair.scene(i) for i in range(pair.n_scenes))])
        scenes += [(s, scales) for s in sc]
    print(f'scenes: {len(scenes)} from {len(bag_dirs)} pairs '
          f'({", ".join(d.name for d in bag_dirs)}); lattice {cfg.lattice.n_ego} ego x '
          f'{cfg.lattice.n_obj} object x {cfg.lattice.n_next} next, '
          f'{cfg.game.md_bins.n} x {cfg.game.thwf_bins.n} bins, {cfg.lattice.n_t} samples')
    return scenes


def time_full_cycle(scenes: list[tuple[Any, Any]], cfg: CoreConfig, w: Any) -> list[Any]:
    """Print the full planning cycle's times (after a warm-up of 3 scenes); the prepared
    scenes, for the timings that follow."""
    for s, scales in scenes[:3]:
        plan_prepared(prepare_scene(s, cfg, scales), w, cfg.game)
    full, feat_t, preps = [], [], []
    for s, scales in scenes:
        t0 = time.perf_counter()
        prep = prepare_scene(s, cfg, scales)
        plan_prepared(prep, w, cfg.game, observed_obj=prep.features.human_obj)
        full.append(time.perf_counter() - t0)
        feat_t.append(prep.features_s)
        preps.append(prep)
    print('\nfull planning cycle (features + game + beliefs + planes), 1 thread:')
    print('  ' + stats_ms(full) + '   target <= 100 ms median')
    print('  of which features + tensors: ' + stats_ms(feat_t))
    return preps


def time_game(preps: list[Any], cfg: CoreConfig, w: Any, repeat: int) -> None:
    """Print the game alone with the features cached (1 and the default threads), play +
    summarise, and forward + backward (what one calibration step costs per scene)."""
    def game_times(threads: int) -> tuple[list[float], list[float]]:
        torch.set_num_threads(threads)
        g, gs = [], []
        with torch.inference_mode():
            for p in preps:
                g += timed(lambda p=p: play(p.tensors, w, cfg.game), repeat)
                gs += timed(lambda p=p: summarise(p, play(p.tensors, w, cfg.game), w, cfg.game),
                            1)
        return g, gs

    g1, gs1 = game_times(1)
    print('\nweight-dependent game alone, features cached (play, inference mode):')
    print('  1 thread:  ' + stats_ms(g1) + '   target <= 10 ms median')
    print('  play + beliefs + planes (summarise), 1 thread: ' + stats_ms(gs1))
    n_default = max(2, torch.get_num_interop_threads())
    g2, _ = game_times(n_default)
    print(f'  {n_default} threads: ' + stats_ms(g2))
    torch.set_num_threads(1)
    fb = []
    for p in preps[: min(len(preps), 60)]:
        wt = type(w)(*(x.clone().requires_grad_(True) for x in (w.theta_e, w.theta_o,
                                                                 w.theta_sc)))

        def step(p=p, wt=wt):
            r = play(p.tensors, wt, cfg.game)
            loss = -(r.log_p_ego[0] + r.log_p_obj_given_ego[0, 0])
            loss.backward()
        fb += timed(step, 2)
    print('  forward + backward (autograd, calibration step per scene), 1 thread: ' +
          stats_ms(fb))


def time_oracle(preps: list[Any], cfg: CoreConfig, w: Any, n: int, repeat: int) -> None:
    """Print the naive loop oracle (test/oracle.py) on `n` scenes beside play() on the same."""
    from oracle import oracle_play
    gc = cfg.game
    o_t, v_t = [], []
    for p in preps[:n]:
        t0 = time.perf_counter()
        oracle_play(p.features, p.scales, w.theta_e.numpy(), w.theta_o.numpy(),
                    w.theta_sc.numpy(), gc.md_centers, gc.thwf_centers, gc.p0_md, gc.p0_thwf)
        o_t.append(time.perf_counter() - t0)
        with torch.inference_mode():
            v_t += timed(lambda p=p: play(p.tensors, w, gc), repeat)
    o_med, v_med = statistics.median(o_t), statistics.median(v_t)
    print(f'\nnaive oracle (test/oracle.py) on {len(o_t)} scenes: median {o_med * 1e3:.0f} ms; '
          f'vectorised play on the same scenes: median {v_med * 1e3:.2f} ms; '
          f'speed-up x{o_med / v_med:.0f}')


def report_memory(preps: list[Any], bag_dir: Path, rss0: float, rss1: float) -> None:
    """Print the peak memory of a fresh process (--memory-probe) and the cache per scene."""
    probe = subprocess.run([sys.executable, __file__, '--memory-probe', str(bag_dir)],
                           capture_output=True, text=True, check=True).stdout.strip()
    print(f'\npeak memory: {probe}')
    t = preps[0].tensors
    n_t = sum(getattr(t, f).numel() * 8 for f in ('f_e0', 'f_e', 'f_o', 'neg_thw_lead',
                                                   'neg_thw_delta', 'next_front', 'next_rear',
                                                   'next_md', 'c_ex', 'c_li'))
    f = preps[0].features
    n_f = sum(v.nbytes for v in vars(f).values() if isinstance(v, np.ndarray)) + sum(
        v.nbytes for tr in (f.ego, f.obj) for v in vars(tr).values() if isinstance(v, np.ndarray))
    print(f'  cache per scene: SceneFeatures {n_f / 2**20:.2f} MiB + SceneTensors '
          f'{n_t / 2**20:.2f} MiB; this process (all {len(preps)} scenes cached): max RSS '
          f'{rss_mib():.0f} MiB ({rss0:.0f} MiB before the timed loops, +{rss1 - rss0:.0f} MiB)')


def profile_cycle(p0: Any, cfg: CoreConfig, w: Any) -> None:
    """Print where play()'s time goes (torch profiler, the dispatch floor) and a cProfile of
    the full cycle, on one prepared scene."""
    from torch.profiler import ProfilerActivity, profile
    with torch.inference_mode(), profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(20):
            play(p0.tensors, w, cfg.game)
    events = prof.key_averages()
    n_ops = sum(e.count for e in events if e.key.startswith('aten::')) / 20
    print('\nwhere the time of play() goes (torch profiler, 20 calls, top ops by self CPU):')
    print(events.table(sort_by='self_cpu_time_total', row_limit=12))
    a = torch.zeros(4, dtype=torch.float64)
    with torch.inference_mode():
        op_t = statistics.median(timed(lambda: a + a, 2000))
    print(f'dispatch floor: ~{n_ops:.0f} aten ops per play() (incl. views) x {op_t * 1e6:.1f} us '
          f'per trivial op = {n_ops * op_t * 1e3:.2f} ms; the rest is arithmetic on the '
          f'(35, 6, 33, 31) virtual-feature tensor and the (35, 6, 4, 33) level-1 tensors.')
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(5):
        prep = prepare_scene(p0.scene, cfg, p0.scales)
        plan_prepared(prep, w, cfg.game)
    pr.disable()
    buf = io.StringIO()
    pstats.Stats(pr, stream=buf).sort_stats('cumulative').print_stats(18)
    print('full cycle, cProfile (5 cycles, by cumulative time):')
    print('\n'.join(line for line in buf.getvalue().splitlines()[6:] if line.strip()))

if __name__ == '__main__':
    raise SystemExit(main())
