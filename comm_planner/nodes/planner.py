"""planner: the level-2 persuasion planner node (paper 3-3), thin over core.plan
(prepare_scene, plan_prepared).

Loads the weights file (`weights_path`; refuses to start on a missing or invalid file, with the
reason; a runtime update loads, validates and swaps in a new file at a cycle boundary, or
refuses it with the reason: nodes/weights_swap.py), keeps the newest scene state and beliefs,
and plans the newest state as soon as it arrives (and from a `rate_hz` cycle timer, which also
watches for stale input). It never plans on invalid or stale input: such a cycle publishes a
Decision with valid=false and the reason, and the reason goes to `status` (PlannerStatus) as
well.

Input checks (each reason logged once per 5 s, the node keeps running):
  invalid   NaN / inf / out-of-range state, missing ego or object (nodes/checks.check_state);
  future    header stamp more than `future_tolerance_s` ahead of the node's clock;
  past      stamp older than the newest accepted one (out of order);
  stale     newest input older than `max_input_age_s` (stamp vs clock, or time since receipt);
  beliefs   no fresh Beliefs (valid, stamp within max_input_age_s of the state) when
            `require_beliefs` is set.

Publishes: decision (Decision), planned_path (nav_msgs/Path), status (PlannerStatus),
markers (visualization_msgs/MarkerArray).   Subscribes: scene_state, beliefs.
"""
from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup

from comm_planner.core.names import CHOICE_RULES
from comm_planner.errors import CommPlannerError, ConfigError
from comm_planner.nodes import convert
from comm_planner.nodes import planner_model
from comm_planner.nodes import markers
from comm_planner.nodes import checks
from comm_planner.nodes.common import (ERROR, INPUT_QOS, LATEST_QOS, OK, STATUS_QOS, STREAM_QOS,
                                       WARN, InputWatch, StatusReporter, guarded, stamp_ns,
                                       steady_clock)
from comm_planner.nodes.lifecycle import AUTOSTART, Managed
from comm_planner.nodes.params import Param, ParamSet, Throttle
from comm_planner.nodes.weights_swap import WeightsSwap

if TYPE_CHECKING:
    from comm_planner.core.scene import Scene

REFUSED_WARN_S = 60.0   # a refused weights_path update keeps the status WARN this long [s]
PARAMS = (
    Param('weights_path', '', 'weights file (comm_planner.weights/1 YAML); empty = the shipped '
          'config/default_weights.yaml. A live update loads and validates the file and swaps '
          'it in at the next cycle boundary, or refuses it with the reason.'),
    Param('rate_hz', 10.0, 'planning cycle rate [Hz] (stale-input watch and re-planning).',
          min=0.1, max=100.0, read_only=True),
    Param('plan_on_arrival', True, 'plan a new scene state as soon as it arrives (lowest '
          'latency); false = plan only on the cycle timer.'),
    Param('max_input_age_s', 0.35, 'input older than this is stale: no plan [s].',
          min=0.01, max=600.0),
    Param('future_tolerance_s', 0.5, 'stamps further ahead of the clock are rejected [s].',
          min=0.0, max=60.0),
    Param('stamp_check', 'clock', 'age of an input: stamp vs the node clock (use with '
          'use_sim_time or live stamps), or time since receipt only.',
          choices=('clock', 'receipt')),
    Param('require_beliefs', True, 'plan only with fresh beliefs from belief_updater.'),
    Param('beliefs_wait_s', 0.2, 'how long a state waits for its first beliefs (start-up, new '
          'pair, replay looped) [s].',
          min=0.0, max=10.0),
    Param('use_belief_priors', True, 'plan with the priors the beliefs carry (recursive belief '
          'mode carries the posterior forward); false = the weights file priors.'),
    Param('top_k', 5, 'number of most probable candidates reported in the decision.',
          min=1, max=100),
    Param('publish_markers', True, 'publish the lattice / chosen path / responses markers.'),
    Param('markers_every', 5, 'publish the markers with every n-th plan (building them costs '
          'about a third of a cycle; 5 = 2 Hz at 10 Hz planning).', min=1, max=1000),
    Param('frame_id', 'road', 'frame of the published path and markers.'),
    Param('safety_gate', True, 'execute only candidates that pass the safety gate (core.safety, '
          "config/core.yaml safety); false = the game's most probable candidate.",
          read_only=True),
    Param('choice', 'hazard', 'which candidate is executed: the manoeuvre rule until the change '
          "is decided at the model's median decision time over the pair's cycles, then the most "
          'probable change (hazard; core.plan.choose, TacticalState), or the most probable '
          'candidate (candidate), or the most probable one of the more probable manoeuvre, lane '
          'keeping or lane changing (manoeuvre).', choices=CHOICE_RULES, read_only=True),
    Param('override_theta_pride', False, "plan with theta_pride instead of the weights file's "
          '(recorded in the decision: theta_sc, theta_sc_overridden).', read_only=True),
    Param('theta_pride', 0.0, 'theta_pride used when override_theta_pride is set [-].',
          min=-100.0, max=100.0, read_only=True),
    Param('override_theta_inquiry', False, 'plan with theta_inquiry instead of the weights '
          "file's (a planner that chooses to listen more, or less, than the calibrated human).",
          read_only=True),
    Param('theta_inquiry', 0.0, 'theta_inquiry used when override_theta_inquiry is set [-].',
          min=-100.0, max=100.0, read_only=True),
    Param('parameter_thread', False, 'serve parameter updates (a new weights file loaded and '
          'validated) in a second executor thread while planning goes on; false = between '
          'planning callbacks (one thread; under heavy load the two-thread executor answered '
          'beliefs later).', read_only=True),
)


