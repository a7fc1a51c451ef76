"""Soak: the whole node suite on a looping 1x replay for a long time. Prints its figures.

    .venv/bin/python bench/soak.py [--minutes 30] [--block-minutes 5] [--bag bags]
                                   [--weights FILE] [--json OUT]

perception_replay loops over the bags (default: every shipped pair, one after the other) at the
log's rate; belief_updater, planner and comm_monitor run as separate processes (as `comm-planner
run` starts them) on loopback DDS in domain $ROS_DOMAIN_ID (default 45). A probe node in this
process keeps every scene state and every plane value (KEEP_ALL) and their arrival times:
  * missed cycle: a scene state for which no valid plane value (the end of the pipeline: a
    valid Decision turned into planes) arrived within --miss-after-s (2 s); reasons of invalid
    decisions are counted;
  * latency: planes arrival - scene-state arrival for the same frame, p50 / p99 / max;
  * RSS of every node process (psutil) at the start of the soak (after the first block's warm-up
    minute) and at the end, and per block.
Targets: 0 missed cycles; RSS growth under 10 MiB per node.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import deque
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
NODES = ('belief_updater', 'planner', 'comm_monitor', 'perception_replay')
RSS_GROWTH_TARGET_MIB = 10.0


def rss_mib(procs: dict[str, psutil.Process]) -> dict[str, float]:
    out = {}
    for n, p in procs.items():
        try:
            out[n] = p.memory_info().rss / 2**20
        except psutil.NoSuchProcess:
            out[n] = float('nan')
    return out


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--minutes', type=float, default=30.0, help='soak length (30)')
    ap.add_argument('--block-minutes', type=float, default=5.0, help='report block (5)')
    ap.add_argument('--bag', default=str(REPO / 'bags'), help='bag or folder of bags (bags)')
    ap.add_argument('--weights', default=None, help='weights file (default: the shipped one)')
    ap.add_argument('--miss-after-s', type=float, default=2.0,
                    help='a frame without valid planes after this long is missed (2 s)')
    ap.add_argument('--warmup-s', type=float, default=60.0,
                    help='the start RSS is taken this long after the first frame (60 s)')
    ap.add_argument('--json', default=None, help='also write the figures to this JSON file')
    return ap.parse_args()


@dataclass
class Record:
    """What the probe's subscriptions received and the measuring loop has not yet judged."""
    # (pair, stamp, arrival) of every scene state, in order of arrival
    pending: deque[tuple[str, int, float]] = field(default_factory=deque)
    # valid planes arrival by frame (pair, stamp)
    done: dict[tuple[str, int], float] = field(default_factory=dict)
    # invalid decisions of the open report block, counted by the first field of their status
    reasons: dict[str, int] = field(default_factory=dict)
    # frame -> status of an invalid decision
    invalid: dict[tuple[str, int], str] = field(default_factory=dict)
    n_states: int = 0   # scene states received over the whole soak


def subscribe(probe: Probe) -> tuple[Record, dict[str, Any]]:
    """KEEP_ALL subscriptions of the probe to scene states, planes and decisions, filling one
    Record; also returns the subscriptions, by topic (node discovery asks them for publishers)."""
    from comm_planner_msgs.msg import CommPlanes, Decision, SceneState

    from comm_planner.nodes.common import RECORD_QOS, stamp_ns

    rec = Record()

    def on_state(m: Any) -> None:
        rec.n_states += 1
        rec.pending.append((m.pair_id, stamp_ns(m.header.stamp), time.monotonic()))

    def on_planes(m: Any) -> None:
        if m.valid:
            rec.done[(m.pair_id, stamp_ns(m.header.stamp))] = time.monotonic()

    def on_decision(m: Any) -> None:
        if not m.valid:
            key = m.status.split(':')[0][:60]
            rec.reasons[key] = rec.reasons.get(key, 0) + 1
            rec.invalid[(m.pair_id, stamp_ns(m.header.stamp))] = m.status

    node = probe.node
    subs = {'scene_state': node.create_subscription(SceneState, 'scene_state', on_state,
                                                    RECORD_QOS),
            'comm_planes': node.create_subscription(CommPlanes, 'comm_planes', on_planes,
                                                    RECORD_QOS),
            'decision': node.create_subscription(Decision, 'decision', on_decision,
                                                 RECORD_QOS)}
    return rec, subs


