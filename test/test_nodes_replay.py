"""perception_replay (pair selection, pause, loop, /clock) and the belief_updater's recursive
mode, each node as its own process over real DDS."""
from __future__ import annotations

import numpy as np
import pytest
from nodes_support import BAGS, Probe, scene_state_msgs, smallest_bag, start_nodes, write_weights

from comm_planner.nodes.common import stamp_ns

pytestmark = pytest.mark.ros


def set_param(probe: Probe, node: str, name: str, value: bool) -> None:
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    cli = probe.node.create_client(SetParameters, f'/{node}/set_parameters')
    probe.spin_until(cli.service_is_ready, 60.0, f'{node} parameter service')
    fut = cli.call_async(SetParameters.Request(parameters=[Parameter(
        name=name, value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value))]))
    probe.spin_until(fut.done, 30.0, 'set_parameters answer')
    assert fut.result().results[0].successful, fut.result().results[0].reason


def test_replay_selects_pairs_pauses_resumes_and_publishes_the_clock(ros_env, tmp_path):
    from comm_planner_msgs.msg import SceneState
    from rosgraph_msgs.msg import Clock

    from comm_planner.nodes.runner import ProcessGroup
    small = smallest_bag()
    other = next(b for b in sorted(p.parent for p in BAGS.glob('*/pair.yaml')) if b != small)
    folder = tmp_path / 'bags'
    folder.mkdir()
    for b in (small, other):
        (folder / b.name).symlink_to(b)
    n_small = len(scene_state_msgs(small))
    probe = Probe(ros_env.domain_id)
    states = probe.collect('scene_state', SceneState)
    clock = probe.collect('/clock', Clock)
    lines: list[str] = []
    group = ProcessGroup(lambda name, line: lines.append(line))
    try:
        start_nodes(group, ['perception_replay'], {'perception_replay': {
            'bag': str(folder), 'pairs': [small.name], 'rate': 20.0, 'paused': True,
            'wait_for_subscribers': 1, 'wait_timeout_s': 300.0}})
        probe.wait_matched({'scene_state': 1})
        probe.spin_for(1.5)
        assert states == []   # paused from the start
        set_param(probe, 'perception_replay', 'paused', False)
        probe.spin_until(lambda: len(states) >= 20, 60.0, 'frames after resuming')
        set_param(probe, 'perception_replay', 'paused', True)
        probe.spin_for(0.5)   # frames in flight when the pause took effect
        held = len(states)
        probe.spin_for(1.0)
        assert len(states) == held < n_small
        set_param(probe, 'perception_replay', 'paused', False)
        probe.wait_count(states, n_small, f'scene states of {small.name}',
                         lambda: group.alive('perception_replay'))
        probe.spin_until(lambda: not group.alive('perception_replay'), 120.0,
                         'the end of the selected pair')
    finally:
        group.stop()
        probe.close()
    assert group.returncode('perception_replay') == 0
    assert len(states) == n_small and {m.pair_id for m in states} == {small.name}
    stamps = [stamp_ns(m.header.stamp) for m in states]
    assert stamps == sorted(stamps)
    assert {stamp_ns(c.clock) for c in clock} <= set(stamps) and len(clock) > 0
    assert any(f'playing {small.name}' in ln for ln in lines)
    assert not any(f'playing {other.name}' in ln for ln in lines)


def test_replay_loops(ros_env):
    from comm_planner_msgs.msg import SceneState

    from comm_planner.nodes.runner import ProcessGroup
    bag = smallest_bag()
    n = len(scene_state_msgs(bag))
    probe = Probe(ros_env.domain_id)
    states = probe.collect('scene_state', SceneState)
    group = ProcessGroup(lambda name, line: None)
    try:
        start_nodes(group, ['perception_replay'], {'perception_replay': {
            'bag': str(bag), 'rate': 50.0, 'loop': True, 'wait_for_subscribers': 1,
            'wait_timeout_s': 300.0}})
        probe.wait_count(states, n + 11, 'scene states of two passes',
                         lambda: group.alive('perception_replay'))
        assert group.alive('perception_replay')
    finally:
        codes = group.stop()
        probe.close()
    assert codes['perception_replay'] == 0
    stamps = [stamp_ns(m.header.stamp) for m in states]
    backs = [i for i in range(1, len(stamps)) if stamps[i] < stamps[i - 1]]
    first = stamp_ns(scene_state_msgs(bag)[0][1].header.stamp)
    assert len(backs) == 1 and stamps[backs[0]] == first   # the second pass starts over
    assert backs[0] >= n - 1   # after a full first pass


