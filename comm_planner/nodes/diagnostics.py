"""/diagnostics of the node suite: diagnostic_msgs/DiagnosticArray beside the `status` topic.

The ecosystem's health tools (rqt_robot_monitor, diagnostic_aggregator, Foxglove's diagnostics
panels) read `diagnostic_msgs/DiagnosticArray` on `/diagnostics` (an absolute name, as
diagnostic_updater publishes it, so one aggregator sees every node of every namespace). Each
node of the suite publishes one DiagnosticStatus there once per second, a fixed period as
diagnostic_updater's (common.StatusReporter.tick calls `Diagnostics.publish`), with the level
and message its `status` topic carries at that moment. Messages are single lines without
numbers that change (a stale input's age is the key value input_age_s, not message text), so
that a message changes when the node's state does. A node whose input is expected but stopped
reports WARN 'stale input' (common.InputWatch: the planner, the belief updater and the
monitor); a refused weights swap keeps the planner at WARN until a good swap or for
planner.REFUSED_WARN_S (60 s).

  name         '<fully qualified node name>: <task>' (diagnostic_updater's form; task
               'status'), e.g. '/planner: status'
  hardware_id  'comm_planner'
  level        OK / WARN / ERROR of the status (common.OK, WARN, ERROR: the same bytes)
  message      the status message
  values       KeyValue pairs (strings), the node's key figures: every node 'input_age_s';
               the planner and the belief updater 'cycle_time_s', 'misses', 'weights_digest',
               'weights_path', 'reading' (the channel reading of the weights' game), and more
               per node (`VALUE_KEYS`, docs/nodes.md "Diagnostics")

Values are formatted by `text()`: floats with 6 significant digits ('nan' when not known),
lists joined by spaces.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DIAGNOSTICS_TOPIC = '/diagnostics'
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
HARDWARE_ID = 'comm_planner'
TASK = 'status'

# node -> the keys of its DiagnosticStatus values, each with its meaning (docs/nodes.md
# "Diagnostics" is generated from this table; test_nodes_diagnostics checks what arrives)
COMMON_KEYS = {
    'input_age_s': 'age of the newest input [s] (nan: none yet); the planner: the larger of '
                   'the stamp age and the time since receipt',
    'matched_in': "DDS-matched publishers of each of the node's subscriptions, 'topic=n ...' "
                  '(the fewest where it has several on one topic)',
    'matched_out': "DDS-matched subscriptions of each of the node's publishers, 'topic=n ...'",
}
SKIP_TOPICS = ('/parameter_events', '/rosout', DIAGNOSTICS_TOPIC)
MODEL_KEYS = {
    'weights_digest': 'first 12 hex digits of the SHA-256 of the weights file in use',
    'weights_path': 'the weights file in use',
    'weights_model': "the weights file's model (mirl, cmirl, ...)",
    'reading': "the channel reading of the weights' game (core/readings.py options, "
               'sigma_next)',
}
VALUE_KEYS: dict[str, dict[str, str]] = {
    'planner': {
        **COMMON_KEYS,
        'cycle_time_s': 'compute time of the last plan [s]',
        'cycles': 'scene states answered (a Decision published, valid or not)',
        'plans': 'valid plans published',
        'misses': 'scene states answered without a plan (valid=false)',
        'skipped': 'scene states superseded by a newer one before they could be planned',
        'input_gaps': 'scene states never received: frame numbers missing within a pair',
        'inactive_ignored': 'scene states that arrived while the node was not active',
        **MODEL_KEYS,
        'weights_swaps': 'weights files swapped in while running (weights_path updates)',
        'weights_since_cycle': 'the cycle from which the weights in use plan (0: from the '
                               'start)',
        'weights_refused': 'why the last weights_path update was refused (empty: none was)',
    },
    'belief_updater': {
        **COMMON_KEYS,
        'cycle_time_s': 'compute time of the last belief update [s]',
        'cycles': 'scene states answered (Beliefs published)',
        'misses': 'scene states answered with valid=false (invalid, stale, failed)',
        'inactive_ignored': 'scene states that arrived while the node was not active',
        'mode': 'per_scene or recursive',
        **MODEL_KEYS,
    },
    'comm_monitor': {
        **COMMON_KEYS,
        'cycles': 'decisions received',
        'valid': 'decisions turned into plane values',
        'misses': 'decisions without plane values',
        'gate_pruned': 'decisions where the safety gate removed candidates',
        'gate_fallbacks': 'decisions where no candidate was safe (the gate fell back)',
    },
    'perception_replay': {
        **COMMON_KEYS,
        'played': 'frames published',
        'timeouts': 'as_fast_as_planner: frames the planner did not answer in time',
    },
    'simulator': {
        **COMMON_KEYS,
        'step': 'the current step of the episode',
        'steps': 'steps of the episode',
    },
    'foxglove_bridge': {
        **COMMON_KEYS,
        'clients': 'WebSocket clients subscribed',
        'forwarded': 'messages forwarded to clients',
    },
}


def text(value: Any) -> str:
    """A key value as the KeyValue string."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return 'nan' if math.isnan(value) else f'{value:.6g}'
    if isinstance(value, (list, tuple)):
        return ' '.join(text(v) for v in value)
    return str(value)


