"""Shared plumbing of the nodes: QoS profiles, the status reporter, the node main loop.

Topic names (relative, remappable with `--ros-args -r scene_state:=...`):

| topic          | type                               | QoS                                   |
|----------------|------------------------------------|---------------------------------------|
| scene_state    | comm_planner_msgs/msg/SceneState   | reliable, keep last 200, volatile (*) |
| beliefs        | comm_planner_msgs/msg/Beliefs      | reliable, keep last 200, volatile     |
| decision       | comm_planner_msgs/msg/Decision     | reliable, keep last 200, volatile     |
| planned_path   | nav_msgs/msg/Path                  | reliable, keep last 200, volatile     |
| comm_planes    | comm_planner_msgs/msg/CommPlanes   | reliable, keep last 200, volatile     |
| status         | comm_planner_msgs/msg/PlannerStatus| reliable, keep last 10, transient     |
| /diagnostics   | diagnostic_msgs/msg/DiagnosticArray| reliable, keep last 10, volatile      |
| markers        | visualization_msgs/msg/MarkerArray | reliable, keep last 1, volatile       |
| /clock         | rosgraph_msgs/msg/Clock            | reliable, keep last 1 (as rclpy)      |

The stream publishers keep the last STREAM_DEPTH = 200 samples: a whole pair's pass (at most
151 frames) fits in a writer's history, so a reliable reader that falls behind (a CPU-starved
process) still receives every sample instead of the writer overwriting unacknowledged ones.
(*) subscriptions to the inputs (scene_state, beliefs, decision) keep the last 100 (INPUT_QOS).
Recorders (comm_monitor's record_path) and the test probes keep all (RECORD_QOS: KEEP_ALL).
"""
from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from rclpy.clock import Clock, ClockType
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from comm_planner.errors import CommPlannerError
from comm_planner.nodes.runner import die_with_runner

STREAM_DEPTH = 200   # samples: more than the frames of one pair's pass (<= 151)
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
# inputs: deep, so that a node starved of CPU for a while still answers every message (a stale
# one with a cheap refusal) instead of DDS dropping it silently
INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
# recorders and counting probes: every sample that arrives is kept until it is taken
RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
RECORD_STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)

OK, WARN, ERROR = 0, 1, 2


