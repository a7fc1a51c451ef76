"""Talking to a running node suite from the command line: print a topic (`comm-planner echo`)
and swap a running planner's weights (`comm-planner set-weights`, nodes/weights_swap.py).
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from collections.abc import Callable
from typing import Any

from comm_planner.errors import CommPlannerError, ConfigError


def _node(name: str) -> tuple[Any, Any, Any]:
    """(context, node, executor) of a command-line node of its own, on loopback unless the
    environment says otherwise."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=[])
    node = rclpy.create_node(name, context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    return ctx, node, executor


def echo_topic(topic_name: str, type_name: str | None = None, count: int = 0,
               timeout_s: float = 0.0, field: str | None = None) -> int:
    """Print the messages of a topic as YAML (or only `field`, dotted) until `count` messages
    or `timeout_s` (0: never); the type from the graph unless `type_name` is given. Exit
    status 1 when fewer than `count` messages came."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from comm_planner.nodes.messages import message_class, msg_to_dict, msg_to_yaml
    ctx, node, executor = _node('comm_planner_echo')
    topic = node.resolve_topic_name(topic_name)
    t_start = time.monotonic()
    n = 0

    def expired() -> bool:
        return bool(timeout_s) and time.monotonic() - t_start > timeout_s

    try:
        type_name = type_name
        while type_name is None:
            types = dict(node.get_topic_names_and_types())
            if topic in types:
                type_name = types[topic][0]
                break
            if expired():
                raise CommPlannerError(f'no publisher of {topic} seen within {timeout_s} s;'
                                       ' give --type or start the publisher.')
            executor.spin_once(timeout_sec=0.1)
        try:
            cls = message_class(type_name)
        except ValueError as exc:
            raise CommPlannerError(str(exc)) from exc
        durability = DurabilityPolicy.VOLATILE
        pubs = node.get_publishers_info_by_topic(topic)
        if pubs and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                        for p in pubs):
            durability = DurabilityPolicy.TRANSIENT_LOCAL
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=durability)
        if topic == '/clock':
            qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)

        def on_msg(msg: Any) -> None:
            nonlocal n
            n += 1
            if field:
                value: Any = msg_to_dict(msg)
                for part in field.split('.'):
                    value = value[part]
                print(value, flush=True)
            else:
                print(msg_to_yaml(msg) + '---', flush=True)

        node.create_subscription(cls, topic, on_msg, qos)
        while ctx.ok() and not (count and n >= count) and not expired():
            executor.spin_once(timeout_sec=0.1)
        if count and n < count:
            print(f'echo: {n} of {count} messages on {topic} before the timeout',
                  file=sys.stderr)
            return 1
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return 0


def set_weights(weights: str | Path, node_name: str = 'planner', timeout_s: float = 60.0) -> int:
    """weights_path of a running planner over its set_parameters service; then wait for the
    planner's /diagnostics to show the new file's digest in use. Exit status 1 on refusal."""
    import hashlib

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    from comm_planner.nodes.diagnostics import DIAGNOSTICS_QOS, DIAGNOSTICS_TOPIC
    path = Path(weights).resolve()
    if not path.is_file():
        raise ConfigError(f'{weights}: no such weights file.')
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    ctx, node, executor = _node('comm_planner_set_weights')
    target = node_name if node_name.startswith('/') else f'/{node_name}'
    t_end = time.monotonic() + timeout_s
    seen: dict[str, str] = {}

    def on_diag(msg: Any) -> None:
        for st in msg.status:
            if st.name == f'{target}: status':
                seen.update({kv.key: kv.value for kv in st.values})
                seen['message'] = st.message

    def spin_until(cond: Callable[[], bool], what: str) -> None:
        while not cond():
            if time.monotonic() > t_end:
                raise CommPlannerError(f'{what} within {timeout_s:g} s (is the planner '
                                       f'running in ROS_DOMAIN_ID '
                                       f'{os.environ.get("ROS_DOMAIN_ID", "0")}?)')
            executor.spin_once(timeout_sec=0.1)

    try:
        node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diag, DIAGNOSTICS_QOS)
        client = node.create_client(SetParameters, f'{target}/set_parameters')
        spin_until(client.service_is_ready, f'no {target}/set_parameters service')
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(path))
        fut = client.call_async(SetParameters.Request(
            parameters=[Parameter(name='weights_path', value=value)]))
        spin_until(fut.done, f'no answer from {target}/set_parameters')
        result = fut.result().results[0]
        if not result.successful:
            print(f'comm-planner set-weights: {target} refused {path}: {result.reason}',
                  file=sys.stderr)
            return 1
        print(f'{target}: weights_path {path} accepted (digest {digest}); waiting for the swap',
              flush=True)
        spin_until(lambda: seen.get('weights_digest') == digest,
                   f'{target} did not report the swap on {DIAGNOSTICS_TOPIC}')
        print(f'{target}: planning with {path} (digest {digest}) from cycle '
              f'{seen.get("weights_since_cycle", "?")}', flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return 0