def edges_text(counts: dict[str, int]) -> str:
    return ' '.join(f'{t}={n}' for t, n in sorted(counts.items()))


def parse_edges(value: str) -> dict[str, int]:
    """'topic=n ...' (matched_in / matched_out) -> {topic: n}."""
    out = {}
    for item in value.split():
        topic, _, n = item.rpartition('=')
        out[topic] = int(n)
    return out


def reading_text(game: Any) -> str:
    """The channel reading of a core.game.GameConfig, e.g. 'feature_scales=dataset ...
    sigma_next=30'."""
    from comm_planner.core.readings import READINGS
    parts = [f'{k}={getattr(game, k)}' for k in READINGS if hasattr(game, k)]
    return ' '.join(parts + [f'sigma_next={text(float(game.sigma_next))}'])


def model_values(model: Any) -> dict[str, Any]:
    """MODEL_KEYS of a nodes.planner_model.Model (empty while unconfigured: None)."""
    if model is None:
        return dict.fromkeys(MODEL_KEYS, '')
    return {'weights_digest': model.weights_id, 'weights_path': model.path,
            'weights_model': model.name, 'reading': reading_text(model.game)}


class Diagnostics:
    """One node's DiagnosticStatus on /diagnostics; `values_from(fn)` adds key values."""

    def __init__(self, node: Node) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        self._array_cls, self._status_cls, self._kv_cls = (DiagnosticArray, DiagnosticStatus,
                                                           KeyValue)
        self.node = node
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        self._sources: list[Callable[[], dict[str, Any]]] = []

    def values_from(self, fn: Callable[[], dict[str, Any]]) -> None:
        """Add `fn()`'s items to the key values of every report."""
        self._sources.append(fn)

    def values(self, input_age_s: float) -> dict[str, str]:
        out = {'input_age_s': text(float(input_age_s)), **self.matched()}
        for fn in self._sources:
            out.update({k: text(v) for k, v in fn().items()})
        return out

    def matched(self) -> dict[str, str]:
        """matched_in / matched_out: what each endpoint of the node has matched at the DDS
        level (not the graph listing), so that a supervisor (comm-planner run) can wait for
        every internal edge of the suite before the first input."""
        ins: dict[str, int] = {}
        for sub in self.node.subscriptions:
            if sub.topic_name not in SKIP_TOPICS:
                n = sub.get_publisher_count()
                ins[sub.topic_name] = min(n, ins.get(sub.topic_name, n))
        outs = {pub.topic_name: pub.get_subscription_count() for pub in self.node.publishers
                if pub.topic_name not in SKIP_TOPICS}
        return {'matched_in': edges_text(ins), 'matched_out': edges_text(outs)}

    def publish(self, level: int, message: str, input_age_s: float, stamp: Any) -> None:
        st = self._status_cls()
        st.level = bytes([int(level)])
        st.name = f'{self.node.get_fully_qualified_name()}: {TASK}'
        st.message = message
        st.hardware_id = HARDWARE_ID
        st.values = [self._kv_cls(key=k, value=v) for k, v in self.values(input_age_s).items()]
        arr = self._array_cls()
        arr.header.stamp = stamp
        arr.status = [st]
        self.pub.publish(arr)
