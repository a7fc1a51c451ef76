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
