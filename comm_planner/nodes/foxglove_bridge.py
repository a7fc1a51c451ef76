"""foxglove_bridge: every topic of the suite over the Foxglove WebSocket protocol, no ROS needed.

The Foxglove SDK (`foxglove-sdk` from PyPI) runs the WebSocket server in this process
(`ws://127.0.0.1:8765` unless `host` / `port` say otherwise). Each topic of the suite (the same
list comm_monitor records, `comm_monitor.RECORD_TOPICS`) is one channel:

  encoding `cdr`, schema encoding `ros2msg`, schema name `pkg/msg/Type`, schema text the
  message definition with its dependencies as the io.msgtypes type store generates it (the
  text the MCAP recordings hold, so a live view and a recording read the same);
  payload the bytes DDS carried (raw subscriptions; nothing is decoded and re-encoded).

Sim time: the server advertises the `time` capability and broadcasts the stamp of every
`/clock` message, and each message's log time is the newest `/clock` stamp (the time source
the broadcasts come from, as the protocol asks), so Foxglove's timeline follows the replay at any
rate. Before the first `/clock` (or with publish_clock off) messages carry the node's clock and
no time is broadcast.

A node of its own rather than a parameter of comm_monitor: serving viewers is I/O that must
never stall the monitor's cycle (a slow client, the server's threads), it runs against any
running suite (a real ROS install included: `ros2 run comm_planner foxglove_bridge`), and only
this process imports the SDK.

Clients: each subscription and unsubscription is logged (a client that disconnects without a
close handshake is unsubscribed by the server); `status` says how many clients are subscribed
and how many messages were forwarded. A port in use stops the node at start-up with the reason
(exit status 2).
"""
from __future__ import annotations

import sys
import threading
from typing import Any, cast

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from comm_planner.errors import ConfigError
from comm_planner.nodes import messages
from comm_planner.nodes.comm_monitor import RECORD_TOPICS
from comm_planner.nodes.common import INPUT_QOS, OK, STATUS_QOS, StatusReporter, guarded, run_node
from comm_planner.nodes.common import steady_clock
from comm_planner.nodes.params import Param, ParamSet

DEFAULT_PORT = 8765   # the Foxglove app's default connection (ws://localhost:8765)
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'


def _check_topics(value: list[str], _: dict) -> str | None:
    unknown = [t for t in value if t not in RECORD_TOPICS]
    if unknown or not value:
        return f'topics: unknown {unknown or "(none given)"}; known: {list(RECORD_TOPICS)}.'
    return None


PARAMS = (
    Param('host', '127.0.0.1', 'address the WebSocket server binds to (loopback unless you '
          'name another).', read_only=True),
    Param('port', DEFAULT_PORT, 'TCP port of the WebSocket server (0 = any free port).',
          min=0, max=65535, read_only=True),
    Param('topics', list(RECORD_TOPICS), "topics to serve (of the suite's topics).",
          read_only=True, check=_check_topics),
    Param('server_name', 'comm_planner', 'name the server gives in its serverInfo.',
          read_only=True),
    Param('message_backlog', 4096, 'outgoing messages buffered per client (the oldest is '
          'dropped when a client falls this far behind).', min=16, max=1_000_000,
          read_only=True),
)


def schema_text(type_name: str) -> str:
    """ros2msg schema of a type: its definition and its dependencies' (MCAP / rosbag2 form)."""
    from comm_planner.io.msgtypes import get_comm_typestore
    text, _ = get_comm_typestore().generate_msgdef(type_name, ros_version=2)
    return text


def topic_qos(topic: str) -> QoSProfile:
    """QoS of the bridge's subscription: compatible with the suite's publisher, deep."""
    if topic == 'status':
        return STATUS_QOS
    if topic == '/clock':
        return QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    return INPUT_QOS


