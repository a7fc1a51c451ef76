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
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import psutil

if TYPE_CHECKING:
    from nodes_support import Probe

    from comm_planner.nodes.runner import ProcessGroup

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'test'))
NODES = ('belief_updater', 'planner', 'comm_monitor')
BASE_AGE_S = 0.35   # [s] max_input_age_s at 1x; a timed replay at rate r uses r times this
# one pass over the bag: wall [s], frames with a valid plan, with valid planes, latencies [s]
Pass = tuple[float, int, int, list[float]]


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


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--bag', default=str(REPO / 'bags' / 'S001'))
    ap.add_argument('--weights', default=None, help='weights file (default: the shipped one, '
                    'else the core defaults with scales from the bag)')
    ap.add_argument('--rates', type=float, nargs='*', default=[1.5, 2.0, 3.0, 4.0, 6.0, 8.0])
    return ap.parse_args()


def inputs(args: argparse.Namespace) -> tuple[Path, Path, int]:
    """The bag, the weights file (the core defaults written to /tmp when there is no shipped
    one) and the bag's frame count; prints them with the machine's CPUs and load."""
    from nodes_support import write_weights

    from comm_planner.io.model import default_weights_path
    from comm_planner.nodes.perception_replay import read_frames

    bag = Path(args.bag)
    weights = Path(args.weights) if args.weights else default_weights_path()
    if not weights.is_file():
        weights = write_weights(Path('/tmp') / f'bench_suite_weights_{os.getpid()}.yaml', bag)
    n_frames = len(read_frames(bag).raw)
    print(f'bench_suite: bag {bag} ({n_frames} frames), weights {weights}, '
          f'ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}, {psutil.cpu_count()} CPUs, '
          f'load {os.getloadavg()[0]:.2f}')
    return bag, weights, n_frames


@dataclass
class Arrivals:
    """What the probe received during the current replay, by frame stamp [ns]."""
    t_state: dict[int, float] = field(default_factory=dict)    # [s] first scene state arrival
    t_planes: dict[int, float] = field(default_factory=dict)   # [s] first plane value arrival
    ok_planes: set[int] = field(default_factory=set)   # frames with a valid plane value
    ok_plan: set[int] = field(default_factory=set)     # frames with a valid Decision
    # invalid Decisions, counted by the first field of their status
    reasons: dict[str, int] = field(default_factory=dict)

    def clear(self) -> None:
        """Forget everything, for the next replay."""
        for d in (self.t_state, self.t_planes):
            d.clear()
        self.ok_plan.clear()
        self.ok_planes.clear()
        self.reasons.clear()

    def valid_counts(self) -> tuple[int, int]:
        """Frames that arrived and got a valid plan; frames that arrived and got valid planes."""
        seen = set(self.t_state)
        return len(self.ok_plan & seen), len(self.ok_planes & seen)


def subscribe(probe: Probe) -> Arrivals:
    """The probe's subscriptions to scene states, planes and decisions, filling one Arrivals."""
    from comm_planner_msgs.msg import CommPlanes, Decision, SceneState

    from comm_planner.nodes.common import STREAM_QOS, stamp_ns

    arr = Arrivals()

    def on_state(m: Any) -> None:
        arr.t_state.setdefault(stamp_ns(m.header.stamp), time.monotonic())

    def on_planes(m: Any) -> None:
        t = stamp_ns(m.header.stamp)
        arr.t_planes.setdefault(t, time.monotonic())
        if m.valid:
            arr.ok_planes.add(t)

    def on_decision(m: Any) -> None:
        if m.valid:
            arr.ok_plan.add(stamp_ns(m.header.stamp))
        else:
            key = m.status.split(':')[0]
            arr.reasons[key] = arr.reasons.get(key, 0) + 1

    probe.node.create_subscription(SceneState, 'scene_state', on_state, STREAM_QOS)
    probe.node.create_subscription(CommPlanes, 'comm_planes', on_planes, STREAM_QOS)
    probe.node.create_subscription(Decision, 'decision', on_decision, STREAM_QOS)
    return arr


def start_nodes(probe: Probe, weights: Path) -> tuple[ProcessGroup, dict[str, Any]]:
    """belief_updater, planner and comm_monitor as processes, waited for until the probe sees
    their endpoints and the parameter services of belief_updater and planner. Returns the group
    and the probe's set_parameters clients, by node."""
    from rcl_interfaces.srv import SetParameters

    from comm_planner.nodes.runner import ProcessGroup, node_command
    from comm_planner.nodes.suite import node_params_files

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
    return group, clients


