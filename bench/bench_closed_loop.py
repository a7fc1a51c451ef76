"""Closed-loop speed (core/sim.py): one step (beliefs + plan + simulate) against one planning
cycle, and a whole episode against real time, on one core (torch 1 thread).

    .venv/bin/python bench/bench_closed_loop.py [--bag bags/S001] [--duration 15] [--object idm]
        [--no-sumo]

Targets (issue "Closed loop"): step <= planning cycle + 20 %; a 15 s episode >= 10x faster than
real time. SUMO world (issue 20; skipped without libsumo): one world step with 40 vehicles
(SUMO drives 39, the ego placed by moveToXY) <= 2 ms, and the same 15 s episode in the SUMO
world (object and traffic SUMO's) >= 5x real time, beside the pure world's.
The planning cycle is what the planner node does per frame: core.plan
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
    ap.add_argument('--no-sumo', action='store_true', help='skip the SUMO world figures')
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
    if not args.no_sumo:
        sumo_figures(inp, model, args.duration, wall, sim_s)
    return 0


class _Timed:
    """A world whose step() calls are timed (the world's share of an episode)."""

    def __init__(self, world) -> None:   # type: ignore[no-untyped-def]
        self.w, self.times = world, []
        self.name, self.object_models = world.name, world.object_models

    def reset(self, ep):   # type: ignore[no-untyped-def]
        return self.w.reset(ep)

    def step(self, ep, ego, obj):   # type: ignore[no-untyped-def]
        t0 = time.perf_counter()
        out = self.w.step(ep, ego, obj)
        self.times.append(time.perf_counter() - t0)
        return out

    def close(self):   # type: ignore[no-untyped-def]
        return self.w.close()

    def reacts(self, name):   # type: ignore[no-untyped-def]
        return self.w.reacts(name)


def _traffic(inp, n_others: int):   # type: ignore[no-untyped-def]
    """The input with n_others further vehicles on four lanes around the pair, 25 m apart."""
    import dataclasses

    import numpy as np
    r = inp.road
    w = r.lane_width_m
    side = 1.0 if r.target_center_y_m > r.origin_center_y_m else -1.0
    lanes = [r.target_center_y_m + side * w, r.target_center_y_m, r.origin_center_y_m,
             r.origin_center_y_m - side * w]
    n = len(inp.obj)
    o = np.zeros((n, n_others, 8))
    for j in range(n_others):
        lane = lanes[j % 4]
        x0 = inp.ego.x_m - 250.0 + 25.0 * (j // 4) + 6.0 * (j % 4)
        o[:, j, :3] = (x0, lane, inp.ego.vx_mps)
        o[:, j, 0] += inp.ego.vx_mps * 0.1 * np.arange(n)
    o[:, :, 6], o[:, :, 7] = 4.5, 1.8
    return dataclasses.replace(inp, others_ids=np.arange(1000, 1000 + n_others), others=o,
                               others_valid=np.ones((n, n_others), bool))


def sumo_figures(inp, model, duration: float, pure_wall: float,  # type: ignore[no-untyped-def]
                 pure_sim: float) -> None:
    import statistics

    import numpy as np
    try:
        from comm_planner.closed_loop.sumo_world import SumoWorld, check_available
        check_available()
    except Exception as exc:   # noqa: BLE001 - report and go on
        print(f'SUMO world: skipped ({exc})')
        return
    from comm_planner.core.sim import Episode, PureWorld, SimConfig
    # one world step, 40 vehicles: ego + object + 38 others, SUMO drives all but the ego;
    # wall and CPU time (process_time: what this process computed, less the machine's load)
    from comm_planner.closed_loop.sumo_world import SumoSettings
    print(f'SUMO world, load average {os.getloadavg()[0]:.1f}')
    for lc in ('SL2015', 'LC2013'):
        ep = Episode(_traffic(inp, 38), model,
                     SimConfig(object_model='sumo', duration_s=duration),
                     world=SumoWorld(SumoSettings(lane_change_model=lc)))
        n_veh = 2 + len(ep.current.others_ids) + (ep.current.lead_target is not None) + \
            (ep.current.lead_origin is not None)
        wall_t, cpu_t = [], []
        ego = ep.ego.copy()
        for _ in range(min(ep.n_steps, 150)):
            ego = ego + np.array([ego[2] * ep.dt, 0, 0, 0, 0, 0])
            t0, c0 = time.perf_counter(), time.process_time()
            ws = ep.world.step(ep, ego, None)
            wall_t.append(time.perf_counter() - t0)
            cpu_t.append(time.process_time() - c0)
            ep.k += 1
            ep.ego = ego
            ep.obj = ws.obj
        ep.close()
        print(f'  world step with {n_veh} vehicles (SUMO drives {n_veh - 1}, {lc}): wall median '
              f'{1e3 * statistics.median(wall_t):.2f} ms (mean '
              f'{1e3 * statistics.mean(wall_t):.2f}), CPU mean '
              f'{1e3 * statistics.mean(cpu_t):.2f} ms (target <= 2 ms)')
    # the episode: planner in the loop, SUMO's object and traffic
    t0 = time.perf_counter()
    timed = _Timed(SumoWorld())
    ep = Episode(inp, model, SimConfig(object_model='sumo', duration_s=duration), world=timed)
    t_reset = time.perf_counter() - t0
    ep.run()
    wall = time.perf_counter() - t0
    sim_s = ep.current.t_s
    pure = _Timed(PureWorld())
    Episode(inp, model, SimConfig(object_model='idm', duration_s=duration), world=pure).run()
    print(f'  world step inside the episode ({inp.pair_id}): SUMO median '
          f'{1e3 * statistics.median(timed.times):.2f} ms, pure (idm object) '
          f'{1e3 * statistics.median(pure.times):.3f} ms')
    print(f'  episode ({inp.pair_id}, object sumo): {sim_s:.1f} s simulated in {wall:.2f} s wall '
          f'= {sim_s / wall:.1f}x real time (target >= 5x; netconvert + start '
          f'{t_reset:.2f} s of it); pure world above: {pure_sim / pure_wall:.1f}x')


if __name__ == '__main__':
    raise SystemExit(main())
