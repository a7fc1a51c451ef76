"""Robustness of the node suite over real DDS, nodes as separate processes.

The test plays the perception (and /clock) itself from a shipped bag's frames, altered per case:
NaN and out-of-range states, stamps from the future and the past, a missing leader, a stalled
publisher, and the restart of one node. Each time the planner publishes no plan from the bad
input and says why (Decision.valid = false + status topic), the reason is logged once
(throttled), and the other nodes keep running.
"""
from __future__ import annotations

import copy
import math
from typing import Any

import pytest
from nodes_support import Probe, scene_state_msgs, smallest_bag, start_nodes, write_weights

from comm_planner.nodes.common import ns_to_stamp, stamp_ns

pytestmark = pytest.mark.ros

NODES = ['belief_updater', 'planner', 'comm_monitor']
MAX_AGE_S = 1.0   # generous: the test machine is shared and loaded


class Rig:
    """Three node processes and the probe that feeds them."""

    def __init__(self, ros_env: Any, tmp_path: Any) -> None:
        from comm_planner_msgs.msg import Beliefs, CommPlanes, Decision, PlannerStatus, SceneState
        from rosgraph_msgs.msg import Clock

        from comm_planner.nodes.runner import ProcessGroup
        bag = smallest_bag()
        self.frames = [m for _, m in scene_state_msgs(bag)]
        self.weights = write_weights(tmp_path / 'weights.yaml', bag)
        self.lines: list[str] = []
        self.group = ProcessGroup(lambda name, line: self.lines.append(f'[{name}] {line}'))
        self.probe = Probe(ros_env.domain_id)
        self.decisions = self.probe.collect('decision', Decision)
        self.beliefs = self.probe.collect('beliefs', Beliefs)
        self.planes = self.probe.collect('comm_planes', CommPlanes)
        self.status = self.probe.collect('status', PlannerStatus)
        self.pub_state = self.probe.publisher('scene_state', SceneState)
        self.pub_clock = self.probe.publisher('/clock', Clock)
        self._clock_cls = Clock
        common = {'use_sim_time': True, 'weights_path': str(self.weights),
                  'max_input_age_s': MAX_AGE_S}
        self.overrides = {'belief_updater': common,
                          'planner': {**common, 'beliefs_wait_s': 1.0},
                          'comm_monitor': {'use_sim_time': True}}
        start_nodes(self.group, NODES, self.overrides)
        self.wait_discovery()
        self.warm_up()

    def wait_discovery(self) -> None:
        n = self.probe.node
        self.probe.spin_until(lambda: n.count_subscribers('scene_state') >= 2
                              and n.count_subscribers('/clock') >= 3
                              and n.count_subscribers('decision') >= 1
                              and n.count_publishers('decision') >= 1
                              and n.count_publishers('beliefs') >= 1
                              and n.count_publishers('comm_planes') >= 1, 180.0, 'discovery')
        self.probe.wait_matched({'decision': 1, 'beliefs': 1, 'comm_planes': 1})
        self.probe.wait_subscribed({'scene_state': 2, '/clock': 3})

    def warm_up(self, attempts: int = 20) -> None:
        """Play frame 0 as another pair, 60 s before the test's frames, until the planner plans
        it from the updater's beliefs. The probe cannot see whether the updater's beliefs
        publisher has matched the planner's subscription (a volatile sample published before
        that is lost, and the planner's first state then waits out max_input_age_s); one
        valid decision shows that it has, and that both nodes' first cycles are behind them.
        Each attempt is 0.1 s later than the one before (never out of order)."""
        t0 = stamp_ns(self.frames[0].header.stamp) - 60_000_000_000
        statuses = []
        for i in range(attempts):
            msg = copy.deepcopy(self.frames[0])
            msg.pair_id = 'WARMUP'
            msg.header.stamp = ns_to_stamp(t0 + i * 100_000_000)
            self.send(msg)
            d = self.decision_for(msg)
            if d.valid:
                return
            statuses.append(d.status)
        pytest.fail(f'no valid decision in {attempts} warm-up frames: {statuses}')

    def send(self, msg: Any, clock_ns: int | None = None) -> None:
        t = stamp_ns(msg.header.stamp) if clock_ns is None else clock_ns
        self.pub_clock.publish(self._clock_cls(clock=ns_to_stamp(t)))
        self.pub_state.publish(msg)

    def decision_for(self, msg: Any, timeout_s: float = 60.0) -> Any:
        t = stamp_ns(msg.header.stamp)

        def found() -> Any:
            return next((d for d in self.decisions if stamp_ns(d.header.stamp) == t), None)
        self.probe.spin_until(lambda: found() is not None, timeout_s, f'decision for {t}')
        return found()

    def play(self, k: int, clock_ns: int | None = None) -> Any:
        """Send frame k (10 Hz pacing is not needed: each waits for its decision)."""
        msg = self.frames[k]
        self.send(msg, clock_ns)
        return self.decision_for(msg)

    def play_valid(self, k: int) -> None:
        """Frame k, which must be planned (the status says why not)."""
        d = self.play(k)
        assert d.valid, f'frame {k}: {d.status}'

    def alive(self) -> None:
        for name in NODES:
            assert self.group.alive(name), (name, self.group.children[name].lines[-10:])

    def planner_status(self, text: str) -> Any:
        return next((s for s in reversed(self.status)
                     if s.node == 'planner' and text in s.message), None)

    def close(self) -> dict[str, int]:
        codes = self.group.stop()
        self.probe.close()
        return codes