@dataclass
class Rig:
    """The probe, what it received, the node processes under test and the bag they replay."""
    probe: Probe
    group: ProcessGroup
    clients: dict[str, Any]   # set_parameters clients of belief_updater and planner
    arr: Arrivals
    bag: Path

    def set_age(self, age_s: float) -> None:
        """max_input_age_s of belief_updater and planner, through their parameter services."""
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        for c in self.clients.values():
            req = SetParameters.Request(parameters=[Parameter(
                name='max_input_age_s', value=ParameterValue(
                    type=ParameterType.PARAMETER_DOUBLE, double_value=float(age_s)))])
            fut = c.call_async(req)
            self.probe.spin_until(fut.done, 30.0, 'set_parameters')
            assert fut.result().results[0].successful, fut.result().results[0].reason

    def replay(self, rate: float, as_fast: bool = False) -> Pass:
        """One pass over the bag; (wall s, frames with valid plan, with valid planes, lat)."""
        from comm_planner.nodes.runner import node_command
        from comm_planner.nodes.suite import node_params_files

        arr = self.arr
        arr.clear()
        t0 = time.monotonic()
        self.group.start('perception_replay', node_command(
            'perception_replay', node_params_files('perception_replay', []),
            {'bag': str(self.bag), 'rate': float(rate), 'as_fast_as_planner': as_fast,
             'wait_for_subscribers': 3, 'planner_timeout_s': 5.0}))
        self.probe.spin_until(lambda: not self.group.alive('perception_replay'), 900.0,
                              'end of replay')
        wall = time.monotonic() - t0
        t_end = time.monotonic() + 5.0   # the last frames still flowing through the nodes
        while len(arr.t_planes) < len(arr.t_state) and time.monotonic() < t_end:
            self.probe.spin_for(0.05)
        lat = [arr.t_planes[t] - arr.t_state[t] for t in arr.t_state
               if t in arr.t_planes and t in arr.ok_planes]
        n_plan, n_planes = arr.valid_counts()
        return wall, n_plan, n_planes, lat

    def safe_replay(self, rate: float, as_fast: bool = False) -> Pass:
        """replay(), or when it times out, what arrived until then (wall NaN; latency over
        every frame with planes, valid or not)."""
        try:
            return self.replay(rate, as_fast)
        except AssertionError:
            arr = self.arr
            wall = float('nan')
            lat = [arr.t_planes[t] - arr.t_state[t] for t in arr.t_state if t in arr.t_planes]
            n_plan, n_planes = arr.valid_counts()
            return wall, n_plan, n_planes, lat


def measure_1x(rig: Rig, n_frames: int) -> int:
    """The 1x replay: misses, latency, CPU and peak RSS per node; prints them, returns the
    misses (a frame that never arrived counts as missed)."""
    rig.set_age(BASE_AGE_S)
    sampler = Sampler({name: pid_of(rig.group, name) for name in NODES})
    wall, n_plan, n_planes, lat = rig.safe_replay(1.0)
    usage = sampler.stop()
    seen = len(rig.arr.t_state)
    miss_1x = seen - min(n_plan, n_planes) + (n_frames - seen)
    print(f'\n1x replay: {seen}/{n_frames} frames arrived, {n_plan} valid plans, '
          f'{n_planes} valid plane values; misses: {miss_1x} '
          f'({wall:.1f} s wall, load {os.getloadavg()[0]:.2f})'
          + (f'; no plan: {rig.arr.reasons}' if rig.arr.reasons else ''))
    if lat:
        ms = np.array(lat) * 1e3
        p99 = np.percentile(ms, 99)
        print(f'latency scene_state -> comm_planes: p50 {np.percentile(ms, 50):.1f} ms, '
              f'p90 {np.percentile(ms, 90):.1f} ms, p99 {p99:.1f} ms, max {ms.max():.1f} ms'
              f' (target p99 <= 150 ms: {"met" if p99 <= 150 else "NOT met"})')
    print('per node over the 1x run (CPU % of one core, peak RSS):')
    for name, (cpu, rss) in usage.items():
        print(f'  {name:15s} CPU {cpu:5.1f} %   RSS {rss:6.1f} MiB')
    return miss_1x


def pid_of(group: ProcessGroup, name: str) -> int:
    """The process id of node `name`, which the group has started."""
    proc = group.children[name].proc
    assert proc is not None, f'{name} was not started'
    return proc.pid


def measure_as_fast(rig: Rig) -> None:
    """Throughput of as_fast_as_planner mode (the replay waits for each plan)."""
    wall, n_plan, n_planes, lat = rig.safe_replay(1.0, as_fast=True)
    n = len(rig.arr.t_state)
    fps = n / wall if wall == wall else float('nan')   # NaN wall: the replay timed out
    print(f'\nas_fast_as_planner: {n} frames in {wall:.1f} s = {fps:.1f} frames/s'
          f' (= {fps / 10:.1f}x the 10 Hz log), {n_planes} valid plane values')


def measure_rates(rig: Rig, n_frames: int, rates: list[float], miss_1x: int) -> None:
    """Fastest sustained timed rate: replays at increasing rates, max_input_age_s scaled to the
    rate (it is in sim seconds), until one misses a frame; prints each and the fastest."""
    best = 1.0 if miss_1x == 0 else 0.0
    for rate in sorted(rates):
        rig.set_age(BASE_AGE_S * rate)
        wall, n_plan, n_planes, lat = rig.safe_replay(rate)
        n = len(rig.arr.t_state)
        miss = n - min(n_plan, n_planes)
        p99 = np.percentile(np.array(lat) * 1e3, 99) if lat else float('nan')
        print(f'rate {rate:4.1f}x: {n} frames, misses {miss}, latency p99 {p99:.1f} ms'
              + (f'; no plan: {rig.arr.reasons}' if rig.arr.reasons else ''))
        if miss == 0 and n == n_frames:
            best = rate
        else:
            break
    print('\nfastest sustained replay rate (no frame missed): '
          + (f'{best:g}x' if best else 'none (1x already misses frames)')
          + f' (rates tried: 1, {", ".join(f"{r:g}" for r in sorted(rates))})')


def main() -> int:
    args = parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', '40')

    from nodes_support import Probe

    bag, weights, n_frames = inputs(args)
    probe = Probe(int(os.environ['ROS_DOMAIN_ID']), 'bench_probe')
    arr = subscribe(probe)
    group, clients = start_nodes(probe, weights)
    rig = Rig(probe, group, clients, arr, bag)
    try:
        miss_1x = measure_1x(rig, n_frames)
        measure_as_fast(rig)
        measure_rates(rig, n_frames, args.rates, miss_1x)
    finally:
        group.stop()
        probe.close()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
