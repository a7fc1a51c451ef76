"""/diagnostics from every node over real DDS, nodes as separate processes.

The suite replays the smallest shipped bag (as fast as the planner answers), then the test
feeds one invalid scene state. Every node publishes diagnostic_msgs/DiagnosticArray on
/diagnostics: its status level and message with every change (the same sequence as its
`status` topic) and once per second, and key values that agree with what the test counts on
the topics and computes itself (the weights file's SHA-256, the last plan's compute time).
"""
from __future__ import annotations

import copy
import hashlib
import math
import time
from typing import Any

import pytest
from nodes_support import Probe, scene_state_msgs, smallest_bag, start_nodes, write_weights

from comm_planner.nodes.common import ns_to_stamp, stamp_ns

pytestmark = pytest.mark.ros

NODES = ('belief_updater', 'planner', 'comm_monitor')


def values(st: Any) -> dict[str, str]:
    return {kv.key: kv.value for kv in st.values}


def check_endpoints(node: Any, names: tuple[str, ...]) -> None:
    """The running nodes' publishers and subscriptions (names, types, the publishers'
    reliability and durability) are those of nodes/interfaces.TOPICS, the table docs/nodes.md is
    generated from."""
    from comm_planner.nodes.interfaces import TOPICS
    by_name = {('/' + t.name).replace('//', '/'): t for t in TOPICS}
    for name in names:
        pubs = dict(node.get_publisher_names_and_types_by_node(name, '/'))
        subs = dict(node.get_subscriber_names_and_types_by_node(name, '/'))
        for topic, t in by_name.items():
            if name in t.publishers:
                assert pubs.get(topic) == [t.type], (name, topic, pubs.get(topic))
                infos = [i for i in node.get_publishers_info_by_topic(topic)
                         if i.node_name == name]
                q = infos[0].qos_profile   # discovery carries no history / depth
                assert (q.reliability, q.durability) == \
                    (t.qos.reliability, t.qos.durability), (name, topic)
            else:
                assert topic not in pubs, f'{name} publishes {topic}: not in TOPICS'
            if topic in subs:
                assert name in t.subscribers and subs[topic] == [t.type], (name, topic)


def _changes(xs: list[Any]) -> list[Any]:
    """xs with consecutive repeats collapsed (the 1 Hz reports of an unchanged state)."""
    return [x for i, x in enumerate(xs) if i == 0 or x != xs[i - 1]]


