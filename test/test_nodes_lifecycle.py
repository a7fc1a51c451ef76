"""Managed nodes over real DDS: the planner and the belief updater walked through every
lifecycle transition over their own lifecycle_msgs services, as a lifecycle manager would.

Started with autostart false and a broken weights file, the node is unconfigured; configure
fails and leaves it unconfigured with the reason in its status and /diagnostics; with a good
file configure succeeds (inactive: endpoints exist, input is not answered), activate answers
input, deactivate stops answering and keeps what the node holds (its counters go on from where
they were after the next activate), cleanup removes the output endpoint and the weights,
shutdown finalizes.
"""
from __future__ import annotations

from typing import Any

import pytest
import yaml
from nodes_support import Probe, scene_state_msgs, smallest_bag, start_nodes, write_weights

pytestmark = pytest.mark.ros

OUTPUT = {'planner': 'decision', 'belief_updater': 'beliefs'}


@pytest.mark.parametrize('node', ['planner', 'belief_updater'])
def test_every_lifecycle_transition(ros_env, tmp_path, node):
    from comm_planner_msgs.msg import Beliefs, Decision, SceneState
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    from comm_planner.nodes.common import RECORD_QOS
    from comm_planner.nodes.runner import ProcessGroup

    bag = smallest_bag()
    frames = [m for _, m in scene_state_msgs(bag)]
    good = write_weights(tmp_path / 'good.yaml', bag)
    data = yaml.safe_load(good.read_text())
    data['theta_sc'].pop('pride')
    broken = tmp_path / 'broken.yaml'
    broken.write_text(yaml.safe_dump(data))

    probe = Probe(ros_env.domain_id)
    out = probe.collect(OUTPUT[node], Decision if node == 'planner' else Beliefs)
    diags: list[Any] = []
    probe.subs['/diagnostics'] = probe.node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: diags.extend(s for s in m.status if s.name == f'/{node}: status'), RECORD_QOS)
    pub = probe.publisher('scene_state', SceneState)
    change = probe.node.create_client(ChangeState, f'/{node}/change_state')
    get = probe.node.create_client(GetState, f'/{node}/get_state')
    setp = probe.node.create_client(SetParameters, f'/{node}/set_parameters')
    group = ProcessGroup(lambda name, line: None)

    def call(client: Any, request: Any) -> Any:
        fut = client.call_async(request)
        probe.spin_until(fut.done, 120.0, f'an answer of {client.srv_name}')
        return fut.result()

    def transition(label: str) -> bool:
        return call(change, ChangeState.Request(transition=Transition(label=label))).success

    def state() -> str:
        return call(get, GetState.Request()).current_state.label

    def value(key: str) -> str:
        return {kv.key: kv.value for kv in diags[-1].values}[key]

    def wait_diag(cond: Any, what: str) -> None:
        probe.spin_until(lambda: bool(diags) and cond(diags[-1]), 30.0, what)

    def n_publishers() -> int:
        return probe.subs[OUTPUT[node]].get_publisher_count()

    params = {'autostart': False, 'weights_path': str(broken), 'stamp_check': 'receipt',
              'max_input_age_s': 30.0}
    if node == 'planner':
        params.update(require_beliefs=False, publish_markers=False)
    try:
        start_nodes(group, [node], {node: params})
        probe.spin_until(lambda: change.service_is_ready() and get.service_is_ready()
                         and setp.service_is_ready(), 180.0, f'the {node} services')
        assert state() == 'unconfigured'
        assert probe.node.count_publishers(OUTPUT[node]) == 0

        # configure with a broken file: refused, still unconfigured, the reason published
        assert not transition('configure')
        assert state() == 'unconfigured'
        wait_diag(lambda d: 'configure failed' in d.message, 'the configure failure')
        assert diags[-1].level == DiagnosticStatus.ERROR
        assert str(broken) in diags[-1].message and 'pride' in diags[-1].message
        assert value('weights_digest') == ''

        string = ParameterType.PARAMETER_STRING
        result = call(setp, SetParameters.Request(parameters=[Parameter(
            name='weights_path', value=ParameterValue(type=string, string_value=str(good)))]))
        assert result.results[0].successful, result.results[0].reason
        assert transition('configure') and state() == 'inactive'
        probe.wait_matched({OUTPUT[node]: 1}, 120.0)
        probe.wait_subscribed({'scene_state': 1}, 120.0)
        wait_diag(lambda d: d.message.startswith('inactive'), 'inactive')
        assert value('weights_digest') != ''

        pub.publish(frames[0])   # inactive: not answered, counted
        probe.spin_for(2.0)
        assert out == []
        wait_diag(lambda d: {kv.key: kv.value for kv in d.values}['inactive_ignored'] == '1',
                  'the ignored state counted')

        assert transition('activate') and state() == 'active'
        for m in frames[1:4]:
            pub.publish(m)
        probe.wait_count(out, 3, f'{OUTPUT[node]} while active', lambda: True, 60.0)
        wait_diag(lambda d: {kv.key: kv.value for kv in d.values}['cycles'] == '3', '3 cycles')

        assert transition('deactivate') and state() == 'inactive'
        pub.publish(frames[4])
        probe.spin_for(2.0)
        assert len(out) == 3   # nothing published while inactive
        assert transition('activate') and state() == 'active'
        pub.publish(frames[5])
        probe.wait_count(out, 4, f'{OUTPUT[node]} after re-activation', lambda: True, 60.0)
        wait_diag(lambda d: {kv.key: kv.value for kv in d.values}['cycles'] == '4',
                  'the counters kept over deactivate / activate')
        assert value('inactive_ignored') == '2'
        assert [o.header.stamp for o in out] == [m.header.stamp for m in (*frames[1:4],
                                                                          frames[5])]

        assert transition('deactivate') and transition('cleanup')
        assert state() == 'unconfigured'
        probe.spin_until(lambda: n_publishers() == 0, 60.0, f'{OUTPUT[node]} to go away')
        wait_diag(lambda d: d.message.startswith('unconfigured'), 'unconfigured')
        assert value('weights_digest') == ''

        assert transition('shutdown') and state() == 'finalized'
        assert group.alive(node)
    finally:
        codes = group.stop()
        probe.close()
    assert codes[node] == 0