@dataclass
class Input:
    """The newest scene state as received: message, core scene (None if invalid), reason."""

    msg: Any
    scene: Scene | None
    reason: str
    received_s: float   # time.monotonic() at receipt
    planned: bool = False
    clock_ok: bool = True   # False for the first state of a pair: its age is judged on receipt


class Planner(Managed):
    """The planner as a managed node (nodes/lifecycle.py): configure loads the weights and
    creates the endpoints, activate starts planning, deactivate stops publishing."""

    # parameter_thread: two executor threads, parameter updates (a weights file loaded and
    # validated) served while the planning callbacks (one mutually exclusive group) go on
    executor_threads = 1

    def __init__(self) -> None:
        super().__init__('planner')
        self.swap = WeightsSwap()
        self.p = ParamSet(self, (*PARAMS, AUTOSTART), before_change=self._before_change)
        self.executor_threads = 2 if self.p['parameter_thread'] else 1
        self.status = StatusReporter(self)
        self.timeline = checks.Timeline()
        self.throttle = Throttle(self)
        self.model: Any = None            # planner_model.Model, loaded by configure
        self.state: Input | None = None
        self.beliefs: Any = None          # newest valid Beliefs
        self.beliefs_refused = ''         # why the newest beliefs were not usable
        self.cycles = 0                   # scene states answered (a Decision published)
        self.plans = 0
        self.counts = {'misses': 0, 'skipped': 0, 'input_gaps': 0, 'inactive_ignored': 0}
        self.cycle_time_s = math.nan
        self.last_frame: tuple[str, int] | None = None   # (pair, frame) of the newest received
        self.watch = InputWatch(self, 'scene_state')   # whether more input is expected
        self.endpoints: tuple[Any, ...] = ()
        self.status.age_from(self.input_age_s)
        self.status.diagnostics.values_from(self.diagnostic_values)
        self.start()

    def load_model(self, path: str) -> planner_model.Model:
        """planner_model.load_planner_model with this planner's settings: the safety gate, and
        theta_pride / theta_inquiry in place of the file's where overridden ('' = the shipped
        weights)."""
        return planner_model.load_planner_model(
            path or None,
            theta_pride=self.p['theta_pride'] if self.p['override_theta_pride'] else None,
            theta_inquiry=self.p['theta_inquiry'] if self.p['override_theta_inquiry'] else None,
            safety_gate=self.p['safety_gate'], choice=self.p['choice'])

    def configure_node(self) -> None:
        """Load and validate the weights (CommPlannerError with the reason), warm up, create
        the publishers, subscriptions and the cycle timer."""
        from comm_planner_msgs.msg import Beliefs, Decision, PlannerStatus, SceneState
        from nav_msgs.msg import Path
        from visualization_msgs.msg import MarkerArray
        self.model = self.load_model(self.p['weights_path'])
        # the choice rule 'hazard' decides the lane change over the cycles of a pair's drive
        # (core.plan.TacticalState: a new pair or time going back starts afresh)
        from comm_planner.core.plan import TacticalState
        self.tactical = TacticalState.for_config(self.model.core) \
            if self.model.core.planner.choice == 'hazard' else None
        self.get_logger().info(f'weights {self.model.path} (model {self.model.name}, id '
                               f'{self.model.weights_id}); lattice {self.model.n_ego} ego x '
                               f'{self.model.n_obj} object candidates')
        convert.warm_up(self.model)
        self.pub_decision = self.create_publisher(Decision, 'decision', STREAM_QOS)
        self.pub_path = self.create_publisher(Path, 'planned_path', STREAM_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, 'markers', LATEST_QOS)
        work = MutuallyExclusiveCallbackGroup()   # the planning: never two callbacks at once
        self.endpoints = (
            self.pub_decision, self.pub_path, self.pub_markers,
            self.create_subscription(Beliefs, 'beliefs', self.on_beliefs, INPUT_QOS,
                                     callback_group=work),
            self.create_subscription(SceneState, 'scene_state', self.on_state, INPUT_QOS,
                                     callback_group=work),
            self.create_subscription(PlannerStatus, 'status', self.on_status, STATUS_QOS,
                                     callback_group=work),
            self.create_timer(1.0 / self.p['rate_hz'], self.on_cycle, clock=steady_clock(),
                              callback_group=work))

    def activated(self) -> None:
        self.status.set(OK, 'waiting for scene_state')

    def cleanup_node(self) -> None:
        """Free what configure made: endpoints, weights, the held state and beliefs."""
        self.destroy_entities(*self.endpoints)
        self.endpoints = ()
        self.model = None
        self.state = None
        self.beliefs = None
        self.swap.take()

    # -- input --------------------------------------------------------------------------------
    def clock_age_s(self, stamp: Any) -> float:
        return (self.get_clock().now().nanoseconds - stamp_ns(stamp)) * 1e-9

    def input_age_s(self) -> float:
        if self.state is None:
            return math.nan
        age = time.monotonic() - self.state.received_s
        if self.p['stamp_check'] == 'clock' and self.state.clock_ok:
            clock_age = self.clock_age_s(self.state.msg.header.stamp)
            # a clock that ran far ahead of the wall-time age is another pair's timeline: the
            # replay moved on (its /clock arrives before the next pair's first state) while
            # this state, the last of its pair, waited to be planned: judged by wall time
            if clock_age <= age + checks.CLOCK_NEAR_S:
                age = max(age, clock_age)
        return age

    # -- weights swapped live ---------------------------------------------------------------------
    def _before_change(self, changed: dict[str, Any]) -> str | None:
        """A weights_path update (parameter service thread): load and validate the file; the
        reason when it is refused (the parameter result), else it waits for a cycle boundary."""
        if 'weights_path' not in changed or self.model is None:
            return None   # unconfigured: configure loads it
        path = changed['weights_path']
        reason = self.swap.prepare(path, self.model, self.load_model)
        if reason:
            why = reason.rstrip('.')
            self.get_logger().error(f'{why}; still planning with {self.model.path} '
                                    f'(digest {self.model.weights_id})')
            self.status.hold(WARN, f'{why}; the weights in use stay', REFUSED_WARN_S)
        else:
            self.get_logger().info(f'weights_path {path!r} loaded and valid; swapping it in at '
                                   'the next cycle')
        return reason

    def take_weights(self) -> None:
        """At a cycle boundary (planning thread): swap in validated pending weights."""
        model = self.swap.take()
        if model is None:
            return
        old, self.model = self.model, model
        self.swap.record(self.cycles + 1)
        if self.state is not None and not self.state.planned:   # built with the old model
            self.state.scene, self.state.reason = convert.scene_from_msg(self.state.msg, model)
        text = (f'weights swapped: {model.path} (model {model.name}, digest {model.weights_id}; '
                f'was {old.weights_id}) from cycle {self.swap.since_cycle}')
        self.get_logger().info(text)
        self.status.release()
        self.status.set(OK, text, log=False)

    @guarded
    def on_state(self, msg: Any) -> None:
        self.count_gap(msg)
        if not self.active:   # inactive: nothing is published; the state held stays
            self.counts['inactive_ignored'] += 1
            return
        self.take_weights()
        t_ns = stamp_ns(msg.header.stamp)
        last = self.state.msg if self.state is not None else None
        # a pair's first states start a new timeline: /clock and scene_state are separate
        # topics, so the clock may still show the previous pair's time (checks.Timeline)
        now = self.get_clock().now().nanoseconds
        accepted = stamp_ns(last.header.stamp) if last is not None and \
            last.pair_id == msg.pair_id else None
        fresh = not self.timeline.judge(msg, now, self.p['future_tolerance_s'], accepted)
        clock = self.p['stamp_check'] == 'clock' and not fresh
        reason = checks.check_stamp(
            t_ns, None if last is None else stamp_ns(last.header.stamp),
            last is not None and last.pair_id == msg.pair_id and not self.timeline.new_pass,
            now if clock else None,
            self.p['future_tolerance_s'])
        if reason:   # keep the newest good state; answer this one
            self.refuse(msg, reason)
            return
        scene, reason = convert.scene_from_msg(msg, self.model)
        if self.state is not None and not self.state.planned:   # never silently dropped
            self.state.planned = True
            self.counts['skipped'] += 1
            self.refuse(self.state.msg, 'skipped: a newer scene_state arrived before this one '
                                        'could be planned (waiting for beliefs, or busy)')
        self.state = Input(msg, scene, reason, time.monotonic(), clock_ok=not fresh)
        if self.p['plan_on_arrival']:
            self.try_plan()

    def count_gap(self, msg: Any) -> None:
        """Count scene states that never arrived (frame numbers skipped within a pair: a queue
        that overflowed, a lost sample) and say so: a planner that falls behind is reported,
        never silent."""
        last = self.last_frame
        self.last_frame = (msg.pair_id, int(msg.frame))
        if last is not None and last[0] == msg.pair_id and msg.frame > last[1] + 1:
            n = int(msg.frame) - last[1] - 1
            self.counts['input_gaps'] += n
            self.throttle.warn('input gap', f'{n} scene_state frame(s) of {msg.pair_id} never '
                                            f'arrived before frame {msg.frame} (fell behind?); '
                                            f'{self.counts["input_gaps"]} so far')

    def diagnostic_values(self) -> dict[str, Any]:
        """The planner's key values on /diagnostics (diagnostics.VALUE_KEYS['planner'])."""
        from comm_planner.nodes.diagnostics import model_values
        return {'cycle_time_s': self.cycle_time_s, 'cycles': self.cycles, 'plans': self.plans,
                **self.counts, **model_values(self.model), **self.swap.values()}

    @guarded
    def on_beliefs(self, msg: Any) -> None:
        if not self.active:
            return
        # invalid beliefs answer an input the planner refuses as well: keep the last valid ones
        if not msg.valid:
            self.beliefs_refused = msg.status
            return
        g = self.model.game
        reason = (checks.check_belief(msg.theta_md, len(g.md_centers), 'theta_md')
                  or checks.check_belief(msg.theta_thwf, len(g.thwf_centers), 'theta_thwf'))
        if reason:
            self.throttle.warn(None, f'beliefs unusable: {reason}')
            self.beliefs_refused = reason
            return
        self.beliefs = msg
        if self.state is not None and not self.state.planned and self.p['plan_on_arrival']:
            self.try_plan()

    @guarded
    def on_status(self, msg: Any) -> None:
        """Notes when perception_replay reports that a finite replay has ended."""
        self.watch.on_status(msg)

    # -- cycle ----------------------------------------------------------------------------------
    @guarded
    def on_cycle(self) -> None:
        if not self.active:
            return
        self.take_weights()
        s = self.state
        if s is None:
            return
        if not s.planned:
            self.try_plan(timer=True)
        elif self.input_age_s() > self.p['max_input_age_s'] and self.watch.ended():
            # the end of a finite replay is expected: idle, not a warning
            self.status.set(OK, f'idle: input ended ({self.watch.ended()})',
                            plan_published=False)
        elif self.input_age_s() > self.p['max_input_age_s']:
            # no number that changes in the message (the age is the input_age_s key value):
            # the status changes when the state does, not at every cycle
            reason = (f'stale input: no scene_state for more than max_input_age_s '
                      f'({self.p["max_input_age_s"]:g} s); no plan published')
            self.throttle.warn('stale input', reason)
            self.status.set(WARN, reason, plan_published=False, log=False)

    def beliefs_problem(self, state_msg: Any) -> str | None:
        """Why the current beliefs cannot be used for this state (None = usable)."""
        if not self.p['require_beliefs']:
            return None
        b = self.beliefs
        if b is None:
            return 'no beliefs received yet (is belief_updater running?)' + (
                f'; last refused: {self.beliefs_refused}' if self.beliefs_refused else '')
        lag_s = (stamp_ns(state_msg.header.stamp) - stamp_ns(b.header.stamp)) * 1e-9
        if lag_s > self.p['max_input_age_s'] or lag_s < -self.p['max_input_age_s']:
            return (f'stale beliefs: {lag_s:.2f} s apart from the scene state (> '
                    f'max_input_age_s {self.p["max_input_age_s"]})')
        return None

    def beliefs_pending(self, state_msg: Any) -> bool:
        """Whether the beliefs for `state_msg` may simply not have arrived yet: none so far, or
        the newest belong to another pair or to a later time (the replay started a new pair,
        looped or restarted). A belief updater that falls behind is not pending but stale."""
        b = self.beliefs
        return (b is None or b.pair_id != state_msg.pair_id
                or stamp_ns(b.header.stamp) > stamp_ns(state_msg.header.stamp))

    def try_plan(self, timer: bool = False) -> None:
        s = self.state
        if s is None or s.planned:
            return
        if s.reason:
            s.planned = True
            self.refuse(s.msg, f'invalid input: {s.reason}')
            return
        age = self.input_age_s()
        if age > self.p['max_input_age_s']:
            s.planned = True
            self.refuse(s.msg, f'stale input: scene_state is {age:.2f} s old (> '
                               f'max_input_age_s {self.p["max_input_age_s"]})')
            return
        problem = self.beliefs_problem(s.msg)
        if problem and self.beliefs_pending(s.msg) and \
                time.monotonic() - s.received_s < self.p['beliefs_wait_s']:
            return   # wait a little for the first beliefs of this pair / of this pass
        if problem:
            s.planned = True
            self.refuse(s.msg, problem)
            return
        s.planned = True
        self.plan(s)

    def plan(self, s: Input) -> None:
        assert s.scene is not None, 'an input without a scene is refused before planning'
        t0 = time.perf_counter()
        try:
            priors = (planner_model.priors_from_beliefs(self.beliefs)
                      if self.p['use_belief_priors'] and self.beliefs is not None else None)
            result, obj_prej, feats = convert.plan(s.scene, self.model, priors, self.p['top_k'],
                                                   self.tactical)
        except (CommPlannerError, ValueError, RuntimeError) as exc:
            self.refuse(s.msg, f'planning failed: {exc}')
            return
        dt = time.perf_counter() - t0
        self.cycle_time_s = dt
        decision = convert.decision_msg(s.msg, result, obj_prej, self.model, self.p['frame_id'],
                                        dt, self.tactical)
        self.pub_decision.publish(decision)
        self.cycles += 1
        self.pub_path.publish(decision.path)
        if self.p['publish_markers'] and self.plans % self.p['markers_every'] == 0:
            self.pub_markers.publish(markers.plan_markers(s.msg, result, feats,
                                                                  self.p['frame_id']))
        self.plans += 1
        self.status.set(OK, 'planning', plan_published=True, input_age_s=self.input_age_s())

    def refuse(self, msg: Any, reason: str) -> None:
        """No plan for this state: Decision(valid=false, status=reason) and the status topic."""
        self.throttle.warn(re.sub(r'[-+]?\d+(\.\d+)?', '#', reason),
                           f'no plan for {msg.pair_id} frame {msg.frame}: {reason}')
        self.pub_decision.publish(convert.refusal_msg(msg, reason, self.model))
        self.cycles += 1
        self.counts['misses'] += 1
        level = ERROR if reason.startswith('planning failed') else WARN
        self.status.set(level, f'no plan published: {reason}', plan_published=False,
                        input_age_s=self.input_age_s(), log=False)


def main(args: list[str] | None = None) -> int:
    from comm_planner.nodes.common import run_node
    return run_node(Planner, args)


if __name__ == '__main__':
    raise SystemExit(main())


__all__ = ['Planner', 'PARAMS', 'ConfigError', 'main']