@pytest.fixture
def rig(ros_env, tmp_path):
    r = Rig(ros_env, tmp_path)
    yield r
    codes = r.close()
    assert all(c == 0 for c in codes.values()), (codes, r.lines[-30:])


def altered(msg: Any, **changes: Any) -> Any:
    """A copy of a SceneState with dotted fields changed, e.g. {'ego.vx_mps': nan}."""
    m = copy.deepcopy(msg)
    for dotted, value in changes.items():
        obj = m
        *path, last = dotted.split('__')
        for part in path:
            obj = getattr(obj, part)
        setattr(obj, last, value)
    return m


def test_bad_states_and_stamps_get_no_plan_and_the_suite_keeps_running(rig):
    for k in range(3):
        rig.play_valid(k)
    # NaN state: no plan, the reason on the decision and on the status topic, logged once
    nan_msg = altered(rig.frames[3], ego__vx_mps=math.nan)
    rig.send(nan_msg)
    d = rig.decision_for(nan_msg)
    assert not d.valid and 'invalid input' in d.status and 'ego.vx_mps is nan' in d.status
    assert len(d.path.poses) == 0
    rig.probe.spin_until(lambda: rig.planner_status('ego.vx_mps is nan') is not None, 30.0,
                         'planner status naming the NaN')
    s = rig.planner_status('ego.vx_mps is nan')
    assert s.level >= 1 and not s.plan_published and 'no plan published' in s.message
    nan_again = altered(rig.frames[4], ego__vx_mps=math.nan)
    rig.send(nan_again)
    assert not rig.decision_for(nan_again).valid
    # the invalid state reaches the monitor as invalid planes, and the beliefs as invalid
    rig.probe.spin_until(lambda: any(not c.valid and stamp_ns(c.header.stamp) == stamp_ns(
        nan_msg.header.stamp) for c in rig.planes), 30.0, 'invalid planes for the NaN state')
    rig.probe.spin_until(lambda: any(not b.valid and 'is nan' in b.status for b in rig.beliefs),
                         30.0, 'invalid beliefs for the NaN state')
    # out of range: an object at 150 m/s
    fast = altered(rig.frames[5], object__vx_mps=150.0)
    rig.send(fast)
    d = rig.decision_for(fast)
    assert not d.valid and 'object.vx_mps' in d.status and 'outside' in d.status
    # back to good input: plans again
    rig.play_valid(6)
    # from the future: stamped 10 s ahead of the clock
    fut = copy.deepcopy(rig.frames[7])
    fut.header.stamp = ns_to_stamp(stamp_ns(fut.header.stamp) + 10_000_000_000)
    rig.send(fut, clock_ns=stamp_ns(rig.frames[7].header.stamp))
    d = rig.decision_for(fut)
    assert not d.valid and 'from the future' in d.status
    # from the past: a frame older than the newest accepted one (out of order)
    old = rig.frames[2]
    n_before = len(rig.decisions)
    rig.send(old, clock_ns=stamp_ns(rig.frames[7].header.stamp))
    rig.probe.spin_until(lambda: len(rig.decisions) > n_before, 30.0, 'answer to the old frame')
    d = rig.decisions[-1]
    assert stamp_ns(d.header.stamp) == stamp_ns(old.header.stamp)
    assert not d.valid and 'out of order' in d.status
    # missing leaders: planned without them
    no_lead = altered(rig.frames[8], lead_target__valid=False, lead_target__x_m=math.nan,
                      lead_origin__valid=False, lead_origin__x_m=math.nan)
    rig.send(no_lead)
    d = rig.decision_for(no_lead)
    assert d.valid, d.status
    rig.play_valid(9)
    rig.alive()
    # each reason logged once by the planner, although the NaN came twice
    nan_logs = [ln for ln in rig.lines if ln.startswith('[planner]') and 'is nan' in ln]
    assert len(nan_logs) == 1, nan_logs