def start_nodes(probe: Probe, subs: dict[str, Any], weights: Path,
                bag: str) -> tuple[ProcessGroup, dict[str, psutil.Process]]:
    """belief_updater, planner and comm_monitor as processes; once the probe sees their
    endpoints, the looping 1x perception_replay. Returns the group and a psutil handle on every
    node process."""
    from comm_planner.nodes.runner import ProcessGroup, node_command
    from comm_planner.nodes.suite import node_params_files

    group = ProcessGroup(lambda name, line: None)
    common = {'use_sim_time': True, 'weights_path': str(weights)}
    for name in NODES[:3]:
        group.start(name, node_command(name, node_params_files(name, []),
                                       common if name != 'comm_monitor'
                                       else {'use_sim_time': True, 'print': False}))
    n = probe.node
    probe.spin_until(lambda: n.count_subscribers('scene_state') >= 2
                     and n.count_subscribers('decision') >= 1
                     and n.count_publishers('comm_planes') >= 1
                     and subs['comm_planes'].get_publisher_count() >= 1
                     and subs['decision'].get_publisher_count() >= 1, 300.0, 'node discovery')
    group.start('perception_replay', node_command(
        'perception_replay', node_params_files('perception_replay', []),
        {'bag': str(Path(bag).resolve()), 'rate': 1.0, 'loop': True,
         'wait_for_subscribers': 3, 'wait_timeout_s': 300.0}))
    return group, {name: psutil.Process(pid_of(group, name)) for name in NODES}


def pid_of(group: ProcessGroup, name: str) -> int:
    """The process id of node `name`, which the group has started."""
    proc = group.children[name].proc
    assert proc is not None, f'{name} was not started'
    return proc.pid


@dataclass
class Tally:
    """The soak's figures: the counts of the open report block, and what the whole run keeps."""
    lat: list[float] = field(default_factory=list)   # [s] latencies of the open block
    missed: int = 0                                  # missed cycles of the open block
    frames: int = 0                                  # frames judged in the open block
    blocks: list[dict[str, Any]] = field(default_factory=list)   # closed blocks' figures
    missed_frames: list[str] = field(default_factory=list)   # which frames were missed, and why
    deaths: dict[str, int] = field(default_factory=dict)     # node -> exit status
    rss_start: dict[str, float] | None = None   # [MiB] per node, after the warm-up


def measure(args: argparse.Namespace, probe: Probe, group: ProcessGroup, rec: Record,
            procs: dict[str, psutil.Process]) -> Tally:
    """The measuring loop, from the first scene state for --minutes: spin the probe, judge the
    frames, take the start RSS after the warm-up, report node deaths, close a block every
    --block-minutes (and at the end)."""
    tally = Tally()
    block_s = args.block_minutes * 60.0
    probe.spin_until(lambda: len(rec.pending) > 0, 300.0, 'the first scene state')
    t_start = time.monotonic()
    t_block = t_start
    t_end = t_start + args.minutes * 60.0
    while True:
        now = time.monotonic()
        probe.executor.spin_once(timeout_sec=0.05)
        settle_frames(rec, tally, now, t_start, args.miss_after_s)
        if tally.rss_start is None and now - t_start >= args.warmup_s:
            tally.rss_start = rss_mib(procs)
        note_deaths(group, tally)
        if now - t_block >= block_s or now >= t_end:
            close_block(rec, tally, procs, t_block - t_start, now - t_start)
            t_block = now
            if now >= t_end:
                break
    return tally


def settle_frames(rec: Record, tally: Tally, now: float, t_start: float,
                  miss_after_s: float) -> None:
    """Judge the pending frames old enough to be judged, oldest first: a frame whose valid
    planes arrived gives a latency; one without them after miss_after_s is a missed cycle,
    printed with the status of its invalid decision if there was one."""
    pending = rec.pending
    while pending and (pending[0][:2] in rec.done or now - pending[0][2] > miss_after_s):
        pair, t_ns, t_arr = pending.popleft()
        tally.frames += 1
        t_pl = rec.done.pop((pair, t_ns), None)
        if t_pl is None:
            tally.missed += 1
            why = rec.invalid.pop((pair, t_ns), f'no valid planes within {miss_after_s} s')
            tally.missed_frames.append(f'{pair} stamp {t_ns} at {(t_arr - t_start) / 60:.2f}'
                                       f' min: {why}')
            print(f'soak: missed {tally.missed_frames[-1]}', flush=True)
        else:
            tally.lat.append(t_pl - t_arr)


def note_deaths(group: ProcessGroup, tally: Tally) -> None:
    """Record and print, once, every node process that has exited."""
    for name in NODES:
        code = group.returncode(name)
        if code is not None and name not in tally.deaths:
            tally.deaths[name] = code
            print(f'soak: {name} DIED with status {code}: '
                  f'{group.children[name].lines[-3:]}', flush=True)


