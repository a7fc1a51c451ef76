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
    step, beliefs, plan_sim = [], [], []
    t_ep = time.perf_counter()
    while not ep.done:
        t0 = time.perf_counter()
        ep.update_beliefs()
        t1 = time.perf_counter()
        p, res = ep.plan()
        ep.advance(p.chosen, res)
        t2 = time.perf_counter()
        if ep.current.k > model.lattice.n_t:     # a full observed window (the steady state)
            beliefs.append(t1 - t0)
        plan_sim.append(t2 - t1)
        step.append(t2 - t0)
    ep.update_beliefs()
    wall = time.perf_counter() - t_ep
    cycle = []
    for s in ep.steps[:-1:3]:   # the planner node's cycle on the same scenes
        sc = ep.scene(s)
        t0 = time.perf_counter()
        with torch.inference_mode():
            plan_prepared(prepare_scene(sc, model.core, model.scales), model.weights,
                          model.core.game)
        cycle.append(time.perf_counter() - t0)
    med = statistics.median
    return {'cycle_s': med(cycle), 'plan_simulate_s': med(plan_sim),
            'beliefs_s': med(beliefs) if beliefs else float('nan'), 'step_s': med(step),
            'step_over_cycle': med(step) / med(cycle), 'realtime_x': ep.current.t_s / wall,
            'steps': float(len(step))}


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
          f'load average {os.getloadavg()[0]:.1f} (2 cores shared), one core')
    print(f'  planning cycle (prepare_scene + plan_prepared): median {1e3 * f["cycle_s"]:.1f} ms')
    print(f'  step plan + simulate:                          median '
          f'{1e3 * f["plan_simulate_s"]:.1f} ms')
    print(f'  step beliefs (full observed window):           median {1e3 * f["beliefs_s"]:.2f} '
          f'ms (target <= 2 ms)')
    print(f'  full step (beliefs + plan + simulate):         median {1e3 * f["step_s"]:.1f} ms '
          f'= {f["step_over_cycle"]:.2f} x the cycle (target <= 1.2)')
    print(f'  episode: {args.duration:g} s simulated at {f["realtime_x"]:.1f}x real time '
          f'(target >= 10x)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
