"""Benchmark of the node suite: 1x replay misses, end-to-end latency, fastest sustained rate,
CPU and memory per node. Prints its figures.

    .venv/bin/python bench/bench_suite.py [--bag bags/S001] [--weights FILE] [--rates 2 4 8]

The four nodes run as separate processes (as `comm-planner run` starts them), on loopback DDS in
domain $ROS_DOMAIN_ID (default 40). A probe node in this process records the wall time at which
each scene state and each plane value arrives:
  * misses: frames of the 1x replay without a valid plan (Decision) or without valid planes;
  * latency: planes arrival - scene-state arrival for the same stamp (the replay publishes a
    frame at its stamp on the sim clock, so this is stamp -> published planes), p50 / p99 / max;
  * fastest sustained rate: timed replays at increasing rates (max_input_age_s scaled to the
    rate through the nodes' parameter services) until a frame is missed; also the throughput of
    as_fast_as_planner mode;
  * CPU (% of one core, averaged over the 1x run) and peak RSS per node process (psutil).
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'test'))
NODES = ('belief_updater', 'planner', 'comm_monitor')
BASE_AGE_S = 0.35


class Sampler:
    """psutil CPU and RSS of the node processes, sampled in a thread."""

    def __init__(self, pids: dict[str, int], period_s: float = 0.25) -> None:
        self.procs = {n: psutil.Process(p) for n, p in pids.items()}
        self.rss = {n: 0 for n in pids}
        self.cpu0 = {n: sum(p.cpu_times()[:2]) for n, p in self.procs.items()}
        self.t0 = time.monotonic()
        self._stop = threading.Event()
        self.period_s = period_s
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            for n, p in self.procs.items():
                try:
                    self.rss[n] = max(self.rss[n], p.memory_info().rss)
                except psutil.NoSuchProcess:
                    pass

    def stop(self) -> dict[str, tuple[float, float]]:
        self._stop.set()
        self._t.join()
        wall = time.monotonic() - self.t0
        out = {}
        for n, p in self.procs.items():
            try:
                cpu = (sum(p.cpu_times()[:2]) - self.cpu0[n]) / wall * 100.0
            except psutil.NoSuchProcess:
                cpu = float('nan')
            out[n] = (cpu, self.rss[n] / 2**20)
        return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--bag', default=str(REPO / 'bags' / 'S001'))
    ap.add_argument('--weights', default=None, help='weights file (default: the shipped one, '
                    'else the core defaults with scales from the bag)')
    ap.add_argument('--rates', type=float, nargs='*', default=[1.5, 2.0, 3.0, 4.0, 6.0, 8.0])
    args = ap.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', '40')

    from comm_planner_msgs.msg import CommPlanes, Decision, SceneState
    from nodes_support import Probe, write_weights
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    from comm_planner.nodes.suite import node_params_files
    from comm_planner.nodes.common import stamp_ns
    from comm_planner.io.model import default_weights_path
    from comm_planner.nodes.perception_replay import read_frames
    from comm_planner.nodes.runner import ProcessGroup, node_command

    bag = Path(args.bag)
    weights = Path(args.weights) if args.weights else default_weights_path()
    if not weights.is_file():
        weights = write_weights(Path('/tmp') / f'bench_suite_weights_{os.getpid()}.yaml', bag)
    n_frames = len(read_frames(bag).raw)
    print(f'bench_suite: bag {bag} ({n_frames} frames), weights {weights}, '
          f'ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}, {psutil.cpu_count()} CPUs, '
          f'load {os.getloadavg()[0]:.2f}')

    probe = Probe(int(os.environ['ROS_DOMAIN_ID']), 'bench_probe')
    t_state: dict[int, float] = {}
    t_planes: dict[int, float] = {}
    ok_planes: set[int] = set()
    ok_plan: set[int] = set()

    def on_state(m):
        t_state.setdefault(stamp_ns(m.header.stamp), time.monotonic())

    def on_planes(m):
        t = stamp_ns(m.header.stamp)
        t_planes.setdefault(t, time.monotonic())
        if m.valid:
            ok_planes.add(t)

    reasons: dict[str, int] = {}

    def on_decision(m):
        if m.valid:
            ok_plan.add(stamp_ns(m.header.stamp))
        else:
            key = m.status.split(':')[0]
            reasons[key] = reasons.get(key, 0) + 1
    from comm_planner.nodes.common import STREAM_QOS
    probe.node.create_subscription(SceneState, 'scene_state', on_state, STREAM_QOS)
    probe.node.create_subscription(CommPlanes, 'comm_planes', on_planes, STREAM_QOS)
    probe.node.create_subscription(Decision, 'decision', on_decision, STREAM_QOS)
    clients = {n: probe.node.create_client(SetParameters, f'/{n}/set_parameters')
               for n in ('belief_updater', 'planner')}

    group = ProcessGroup(lambda name, line: None)
    common = {'use_sim_time': True, 'weights_path': str(weights)}
    for name in NODES:
        group.start(name, node_command(name, node_params_files(name, []),
                                       {**common} if name != 'comm_monitor'
                                       else {'use_sim_time': True, 'print': False}))
    n = probe.node
    probe.spin_until(lambda: n.count_subscribers('scene_state') >= 3
                     and n.count_subscribers('decision') >= 2
                     and n.count_publishers('comm_planes') >= 1
                     and all(c.service_is_ready() for c in clients.values()), 120.0,
                     'node discovery')

    def set_age(age_s: float) -> None:
        for c in clients.values():
            req = SetParameters.Request(parameters=[Parameter(
                name='max_input_age_s', value=ParameterValue(
                    type=ParameterType.PARAMETER_DOUBLE, double_value=float(age_s)))])
            fut = c.call_async(req)
            probe.spin_until(fut.done, 30.0, 'set_parameters')
            assert fut.result().results[0].successful, fut.result().results[0].reason

    def replay(rate: float, as_fast: bool = False) -> tuple[float, int, int, list[float]]:
        """One pass over the bag; (wall s, frames with valid plan, with valid planes, lat)."""
        for d in (t_state, t_planes):
            d.clear()
        ok_plan.clear()
        ok_planes.clear()
        reasons.clear()
        t0 = time.monotonic()
        group.start('perception_replay', node_command(
            'perception_replay', node_params_files('perception_replay', []),
            {'bag': str(bag), 'rate': float(rate), 'as_fast_as_planner': as_fast,
             'wait_for_subscribers': 3, 'planner_timeout_s': 5.0}))
        probe.spin_until(lambda: not group.alive('perception_replay'), 900.0, 'end of replay')
        wall = time.monotonic() - t0
        t_end = time.monotonic() + 5.0   # the last frames still flowing through the nodes
        while len(t_planes) < len(t_state) and time.monotonic() < t_end:
            probe.spin_for(0.05)
        lat = [t_planes[t] - t_state[t] for t in t_state if t in t_planes and t in ok_planes]
        return wall, len(ok_plan & set(t_state)), len(ok_planes & set(t_state)), lat

    def safe_replay(rate: float, as_fast: bool = False):
        try:
            return replay(rate, as_fast)
        except AssertionError:
            wall = float('nan')
            lat = [t_planes[t] - t_state[t] for t in t_state if t in t_planes]
            return wall, len(ok_plan & set(t_state)), len(ok_planes & set(t_state)), lat

    try:
        # 1x: misses, latency, CPU / memory
        set_age(BASE_AGE_S)
        pids = {name: group.children[name].proc.pid for name in NODES}
        sampler = Sampler(pids)
        wall, n_plan, n_planes, lat = safe_replay(1.0)
        usage = sampler.stop()
        seen = len(t_state)
        miss_1x = seen - min(n_plan, n_planes) + (n_frames - seen)
        print(f'\n1x replay: {seen}/{n_frames} frames arrived, {n_plan} valid plans, '
              f'{n_planes} valid plane values; misses: {miss_1x} '
              f'({wall:.1f} s wall, load {os.getloadavg()[0]:.2f})'
              + (f'; no plan: {reasons}' if reasons else ''))
        if lat:
            ms = np.array(lat) * 1e3
            p99 = np.percentile(ms, 99)
            print(f'latency scene_state -> comm_planes: p50 {np.percentile(ms, 50):.1f} ms, '
                  f'p90 {np.percentile(ms, 90):.1f} ms, p99 {p99:.1f} ms, max {ms.max():.1f} ms'
                  f' (target p99 <= 150 ms: {"met" if p99 <= 150 else "NOT met"})')
        print('per node over the 1x run (CPU % of one core, peak RSS):')
        for name, (cpu, rss) in usage.items():
            print(f'  {name:15s} CPU {cpu:5.1f} %   RSS {rss:6.1f} MiB')

        # throughput of as_fast_as_planner mode
        wall, n_plan, n_planes, lat = safe_replay(1.0, as_fast=True)
        fps = len(t_state) / wall if wall == wall else float('nan')
        print(f'\nas_fast_as_planner: {len(t_state)} frames in {wall:.1f} s = {fps:.1f} frames/s'
              f' (= {fps / 10:.1f}x the 10 Hz log), {n_planes} valid plane values')

        # fastest sustained timed rate: scale max_input_age_s to the rate (sim seconds)
        best = 1.0 if miss_1x == 0 else 0.0
        for rate in sorted(args.rates):
            set_age(BASE_AGE_S * rate)
            wall, n_plan, n_planes, lat = safe_replay(rate)
            miss = len(t_state) - min(n_plan, n_planes)
            p99 = np.percentile(np.array(lat) * 1e3, 99) if lat else float('nan')
            print(f'rate {rate:4.1f}x: {len(t_state)} frames, misses {miss}, '
                  f'latency p99 {p99:.1f} ms' + (f'; no plan: {reasons}' if reasons else ''))
            if miss == 0 and len(t_state) == n_frames:
                best = rate
            else:
                break
        print('\nfastest sustained replay rate (no frame missed): '
              + (f'{best:g}x' if best else 'none (1x already misses frames)')
              + f' (rates tried: 1, {", ".join(f"{r:g}" for r in sorted(args.rates))})')
    finally:
        group.stop()
        probe.close()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
