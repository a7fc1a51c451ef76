"""Benchmark of foxglove_bridge: DDS -> WebSocket latency, throughput, CPU and memory. Prints
its figures.

    .venv/bin/python bench/bench_foxglove.py [--bag bags/S001] [--rate-hz 10] [--burst 2000]

The bridge runs as its own process (as `comm-planner run --foxglove` starts it) on loopback DDS
in domain $ROS_DOMAIN_ID (default 40), port 0 (any free one). This process publishes the bag's
scene states (raw CDR as stored) on `scene_state` and has one Foxglove protocol client
(test/foxglove_support.py) subscribed to every channel:
  * latency: client receipt - publish (wall clock, one machine) of each scene state published
    at --rate-hz, p50 / p99 / max;
  * throughput: --burst scene states published back to back in batches of 50 (half the
    bridge's queue depth: a longer burst than the bridge can take is dropped at its DDS queue,
    by design, so that a slow viewer never holds the suite back), each batch waiting until the
    client has it; messages and MB per second;
  * CPU (% of one core, over the timed part) and peak RSS of the bridge process (psutil).
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import time
from pathlib import Path

import numpy as np
import psutil

REPO = Path(__file__).resolve().parents[1]
BATCH = 50   # the bridge's subscriptions keep the last 100 messages (common.INPUT_QOS)
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'test'))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--bag', default=str(REPO / 'bags' / 'S001'))
    ap.add_argument('--rate-hz', type=float, default=10.0)
    ap.add_argument('--burst', type=int, default=2000)
    args = ap.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', '40')

    from comm_planner_msgs.msg import SceneState
    from foxglove_support import FoxgloveClient
    from nodes_support import Probe
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from test_foxglove import bag_frames

    from comm_planner.nodes.runner import ProcessGroup, node_command
    frames = [raw for _, raw in bag_frames(Path(args.bag))]
    lines: list[str] = []
    group = ProcessGroup(lambda name, line: lines.append(line))
    probe = Probe(int(os.environ['ROS_DOMAIN_ID']), 'bench_foxglove')
    pub = probe.node.create_publisher(SceneState, 'scene_state', QoSProfile(
        history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE))
    pattern = re.compile(r'serving \d+ topics on (ws://\S+)')
    try:
        group.start('foxglove_bridge', node_command('foxglove_bridge', [], {'port': 0}))
        probe.spin_until(lambda: any(pattern.search(ln) for ln in lines), 60.0, 'the bridge')
        url = next(pattern.search(ln)[1] for ln in lines if pattern.search(ln))
        proc = psutil.Process(group.children['foxglove_bridge'].proc.pid)
        client = FoxgloveClient(url)
        client.wait(lambda: '/scene_state' in client.topics(), 30.0, 'channels')
        client.subscribe(sorted(client.topics()))
        probe.spin_until(lambda: pub.get_subscription_count() >= 1, 60.0, 'DDS matching')
        time.sleep(1.0)   # the subscription reaches the server

        # latency at a steady rate
        sent: list[float] = []
        got_at: list[float] = []
        n0 = len(client.payloads('/scene_state'))
        cpu0, t0 = proc.cpu_times(), time.monotonic()
        period = 1.0 / args.rate_hz
        for i, raw in enumerate(frames):
            t_pub = t0 + i * period
            while time.monotonic() < t_pub:
                time.sleep(0.0005)
            sent.append(time.monotonic())
            pub.publish(raw)
            while len(client.payloads('/scene_state')) < n0 + i + 1 and \
                    time.monotonic() - sent[-1] < 5.0:
                time.sleep(0.0002)
            got_at.append(time.monotonic())
        wall = time.monotonic() - t0
        cpu1 = proc.cpu_times()
        cpu_pct = 100.0 * (cpu1.user + cpu1.system - cpu0.user - cpu0.system) / wall
        lat_ms = 1e3 * (np.array(got_at) - np.array(sent))
        missing = n0 + len(frames) - len(client.payloads('/scene_state'))

        # burst throughput
        n1 = len(client.payloads('/scene_state'))
        size = sum(len(r) for r in frames) / len(frames)
        t_b = time.monotonic()
        for i in range(0, args.burst, BATCH):   # batches of half the bridge's queue depth
            for j in range(i, min(i + BATCH, args.burst)):
                pub.publish(frames[j % len(frames)])
            k = min(i + BATCH, args.burst)
            client.wait(lambda k=k: len(client.payloads('/scene_state')) >= n1 + k, 60.0,
                        f'{k} of the {args.burst} burst messages')
        t_burst = time.monotonic() - t_b
        rss = proc.memory_info().rss / 2**20
        client.close()
    finally:
        group.stop()
        probe.close()
    print(f'foxglove_bridge, scene states of {args.bag} ({size:.0f} B each):')
    print(f'  latency publish -> client at {args.rate_hz:g} Hz ({len(frames)} msgs, '
          f'{missing} missing): p50 {np.percentile(lat_ms, 50):.2f} ms, '
          f'p99 {np.percentile(lat_ms, 99):.2f} ms, max {lat_ms.max():.2f} ms')
    print(f'  CPU of the bridge at {args.rate_hz:g} Hz: {cpu_pct:.1f} % of one core; '
          f'RSS {rss:.0f} MiB')
    print(f'  burst of {args.burst}: {args.burst / t_burst:.0f} msgs/s '
          f'({args.burst * size / t_burst / 1e6:.1f} MB/s) to one client')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
