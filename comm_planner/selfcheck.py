"""Round trip of every custom message between two processes over real DDS (the set-up check).

`python -m comm_planner.selfcheck` builds one instance of each message type of
`comm_planner_msgs` with every field set to a non-default value, starts a second process that
publishes them, receives them here and compares them field by field. It exits 0 when every
message arrived intact and 1 otherwise, naming the type and field that differed.

Discovery stays on loopback: ROS_AUTOMATIC_DISCOVERY_RANGE defaults to LOCALHOST here (an explicit
setting in the environment wins) and the domain is ROS_DOMAIN_ID (default 0).
"""
from __future__ import annotations

import argparse
import functools
import importlib
import itertools
import os
import select
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

MSG_PACKAGE = 'comm_planner_msgs'
TOPIC_PREFIX = 'selfcheck'
_INT_RANGES = {
    'int8': (-128, 127), 'uint8': (0, 255), 'int16': (-2**15, 2**15 - 1), 'uint16': (0, 2**16 - 1),
    'int32': (-2**31, 2**31 - 1), 'uint32': (0, 2**32 - 1), 'int64': (-2**63, 2**63 - 1),
    'uint64': (0, 2**64 - 1), 'octet': (0, 255), 'char': (0, 255),
}


def message_types() -> dict[str, type]:
    """All message classes of comm_planner_msgs, by name (e.g. 'SceneState')."""
    module = importlib.import_module(f'{MSG_PACKAGE}.msg')
    return {name: cls for name, cls in sorted(vars(module).items())
            if isinstance(cls, type) and hasattr(cls, 'get_fields_and_field_types')}


def _message_class(namespaced: Any) -> type:
    module = importlib.import_module('.'.join(namespaced.namespaces))
    return getattr(module, namespaced.name)


def _basic_value(typename: str, k: int) -> Any:
    """A value of a rosidl basic type that differs from its default (0, False, '')."""
    if typename in ('double', 'float', 'long double'):
        return k + 0.25 if typename != 'float' else float(k) + 0.5   # exact in float32 too
    if typename == 'boolean':
        return True
    if typename in _INT_RANGES:
        low, high = _INT_RANGES[typename]
        span = min(high, 250) - max(low, 0)
        return max(low, 0) + 1 + (k % span)
    raise TypeError(f'selfcheck: no sample value for rosidl type {typename!r}')


def _value_for(slot: Any, path: str, counter: Iterator[int]) -> Any:
    from rosidl_parser import definition as d

    if isinstance(slot, d.BasicType):
        return _basic_value(slot.typename, next(counter))
    if isinstance(slot, d.AbstractString):
        return f'{path} #{next(counter)} é'     # non-ASCII: checks the UTF-8 path too
    if isinstance(slot, d.NamespacedType):
        return fill(_message_class(slot)(), path, counter)
    if isinstance(slot, d.AbstractNestedType):
        size = slot.size if isinstance(slot, d.Array) else 2 if isinstance(
            slot.value_type, d.NamespacedType) else 3
        if isinstance(slot, d.BoundedSequence):
            size = min(size, slot.maximum_size)
        return [_value_for(slot.value_type, f'{path}[{i}]', counter) for i in range(size)]
    raise TypeError(f'selfcheck: unsupported field type {slot!r} at {path}')


def fill(msg: Any, path: str = '', counter: Iterator[int] | None = None) -> Any:
    """Set every field of `msg` (recursively) to a deterministic non-default value; return it."""
    counter = itertools.count(1) if counter is None else counter
    for name, slot in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES, strict=True):
        setattr(msg, name, _value_for(slot, f'{path}.{name}' if path else name, counter))
    return msg


def sample_message(name: str) -> Any:
    """The sample instance of comm_planner_msgs/msg/<name> that the round trip sends."""
    return fill(message_types()[name](), name)


def differences(expected: Any, actual: Any, path: str) -> list[str]:
    """Field-by-field comparison; one line per leaf that differs (empty when equal)."""
    if hasattr(expected, 'get_fields_and_field_types'):
        if type(actual) is not type(expected):
            return [f'{path}: expected {type(expected).__name__}, got {type(actual).__name__}']
        out: list[str] = []
        for name in expected.get_fields_and_field_types():
            out += differences(getattr(expected, name), getattr(actual, name), f'{path}.{name}')
        return out
    if isinstance(expected, (list, tuple)) or hasattr(expected, 'tolist'):
        exp, act = list(expected), list(actual)
        if len(exp) != len(act):
            return [f'{path}: expected {len(exp)} elements, got {len(act)}']
        out = []
        for i, (e, a) in enumerate(zip(exp, act, strict=True)):
            out += differences(e, a, f'{path}[{i}]')
        return out
    if expected != actual or type(expected) is not type(actual):
        return [f'{path}: expected {expected!r}, got {actual!r}']
    return []


