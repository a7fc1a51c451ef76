"""comm_monitor: P-I and P-P plane values of every planning cycle (paper 3-4 "planes", 5-4).

For each Decision of the planner it computes the plane coordinates with core.planes
(compute_planes over the planner's per-candidate pride / inquiry and per-response prejudice),
publishes them on `comm_planes` (CommPlanes), prints one compact line per cycle to stdout
(`PI <pair> ...`, what `comm-planner run` shows), publishes plane markers, and can record every
topic of the suite into an MCAP bag (rosbags writer fed with the raw CDR of raw subscriptions,
so the recording holds exactly what went over DDS).

prejudice_source:
  plan      (default) the plan's prejudice: expected over the object's predicted responses for
            the chosen action (core.plan; equals plan_scene offline for the same scene);
  observed  the belief_updater's prejudice after the object's observed motion (same stamp),
            with the bounds of the plan.

Subscribes: decision, beliefs (+ every recorded topic).  Publishes: comm_planes, markers
(namespace planes_*), status.
"""
from __future__ import annotations

import functools
import math
import sys
from collections import Counter, OrderedDict
from pathlib import Path
from typing import Any

from rclpy.node import Node

from comm_planner.errors import CommPlannerError, ConfigError
from comm_planner.nodes import convert
from comm_planner.nodes import messages
from comm_planner.nodes import markers
from comm_planner.nodes.common import (INPUT_QOS, LATEST_QOS, OK, RECORD_QOS, RECORD_STATUS_QOS,
                                       STATUS_QOS, STREAM_QOS, WARN, InputWatch,
                                       StatusReporter, guarded, run_node, stamp_ns)
from comm_planner.nodes.params import Param, ParamSet, Throttle

# topic -> message type name, recorded with record_path (relative names, resolved per node)
RECORD_TOPICS = OrderedDict((
    ('scene_state', 'comm_planner_msgs/msg/SceneState'),
    ('beliefs', 'comm_planner_msgs/msg/Beliefs'),
    ('decision', 'comm_planner_msgs/msg/Decision'),
    ('planned_path', 'nav_msgs/msg/Path'),
    ('comm_planes', 'comm_planner_msgs/msg/CommPlanes'),
    ('status', 'comm_planner_msgs/msg/PlannerStatus'),
    ('markers', 'visualization_msgs/msg/MarkerArray'),
    ('/clock', 'rosgraph_msgs/msg/Clock'),
))


def _check_record(value: str, _: dict) -> str | None:
    if value and Path(value).exists():
        return f'record_path {value} exists already; not overwriting (give a new folder).'
    return None


PARAMS = (
    Param('prejudice_source', 'plan', "prejudice of the P-P plane: the plan's (expected over "
          "responses) or the belief_updater's (observed motion).", choices=('plan', 'observed')),
    Param('print', True, 'print one compact line per cycle to stdout.'),
    Param('publish_markers', True, 'publish the plane points as markers.'),
    Param('markers_frame_id', 'comm_planes', 'frame of the plane markers.'),
    Param('record_path', '', 'record all topics of the suite into this new MCAP bag folder '
          '(empty = no recording).', read_only=True, check=_check_record),
    Param('record_topics', list(RECORD_TOPICS), "topics to record (of the suite's topics).",
          read_only=True),
    Param('max_input_age_s', 2.0, 'no decision for longer than this while input is expected: '
          'status WARN (stale input) [s].', min=0.01, max=600.0),
    Param('beliefs_keep', 50, 'beliefs kept for matching by stamp (observed mode).',
          min=1, max=10000),
)


class Recorder:
    """rosbag2 MCAP writer fed with raw CDR (rosbags); one connection per topic."""

    def __init__(self, node: Node, path: str, topics: list[str]) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        from comm_planner.io.msgtypes import get_comm_typestore
        unknown = [t for t in topics if t not in RECORD_TOPICS]
        if unknown:
            raise ConfigError(f'record_topics: unknown topic(s) {unknown}; known: '
                              f'{list(RECORD_TOPICS)}.')
        self.node = node
        self.ts = get_comm_typestore()
        self.writer = Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.count = 0
        for topic in topics:
            type_name = RECORD_TOPICS[topic]
            name = node.resolve_topic_name(topic)
            conn = self.writer.add_connection(name, type_name, typestore=self.ts)
            qos = RECORD_STATUS_QOS if topic == 'status' else RECORD_QOS   # keep every sample
            if topic == '/clock':
                from rclpy.qos import QoSProfile, ReliabilityPolicy
                qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
            node.create_subscription(messages.message_class(type_name), topic,
                                     functools.partial(self.write, conn), qos, raw=True)

    def write(self, conn: Any, raw: bytes) -> None:
        self.writer.write(conn, self.node.get_clock().now().nanoseconds, raw)
        self.count += 1

    def close(self) -> None:
        self.writer.close()