# Every transition id of lifecycle_msgs/Transition, and ids no transition has
ALL_IDS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 20, 21, 22, 30, 31, 32, 40, 41, 42, 50,
           51, 52, 60, 61, 62, 97, 98, 99, 255)
ALL_LABELS = ('create', 'configure', 'cleanup', 'activate', 'deactivate', 'shutdown',
              'destroy', 'transition_success', 'transition_failure', 'transition_error',
              'unconfigured_shutdown', 'jump')
# the ROS 2 managed-node design (design.ros2.org/articles/node_lifecycle.html): from each
# primary state, the transition ids and labels it has and the state each leads to
HAS = {'unconfigured': {1: 'inactive', 5: 'finalized'},
       'inactive': {2: 'unconfigured', 3: 'active', 6: 'finalized'},
       'active': {4: 'inactive', 7: 'finalized'},
       'finalized': {}}
HAS_LABELS = {'unconfigured': {'configure', 'shutdown'},
              'inactive': {'cleanup', 'activate', 'shutdown'},
              'active': {'deactivate', 'shutdown'}, 'finalized': set()}


class Lifecycle:
    """A lifecycle manager's client of one managed node process: ChangeState by id or label,
    GetState, each call bounded by `timeout_s` (as Nav2's lifecycle manager without bonds);
    a call fails at once, saying so, when the node's process has ended."""

    def __init__(self, probe: Any, node: str, group: Any, timeout_s: float = 60.0) -> None:
        from lifecycle_msgs.srv import ChangeState, GetState
        self.probe, self.node, self.group, self.timeout_s = probe, node, group, timeout_s
        self.change = probe.node.create_client(ChangeState, f'/{node}/change_state')
        self.get = probe.node.create_client(GetState, f'/{node}/get_state')

    def wait_ready(self) -> None:
        self.probe.spin_until(lambda: self.change.service_is_ready()
                              and self.get.service_is_ready(), 180.0, f'the {self.node} services')

    def call(self, client: Any, request: Any) -> Any:
        fut = client.call_async(request)
        self.probe.spin_until(lambda: fut.done() or not self.group.alive(self.node),
                              self.timeout_s, f'an answer of {client.srv_name}')
        assert fut.done(), f'{self.node} died on {request}'
        return fut.result()

    def by_id(self, tid: int) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        return self.call(self.change, ChangeState.Request(transition=Transition(id=tid))).success

    def by_label(self, label: str) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        return self.call(self.change,
                         ChangeState.Request(transition=Transition(label=label))).success

    def state(self) -> str:
        from lifecycle_msgs.srv import GetState
        return self.call(self.get, GetState.Request()).current_state.label


def managed_params(node: str, weights: Any) -> dict[str, Any]:
    params = {'autostart': False, 'weights_path': str(weights), 'stamp_check': 'receipt',
              'max_input_age_s': 30.0}
    if node == 'planner':
        params.update(require_beliefs=False, publish_markers=False)
    return params