def test_every_node_publishes_diagnostics_beside_its_status(ros_env, tmp_path):
    from comm_planner_msgs.msg import Beliefs, CommPlanes, Decision, PlannerStatus, SceneState
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rosgraph_msgs.msg import Clock

    from comm_planner.nodes.common import RECORD_QOS
    from comm_planner.nodes.diagnostics import VALUE_KEYS
    from comm_planner.nodes.runner import ProcessGroup

    bag = smallest_bag()
    frames = [m for _, m in scene_state_msgs(bag)]
    weights = write_weights(tmp_path / 'weights.yaml', bag)
    digest = hashlib.sha256(weights.read_bytes()).hexdigest()[:12]

    probe = Probe(ros_env.domain_id)
    diags: list[tuple[float, Any]] = []   # (arrival time, DiagnosticStatus)
    probe.subs['/diagnostics'] = probe.node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: diags.extend((time.monotonic(), s) for s in m.status), RECORD_QOS)
    status = probe.collect('status', PlannerStatus)
    decisions = probe.collect('decision', Decision)
    beliefs = probe.collect('beliefs', Beliefs)
    planes = probe.collect('comm_planes', CommPlanes)
    pub_state = probe.publisher('scene_state', SceneState)
    pub_clock = probe.publisher('/clock', Clock)
    lines: list[str] = []
    group = ProcessGroup(lambda name, line: lines.append(f'[{name}] {line}'))
    common = {'use_sim_time': True, 'weights_path': str(weights), 'max_input_age_s': 30.0}
    try:
        start_nodes(group, list(NODES), {'belief_updater': common,
                                         'planner': {**common, 'beliefs_wait_s': 5.0},
                                         'comm_monitor': {'use_sim_time': True}})
        probe.wait_matched({'/diagnostics': 3, 'status': 3, 'decision': 1, 'beliefs': 1,
                            'comm_planes': 1}, 180.0)
        probe.wait_subscribed({'scene_state': 2, '/clock': 3}, 180.0)
        start_nodes(group, ['perception_replay'], {'perception_replay': {
            'bag': str(bag), 'as_fast_as_planner': True, 'wait_for_subscribers': 2,
            'wait_timeout_s': 300.0}})
        probe.wait_count(planes, len(frames), 'plane values',
                         lambda: group.alive('perception_replay'))
        probe.spin_until(lambda: not group.alive('perception_replay'), 60.0, 'the replay end')
        # one invalid state after the replay: the planner and the belief updater warn
        bad = copy.deepcopy(frames[-1])
        bad.frame += 3   # two frames never sent: counted as input gaps
        bad.header.stamp = ns_to_stamp(stamp_ns(bad.header.stamp) + 100_000_000)
        bad.ego.vx_mps = math.nan
        pub_clock.publish(Clock(clock=bad.header.stamp))
        pub_state.publish(bad)
        probe.wait_count(decisions, len(frames) + 1, 'the refusal', lambda: True, 60.0)
        t_quiet = time.monotonic()
        probe.spin_for(3.5)   # idle: only the 1 Hz reports
        check_endpoints(probe.node, NODES)
        for name in NODES:
            assert group.alive(name), f'{name} died: {group.children[name].lines[-5:]}'
    finally:
        codes = group.stop()
        probe.close()
    assert all(c == 0 for c in codes.values()), (codes, lines[-30:])

    by_node: dict[str, list[tuple[float, Any]]] = {}
    for t, st in diags:
        by_node.setdefault(st.name, []).append((t, st))
    assert set(by_node) == {f'/{n}: status' for n in (*NODES, 'perception_replay')}, \
        set(by_node)
    for node in (*NODES, 'perception_replay'):
        reports = [st for _, st in by_node[f'/{node}: status']]
        assert all(st.hardware_id == 'comm_planner' for st in reports)
        assert all(set(values(st)) == set(VALUE_KEYS[node]) for st in reports), node
        # level and message follow the status topic, change by change (on change, not only
        # at 1 Hz): with repeats collapsed, the two sequences end alike over the part both
        # probes heard (a loaded machine can match one subscription later than the other)
        seq = _changes([(st.level, st.message) for st in reports])
        sts = _changes([(bytes([s.level]), s.message) for s in status if s.node == node])
        n = min(len(seq), len(sts))
        assert n >= 2 and seq[-n:] == sts[-n:], (node, seq[-5:], sts[-5:])
    # 1 Hz while idle
    for node in NODES:
        idle = [t for t, _ in by_node[f'/{node}: status'] if t > t_quiet + 0.5]
        assert len(idle) >= 2, (node, len(idle))

    planner = [st for _, st in by_node['/planner: status']]
    last = values(planner[-1])
    assert planner[-1].level == DiagnosticStatus.WARN
    assert 'invalid input' in planner[-1].message and 'vx_mps' in planner[-1].message
    assert last['weights_digest'] == digest and last['weights_path'] == str(weights)
    assert 'sigma_next=' in last['reading'] and 'thwf_feature=' in last['reading']
    n_valid = sum(d.valid for d in decisions)
    assert n_valid == len(frames)
    assert int(last['cycles']) == len(decisions)
    assert int(last['plans']) == n_valid
    assert int(last['misses']) == len(decisions) - n_valid == 1
    assert int(last['input_gaps']) == 2 and int(last['skipped']) == 0
    assert any('2 scene_state frame(s)' in line and 'never arrived' in line for line in lines)
    compute_s = [d.compute_time_s for d in decisions if d.valid][-1]
    assert float(last['cycle_time_s']) == pytest.approx(compute_s, rel=1e-5)
    assert any(st.level == DiagnosticStatus.OK and st.message == 'planning' for st in planner)

    bu = values([st for _, st in by_node['/belief_updater: status']][-1])
    assert int(bu['cycles']) == len(beliefs) and int(bu['misses']) == 1
    assert bu['weights_digest'] == digest and bu['mode'] == 'per_scene'
    assert float(bu['cycle_time_s']) > 0.0
    mon = values([st for _, st in by_node['/comm_monitor: status']][-1])
    assert int(mon['cycles']) == len(decisions)
    assert int(mon['valid']) == sum(c.valid for c in planes) == len(frames)
    rp = values([st for _, st in by_node['/perception_replay: status']][-1])
    assert int(rp['played']) == len(frames)