def test_first_state_of_a_new_pair_is_planned_although_the_clock_lags(rig):
    """/clock and scene_state are separate topics: at a pair change the first state can arrive
    while the clock still shows the previous pair's time, minutes away. Kills: refusing it as
    'stale input' / 'from the future' (one miss every few minutes in the soak). The next state
    of that pair is checked against the clock again."""
    for k in range(3):
        rig.play_valid(k)
    clock_a = stamp_ns(rig.frames[2].header.stamp)
    for i, shift_s in enumerate((-600.0, +600.0)):   # the new pair's log is earlier / later
        first = copy.deepcopy(rig.frames[3 + i])
        first.pair_id = f'S99{i}'
        first.header.stamp = ns_to_stamp(stamp_ns(first.header.stamp) + int(shift_s * 1e9))
        rig.send(first, clock_ns=clock_a)          # the clock has not caught up yet
        d = rig.decision_for(first)
        assert d.valid, d.status
        b = next(b for b in reversed(rig.beliefs)
                 if stamp_ns(b.header.stamp) == stamp_ns(first.header.stamp))
        assert b.valid, b.status
        # the same pair 10 s ahead of the clock is still from the future
        late = copy.deepcopy(first)
        late.header.stamp = ns_to_stamp(stamp_ns(first.header.stamp) + 10_000_000_000)
        rig.send(late, clock_ns=stamp_ns(first.header.stamp))
        d = rig.decision_for(late)
        assert not d.valid and 'from the future' in d.status
        clock_a = stamp_ns(first.header.stamp)
    rig.alive()


def test_stalled_publisher_makes_the_planner_report_stale_input_and_publish_nothing(rig):
    for k in range(4):
        rig.play_valid(k)
    n_decisions = len(rig.decisions)
    # the publisher stalls (no scene_state, no /clock): after max_input_age_s the planner
    # reports stale input on the status topic and publishes no plan
    rig.probe.spin_until(lambda: rig.planner_status('stale input') is not None,
                         MAX_AGE_S + 30.0, 'stale-input status')
    s = rig.planner_status('stale input')
    assert not s.plan_published and s.level >= 1 and s.input_age_s > MAX_AGE_S
    rig.probe.spin_for(1.0)
    assert len(rig.decisions) == n_decisions   # nothing planned from the stale state
    rig.alive()
    # the publisher comes back: plans again
    rig.play_valid(4)


def test_restart_of_one_node_leaves_the_others_running(rig):
    from comm_planner.nodes.suite import node_params_files
    from comm_planner.nodes.runner import node_command
    k = 0

    t0_ns = stamp_ns(rig.frames[0].header.stamp)

    def feed_until(pred: Any, what: str, timeout_s: float = 60.0) -> None:
        """Stream frames at about 10 Hz (restamped 0.1 s apart, cycling through the bag)."""
        nonlocal k
        import time
        t_end = time.monotonic() + timeout_s
        while not pred():
            assert time.monotonic() < t_end, f'timed out waiting for {what}'
            msg = copy.deepcopy(rig.frames[k % len(rig.frames)])
            msg.header.stamp = ns_to_stamp(t0_ns + k * 100_000_000)
            rig.send(msg)
            rig.probe.spin_for(0.1)
            k += 1

    def last_valid() -> bool:
        return bool(rig.decisions) and rig.decisions[-1].valid

    feed_until(last_valid, 'a first valid plan')
    # belief_updater goes away: the planner refuses (no fresh beliefs), the monitor goes on
    rig.group.stop(['belief_updater'])
    n_planes = len(rig.planes)
    feed_until(lambda: bool(rig.decisions) and not rig.decisions[-1].valid
               and 'beliefs' in rig.decisions[-1].status, 'planner refusing without beliefs')
    assert rig.group.alive('planner') and rig.group.alive('comm_monitor')
    feed_until(lambda: len(rig.planes) > n_planes + 2, 'monitor still publishing')
    # restart it: plans again
    rig.group.start('belief_updater', node_command(
        'belief_updater', node_params_files('belief_updater', []),
        rig.overrides['belief_updater']))
    feed_until(lambda: last_valid() and rig.group.alive('belief_updater'), 'plans after restart')
    # the planner restarts: beliefs keep flowing meanwhile, then plans again
    rig.group.stop(['planner'])
    n_beliefs = len(rig.beliefs)
    feed_until(lambda: len(rig.beliefs) > n_beliefs + 2, 'beliefs without the planner')
    assert rig.group.alive('belief_updater') and rig.group.alive('comm_monitor')
    n_decisions = len(rig.decisions)
    rig.group.start('planner', node_command('planner', node_params_files('planner', []),
                                            rig.overrides['planner']))
    feed_until(lambda: len(rig.decisions) > n_decisions and last_valid(),
               'plans from the restarted planner', timeout_s=90.0)
    rig.alive()