@pytest.mark.parametrize('node', ['planner', 'belief_updater'])
def test_every_transition_id_and_label_from_every_state(ros_env, tmp_path, node):
    """Every (state, transition id) and (state, label) pair over the node's change_state
    service: the transitions a state does not have answer success=false, the node stays in its
    state and alive; the ones it has (sent by id) lead where the design says.

    Kills: ChangeState by an id the state does not have (activate while unconfigured, configure
    while active) raising RCLError out of the service callback, which ended the process
    (ros2/rclpy#1209); planted by serving rclpy's own callback again."""
    from comm_planner.nodes.runner import ProcessGroup
    from nodes_support import Probe

    good = write_weights(tmp_path / 'good.yaml', smallest_bag())
    probe = Probe(ros_env.domain_id)
    group = ProcessGroup(lambda name, line: None)
    lc = Lifecycle(probe, node, group)

    def refuse_all_but_the_state_has(state: str) -> None:
        for tid in ALL_IDS:
            if tid in HAS[state]:
                continue
            assert not lc.by_id(tid), f'{state}: id {tid} answered success'
            assert group.alive(node), f'{node} died on transition id {tid} from {state}'
            assert lc.state() == state, (state, tid)
        for label in ALL_LABELS:
            if label in HAS_LABELS[state]:
                continue
            assert not lc.by_label(label), f'{state}: label {label!r} answered success'
            assert group.alive(node) and lc.state() == state, (state, label)

    try:
        start_nodes(group, [node], {node: managed_params(node, good)})
        lc.wait_ready()
        # unconfigured -> inactive -> active -> inactive -> unconfigured -> inactive -> active
        # -> finalized, every step by id, every other id and label refused on the way
        walk = [1, 3, 4, 2, 1, 3, 7]
        state = lc.state()
        assert state == 'unconfigured'
        seen = set()
        for tid in walk:
            if state not in seen:
                refuse_all_but_the_state_has(state)
                seen.add(state)
            assert lc.by_id(tid), f'{state}: id {tid} refused'
            state = HAS[state][tid]
            assert lc.state() == state
        refuse_all_but_the_state_has('finalized')
        assert seen == {'unconfigured', 'inactive', 'active'}
        assert group.alive(node)
    finally:
        codes = group.stop()
        probe.close()
    assert codes[node] == 0


def test_both_nodes_driven_as_nav2s_lifecycle_manager_does(ros_env, tmp_path):
    """The belief updater and the planner managed as Nav2's lifecycle manager manages its
    nodes without bonds (node_names in order; transitions by id, each followed by get_state
    and bounded by a timeout): startup (configure all, activate all), a second manager's
    startup against the running nodes, pause (deactivate in reverse), resume, reset
    (deactivate, cleanup in reverse), startup again, shutdown (deactivate, cleanup, shutdown
    in reverse). The nodes answer input while active, every call is answered, no node dies,
    and each ends finalized with exit status 0.

    Kills: the second startup's configure (id 1) to an active node ending the process with
    RCLError (ros2/rclpy#1209)."""
    from comm_planner_msgs.msg import Beliefs, Decision, SceneState
    from lifecycle_msgs.msg import Transition as T

    from comm_planner.nodes.runner import ProcessGroup
    from nodes_support import Probe

    bag = smallest_bag()
    frames = [m for _, m in scene_state_msgs(bag)]
    good = write_weights(tmp_path / 'good.yaml', bag)
    names = ['belief_updater', 'planner']
    probe = Probe(ros_env.domain_id)
    beliefs = probe.collect('beliefs', Beliefs)
    decisions = probe.collect('decision', Decision)
    pub = probe.publisher('scene_state', SceneState)
    group = ProcessGroup(lambda name, line: None)
    lcs = {n: Lifecycle(probe, n, group, timeout_s=60.0) for n in names}

    def change_all(tid: int, want: str, order: list[str], expect: bool = True) -> None:
        """Nav2's changeStateForAllNodes: one node after the other, the answer and the state
        checked (a manager that gets success=false reports the node as failed)."""
        for n in order:
            assert lcs[n].by_id(tid) is expect, (n, tid)
            assert lcs[n].state() == want, (n, tid)
            assert group.alive(n), f'{n} died on transition id {tid}'

    def startup() -> None:
        change_all(T.TRANSITION_CONFIGURE, 'inactive', names)
        change_all(T.TRANSITION_ACTIVATE, 'active', names)

    def answered(k: int) -> None:
        """Frame k in, one Beliefs and one Decision out."""
        nb, nd = len(beliefs), len(decisions)
        pub.publish(frames[k])
        probe.wait_count(beliefs, nb + 1, 'beliefs', lambda: group.alive('belief_updater'),
                         60.0)
        probe.wait_count(decisions, nd + 1, 'decisions', lambda: group.alive('planner'), 60.0)

    rev = names[::-1]
    try:
        for n in names:
            start_nodes(group, [n], {n: managed_params(n, good)})
        for n in names:
            lcs[n].wait_ready()
        startup()
        probe.wait_matched({'beliefs': 1, 'decision': 1}, 120.0)
        probe.wait_subscribed({'scene_state': 2}, 120.0)
        answered(0)
        # a second manager (or a restarted one) runs its startup against the running nodes
        change_all(T.TRANSITION_CONFIGURE, 'active', names, expect=False)
        change_all(T.TRANSITION_ACTIVATE, 'active', names, expect=False)
        answered(1)
        change_all(T.TRANSITION_DEACTIVATE, 'inactive', rev)              # pause
        change_all(T.TRANSITION_ACTIVATE, 'active', names)                # resume
        answered(2)
        change_all(T.TRANSITION_DEACTIVATE, 'inactive', rev)              # reset
        change_all(T.TRANSITION_CLEANUP, 'unconfigured', rev)
        startup()
        probe.wait_subscribed({'scene_state': 2}, 120.0)
        probe.wait_matched({'beliefs': 1, 'decision': 1}, 120.0)
        answered(3)
        change_all(T.TRANSITION_DEACTIVATE, 'inactive', rev)              # shutdown
        change_all(T.TRANSITION_CLEANUP, 'unconfigured', rev)
        change_all(T.TRANSITION_UNCONFIGURED_SHUTDOWN, 'finalized', rev)
        change_all(T.TRANSITION_CONFIGURE, 'finalized', names, expect=False)
    finally:
        codes = group.stop()
        probe.close()
    assert codes == {n: 0 for n in names}, codes


