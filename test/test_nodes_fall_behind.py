"""A planner that falls behind says so, over real DDS: no scene state is lost unseen.

The planner answers a pair's first frame, then its process is stopped (SIGSTOP) while the test
publishes the rest of the pair's frames, then continued: its input queue (INPUT_QOS, keep last
100) cannot hold them all, so DDS drops the oldest. Every frame is accounted for: each one the
planner received has its Decision, and each one it never received is counted in /diagnostics
`input_gaps` (and logged), so decisions plus gaps equal the frames published.
"""
from __future__ import annotations

import os
import signal
from typing import Any

import pytest
from nodes_support import Probe, scene_state_msgs, smallest_bag, start_nodes, write_weights

pytestmark = pytest.mark.ros


def test_a_planner_that_fell_behind_counts_what_it_never_received(ros_env, tmp_path):
    from comm_planner_msgs.msg import Decision, SceneState
    from diagnostic_msgs.msg import DiagnosticArray

    from comm_planner.nodes.common import RECORD_QOS
    from comm_planner.nodes.runner import ProcessGroup

    bag = smallest_bag()
    frames = [m for _, m in scene_state_msgs(bag)]
    weights = write_weights(tmp_path / 'w.yaml', bag)
    probe = Probe(ros_env.domain_id)
    decisions = probe.collect('decision', Decision)
    diags: list[dict[str, str]] = []
    probe.subs['/diagnostics'] = probe.node.create_subscription(
        DiagnosticArray, '/diagnostics', lambda m: diags.extend(
            {kv.key: kv.value for kv in s.values} for s in m.status
            if s.name == '/planner: status'), RECORD_QOS)
    pub = probe.publisher('scene_state', SceneState)
    lines: list[str] = []
    group = ProcessGroup(lambda name, line: lines.append(line))
    try:
        start_nodes(group, ['planner'], {'planner': {
            'weights_path': str(weights), 'require_beliefs': False, 'stamp_check': 'receipt',
            'max_input_age_s': 600.0, 'publish_markers': False}})
        probe.wait_matched({'decision': 1, '/diagnostics': 1}, 180.0)
        probe.wait_subscribed({'scene_state': 1}, 180.0)
        pub.publish(frames[0])   # a frame before the stall: later losses are gaps after it
        probe.wait_count(decisions, 1, 'the first decision', lambda: True, 120.0)
        pid = group.children['planner'].proc.pid
        os.kill(pid, signal.SIGSTOP)
        try:
            for m in frames[1:]:
                pub.publish(m)
            probe.spin_for(1.0)
        finally:
            os.kill(pid, signal.SIGCONT)

        def settled(d: dict[str, Any]) -> bool:
            return int(d['cycles']) + int(d['input_gaps']) == len(frames)
        try:
            probe.spin_until(lambda: bool(diags) and settled(diags[-1]), 240.0,
                             'every frame answered or counted as never received')
        except AssertionError:
            raise AssertionError(f'{len(frames)} frames, {len(decisions)} decisions, last '
                                 f'diagnostics {diags[-1:]}') from None
        probe.spin_for(1.0)
        assert group.alive('planner')
    finally:
        codes = group.stop()
        probe.close()
    assert codes['planner'] == 0
    last = diags[-1]
    gaps = int(last['input_gaps'])
    assert gaps > 0, 'the planner did not fall behind: the test did not test anything'
    assert len(decisions) == int(last['cycles']) == len(frames) - gaps
    assert decisions[-1].header.stamp == frames[-1].header.stamp   # the newest is never lost
    assert any('never arrived' in line for line in lines)
