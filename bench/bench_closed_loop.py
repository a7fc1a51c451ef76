"""Closed-loop speed (core/sim.py): one step (beliefs + plan + simulate) against one planning
cycle, and a whole episode against real time, on one core (torch 1 thread).

    .venv/bin/python bench/bench_closed_loop.py [--bag bags/S001] [--duration 15] [--object idm]

Targets (issue "Closed loop"): step <= planning cycle + 20 %; a 15 s episode >= 10x faster than
real time. The planning cycle is what the planner node does per frame: core.plan
prepare_scene + plan_prepared on the online scene. Prints medians and the load average (the
machine may be shared).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--bag', default=str(REPO / 'bags' / 'S001'))
    ap.add_argument('--duration', type=float, default=15.0)
    ap.add_argument('--object', default='idm', choices=('log', 'idm', 'level1'))
    args = ap.parse_args()
    import torch
    torch.set_num_threads(1)
    from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
    from comm_planner.core.plan import plan_prepared, prepare_scene
    from comm_planner.core.sim import Episode, SimConfig
    model, _ = load_sim_model(None)
    inp = load_episode_input(args.bag)
    cfg = SimConfig(object_model=args.object, duration_s=args.duration,
                    true_thwf=-2.5 if args.object == 'level1' else None)
    Episode(inp, model, SimConfig(object_model=args.object, duration_s=0.3,
                                  true_thwf=cfg.true_thwf)).run()   # warm-up

    ep = Episode(inp, model, cfg)
    cycle, step, beliefs, plan_sim = [], [], [], []
    t_ep = time.perf_counter()
    while not ep.done:
        t0 = time.perf_counter()
        ep.update_beliefs()
        t1 = time.perf_counter()
        p, res = ep.plan()
        ep.advance(p.chosen, res)
        t2 = time.perf_counter()
        beliefs.append(t1 - t0)
        plan_sim.append(t2 - t1)
        step.append(t2 - t0)
    ep.update_beliefs()
    wall = time.perf_counter() - t_ep
    for s in ep.steps[:-1:5]:   # the planner node's cycle on the same scenes
        t0 = time.perf_counter()
        with torch.inference_mode():
            plan_prepared(prepare_scene(ep.scene(s), model.core, model.scales), model.weights,
                          model.core.game)
        cycle.append(time.perf_counter() - t0)
    med = statistics.median
    sim_s = ep.current.t_s
    print(f'closed loop, {inp.pair_id}, object {args.object}, {len(step)} steps, '
          f'load average {os.getloadavg()[0]:.1f} (2 cores shared)')
    print(f'  planning cycle (prepare_scene + plan_prepared): median {1e3 * med(cycle):.1f} ms')
    print(f'  step plan + simulate:                          median {1e3 * med(plan_sim):.1f} '
          f'ms ({med(plan_sim) / med(cycle) - 1:+.0%} vs the cycle; target <= +20 %)')
    print(f'  step beliefs (observed window):                median {1e3 * med(beliefs):.1f} ms')
    print(f'  full step (beliefs + plan + simulate):         median {1e3 * med(step):.1f} ms '
          f'({med(step) / med(cycle) - 1:+.0%} vs the cycle)')
    print(f'  episode: {sim_s:.1f} s simulated in {wall:.2f} s wall = {sim_s / wall:.1f}x real '
          f'time (target >= 10x)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