@pytest.mark.parametrize('node', ['planner', 'belief_updater'])
@pytest.mark.parametrize('how', ['shutdown', 'cleanup'])
def test_shutdown_and_cleanup_release_the_endpoints(ros_env, tmp_path, node, how):
    """From active, shutdown (or deactivate + cleanup) leaves no output publisher and no input
    subscription of the node in the graph (only the status and /diagnostics stay), so a
    finalized node neither advertises its outputs nor counts the inputs sent to it.

    Kills: on_shutdown keeping the publishers, subscriptions and the cycle timer that
    configure created (the finalized planner still advertised decision, planned_path and
    markers and stayed subscribed to scene_state and beliefs). Cleanup released them before;
    its variant kills a cleanup that keeps the subscriptions (planted: destroy_entities
    skipping them; all four cases failed)."""
    from comm_planner.nodes.runner import ProcessGroup
    from nodes_support import Probe

    good = write_weights(tmp_path / 'good.yaml', smallest_bag())
    probe = Probe(ros_env.domain_id)
    group = ProcessGroup(lambda name, line: None)
    lc = Lifecycle(probe, node, group)
    outputs = ['decision', 'planned_path', 'markers'] if node == 'planner' else ['beliefs']
    inputs = ['scene_state', 'beliefs'] if node == 'planner' else ['scene_state']

    def endpoints() -> dict[str, int]:
        g = probe.node
        return {**{t: len(g.get_publishers_info_by_topic(f'/{t}')) for t in outputs},
                **{t: sum(i.node_name == node for i in g.get_subscriptions_info_by_topic(
                    f'/{t}')) for t in inputs},
                'status': len(g.get_publishers_info_by_topic('/status'))}

    try:
        start_nodes(group, [node], {node: managed_params(node, good)})
        lc.wait_ready()
        assert lc.by_label('configure') and lc.by_label('activate')
        probe.spin_until(lambda: all(endpoints().values()), 60.0, 'the endpoints of the node')
        if how == 'shutdown':
            assert lc.by_label('shutdown') and lc.state() == 'finalized'
        else:
            assert lc.by_label('deactivate') and lc.by_label('cleanup')
            assert lc.state() == 'unconfigured'
        probe.spin_until(lambda: not any(v for k, v in endpoints().items() if k != 'status'),
                         60.0, f'the endpoints to go away after {how}: {endpoints()}')
        assert endpoints()['status'] == 1   # still reports its state
        assert group.alive(node)
    finally:
        codes = group.stop()
        probe.close()
    assert codes[node] == 0