def count_leaves(msg: Any) -> int:
    if hasattr(msg, 'get_fields_and_field_types'):
        return sum(count_leaves(getattr(msg, n)) for n in msg.get_fields_and_field_types())
    if isinstance(msg, (list, tuple)) or hasattr(msg, 'tolist'):
        return sum(count_leaves(v) for v in msg)
    return 1


def qos() -> Any:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def publish(names: list[str], timeout_s: float) -> int:
    """Publisher role: wait for a subscriber on each topic, publish, stay until stdin closes."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('comm_planner_selfcheck_pub', context=context)
    types = message_types()
    try:
        pubs = {n: node.create_publisher(types[n], f'{TOPIC_PREFIX}/{n}', qos()) for n in names}
        deadline = time.monotonic() + timeout_s
        while any(p.get_subscription_count() == 0 for p in pubs.values()):
            if time.monotonic() > deadline:
                missing = [n for n, p in pubs.items() if p.get_subscription_count() == 0]
                print(f'selfcheck publisher: no subscriber for {missing} within {timeout_s} s',
                      file=sys.stderr)
                return 1
            time.sleep(0.02)   # polling discovery state, not waiting for data
        for name, pub in pubs.items():
            pub.publish(sample_message(name))
        # Keep the participant alive (reliable delivery, transient-local history) until the
        # receiver closes our stdin, or the deadline passes.
        select.select([sys.stdin], [], [], max(0.0, deadline - time.monotonic()))
        return 0
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def spawn_publisher(names: list[str], timeout_s: float,
                    env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
    """Start the publisher role in a separate Python process (full environment inherited)."""
    return subprocess.Popen(
        [sys.executable, '-m', 'comm_planner.selfcheck', '--role', 'publisher',
         '--timeout', str(timeout_s), *names],
        stdin=subprocess.PIPE, env=dict(os.environ) if env is None else env)


def receive(names: list[str], timeout_s: float) -> dict[str, Any]:
    """Subscribe to each type, start the publisher process, return what arrived by name."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('comm_planner_selfcheck_sub', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    types = message_types()
    received: dict[str, Any] = {}
    child = None
    try:
        for name in names:
            node.create_subscription(types[name], f'{TOPIC_PREFIX}/{name}',
                                     functools.partial(received.setdefault, name), qos())
        child = spawn_publisher(names, timeout_s)
        deadline = time.monotonic() + timeout_s
        while len(received) < len(names) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            if child.poll() not in (None, 0):
                break
        return received
    finally:
        if child is not None:
            _stop(child)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


def _stop(child: subprocess.Popen[bytes]) -> None:
    if child.stdin is not None:
        child.stdin.close()
    try:
        child.wait(timeout=10)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m comm_planner.selfcheck',
        description='Send every comm_planner_msgs message between two processes over DDS and '
                    'check each field on arrival.')
    parser.add_argument('types', nargs='*', help='message names (default: all)')
    parser.add_argument('--role', choices=('receiver', 'publisher'), default='receiver',
                        help=argparse.SUPPRESS)
    parser.add_argument('--timeout', type=float, default=60.0, help='seconds (default 60)')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    known = message_types()
    names = args.types or list(known)
    unknown = sorted(set(names) - set(known))
    if unknown:
        print(f'selfcheck: unknown message type(s) {unknown}; {MSG_PACKAGE} has {list(known)}',
              file=sys.stderr)
        return 2
    if args.role == 'publisher':
        return publish(names, args.timeout)
    t0 = time.monotonic()
    received = receive(names, args.timeout)
    failed = 0
    for name in names:
        if name not in received:
            print(f'FAIL {name}: nothing arrived within {args.timeout} s')
            failed += 1
            continue
        expected = sample_message(name)
        diffs = differences(expected, received[name], name)
        if diffs:
            failed += 1
            print(f'FAIL {name}: ' + '; '.join(diffs))
        else:
            print(f'ok   {name}: {count_leaves(expected)} fields intact')
    domain = os.environ.get('ROS_DOMAIN_ID', '0')
    print(f'selfcheck: {len(names) - failed}/{len(names)} message types round-tripped between '
          f'two processes (domain {domain}, {os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}) in '
          f'{time.monotonic() - t0:.1f} s')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
