"""The node suite across processes over real DDS: replay -> belief_updater -> planner -> monitor.

For every scene of a replayed shipped bag, the plane values comm_monitor publishes equal what
the pure core (core.plan.plan_scene) computes offline for the same scene (the online scene of
the scene's start frame: its state, leaders extrapolated at constant speed), within 1e-9; and
every decision's executed candidate is the core's, under the default choice rule and under
'hazard', whose state the planner node carries from frame to frame (core.plan.TacticalState).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from nodes_support import Probe, scene_state_msgs, smallest_bag, start_nodes, write_weights

from comm_planner.nodes.common import stamp_ns

pytestmark = pytest.mark.ros

PLANE_FIELDS = ('pride', 'inquiry', 'prejudice', 'pride_min', 'pride_max', 'inquiry_min',
                'inquiry_max', 'prejudice_min', 'prejudice_max', 'pi_tendency', 'pi_intensity',
                'pp_tendency', 'pp_intensity')


@pytest.mark.parametrize('choice', ['candidate', 'hazard'])
def test_replayed_bag_planes_equal_offline_core(ros_env, tmp_path, choice):
    from comm_planner_msgs.msg import Beliefs, CommPlanes, Decision, SceneState
    from nav_msgs.msg import Path
    from visualization_msgs.msg import MarkerArray

    from comm_planner.nodes.common import STREAM_QOS

    from comm_planner.core.plan import TacticalState, change_probability, plan_scene
    from comm_planner.io.bagio import load_record
    from comm_planner.nodes import convert
    from comm_planner.nodes import planner_model
    from comm_planner.nodes.runner import ProcessGroup

    bag = smallest_bag()
    weights = write_weights(tmp_path / 'weights.yaml', bag)
    frames = scene_state_msgs(bag)
    record = load_record(bag)

    probe = Probe(ros_env.domain_id)
    states = probe.collect('scene_state', SceneState)
    beliefs = probe.collect('beliefs', Beliefs)
    decisions = probe.collect('decision', Decision)
    planes = probe.collect('comm_planes', CommPlanes)
    paths = probe.collect('planned_path', Path)
    markers = probe.collect('markers', MarkerArray, STREAM_QOS)
    lines: list[str] = []
    group = ProcessGroup(lambda name, line: lines.append(f'[{name}] {line}'))
    common = {'use_sim_time': True, 'weights_path': str(weights), 'max_input_age_s': 30.0}
    try:
        start_nodes(group, ['belief_updater', 'planner', 'comm_monitor'], {
            'belief_updater': common,
            'planner': {**common, 'beliefs_wait_s': 5.0, 'choice': choice},
            'comm_monitor': {'use_sim_time': True}})
        # discovery: every node's subscriptions and publishers are matched with the probe's
        n = probe.node
        probe.spin_until(lambda: n.count_subscribers('scene_state') >= 3
                         and n.count_subscribers('decision') >= 2
                         and n.count_publishers('comm_planes') >= 1
                         and n.count_publishers('beliefs') >= 1, 180.0, 'node discovery')
        probe.wait_matched({'beliefs': 1, 'decision': 1, 'comm_planes': 1, 'planned_path': 1})
        start_nodes(group, ['perception_replay'], {'perception_replay': {
            'bag': str(bag), 'as_fast_as_planner': True, 'planner_timeout_s': 20.0,
            'wait_for_subscribers': 3, 'wait_timeout_s': 300.0}})
        probe.wait_matched({'scene_state': 1})
        probe.wait_count(planes, len(frames), 'plane values',
                         lambda: group.alive('perception_replay'))
        # the last plane value may be taken from the probe's readers before the last scene
        # state or decision (each topic has its own queue): wait for every topic's count
        for box, what in ((states, 'scene states'), (decisions, 'decisions'),
                          (paths, 'planned paths')):
            probe.wait_count(box, len(frames), what, lambda: group.alive('planner'))
        probe.spin_until(lambda: not group.alive('perception_replay'), 30.0,
                         'perception_replay to end at the end of the bag')
        assert group.returncode('perception_replay') == 0
        for name in ('belief_updater', 'planner', 'comm_monitor'):
            assert group.alive(name), f'{name} died: {group.children[name].lines[-5:]}'
    finally:
        codes = group.stop()
        probe.close()
    assert all(c == 0 for c in codes.values()), (codes, lines[-30:])

    # every frame went through the whole pipeline, in order, with valid plans
    stamps = [t for t, _ in frames]
    assert [stamp_ns(m.header.stamp) for m in states] == stamps
    assert [stamp_ns(m.header.stamp) for m in decisions] == stamps
    bad = [(d.pair_id, d.status) for d in decisions if not d.valid]
    assert not bad, bad
    by_stamp = {stamp_ns(c.header.stamp): c for c in planes}
    assert set(by_stamp) == set(stamps)

    # beliefs: probability vectors; prejudice = KL(theta_thwf posterior || prior) >= 0;
    # after the first 3 s the observed motion moves the posteriors off the priors
    moved = 0
    for b in beliefs:
        assert b.valid, b.status
        for bel in (b.theta_md, b.theta_thwf):
            for p in (bel.prior, bel.posterior):
                assert abs(sum(p) - 1.0) < 1e-9 and min(p) >= 0.0
        assert b.prejudice_nats >= 0.0
        assert b.prejudice_nats == pytest.approx(b.theta_thwf.kl_nats, abs=1e-12)
        moved += max(np.abs(np.subtract(bel.posterior, bel.prior)).max()
                     for bel in (b.theta_md, b.theta_thwf)) > 1e-6
    assert moved >= len(beliefs) - 31, (moved, len(beliefs))

    # the equality with the offline core: every frame's executed candidate (the frames in
    # order, the hazard rule's state carried as the node carries it), every scene's planes
    model = planner_model.load_planner_model(weights, choice=choice)
    tactical = TacticalState.for_config(model.core) if choice == 'hazard' else None
    offline_plan, offline_rule = {}, {}
    for t, msg in frames:
        scene, reason = convert.scene_from_msg(msg, model)
        assert not reason, reason
        offline_plan[t] = convert.plan(scene, model, None, 3, tactical)[0]
        if tactical is not None:
            offline_rule[t] = (tactical.p_change, tactical.survival, tactical.decided)
        else:
            pc = change_probability(offline_plan[t].probs, offline_plan[t].lateral_target)
            offline_rule[t] = (pc, 1.0, pc >= 0.5)
        if choice == 'candidate':
            assert offline_plan[t].chosen == plan_scene(scene, model.weights, model.core,
                                                        model.scales).chosen
    assert [d.chosen_index for d in decisions] == [offline_plan[t].chosen for t in stamps]
    # the choice rule's state in every decision: the rule, P(change), survival, decided
    assert {d.choice_rule for d in decisions} == {choice}
    assert [(d.p_change, d.change_survival, d.change_decided) for d in decisions] \
        == [offline_rule[t] for t in stamps]
    if choice == 'hazard':
        surv = [d.change_survival for d in decisions]
        assert all(a >= b for a, b in zip(surv, surv[1:]))
    for s in record.scenes:
        t = int(s['start_stamp_ns'])
        offline = offline_plan[t].planes
        online = by_stamp[t]
        assert online.valid and online.pair_id == record.pair_id
        for name in PLANE_FIELDS:
            want, got = getattr(offline, name), getattr(online, name)
            assert math.isfinite(got)
            assert abs(got - want) <= 1e-9, (s['index'], name, got, want)
    # the chosen path of every plan, and markers for RViz / Foxglove from planner and monitor
    assert [stamp_ns(p.header.stamp) for p in paths] == stamps
    assert all(len(p.poses) == model.n_t for p in paths)
    spaces = {m.ns for a in markers for m in a.markers}
    assert {'lattice', 'chosen', 'object_responses', 'vehicles', 'planes_point'} <= spaces
    # the monitor printed one compact line per cycle
    assert sum(1 for line in lines if line.startswith('[comm_monitor] PI ')) == len(frames)