def stamp_ns(stamp: TimeMsg) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> TimeMsg:
    return TimeMsg(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def steady_clock() -> Clock:
    return Clock(clock_type=ClockType.STEADY_TIME)


def one_line(message: str) -> str:
    """A status message on one line: the lines of a multi-line text (a YAML parser's error)
    joined with ' | '."""
    return ' | '.join(part.strip() for part in message.splitlines() if part.strip())


class StatusReporter:
    """The node's state on `status` (PlannerStatus: on every change and once per period) and
    on /diagnostics (DiagnosticStatus with the node's key values: once per period, the fixed
    period of diagnostic_updater, nodes/diagnostics).

    Beside the level and message the node sets, two overlays decide what is reported:
      stale_when(fn)  fn() -> why the input is stale ('' = it is not), judged every period: the
                      level is then at least WARN and the message says why (InputWatch.stale);
      hold(...)       a WARN kept for a stated time or until `release()` (a refused weights
                      swap), put in front of the node's own message.
    Messages are single lines (`one_line`) without changing numbers, so that a status changes
    when the state does; the numbers are key values (input_age_s on both topics)."""

    def __init__(self, node: Node, period_s: float = 1.0) -> None:
        from comm_planner_msgs.msg import PlannerStatus
        self._cls = PlannerStatus
        self.node = node
        self.pub = node.create_publisher(PlannerStatus, 'status', STATUS_QOS)
        self.level = OK
        self.message = 'starting'
        self.plan_published = False
        self.input_age_s = math.nan
        self._age_fn: Callable[[], float] | None = None
        self._stale_fn: Callable[[], str] | None = None
        self._hold: tuple[int, str, float] | None = None   # level, message, until (monotonic)
        self._published: tuple[int, str] | None = None      # the last (level, message) sent
        from comm_planner.nodes.diagnostics import Diagnostics
        self.diagnostics = Diagnostics(node)   # /diagnostics, published every period
        node.create_timer(period_s, self.tick, clock=steady_clock())

    def age_from(self, fn: Callable[[], float]) -> None:
        """Use `fn()` for input_age_s in every report."""
        self._age_fn = fn

    def stale_when(self, fn: Callable[[], str]) -> None:
        """Report WARN with `fn()`'s reason whenever it is not ''."""
        self._stale_fn = fn

    def hold(self, level: int, message: str, seconds: float) -> None:
        """Keep reporting at least `level` with `message` for `seconds` (or until release)."""
        self._hold = (level, one_line(message), time.monotonic() + seconds)
        self.publish()

    def release(self) -> None:
        self._hold = None

    def set(self, level: int, message: str, plan_published: bool = False,
            input_age_s: float = math.nan, log: bool = True) -> None:
        """Set the state; publish `status` (and log, unless log=False: the caller logs
        throttled) when it changed."""
        message = one_line(message)
        changed = (level, message) != (self.level, self.message)
        self.level, self.message = level, message
        self.plan_published = plan_published
        self.input_age_s = input_age_s
        if changed and log:
            logger = self.node.get_logger()
            if level == OK:   # one call per severity: rclpy keys log calls by call site
                logger.info(f'status: {message}')
            elif level == WARN:
                logger.warning(f'status: {message}')
            else:
                logger.error(f'status: {message}')
        if changed:
            self.publish()

    def reported(self) -> tuple[int, str]:
        """(level, message) as reported: the node's, with the stale and hold overlays."""
        level, message = self.level, self.message
        why = self._stale_fn() if self._stale_fn is not None else ''
        if why:
            level, message = max(level, WARN), why
        if self._hold is not None:
            held_level, held, until = self._hold
            if time.monotonic() >= until:
                self._hold = None
            else:
                level, message = max(level, held_level), f'{held}; {message}'
        return level, message

    def age(self) -> float:
        return float(self._age_fn() if self._age_fn is not None else self.input_age_s)

    def publish(self) -> None:
        """`status` now (the state as reported)."""
        msg = self._cls()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.node = self.node.get_name()
        msg.level, msg.message = self.reported()
        msg.plan_published = self.plan_published
        msg.input_age_s = self.age()
        if self._stale_fn is not None and (msg.level, msg.message) != self._published and \
                self._stale_fn():
            self.node.get_logger().warning(f'status: {msg.message}')
        self._published = (msg.level, msg.message)
        try:
            self.pub.publish(msg)
        except Exception:   # context shut down between timer and publish  # noqa: BLE001
            return

    def tick(self) -> None:
        """Every period: `status` if the reported state changed (the overlays) or once per
        period anyway, and /diagnostics."""
        self.publish()
        level, message = self._published or self.reported()
        try:
            self.diagnostics.publish(level, message, self.age(),
                                     self.node.get_clock().now().to_msg())
        except Exception as exc:  # noqa: BLE001 - a node's key values must not stop its status
            self.node.get_logger().error(f'/diagnostics not published: {type(exc).__name__}: '
                                         f'{exc}', throttle_duration_sec=5.0)


    def force_update(self) -> None:
        """Report now, outside the period (diagnostic_updater's force_update): a node that
        is about to end sends its last state and key values."""
        self.tick()


class InputWatch:
    """When a node's newest input arrived and whether more is expected: what its status calls
    stale. Input is expected while a node publishes the topic and perception_replay has not
    reported 'finished' (the end of a finite replay is idle, not a fault). The node feeds
    `seen()` with every input and `on_status` with the `status` topic."""

    def __init__(self, node: Node, topic: str) -> None:
        self.node, self.topic = node, topic
        self.received_s = math.nan      # time.monotonic() of the newest input
        self.source_finished = ''       # the replay's last 'finished: ...' status, if any

    def seen(self) -> None:
        self.received_s = time.monotonic()

    def age_s(self) -> float:
        """Seconds since the newest input (nan: none yet)."""
        return time.monotonic() - self.received_s

    def on_status(self, msg: Any) -> None:
        if msg.node == 'perception_replay':
            self.source_finished = msg.message if msg.message.startswith('finished') else ''

    def ended(self) -> str:
        """Why no more input is expected ('' = it is)."""
        if self.source_finished:
            return f'perception_replay {self.source_finished}'
        if self.node.count_publishers(self.topic) == 0:
            return f'no {self.topic} publisher'
        return ''

    def stale(self, max_age_s: float) -> str:
        """Why the input is stale ('' = it is not: fresh, none yet, or ended)."""
        if not self.age_s() > max_age_s or self.ended():
            return ''
        return (f'stale input: no {self.topic} for more than max_input_age_s '
                f'({max_age_s:g} s)')


def guarded(fn: Callable[..., None]) -> Callable[..., None]:
    """Wrap a callback so that an unexpected exception is logged (throttled) and the node lives.

    A bad message must never kill a node; expected problems are handled in the callbacks, this
    catches the rest (it is a bug then: the traceback's last line is logged).
    """
    import functools
    import traceback

    @functools.wraps(fn)
    def wrapper(self: Node, *args: object) -> None:
        try:
            fn(self, *args)
        except Exception as exc:  # noqa: BLE001 - survive, report
            tb = traceback.format_exc().strip().splitlines()
            where = tb[-3].strip() if len(tb) >= 3 else ''
            self.get_logger().error(f'{fn.__name__} failed: {type(exc).__name__}: {exc} '
                                    f'({where})', throttle_duration_sec=5.0)
    return wrapper


def run_node(factory: Callable[[], Node], argv: list[str] | None = None) -> int:
    """Create the node (errors during start-up: one clear line, exit 2), spin until shutdown.

    SIGINT / SIGTERM only set a stop flag that the spin loop checks every 0.1 s (rclpy's own
    handlers are off): the interrupt then can never surface as a KeyboardInterrupt in the
    middle of the node's `close()` (if any), which runs before exit. A node sets
    `node.done = True` to end on its own (perception_replay at end of bag). A node with
    `executor_threads` > 1 (the planner: parameter updates served beside the planning) spins in a
    MultiThreadedExecutor of that many threads; its callback groups say what may run together.
    """
    args = sys.argv if argv is None else argv
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    die_with_runner()   # after the handlers: the SIGTERM it may send stops the node cleanly
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = factory()
    except CommPlannerError as exc:
        print(f'error: {exc}', file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    threads = int(getattr(node, 'executor_threads', 1))
    executor = (MultiThreadedExecutor(num_threads=threads) if threads > 1
                else SingleThreadedExecutor())
    executor.add_node(node)
    try:
        while not stop.is_set() and rclpy.ok() and not getattr(node, 'done', False):
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    finally:
        close = getattr(node, 'close', None)
        if close is not None:
            try:
                close()
            except Exception as exc:  # noqa: BLE001 - report, still shut down cleanly
                print(f'{node.get_name()}: error while closing: {exc}', file=sys.stderr)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return int(getattr(node, 'exit_code', 0))
