"""Support for the node tests (test_nodes_*.py): node processes, an in-process probe node.

Real DDS on loopback in the test's own domain (conftest's ros_env). Nodes run as separate
processes (comm_planner.nodes.runner.ProcessGroup, the same runner `comm-planner run` uses);
the test side is one rclpy node in its own context that publishes inputs, collects outputs and
waits for discovery with publisher / subscriber counts (never blind sleeps).

Nothing a test counts can be dropped: the probe's subscriptions keep every sample (KEEP_ALL,
RECORD_QOS), the nodes' stream publishers keep a whole pass (STREAM_DEPTH), `wait_matched`
waits until each probe subscription has matched its publishers at the DDS level (not only the
graph listing them), and `wait_count` fails as soon as the producer has ended and nothing more
arrives, with the count, instead of running into a long timeout.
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


def process_alive(pid: int) -> bool:
    """Whether process `pid` still runs (a zombie, exited but not yet reaped, does not)."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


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
        self.subs: dict[str, Any] = {}
        self.pubs: dict[str, Any] = {}

    def collect(self, topic: str, cls: type, qos: Any = None) -> list[Any]:
        """A list that receives every message of `topic` (KEEP_ALL unless `qos` is given)."""
        from comm_planner.nodes.common import RECORD_QOS, RECORD_STATUS_QOS
        box: list[Any] = []
        self.got[topic] = box
        q = qos or (RECORD_STATUS_QOS if topic == 'status' else RECORD_QOS)
        self.subs[topic] = self.node.create_subscription(cls, topic, box.append, q)
        return box

    def wait_matched(self, want: dict[str, int], timeout_s: float = 120.0) -> None:
        """Until each probe subscription `topic` has matched >= n publishers (DDS matching)."""
        self._wait_endpoints(want, lambda t: self.subs[t].get_publisher_count(), 'publishers',
                             timeout_s)

    def wait_count(self, box: list[Any], n: int, what: str, producer_alive: Callable[[], bool],
                   timeout_s: float = 300.0, quiet_s: float = 10.0) -> None:
        """Until `box` holds `n` messages. Fails fast, with the count, when the producer has
        ended and nothing arrived for `quiet_s` (a lost message would never come), or at
        `timeout_s`."""
        t_end = time.monotonic() + timeout_s
        last_n, last_t = len(box), time.monotonic()
        while len(box) < n:
            now = time.monotonic()
            if len(box) != last_n:
                last_n, last_t = len(box), now
            if not producer_alive() and now - last_t > quiet_s:
                raise AssertionError(f'{what}: {len(box)} of {n} arrived; the producer has '
                                     f'ended and nothing came for {quiet_s} s')
            if now > t_end:
                raise AssertionError(f'{what}: {len(box)} of {n} arrived within {timeout_s} s')
            self.executor.spin_once(timeout_sec=0.05)

    def publisher(self, topic: str, cls: type, qos: Any = None) -> Any:
        from comm_planner.nodes.common import LATEST_QOS, STREAM_QOS
        q = qos or (LATEST_QOS if topic == '/clock' else STREAM_QOS)
        self.pubs[topic] = self.node.create_publisher(cls, topic, q)
        return self.pubs[topic]

    def wait_subscribed(self, want: dict[str, int], timeout_s: float = 120.0) -> None:
        """Until each probe publisher `topic` has matched >= n subscriptions (DDS matching, not
        the graph): what is published before that can be lost."""
        self._wait_endpoints(want, lambda t: self.pubs[t].get_subscription_count(),
                             'subscriptions', timeout_s)

    def _wait_endpoints(self, want: dict[str, int], count: Callable[[str], int], what: str,
                        timeout_s: float) -> None:
        try:
            self.spin_until(lambda: all(count(t) >= n for t, n in want.items()), timeout_s,
                            f'matched {what}')
        except AssertionError:
            got = ', '.join(f'{t} {count(t)}/{n}' for t, n in want.items())
            raise AssertionError(f'after {timeout_s} s, matched {what}: {got}') from None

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
    from comm_planner.nodes.suite import node_params_files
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


def start_planning_nodes(group: Any, tmp_path: Path) -> None:
    """Belief updater and planner for a closed loop over DDS, as the offline loop plans:
    per_scene beliefs (the weights file's priors), the planner with the file's priors and
    without waiting for beliefs, generous input ages (a loaded machine must not refuse).
    Node-specific values come from a parameter file: a global -p does not override the shipped
    files' node-specific entries."""
    from comm_planner.nodes.suite import node_params_files
    from comm_planner.nodes.runner import node_command
    params = tmp_path / 'closed_loop.params.yaml'
    params.write_text(
        'belief_updater:\n  ros__parameters:\n    mode: per_scene\n    max_input_age_s: 60.0\n'
        'planner:\n  ros__parameters:\n    max_input_age_s: 60.0\n'
        '    require_beliefs: false\n    use_belief_priors: false\n')
    for name in ('belief_updater', 'planner'):
        group.start(name, node_command(name, node_params_files(name, [str(params)]),
                                       {'use_sim_time': True}))