class _Listener:
    """Server callbacks (called on the SDK's threads): who is subscribed to what."""

    def __init__(self, node: FoxgloveBridge) -> None:
        self.node = node
        self.lock = threading.Lock()
        self.subs: set[tuple[int, str]] = set()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.subs.add((client.id, channel.topic))
        self.node.get_logger().info(f'client {client.id} subscribed to {channel.topic}')

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.subs.discard((client.id, channel.topic))
        self.node.get_logger().info(f'client {client.id} unsubscribed from {channel.topic}')

    def counts(self) -> tuple[int, int]:
        """(clients with a subscription, subscriptions)."""
        with self.lock:
            return len({c for c, _ in self.subs}), len(self.subs)


class FoxgloveBridge(Node):
    def __init__(self) -> None:
        super().__init__('foxglove_bridge')
        import foxglove
        from foxglove.websocket import Capability

        from comm_planner.io.msgtypes import get_comm_typestore
        self.p = ParamSet(self, PARAMS)
        self.status = StatusReporter(self)
        self.ts = get_comm_typestore()
        self.listener = _Listener(self)
        self.ctx = foxglove.Context()
        self.clock_ns: int | None = None
        self.forwarded: dict[str, int] = {}
        self.status.diagnostics.values_from(lambda: {
            'clients': self.listener.counts()[0], 'forwarded': sum(self.forwarded.values())})
        host, port = self.p['host'], self.p['port']
        try:
            self.server = foxglove.start_server(
                name=self.p['server_name'], host=host, port=port,
                capabilities=[Capability.Time],
                # the SDK calls the ServerListener callbacks a listener defines (duck typing)
                server_listener=cast('foxglove.ServerListener', self.listener),
                context=self.ctx, message_backlog_size=self.p['message_backlog'])
        except RuntimeError as exc:
            hint = ('the port is in use (another comm-planner run --foxglove or Foxglove '
                    'bridge?): give another with --foxglove-port P or -p port:=P, or 0 for any '
                    'free port' if 'in use' in str(exc) else 'check host and port')
            raise ConfigError(f'cannot serve Foxglove on {host}:{port}: {exc}; {hint}.'
                              ) from exc
        self.url = f'ws://{host}:{self.server.port}'
        self.channels: dict[str, Any] = {}
        for topic in self.p['topics']:
            type_name = RECORD_TOPICS[topic]
            name = self.resolve_topic_name(topic)
            schema = foxglove.Schema(name=type_name, encoding=SCHEMA_ENCODING,
                                     data=schema_text(type_name).encode())
            ch = foxglove.Channel(name, schema=schema, message_encoding=MESSAGE_ENCODING,
                                  context=self.ctx)
            self.channels[name] = ch
            self.forwarded[name] = 0
            cb = self.on_clock if topic == '/clock' else (
                lambda raw, n=name, c=ch: self.forward(n, c, raw))
            self.create_subscription(messages.message_class(type_name), topic, cb,
                                     topic_qos(topic), raw=True)
        self.create_timer(0.5, self.report, clock=steady_clock())
        print(f'foxglove_bridge: serving {len(self.channels)} topics on {self.url}',
              flush=True)
        self.report()

    def log_time_ns(self) -> int:
        return self.clock_ns if self.clock_ns is not None else \
            self.get_clock().now().nanoseconds

    @guarded
    def forward(self, name: str, channel: Any, raw: bytes) -> None:
        channel.log(bytes(raw), log_time=self.log_time_ns())
        self.forwarded[name] += 1

    @guarded
    def on_clock(self, raw: bytes) -> None:
        msg: Any = self.ts.deserialize_cdr(bytes(raw), 'rosgraph_msgs/msg/Clock')
        clock = msg.clock
        self.clock_ns = int(clock.sec) * 1_000_000_000 + int(clock.nanosec)
        self.server.broadcast_time(self.clock_ns)
        self.forward('/clock', self.channels['/clock'], raw)

    def report(self) -> None:
        clients, subs = self.listener.counts()
        self.status.set(OK, f'serving {self.url}: {clients} client(s) subscribed '
                            f'({subs} subscriptions)', log=False)

    def close(self) -> None:
        self.server.stop()
        counts = ', '.join(f'{k} {v}' for k, v in self.forwarded.items())
        print(f'foxglove_bridge: stopped serving {self.url}; forwarded {counts}',
              file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> int:
    return run_node(FoxgloveBridge, args)


if __name__ == '__main__':
    raise SystemExit(main())