def test_recursive_beliefs_carry_the_flattened_posterior_forward(ros_env, tmp_path):
    from comm_planner_msgs.msg import Beliefs

    from comm_planner.nodes.runner import ProcessGroup
    bag = smallest_bag()
    weights = write_weights(tmp_path / 'w.yaml', bag)
    frames = [m for _, m in scene_state_msgs(bag)][:40]
    f = 0.25
    probe = Probe(ros_env.domain_id)
    beliefs = probe.collect('beliefs', Beliefs)
    pub = probe.publisher('scene_state', type(frames[0]))
    group = ProcessGroup(lambda name, line: None)
    try:
        start_nodes(group, ['belief_updater'], {'belief_updater': {
            'weights_path': str(weights), 'mode': 'recursive', 'forgetting': f,
            'stamp_check': 'receipt'}})
        probe.spin_until(lambda: pub.get_subscription_count() >= 1, 120.0, 'discovery')
        probe.wait_matched({'beliefs': 1})
        for k, m in enumerate(frames):
            pub.publish(m)
            probe.spin_until(lambda k=k: len(beliefs) > k, 60.0, f'beliefs of frame {k}')
    finally:
        group.stop()
        probe.close()
    p0 = np.full(6, 1.0 / 6.0)
    assert all(b.valid for b in beliefs)
    # prior only for the first 30 frames (no full 3 s window yet)
    for b in beliefs[:30]:
        np.testing.assert_allclose(b.theta_md.prior, p0, atol=1e-15)
        np.testing.assert_allclose(b.theta_md.posterior, b.theta_md.prior, atol=1e-15)
    # then each window's prior is the last posterior flattened towards the prior
    for prev, b in zip(beliefs[30:], beliefs[31:]):
        for name in ('theta_md', 'theta_thwf'):
            post = np.asarray(getattr(prev, name).posterior)
            base = np.asarray(getattr(beliefs[0], name).prior)
            want = post ** (1.0 - f) * base ** f            # p ∝ post^(1-f) p0^f, by hand
            want /= want.sum()
            np.testing.assert_allclose(getattr(b, name).prior, want, atol=1e-12)
    assert any(np.abs(np.subtract(b.theta_thwf.prior, beliefs[0].theta_thwf.prior)).max() > 1e-6
               for b in beliefs[31:])


def test_a_looped_pair_loses_no_frame_at_the_wrap_over_three_wraps(ros_env, tmp_path):
    """A pair played four times in a row (three wraps) to the belief updater and the planner on
    sim time, each frame after its /clock, except the first frame of each new pass, which is
    sent before the rewound /clock (the order a replay's two topics can arrive in). Every frame
    of every pass is answered with valid beliefs and a valid decision.

    Kills: the first frame after a wrap refused as 'out of order: stamp ... older than the newest
    accepted one' while the clock still showed the end of the previous pass (the docs say a
    loop starts afresh)."""
    from comm_planner_msgs.msg import Beliefs, Decision, SceneState
    from rosgraph_msgs.msg import Clock

    from comm_planner.nodes.runner import ProcessGroup

    bag = smallest_bag()
    frames = [m for _, m in scene_state_msgs(bag)][:31]   # one pass: 3 s of the pair
    weights = write_weights(tmp_path / 'weights.yaml', bag)
    probe = Probe(ros_env.domain_id)
    beliefs = probe.collect('beliefs', Beliefs)
    decisions = probe.collect('decision', Decision)
    pub = probe.publisher('scene_state', SceneState)
    clock = probe.publisher('/clock', Clock)
    group = ProcessGroup(lambda name, line: None)
    common = {'use_sim_time': True, 'weights_path': str(weights), 'max_input_age_s': 2.0}
    passes = 4
    try:
        start_nodes(group, ['belief_updater', 'planner'], {
            'belief_updater': common,
            'planner': {**common, 'require_beliefs': False, 'publish_markers': False}})
        probe.wait_matched({'beliefs': 1, 'decision': 1}, 180.0)
        probe.wait_subscribed({'scene_state': 2, '/clock': 2}, 180.0)
        n = 0
        for k in range(passes):
            for i, m in enumerate(frames):
                wrap = k > 0 and i == 0
                if not wrap:
                    clock.publish(Clock(clock=m.header.stamp))
                    probe.spin_for(0.05)
                pub.publish(m)
                n += 1
                probe.wait_count(decisions, n, f'decision {n}', lambda: group.alive('planner'),
                                 60.0)
                probe.wait_count(beliefs, n, f'beliefs {n}',
                                 lambda: group.alive('belief_updater'), 60.0)
                if wrap:   # the rewound clock only now
                    clock.publish(Clock(clock=m.header.stamp))
    finally:
        codes = group.stop()
        probe.close()
    assert codes == {'belief_updater': 0, 'planner': 0}, codes
    refused = [(i, d.status) for i, d in enumerate(decisions) if not d.valid]
    assert not refused, refused
    bad = [(i, b.status) for i, b in enumerate(beliefs) if not b.valid]
    assert not bad, bad
    assert len(decisions) == len(beliefs) == passes * len(frames)