class CommMonitor(Node):
    def __init__(self) -> None:
        super().__init__('comm_monitor')
        from comm_planner_msgs.msg import Beliefs, CommPlanes, Decision, PlannerStatus
        from visualization_msgs.msg import MarkerArray
        self.p = ParamSet(self, PARAMS)
        self.status = StatusReporter(self)
        self.throttle = Throttle(self)
        self.pub = self.create_publisher(CommPlanes, 'comm_planes', STREAM_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, 'markers', LATEST_QOS)
        self.beliefs: OrderedDict[int, Any] = OrderedDict()
        self.first_stamp: dict[str, int] = {}
        self.cycles = 0
        self.valid = 0
        self.gated = 0                    # decisions where the safety gate pruned candidates
        self.fallbacks: Counter[str] = Counter()   # decisions by the gate's fallback
        self.status.diagnostics.values_from(lambda: {
            'cycles': self.cycles, 'valid': self.valid, 'misses': self.cycles - self.valid,
            'gate_pruned': self.gated, 'gate_fallbacks': sum(self.fallbacks.values())})
        self.watch = InputWatch(self, 'decision')
        self.status.age_from(self.watch.age_s)
        self.status.stale_when(lambda: self.watch.stale(self.p['max_input_age_s']))
        self.recorder = None
        if self.p['record_path']:
            try:
                self.recorder = Recorder(self, self.p['record_path'],
                                         list(self.p['record_topics']))
            except CommPlannerError:
                raise
            except Exception as exc:  # noqa: BLE001 - rosbags raises its own types
                raise ConfigError(f'cannot record to {self.p["record_path"]}: {exc}') from exc
            self.get_logger().info(f'recording to {self.p["record_path"]}')
        self.create_subscription(Beliefs, 'beliefs', self.on_beliefs, INPUT_QOS)
        self.create_subscription(Decision, 'decision', self.on_decision, INPUT_QOS)
        # the replay's 'finished': no more input is expected (InputWatch)
        self.create_subscription(PlannerStatus, 'status', self.watch.on_status, STATUS_QOS)
        self.status.set(OK, 'waiting for decision')

    @guarded
    def on_beliefs(self, msg: Any) -> None:
        self.beliefs[stamp_ns(msg.header.stamp)] = msg
        while len(self.beliefs) > self.p['beliefs_keep']:
            self.beliefs.popitem(last=False)

    @guarded
    def on_decision(self, d: Any) -> None:
        self.watch.seen()
        self.cycles += 1
        if d.valid and d.gate_enabled:
            self.gated += int(d.n_pruned > 0)
            if d.fallback_used:
                self.fallbacks[d.fallback] += 1
        b = self.beliefs.get(stamp_ns(d.header.stamp))
        planes, why = None, d.status
        if d.valid:
            try:
                if self.p['prejudice_source'] == 'observed':
                    if b is None or not b.valid:
                        raise CommPlannerError('no valid beliefs of the same stamp')
                    d.prejudice_nats = float(b.prejudice_nats)
                planes = convert.planes_from_decision(d)
            except CommPlannerError as exc:
                why = f'planes not computed: {exc}'
                self.throttle.warn('planes', why)
        c = convert.planes_msg(d, planes)
        self.pub.publish(c)
        if self.p['publish_markers']:
            self.pub_markers.publish(markers.planes_markers(c, self.p['markers_frame_id']))
        if planes is not None:
            self.valid += 1
            self.status.set(OK, 'publishing plane values')
        else:
            self.throttle.warn(None, f'no plane values: {why}')
            self.status.set(WARN, f'no plane values: {why}', log=False)
        if self.p['print']:
            print(self.line(d, c, b, why), flush=True)

    def line(self, d: Any, c: Any, b: Any, why: str) -> str:
        t_ns = stamp_ns(d.header.stamp)
        t0 = self.first_stamp.setdefault(d.pair_id, t_ns)
        head = f'PI {d.pair_id:>6s} t={(t_ns - t0) * 1e-9:6.1f}s'
        if not c.valid:
            return f'{head} | no plan: {why}'
        obs = (f' | observed prejudice {b.prejudice_nats:.3f}' if b is not None and b.valid
               and math.isfinite(b.prejudice_nats) else '')
        if d.gate_enabled and d.n_pruned:
            obs += f' | gate pruned {d.n_pruned}' + (f', fallback {d.fallback}'
                                                     if d.fallback_used else '')
        return (f'{head} | P-I pride {c.pride:.3f} inquiry {c.inquiry:.3f} tendency '
                f'{c.pi_tendency:+.2f} intensity {c.pi_intensity:.2f} | P-P prejudice '
                f'{c.prejudice:.3f} tendency {c.pp_tendency:+.2f} intensity '
                f'{c.pp_intensity:.2f}{obs} | p={d.chosen_probability:.2f} '
                f'{d.compute_time_s * 1e3:.0f} ms')

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
            self.get_logger().info(f'recorded {self.recorder.count} messages to '
                                   f'{self.p["record_path"]}')
        fb = ', '.join(f'{k} {n}' for k, n in sorted(self.fallbacks.items())) or 'none'
        print(f'comm_monitor: {self.cycles} cycles, {self.valid} with plane values; safety gate '
              f'pruned candidates in {self.gated}, fallbacks: {fb}', file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> int:
    return run_node(CommMonitor, args)


if __name__ == '__main__':
    raise SystemExit(main())
