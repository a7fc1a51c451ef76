"""Closed-loop speed (core/sim.py): one step (beliefs + plan + simulate) against one planning
cycle, and a whole episode against real time, on one core (torch 1 thread).

    .venv/bin/python bench/bench_closed_loop.py [--bag bags/S001] [--duration 15] [--object idm]
    .venv/bin/python bench/bench_closed_loop.py --baseline bec3369 [--repeats 3]

Targets (issues "Closed loop", 22): step <= 1.2 x planning cycle; a 15 s episode >= 10x faster
than real time; the belief update <= 2 ms per frame. The planning cycle is what the planner node
does per frame: core.plan prepare_scene + plan_prepared on the online scene. Prints medians and
the load average (the machine may be shared). With --baseline REV the code of git revision REV
runs beside today's, interleaved (bench/beside.py), and the ratios are printed.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import beside  # noqa: E402

REPO = beside.REPO


def measure(bag: str, duration: float, obj: str) -> dict[str, float]:
    """Figures of one episode [s] (and `realtime_x`, simulated / wall time)."""
    beside.one_core()
    import torch

    from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
    from comm_planner.core.plan import plan_prepared, prepare_scene
    from comm_planner.core.sim import Episode, SimConfig
    model, _ = load_sim_model(None)
    inp = load_episode_input(bag)
    thwf = -2.5 if obj == 'level1' else None
    cfg = SimConfig(object_model=obj, duration_s=duration, true_thwf=thwf)
    Episode(inp, model, SimConfig(object_model=obj, duration_s=3.5, true_thwf=thwf)).run()
    ep = Episode(inp, model, cfg)
    step, beliefs, plan_sim = [], [], []      # (wall, CPU) [s]
    t_ep, c_ep = time.perf_counter(), time.process_time()
    while not ep.done:
        t0, c0 = time.perf_counter(), time.process_time()
        ep.update_beliefs()
        t1, c1 = time.perf_counter(), time.process_time()
        p, res = ep.plan()
        ep.advance(p.chosen, res)
        t2, c2 = time.perf_counter(), time.process_time()
        if ep.current.k > model.lattice.n_t:     # a full observed window (the steady state)
            beliefs.append((t1 - t0, c1 - c0))
        plan_sim.append((t2 - t1, c2 - c1))
        step.append((t2 - t0, c2 - c0))
    ep.update_beliefs()
    wall, cpu = time.perf_counter() - t_ep, time.process_time() - c_ep
    cycle = []
    for s in ep.steps[:-1:3]:   # the planner node's cycle on the same scenes
        sc = ep.scene(s)
        t0, c0 = time.perf_counter(), time.process_time()
        with torch.inference_mode():
            plan_prepared(prepare_scene(sc, model.core, model.scales), model.weights,
                          model.core.game)
        cycle.append((time.perf_counter() - t0, time.process_time() - c0))
    out: dict[str, float] = {}
    for name, xs in (('cycle', cycle), ('plan_simulate', plan_sim), ('beliefs', beliefs),
                     ('step', step)):
        out[name + '_s'] = statistics.median(x[0] for x in xs) if xs else float('nan')
        out[name + '_cpu_s'] = statistics.median(x[1] for x in xs) if xs else float('nan')
    out['step_over_cycle'] = out['step_s'] / out['cycle_s']
    out['step_over_cycle_cpu'] = out['step_cpu_s'] / out['cycle_cpu_s']
    out['realtime_x'] = ep.current.t_s / wall
    out['realtime_cpu_x'] = ep.current.t_s / cpu
    out['steps'] = float(len(step))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--bag', default=str(REPO / 'bags' / 'S001'))
    ap.add_argument('--duration', type=float, default=15.0)
    ap.add_argument('--object', default='idm', choices=('log', 'idm', 'level1'))
    ap.add_argument('--baseline', metavar='REV', default=None,
                    help='also run the code of git revision REV, interleaved, and print ratios')
    ap.add_argument('--repeats', type=int, default=3, help='runs per tree with --baseline')
    ap.add_argument('--worker', action='store_true', help=argparse.SUPPRESS)
    args = ap.parse_args()
    fwd = ['--bag', str(Path(args.bag).resolve()), '--duration', str(args.duration),
           '--object', args.object]
    if args.baseline:
        print(f'closed loop, {Path(args.bag).name}, object {args.object}, '
              f'{args.duration:g} s episode')
        beside.compare(__file__, args.baseline, fwd, args.repeats)
        return 0
    beside.tree_root()
    f = measure(args.bag, args.duration, args.object)
    if args.worker:
        beside.emit(f)
        return 0
    print(f'closed loop, {Path(args.bag).name}, object {args.object}, {f["steps"]:.0f} steps, '
          f'load average {os.getloadavg()[0]:.1f} (2 cores shared), one core; medians, '
          'wall / CPU')
    for name, label, target in (
            ('cycle', 'planning cycle (prepare_scene + plan_prepared)', ''),
            ('plan_simulate', 'step plan + simulate', ''),
            ('beliefs', 'step beliefs (full observed window)', '   target <= 2 ms'),
            ('step', 'full step (beliefs + plan + simulate)', '')):
        print(f'  {label:48s} {1e3 * f[name + "_s"]:7.2f} / {1e3 * f[name + "_cpu_s"]:7.2f} ms'
              f'{target}')
    print(f'  full step / cycle: {f["step_over_cycle"]:.2f} (CPU {f["step_over_cycle_cpu"]:.2f}; '
          'target <= 1.2)')
    print(f'  episode: {args.duration:g} s simulated at {f["realtime_x"]:.1f}x real time wall, '
          f'{f["realtime_cpu_x"]:.1f}x per CPU second (target >= 10x)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
