"""Closed-loop speed (core/sim.py): one step (beliefs + plan + simulate) against one planning
cycle, and a whole episode against real time, on one core (torch 1 thread).

    .venv/bin/python bench/bench_closed_loop.py [--bag bags/S001] [--duration 15] [--object idm]
    .venv/bin/python bench/bench_closed_loop.py --baseline bec3369 [--repeats 3]
    .venv/bin/python bench/bench_closed_loop.py --no-sumo   # without the SUMO world's figures
    .venv/bin/python bench/bench_closed_loop.py --stages    # the belief update, part by part
    .venv/bin/python bench/bench_closed_loop.py --batch-sizes 1 8 32 128 --duration 5
        # aggregate simulated seconds per wall second of core/batch_sim.py, one core and 2
        # workers, beside the serial path (Episode.run), interleaved rounds in one run

Targets (issues "Closed loop", 22): step <= 1.2 x planning cycle; a 15 s episode >= 10x faster
than real time; the belief update <= 2 ms per frame. The planning cycle is what the planner node
does per frame: core.plan prepare_scene + plan_prepared on the online scene, without and with
the safety gate (the planner node's default, which the closed loop's step runs). Prints medians and
the load average (the machine may be shared). With --baseline REV the code of git revision REV
runs beside today's, interleaved (bench/beside.py), and the ratios are printed.
SUMO world (skipped without libsumo): one world step with 40 vehicles (SUMO drives 39,
the ego placed by moveToXY) <= 2 ms, and the same 15 s episode in the SUMO world (object and
traffic SUMO's) >= 5x real time, beside the pure world's.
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
    cycle, gated = [], []
    # a revision before the safety gate (no CoreConfig.safety) has no gated cycle: its step
    # runs the cycle without it, which then stands for both
    safety = getattr(model.core, 'safety', None)
    for s in ep.steps[:-1:3]:   # the planner node's cycle on the same scenes
        sc = ep.scene(s)
        for gate, xs in ((False, cycle), (True, gated)):
            t0, c0 = time.perf_counter(), time.process_time()
            with torch.inference_mode():
                prep = prepare_scene(sc, model.core, model.scales)
                if gate and safety is not None:
                    plan_prepared(prep, model.weights, model.core.game, None, 3, safety)
                else:
                    plan_prepared(prep, model.weights, model.core.game)
            xs.append((time.perf_counter() - t0, time.process_time() - c0))
    out: dict[str, float] = {}
    for name, xs in (('cycle', cycle), ('cycle_gated', gated), ('plan_simulate', plan_sim),
                     ('beliefs', beliefs), ('step', step)):
        out[name + '_s'] = statistics.median(x[0] for x in xs) if xs else float('nan')
        out[name + '_cpu_s'] = statistics.median(x[1] for x in xs) if xs else float('nan')
    out['step_over_cycle'] = out['step_s'] / out['cycle_s']
    out['step_over_cycle_cpu'] = out['step_cpu_s'] / out['cycle_cpu_s']
    out['step_over_gated'] = out['step_s'] / out['cycle_gated_s']
    out['step_over_gated_cpu'] = out['step_cpu_s'] / out['cycle_gated_cpu_s']
    out['realtime_x'] = ep.current.t_s / wall
    out['realtime_cpu_x'] = ep.current.t_s / cpu
    out['steps'] = float(len(step))
    return out


def stages(bag: str, duration: float, obj: str) -> None:
    """The closed loop's belief update part by part (today's tree, private functions): on the
    observed windows of one episode, each with the lattices of its first instant's planning
    cycle (as Episode.update_beliefs hands them over), the min of 5 calls per window, medians
    over the windows, CPU ms."""
    beside.one_core()
    import numpy as np
    import torch

    from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
    from comm_planner.core import features as F
    from comm_planner.core import game as G
    from comm_planner.core.plan import forget, observed_beliefs
    from comm_planner.core.sim import Episode, SimConfig, custom_priors
    model, _ = load_sim_model(None)
    m = model
    lc, fc = m.core.lattice, m.core.features
    thwf = -2.5 if obj == 'level1' else None
    ep = Episode(load_episode_input(bag), model,
                 SimConfig(object_model=obj, duration_s=duration, true_thwf=thwf))
    wins = []
    while not ep.done:
        lat = ep._lattices.get(ep.k - ep.n_t + 1)
        if lat is not None:
            wins.append((ep.observed_scene(), lat, ep.prior_md.copy(), ep.prior_thwf.copy()))
        ep.update_beliefs()
        p, res = ep.plan()
        ep.advance(p.chosen, res)

    def best(fn) -> float:   # type: ignore[no-untyped-def]
        b = float('inf')
        for _ in range(5):
            c0 = time.process_time()
            fn()
            b = min(b, time.process_time() - c0)
        return b

    sv = G.scales_vector(m.scales)

    def parts(sc, lat, pm, pt):   # type: ignore[no-untyped-def]
        """name -> the call, for one window."""
        gcfg = custom_priors(m.core, pm, pt)
        obs = F.observed_features(sc, lc, fc, lat)
        ego, obj_l = lat
        lt, lo = F._leader(sc.lead_target, fc), F._leader(sc.lead_origin, fc)
        ev, w = F._ego_agent(ego, sc)
        rows = np.array([obs.human_ego])
        x_u, v_u, y_end = F._next_lc_rows(ego, sc, lc)
        g = F._long_groups(ego, accel=True)
        nxt = (x_u[g[1][rows]], v_u[g[1][rows]], y_end[rows])
        row = F._rows(ego, rows)
        t_row = G.to_tensors(obs.row, sv, 'dataset', fc.thw_cap_s, gcfg)
        f_e0 = torch.as_tensor(obs.f_ego_l0 / sv, dtype=torch.float64)
        return {
            'observed_beliefs (the update, Episode aside)': lambda: observed_beliefs(
                sc, m.weights, m.core, m.scales, gcfg, lat),
            '  observed_features': lambda: F.observed_features(sc, lc, fc, lat),
            '    level-0 features, all ego candidates': lambda: F._level0_features(
                ev, w, F._kinematic_features(ego), sc, lc, lt, lo, F._lane_end(sc, fc), fc,
                g),
            '    the matched candidate against the object': lambda: F._features(
                sc, lc, fc, row, obj_l, obs.f_ego_l0[rows], nxt),
            '  to_tensors (the matched row)': lambda: G.to_tensors(
                obs.row, sv, 'dataset', fc.thw_cap_s, gcfg),
            '  observed_posteriors (steps 1-4 of the game)': lambda: G.observed_posteriors(
                t_row, f_e0, obs.human_ego, 0, obs.human_obj, m.weights, gcfg),
            "the window's scene (Episode.observed_scene)": ep.observed_scene,
            'the priors (custom_priors)': lambda: custom_priors(m.core, pm, pt),
            'the recursive carry-over (forget x 2)': lambda: (
                forget(pm, ep.p0_md, 0.1), forget(pt, ep.p0_thwf, 0.1)),
        }

    acc: dict[str, list[float]] = {}
    with torch.inference_mode():
        for win in wins:
            for name, fn in parts(*win).items():
                acc.setdefault(name, []).append(best(fn))
    print(f'belief update of the closed loop, {len(wins)} observed windows of a '
          f'{duration:g}-s episode, one core, min of 5 calls per window, medians; load average '
          f'{os.getloadavg()[0]:.1f}')
    for name, v in acc.items():
        print(f'  {name:52s} {1e3 * statistics.median(v):7.3f} ms CPU')


BATCH_BAGS = ('S001', 'S002', 'S008', 'S019', 'S022', 'S023')


def batch_specs(n: int, duration: float, first: int = 0) -> list[tuple[str, dict]]:
    """n mixed episodes: the shipped pairs x (idm, log, level1 at each theta_THWF bin centre),
    seeds counting up (the mix of `comm-planner simulate` runs)."""
    objs = [('idm', None), ('log', None), ('level1', -3.5), ('level1', -2.5), ('level1', -1.5),
            ('level1', -0.5)]
    out = []
    for j in range(first, first + n):
        obj, thwf = objs[j % len(objs)]
        out.append((BATCH_BAGS[(j // len(objs)) % len(BATCH_BAGS)],
                    dict(object_model=obj, true_thwf=thwf, duration_s=duration, seed=j)))
    return out


def batch_run(args: tuple[int, float, int, int]) -> tuple[float, float, float]:
    """(simulated s, wall s, CPU s) of n episodes (batch_specs, from `first`) run in batches of
    `batch` (0: the serial path, Episode.run one by one)."""
    n, duration, batch, first = args
    import torch

    from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
    from comm_planner.core.batch_sim import run_batch
    from comm_planner.core.sim import Episode, SimConfig
    torch.set_num_threads(1)
    model = load_sim_model(None)[0]
    specs = batch_specs(n, duration, first)
    inputs = {b: load_episode_input(REPO / 'bags' / b) for b in {b for b, _ in specs}}
    eps = [Episode(inputs[b], model, SimConfig(**kw)) for b, kw in specs]
    t0, c0 = time.perf_counter(), time.process_time()
    if batch == 0:
        for ep in eps:
            ep.run()
    else:
        for k in range(0, len(eps), batch):
            res = run_batch(eps[k:k + batch])
            assert not any(res.errors), res.errors
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return sum(ep.steps[-1].t_s for ep in eps), wall, cpu


def batch_throughput(sizes: list[int], duration: float, min_episodes: int, rounds: int) -> None:
    """Aggregate simulated seconds per wall second: each batch size B on one core (max(B,
    min_episodes) episodes in batches of B) and on 2 workers (as many again in the second), the
    serial path (Episode.run, min_episodes episodes) beside them; `rounds` interleaved rounds,
    medians printed at the end (per CPU second in brackets)."""
    import multiprocessing as mp
    ctx = mp.get_context('fork')
    configs = [('serial', 0)] + [(f'batch {b}', b) for b in sizes]
    got: dict[tuple[str, int], list[tuple[float, float]]] = {}
    print(f'batched closed loop: {duration:g}-s episodes, mixed pairs and objects, load average '
          f'{os.getloadavg()[0]:.1f} (2 cores shared); aggregate simulated s per wall s '
          '(per CPU s)', flush=True)
    for r in range(rounds):
        for workers in (1, 2):
            for label, b in configs:
                n = max(b, min_episodes)
                jobs = [(n, duration, b, k * n) for k in range(workers)]
                t0 = time.perf_counter()
                if workers == 1:
                    parts = [batch_run(jobs[0])]
                else:
                    with ctx.Pool(2) as pool:
                        parts = pool.map(batch_run, jobs)
                wall = time.perf_counter() - t0
                sim, cpu = sum(p[0] for p in parts), sum(p[2] for p in parts)
                got.setdefault((label, workers), []).append((sim / wall, sim / cpu))
                print(f'  round {r + 1}, {workers} worker(s), {label:10s} {workers * n:4d} '
                      f'episodes: {sim / wall:6.1f}x ({sim / cpu:5.1f}x), load '
                      f'{os.getloadavg()[0]:.1f}', flush=True)
    print(f'medians over {rounds} rounds: aggregate simulated s per wall s (per CPU s)')
    print(f'  {"":12s} {"1 core":>16s} {"2 workers":>16s}')
    for label, _ in configs:
        cells = []
        for workers in (1, 2):
            v = got[(label, workers)]
            cells.append(f'{statistics.median(x for x, _ in v):6.1f}x '
                         f'({statistics.median(y for _, y in v):5.1f}x)')
        print(f'  {label:12s} {cells[0]:>16s} {cells[1]:>16s}')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--bag', default=str(REPO / 'bags' / 'S001'))
    ap.add_argument('--duration', type=float, default=15.0)
    ap.add_argument('--object', default='idm', choices=('log', 'idm', 'level1'))
    ap.add_argument('--baseline', metavar='REV', default=None,
                    help='also run the code of git revision REV, interleaved, and print ratios')
    ap.add_argument('--repeats', type=int, default=3, help='runs per tree with --baseline')
    ap.add_argument('--worker', action='store_true', help=argparse.SUPPRESS)
    ap.add_argument('--no-sumo', action='store_true', help='skip the SUMO world figures')
    ap.add_argument('--stages', action='store_true',
                    help="the belief update part by part (today's tree only)")
    ap.add_argument('--batch-sizes', type=int, nargs='+', default=None, metavar='N',
                    help='the batched closed loop (core/batch_sim.py) at these batch sizes, '
                         'one core and 2 workers, beside the serial path')
    ap.add_argument('--min-episodes', type=int, default=16,
                    help='--batch-sizes: episodes per measurement at least (16; the serial '
                         "path's count)")
    ap.add_argument('--rounds', type=int, default=2,
                    help='--batch-sizes: interleaved rounds (2), medians printed')
    args = ap.parse_args()
    if args.batch_sizes:
        beside.tree_root()
        batch_throughput(args.batch_sizes, args.duration, args.min_episodes, args.rounds)
        return 0
    if args.stages:
        beside.tree_root()
        stages(args.bag, args.duration, args.object)
        return 0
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
            ('cycle_gated', "planning cycle with the safety gate (the node's)", ''),
            ('plan_simulate', 'step plan + simulate', ''),
            ('beliefs', 'step beliefs (full observed window)', '   target <= 2 ms'),
            ('step', 'full step (beliefs + plan + simulate)', '')):
        print(f'  {label:48s} {1e3 * f[name + "_s"]:7.2f} / {1e3 * f[name + "_cpu_s"]:7.2f} ms'
              f'{target}')
    print(f'  full step / cycle: {f["step_over_cycle"]:.2f} (CPU {f["step_over_cycle_cpu"]:.2f}; '
          'target <= 1.2); / the gated cycle: '
          f'{f["step_over_gated"]:.2f} (CPU {f["step_over_gated_cpu"]:.2f})')
    print(f'  episode: {args.duration:g} s simulated at {f["realtime_x"]:.1f}x real time wall, '
          f'{f["realtime_cpu_x"]:.1f}x per CPU second (target >= 10x)')
    if not args.no_sumo:
        sumo_figures(args.bag, args.duration, f['realtime_x'])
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


def sumo_figures(bag: str, duration: float, pure_rt: float) -> None:
    """SUMO world: a world step with 40 vehicles, the world's share of an episode, and the
    episode against real time, beside the pure world's."""
    import numpy as np
    try:
        from comm_planner.closed_loop.sumo_world import SumoWorld, check_available
        check_available()
    except Exception as exc:   # noqa: BLE001 - report and go on
        print(f'SUMO world: skipped ({exc})')
        return
    from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
    from comm_planner.core.sim import Episode, PureWorld, SimConfig
    model, _ = load_sim_model(None)
    inp = load_episode_input(bag)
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
    t0, c0 = time.perf_counter(), time.process_time()
    timed = _Timed(SumoWorld())
    ep = Episode(inp, model, SimConfig(object_model='sumo', duration_s=duration), world=timed)
    t_reset = time.perf_counter() - t0
    ep.run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sim_s = ep.current.t_s
    pure = _Timed(PureWorld())
    Episode(inp, model, SimConfig(object_model='idm', duration_s=duration), world=pure).run()
    print(f'  world step inside the episode ({inp.pair_id}): SUMO median '
          f'{1e3 * statistics.median(timed.times):.2f} ms, pure (idm object) '
          f'{1e3 * statistics.median(pure.times):.3f} ms')
    print(f'  episode ({inp.pair_id}, object sumo): {sim_s:.1f} s simulated in {wall:.2f} s wall '
          f'= {sim_s / wall:.1f}x real time, {sim_s / cpu:.1f}x per CPU second of this process '
          f'(target >= 5x; netconvert + start '
          f'{t_reset:.2f} s of it); pure world above: {pure_rt:.1f}x')



if __name__ == '__main__':
    raise SystemExit(main())
