"""Every comm_planner_msgs message crosses real DDS between two processes with its fields intact.

The publisher is a separate Python process (`python -m comm_planner.selfcheck --role publisher`);
this test process subscribes with rclpy, waits for the messages (not a fixed sleep) and compares
every leaf field with the sample it expects. The samples must set every leaf to a non-default
value, so a field that is dropped or zeroed on the way cannot go unnoticed.
"""
from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from comm_planner import selfcheck

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.ros


def leaves(value: Any, path: str = '') -> dict[str, Any]:
    """Flatten a message into {'field.sub[0].x': leaf value}."""
    if hasattr(value, 'get_fields_and_field_types'):
        out: dict[str, Any] = {}
        for name in value.get_fields_and_field_types():
            out |= leaves(getattr(value, name), f'{path}.{name}' if path else name)
        return out
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        out = {f'{path}.len': len(value)}
        for i, v in enumerate(value):
            out |= leaves(v, f'{path}[{i}]')
        return out
    return {path: value}


def test_installed_types_match_msg_files() -> None:
    """The built comm_planner_msgs holds exactly the .msg files of msg_defs/ (no stale build)."""
    files = sorted(p.stem for p in (REPO / 'msg_defs' / 'msg').glob('*.msg'))
    assert files, 'no .msg files under msg_defs/msg'
    assert sorted(selfcheck.message_types()) == files


@pytest.mark.parametrize('name', sorted(selfcheck.message_types()))
def test_sample_sets_every_leaf_to_a_non_default_value(name: str) -> None:
    sample = leaves(selfcheck.sample_message(name))
    default = leaves(selfcheck.message_types()[name]())
    for path, value in sample.items():
        if path.endswith('.len'):
            assert value > 0, f'{name}.{path}: empty sequence in the sample'
        elif path in default:   # fixed-size fields; sequence elements have no default at all
            assert value != default[path], f'{name}.{path} keeps its default {value!r}'


def test_differences_names_the_changed_field() -> None:
    expected = selfcheck.sample_message('SceneState')
    actual = selfcheck.sample_message('SceneState')
    actual.ego.vx_mps = -1.0
    actual.others[1].lane += 1
    assert selfcheck.differences(expected, actual, 'SceneState') == [
        f'SceneState.ego.vx_mps: expected {expected.ego.vx_mps!r}, got -1.0',
        f'SceneState.others[1].lane: expected {expected.others[1].lane!r}, '
        f'got {expected.others[1].lane + 1!r}',
    ]
    assert selfcheck.differences(expected, selfcheck.sample_message('SceneState'), 'S') == []


def _receive_from_child(ros_env: Any, names: list[str], timeout_s: float) -> dict[str, Any]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_env.domain_id)
    node = rclpy.create_node('test_messages_pubsub', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    types = selfcheck.message_types()
    got: dict[str, Any] = {}
    child = None
    try:
        for name in names:
            node.create_subscription(types[name], f'{selfcheck.TOPIC_PREFIX}/{name}',
                                     lambda m, n=name: got.setdefault(n, m), selfcheck.qos())
        child = selfcheck.spawn_publisher(names, timeout_s, env=ros_env.env)
        deadline = time.monotonic() + timeout_s
        while len(got) < len(names) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            assert child.poll() in (None, 0), f'publisher process exited with {child.returncode}'
        return got
    finally:
        if child is not None:
            child.stdin.close()
            child.wait(timeout=20)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_every_message_round_trips_between_processes(ros_env: Any) -> None:
    names = sorted(selfcheck.message_types())
    got = _receive_from_child(ros_env, names, timeout_s=60.0)
    assert sorted(got) == names, f'nothing arrived for {sorted(set(names) - set(got))}'
    for name in names:
        expected, actual = leaves(selfcheck.sample_message(name)), leaves(got[name])
        assert set(actual) == set(expected), name
        for path, value in expected.items():
            arrived = actual[path]
            assert type(arrived) is type(value), f'{name}.{path}: type {type(arrived)}'
            if isinstance(value, float) and math.isnan(value):
                assert math.isnan(arrived), f'{name}.{path}'
            else:
                assert arrived == value, f'{name}.{path}: sent {value!r}, got {arrived!r}'


def test_selfcheck_command_passes(ros_env: Any) -> None:
    """The set-up's main job: both roles in their own processes, exit 0, one line per type."""
    proc = subprocess.run([sys.executable, '-m', 'comm_planner.selfcheck', '--timeout', '60'],
                          env=ros_env.env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for name in selfcheck.message_types():
        assert f'ok   {name}:' in proc.stdout
    assert f'domain {ros_env.domain_id}, LOCALHOST' in proc.stdout


def test_selfcheck_rejects_unknown_type(ros_env: Any) -> None:
    proc = subprocess.run([sys.executable, '-m', 'comm_planner.selfcheck', 'NoSuchMsg'],
                          env=ros_env.env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "unknown message type(s) ['NoSuchMsg']" in proc.stderr
