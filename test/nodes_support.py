"""Support for the node tests (test_nodes_*.py): node processes, an in-process probe node.

Real DDS on loopback in the test's own domain (conftest's ros_env). Nodes run as separate
processes (comm_planner.nodes.runner.ProcessGroup, the same runner `comm-planner run` uses);
the test side is one rclpy node in its own context that publishes inputs, collects outputs and
waits for discovery with publisher / subscriber counts (never blind sleeps).
"""
from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'


def smallest_bag() -> Path:
    """The shipped pair bag with the fewest frames (the quickest full replay)."""
    from comm_planner.io.bagio import load_record
    bags = sorted(p.parent for p in BAGS.glob('*/pair.yaml'))
    return min(bags, key=lambda b: load_record(b).counts['messages'])


def write_weights(path: Path, bag: Path) -> Path:
    """A valid weights file: the core's documented default weights, scales over the bag's
    scenes (so the test does not depend on a calibration)."""
    from comm_planner.core import game
    from comm_planner.core.features import FEATURE_NAMES, compute_features, feature_scales
    from comm_planner.io.scenes import load_pair
    from comm_planner.io.weights import WeightsFile, save_weights
    pair = load_pair(bag)
    feats = [compute_features(pair.scene(i)) for i in range(0, pair.n_scenes, 10)]
    scales = feature_scales(feats)
    scales = np.where(scales > 0, scales, 1.0)
    w = game.default_weights().to_mappings()
    wf = WeightsFile(model='default', theta_e=w['theta_e'], theta_o=w['theta_o'],
                     theta_sc=w['theta_sc'], scales=dict(zip(FEATURE_NAMES, map(float, scales))),
                     game={'prior': 'uniform'}, description='test weights (core defaults)')
    save_weights(wf, path)
    return path


class Probe:
    """In-process rclpy node of the test: subscriptions that collect, publishers, waits."""

    def __init__(self, domain_id: int, name: str = 'test_probe') -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id, args=[])
        self.node = rclpy.create_node(name, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.got: dict[str, list[Any]] = {}

    def collect(self, topic: str, cls: type, qos: Any = None) -> list[Any]:
        from comm_planner.nodes.common import STATUS_QOS, STREAM_QOS
        box: list[Any] = []
        self.got[topic] = box
        q = qos or (STATUS_QOS if topic == 'status' else STREAM_QOS)
        self.node.create_subscription(cls, topic, box.append, q)
        return box

    def publisher(self, topic: str, cls: type, qos: Any = None) -> Any:
        from comm_planner.nodes.common import LATEST_QOS, STREAM_QOS
        q = qos or (LATEST_QOS if topic == '/clock' else STREAM_QOS)
        return self.node.create_publisher(cls, topic, q)

    def spin_until(self, cond: Callable[[], bool], timeout_s: float, what: str) -> None:
        t_end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > t_end:
                raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds: float) -> None:
        """Keep serving callbacks for a while (to observe that something does NOT happen)."""
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        import rclpy
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def start_nodes(group: Any, names: list[str], overrides: dict[str, dict[str, Any]]) -> None:
    """Start nodes as processes with the shipped parameter files and per-node overrides."""
    from comm_planner.nodes.commands import node_params_files
    from comm_planner.nodes.runner import node_command
    for name in names:
        group.start(name, node_command(name, node_params_files(name, []),
                                       overrides.get(name, {})))


def scene_state_msgs(bag: Path) -> list[tuple[int, Any]]:
    """(stamp ns, rclpy SceneState) of a bag, deserialised from the recorded CDR."""
    from comm_planner_msgs.msg import SceneState
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader
    out = []
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/scene_state']
        for _, t_ns, raw in reader.messages(connections=conns):
            out.append((int(t_ns), deserialize_message(bytes(raw), SceneState)))
    return out
