"""/diagnostics from every node over real DDS, nodes as separate processes.

The suite replays the smallest shipped bag (as fast as the planner answers), then the test
feeds one invalid scene state. Every node publishes diagnostic_msgs/DiagnosticArray on
/diagnostics once per second (a fixed period): the level and message of its `status` topic,
and key values that agree with what the test counts on
the topics and computes itself (the weights file's SHA-256, the last plan's compute time).
"""
from __future__ import annotations

import copy
import hashlib
import math
import time
from pathlib import Path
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
        # at the fixed period, each report carries the level and message the status topic
        # carried then: the last reports are states the status topic had, the last one its
        # last state
        seq = [(st.level, st.message) for st in reports]
        sts = [(bytes([s.level]), s.message) for s in status if s.node == node]
        assert set(seq[-5:]) <= set(sts), (node, seq[-5:], sts[-5:])
        if node != 'perception_replay':   # the replay ends right after its last status
            assert seq[-1] == sts[-1], (node, seq[-5:], sts[-5:])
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


def test_stale_input_and_a_refused_swap_are_reported_as_diagnostic_updater_would(ros_env,
                                                                                 tmp_path):
    """The belief updater, the planner and the monitor get three scene states, then none while
    the probe still publishes scene_state (input expected). Each then reports WARN 'stale
    input' on /diagnostics at the fixed period: one unchanging message, the growing age as the
    input_age_s key value (a number, never nan), reports of a node >= 0.5 s apart by their
    stamps. A weights_path update whose file is not YAML (a parser error of several lines) is
    refused: the planner stays WARN with a single-line reason while it plans again, until a
    good file is swapped in.

    Kills: the stale planner publishing /diagnostics and status at 10 Hz (the age in the
    message text); the belief updater and the monitor OK with stopped input and input_age_s
    nan; a refused swap at WARN for one message only; the parser's multi-line error copied
    into DiagnosticStatus.message."""
    from comm_planner_msgs.msg import Decision, PlannerStatus, SceneState
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    from comm_planner.nodes.common import RECORD_QOS
    from comm_planner.nodes.runner import ProcessGroup

    bag = smallest_bag()
    frames = [m for _, m in scene_state_msgs(bag)]
    good = write_weights(tmp_path / 'good.yaml', bag)
    other = tmp_path / 'other.yaml'
    other.write_text(good.read_text())
    broken = tmp_path / 'broken.yaml'
    broken.write_text('model: [cmirl\n')
    probe = Probe(ros_env.domain_id)
    diags: dict[str, list[Any]] = {n: [] for n in NODES}    # DiagnosticStatus by node
    stamps: dict[str, list[int]] = {n: [] for n in NODES}   # its array's stamp [ns]

    def on_diag(m: Any) -> None:
        for st in m.status:
            node = st.name.split(':')[0].lstrip('/')
            if node in diags:
                diags[node].append(st)
                stamps[node].append(stamp_ns(m.header.stamp))
    probe.subs['/diagnostics'] = probe.node.create_subscription(
        DiagnosticArray, '/diagnostics', on_diag, RECORD_QOS)
    status = probe.collect('status', PlannerStatus)
    decisions = probe.collect('decision', Decision)
    pub = probe.publisher('scene_state', SceneState)
    setp = probe.node.create_client(SetParameters, '/planner/set_parameters')
    group = ProcessGroup(lambda name, line: None)
    common = {'weights_path': str(good), 'stamp_check': 'receipt', 'max_input_age_s': 1.0}
    stale_s = {'belief_updater': 1.0, 'planner': 1.0, 'comm_monitor': 1.0}

    def last(node: str) -> Any:
        return diags[node][-1] if diags[node] else None

    def stale(node: str) -> list[Any]:
        return [d for d in diags[node] if 'stale input' in d.message]

    def set_weights(path: Path) -> Any:
        fut = setp.call_async(SetParameters.Request(parameters=[Parameter(
            name='weights_path', value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                      string_value=str(path)))]))
        probe.spin_until(fut.done, 120.0, 'the set_parameters answer')
        return fut.result().results[0]

    def next_report(node: str, what: str) -> Any:
        n = len(diags[node])
        probe.spin_until(lambda: len(diags[node]) > n, 30.0, what)
        return diags[node][n]

    try:
        start_nodes(group, list(NODES), {
            'belief_updater': common,
            'planner': {**common, 'require_beliefs': False, 'publish_markers': False},
            'comm_monitor': {'max_input_age_s': stale_s['comm_monitor'], 'print': False}})
        probe.wait_matched({'/diagnostics': 3, 'decision': 1}, 180.0)
        probe.wait_subscribed({'scene_state': 2}, 180.0)
        for m in frames[:3]:
            pub.publish(m)
        probe.wait_count(decisions, 3, 'decisions', lambda: group.alive('planner'), 60.0)
        # input stops (the probe still publishes scene_state: more is expected)
        for node in NODES:
            probe.spin_until(lambda n=node: len(stale(n)) >= 3, 60.0, f'{node} stale x3')
        for node in NODES:
            reports = stale(node)
            assert all(d.level == DiagnosticStatus.WARN for d in reports), node
            assert len({d.message for d in reports}) == 1, (node, {d.message for d in reports})
            ages = [float(values(d)['input_age_s']) for d in reports]
            assert all(a > stale_s[node] for a in ages) and ages == sorted(ages), (node, ages)
            assert len(set(ages)) == len(ages), (node, ages)
            # the fixed period (1 s) between consecutive stale reports, by their stamps
            at = [stamps[node][i] for i, d in enumerate(diags[node]) if 'stale input' in
                  d.message]
            gaps = [(t1 - t0) * 1e-9 for t0, t1 in zip(at, at[1:])]
            assert min(gaps) >= 0.5, (node, min(gaps), len(gaps))
        planner_stale = [s.message for s in status if s.node == 'planner'
                         and 'stale input' in s.message]
        assert len(set(planner_stale)) == 1, set(planner_stale)

        # a refused swap: WARN with the reason on one line while the planner plans again
        refused = set_weights(broken)
        assert not refused.successful and str(broken) in refused.reason
        n = len(decisions)
        pub.publish(frames[3])
        probe.wait_count(decisions, n + 1, 'the plan after the refusal',
                         lambda: group.alive('planner'), 60.0)
        assert decisions[-1].valid, decisions[-1].status
        after = next_report('planner', 'a report after the plan')
        after = next_report('planner', 'a second report after the plan')
        assert after.level == DiagnosticStatus.WARN, after.message
        assert 'refused' in after.message and str(broken) in after.message, after.message
        assert '\n' not in after.message and 'the weights in use stay' in after.message
        # a good swap ends the warning about the refused one
        assert set_weights(other).successful
        probe.spin_until(lambda: last('planner') is not None
                         and values(last('planner'))['weights_swaps'] == '1', 30.0,
                         'the swap reported')
        after = next_report('planner', 'a report after the swap')
        assert 'refused' not in after.message, after.message
        for node in NODES:
            assert group.alive(node)
    finally:
        codes = group.stop()
        probe.close()
    assert all(c == 0 for c in codes.values()), codes