def close_block(rec: Record, tally: Tally, procs: dict[str, psutil.Process], from_s: float,
                to_s: float) -> None:
    """Close the open report block (from_s .. to_s after the first frame): keep and print its
    figures, then start the next block's counts from zero."""
    ms = np.array(tally.lat) * 1e3 if tally.lat else np.array([np.nan])
    b: dict[str, Any] = {
        'block': len(tally.blocks) + 1, 'from_min': from_s / 60.0, 'to_min': to_s / 60.0,
        'frames': tally.frames, 'missed': tally.missed,
        'latency_p50_ms': float(np.percentile(ms, 50)),
        'latency_p99_ms': float(np.percentile(ms, 99)),
        'latency_max_ms': float(np.max(ms)), 'rss_mib': rss_mib(procs),
        'no_plan_reasons': dict(rec.reasons), 'load': os.getloadavg()[0]}
    tally.blocks.append(b)
    print(f'block {b["block"]} ({b["from_min"]:.1f}-{b["to_min"]:.1f} min): '
          f'{tally.frames} frames, {tally.missed} missed, latency p50 '
          f'{b["latency_p50_ms"]:.1f} ms p99 {b["latency_p99_ms"]:.1f} ms max '
          f'{b["latency_max_ms"]:.1f} ms, load {b["load"]:.2f}, RSS MiB '
          + ', '.join(f'{k} {v:.1f}' for k, v in b['rss_mib'].items())
          + (f'; no plan: {rec.reasons}' if rec.reasons else ''), flush=True)
    tally.lat, tally.missed, tally.frames = [], 0, 0
    rec.reasons.clear()


@dataclass(frozen=True)
class Summary:
    """The whole soak's figures."""
    frames: int
    missed: int
    rss_start: dict[str, float]   # [MiB] per node, after the warm-up
    rss_end: dict[str, float]     # [MiB] per node, at the end
    growth: dict[str, float]      # [MiB] per node, end - start


def summarise(tally: Tally, rss_end: dict[str, float]) -> Summary:
    """Totals over the blocks and RSS growth per node; a soak shorter than the warm-up takes
    its start RSS from the first block."""
    rss_start = tally.rss_start or tally.blocks[0]['rss_mib']
    return Summary(frames=sum(b['frames'] for b in tally.blocks),
                   missed=sum(b['missed'] for b in tally.blocks),
                   rss_start=rss_start, rss_end=rss_end,
                   growth={k: rss_end[k] - rss_start[k] for k in NODES})


def print_summary(s: Summary, tally: Tally, minutes: float, n_states: int,
                  codes: dict[str, int | None]) -> None:
    """The whole soak's figures against their targets, node deaths, the first 20 missed frames
    and the nodes' exit codes."""
    print(f'\nsoak: {s.frames} frames in {minutes:g} min, {s.missed} missed cycles '
          f'(target 0: {"met" if s.missed == 0 else "NOT met"}); scene states received '
          f'{n_states}')
    print('RSS per node, start (after warm-up) -> end [MiB]:')
    for k in NODES:
        ok = s.growth[k] < RSS_GROWTH_TARGET_MIB
        print(f'  {k:17s} {s.rss_start[k]:7.1f} -> {s.rss_end[k]:7.1f}  ({s.growth[k]:+.1f} '
              f'MiB, target < {RSS_GROWTH_TARGET_MIB:g}: {"met" if ok else "NOT met"})')
    if tally.deaths:
        print(f'nodes that died: {tally.deaths}')
    for line in tally.missed_frames[:20]:
        print(f'  missed: {line}')
    print(f'exit codes at stop: {codes}')


def write_json(path: str, s: Summary, tally: Tally, minutes: float) -> None:
    """The figures, per block and in total, as JSON."""
    Path(path).write_text(json.dumps({
        'minutes': minutes, 'blocks': tally.blocks, 'missed': s.missed,
        'frames': s.frames, 'rss_start_mib': s.rss_start, 'rss_end_mib': s.rss_end,
        'deaths': tally.deaths, 'missed_frames': tally.missed_frames}, indent=1))


def exit_status(s: Summary, tally: Tally) -> int:
    """0 when both targets are met (no missed cycle, RSS growth under target for every node)
    and no node died; else 1."""
    met = s.missed == 0 and all(g < RSS_GROWTH_TARGET_MIB for g in s.growth.values())
    return 0 if met and not tally.deaths else 1


def main() -> int:
    args = parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', '45')

    from nodes_support import Probe

    from comm_planner.io.model import default_weights_path
    from comm_planner.nodes.runner import interrupt_on_signals

    weights = Path(args.weights) if args.weights else default_weights_path()
    print(f'soak: {args.minutes:g} min at 1x over {args.bag}, weights {weights}, blocks of '
          f'{args.block_minutes:g} min, ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}, '
          f'{psutil.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}', flush=True)

    # SIGINT / SIGTERM / SIGHUP (Ctrl-C, `timeout`, a closed terminal) stop the soak, so that the
    # `finally` below stops the node processes instead of leaving them in the domain
    interrupt_on_signals()

    probe = Probe(int(os.environ['ROS_DOMAIN_ID']), 'soak_probe')
    rec, subs = subscribe(probe)
    group, procs = start_nodes(probe, subs, weights, args.bag)
    try:
        tally = measure(args, probe, group, rec, procs)
    finally:
        rss_end = rss_mib(procs)
        codes = group.stop()
        probe.close()
    s = summarise(tally, rss_end)
    print_summary(s, tally, args.minutes, rec.n_states, codes)
    if args.json:
        write_json(args.json, s, tally, args.minutes)
    return exit_status(s, tally)


if __name__ == '__main__':
    raise SystemExit(main())
