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
from pathlib import Path

import numpy as np
import psutil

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


def main() -> int:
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
    args = ap.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', '45')

    from comm_planner_msgs.msg import CommPlanes, Decision, SceneState
    from nodes_support import Probe

    from comm_planner.nodes.suite import node_params_files
    from comm_planner.nodes.common import RECORD_QOS, stamp_ns
    from comm_planner.io.model import default_weights_path
    from comm_planner.nodes.runner import ProcessGroup, interrupt_on_signals, node_command

    weights = Path(args.weights) if args.weights else default_weights_path()
    print(f'soak: {args.minutes:g} min at 1x over {args.bag}, weights {weights}, blocks of '
          f'{args.block_minutes:g} min, ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}, '
          f'{psutil.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}', flush=True)

    # SIGINT / SIGTERM / SIGHUP (Ctrl-C, `timeout`, a closed terminal) stop the soak, so that the
    # `finally` below stops the node processes instead of leaving them in the domain
    interrupt_on_signals()

    probe = Probe(int(os.environ['ROS_DOMAIN_ID']), 'soak_probe')
    pending: deque[tuple[str, int, float]] = deque()   # (pair, stamp, arrival) in order
    done: dict[tuple[str, int], float] = {}             # valid planes arrival by frame
    reasons: dict[str, int] = {}
    invalid: dict[tuple[str, int], str] = {}           # frame -> status of an invalid decision
    n_states = [0]

    def on_state(m):
        n_states[0] += 1
        pending.append((m.pair_id, stamp_ns(m.header.stamp), time.monotonic()))

    def on_planes(m):
        if m.valid:
            done[(m.pair_id, stamp_ns(m.header.stamp))] = time.monotonic()

    def on_decision(m):
        if not m.valid:
            key = m.status.split(':')[0][:60]
            reasons[key] = reasons.get(key, 0) + 1
            invalid[(m.pair_id, stamp_ns(m.header.stamp))] = m.status

    subs = {'scene_state': probe.node.create_subscription(SceneState, 'scene_state', on_state,
                                                          RECORD_QOS),
            'comm_planes': probe.node.create_subscription(CommPlanes, 'comm_planes', on_planes,
                                                          RECORD_QOS),
            'decision': probe.node.create_subscription(Decision, 'decision', on_decision,
                                                       RECORD_QOS)}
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
        {'bag': str(Path(args.bag).resolve()), 'rate': 1.0, 'loop': True,
         'wait_for_subscribers': 3, 'wait_timeout_s': 300.0}))
    procs = {name: psutil.Process(group.children[name].proc.pid) for name in NODES}

    blocks = []
    block_s = args.block_minutes * 60.0
    t_start = None
    rss_start: dict[str, float] | None = None
    lat: list[float] = []
    missed = 0
    frames = 0
    missed_frames: list[str] = []   # which frames were missed, and why
    deaths: dict[str, int] = {}
    try:
        probe.spin_until(lambda: len(pending) > 0, 300.0, 'the first scene state')
        t_start = time.monotonic()
        t_block = t_start
        t_end = t_start + args.minutes * 60.0
        while True:
            now = time.monotonic()
            probe.executor.spin_once(timeout_sec=0.05)
            # settle the frames old enough to be judged
            while pending and (pending[0][:2] in done or now - pending[0][2] > args.miss_after_s):
                pair, t_ns, t_arr = pending.popleft()
                frames += 1
                t_pl = done.pop((pair, t_ns), None)
                if t_pl is None:
                    missed += 1
                    why = invalid.pop((pair, t_ns), 'no valid planes within '
                                      f'{args.miss_after_s} s')
                    missed_frames.append(f'{pair} stamp {t_ns} at {(t_arr - t_start) / 60:.2f}'
                                         f' min: {why}')
                    print(f'soak: missed {missed_frames[-1]}', flush=True)
                else:
                    lat.append(t_pl - t_arr)
            if rss_start is None and now - t_start >= args.warmup_s:
                rss_start = rss_mib(procs)
            for name in NODES:
                code = group.returncode(name)
                if code is not None and name not in deaths:
                    deaths[name] = code
                    print(f'soak: {name} DIED with status {code}: '
                          f'{group.children[name].lines[-3:]}', flush=True)
            if now - t_block >= block_s or now >= t_end:
                ms = np.array(lat) * 1e3 if lat else np.array([np.nan])
                b = {'block': len(blocks) + 1, 'from_min': (t_block - t_start) / 60.0,
                     'to_min': (now - t_start) / 60.0, 'frames': frames, 'missed': missed,
                     'latency_p50_ms': float(np.percentile(ms, 50)),
                     'latency_p99_ms': float(np.percentile(ms, 99)),
                     'latency_max_ms': float(np.max(ms)), 'rss_mib': rss_mib(procs),
                     'no_plan_reasons': dict(reasons), 'load': os.getloadavg()[0]}
                blocks.append(b)
                print(f'block {b["block"]} ({b["from_min"]:.1f}-{b["to_min"]:.1f} min): '
                      f'{frames} frames, {missed} missed, latency p50 '
                      f'{b["latency_p50_ms"]:.1f} ms p99 {b["latency_p99_ms"]:.1f} ms max '
                      f'{b["latency_max_ms"]:.1f} ms, load {b["load"]:.2f}, RSS MiB '
                      + ', '.join(f'{k} {v:.1f}' for k, v in b['rss_mib'].items())
                      + (f'; no plan: {reasons}' if reasons else ''), flush=True)
                lat, missed, frames = [], 0, 0
                reasons.clear()
                t_block = now
                if now >= t_end:
                    break
    finally:
        rss_end = rss_mib(procs)
        codes = group.stop()
        probe.close()
    rss_start = rss_start or blocks[0]['rss_mib']
    total_missed = sum(b['missed'] for b in blocks)
    total_frames = sum(b['frames'] for b in blocks)
    growth = {k: rss_end[k] - rss_start[k] for k in NODES}
    print(f'\nsoak: {total_frames} frames in {args.minutes:g} min, {total_missed} missed cycles '
          f'(target 0: {"met" if total_missed == 0 else "NOT met"}); scene states received '
          f'{n_states[0]}')
    print('RSS per node, start (after warm-up) -> end [MiB]:')
    for k in NODES:
        ok = growth[k] < RSS_GROWTH_TARGET_MIB
        print(f'  {k:17s} {rss_start[k]:7.1f} -> {rss_end[k]:7.1f}  ({growth[k]:+.1f} MiB, '
              f'target < {RSS_GROWTH_TARGET_MIB:g}: {"met" if ok else "NOT met"})')
    if deaths:
        print(f'nodes that died: {deaths}')
    for line in missed_frames[:20]:
        print(f'  missed: {line}')
    print(f'exit codes at stop: {codes}')
    if args.json:
        Path(args.json).write_text(json.dumps({
            'minutes': args.minutes, 'blocks': blocks, 'missed': total_missed,
            'frames': total_frames, 'rss_start_mib': rss_start, 'rss_end_mib': rss_end,
            'deaths': deaths, 'missed_frames': missed_frames}, indent=1))
    met = total_missed == 0 and all(g < RSS_GROWTH_TARGET_MIB for g in growth.values())
    return 0 if met and not deaths else 1


if __name__ == '__main__':
    raise SystemExit(main())
