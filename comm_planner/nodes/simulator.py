"""simulator: the closed loop over ROS (core/sim.py driven by the planner's decisions).

From a pair bag's first frame it publishes `/clock` and `scene_state` for step k, waits for the
planner's `decision` and the belief updater's `beliefs` of that stamp, then executes the first
0.1 s of the chosen candidate (core.sim.Episode.advance: the ego moves, the object model steps,
the leaders follow their log) and publishes step k + 1. The episode is the offline simulator's
(`comm-planner simulate`) step for step: the same core.sim.Episode, only the beliefs and the
plan come over DDS. At the end it writes the episode record (metrics + trace, the JSON of
`simulate`) to `out_path` and, with `exit_at_end`, exits.

Deterministic equality with the offline loop needs the planner to plan step k with the priors
of step k. The planner plans a state on arrival with the newest beliefs it has processed, which
under load may be a few steps old; so the equality holds in the belief updater's per_scene mode
(the priors are the weights file's at every step) and, exactly, with the planner's
use_belief_priors false; in recursive mode the ROS loop may plan with older priors than the
offline loop.

Publishes: scene_state (SceneState), /clock (Clock), status.  Subscribes: decision, beliefs.
"""
from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.node import Node

from comm_planner.closed_loop import WORLDS
from comm_planner.core.names import BELIEF_MODES, LEVEL1_CHOICES, OBJECT_MODELS
from comm_planner.errors import CommPlannerError
from comm_planner.nodes.common import (ERROR, INPUT_QOS, LATEST_QOS, OK, STREAM_QOS,
                                       StatusReporter, ns_to_stamp, run_node, stamp_ns)
from comm_planner.nodes.params import Param, ParamSet

PARAMS = (
    Param('bag', '', 'pair bag folder of the episode.', read_only=True, check=lambda v, _: None
          if v else 'bag is required: the pair bag folder of the episode (-p bag:=bags/S001).'),
    Param('weights_path', '', 'weights file (as the planner; the level1 object and the '
          'lattice); empty = the shipped config/default_weights.yaml.', read_only=True),
    Param('object_model', 'idm', "object model ('sumo': SUMO's driver, world sumo only).",
          choices=OBJECT_MODELS, read_only=True),
    Param('world', 'pure', 'what moves every vehicle but the ego: pure (the logs) or sumo '
          '(Eclipse SUMO, SUMO traffic, nearest leaders; docs/closed_loop.md).',
          choices=WORLDS, read_only=True),
    Param('true_thwf', '', 'level1: the hidden true theta_THWF (a number; empty for the '
          'other models).', read_only=True),
    Param('seed', 0, 'seed of the level1 object.', min=0, max=2**31 - 1, read_only=True),
    Param('duration_s', 15.0, 'episode length [s].', min=0.1, max=3600.0, read_only=True),
    Param('belief_mode', 'per_scene', "the belief updater's mode (recorded in the episode).",
          choices=BELIEF_MODES, read_only=True),
    Param('forgetting', 0.1, "the belief updater's forgetting (recorded).", min=0.0, max=1.0,
          read_only=True),
    Param('level1_choice', 'sample', 'level1: sample its response or take the most probable.',
          choices=LEVEL1_CHOICES, read_only=True),
    Param('out_path', '', 'episode record (JSON) written at the end; empty = none.',
          read_only=True),
    Param('answer_timeout_s', 20.0, 'how long to wait for the decision and beliefs of a step '
          '[s].', min=0.1, max=600.0),
    Param('wait_for_subscribers', 2, 'scene_state subscribers to wait for before the first '
          'step (planner, belief updater).', min=0, max=100),
    Param('wait_timeout_s', 60.0, 'how long to wait for them [s].', min=0.0, max=600.0),
    Param('exit_at_end', True, 'exit when the episode is over.'),
)


def state_msg(ep: Any, t_ns: int, leader_width_m: float) -> Any:
    """SceneState of the episode's current step (leaders: x, y, vx, length; logged ids 0)."""
    from comm_planner_msgs.msg import SceneState, VehicleState
    s = ep.current
    inp = ep.inp
    m = SceneState()
    m.header.stamp = ns_to_stamp(t_ns)
    m.header.frame_id = 'road'
    m.pair_id, m.frame, m.kind = inp.pair_id, int(inp.frame0 + s.k), inp.kind

    def fill(v: Any, vid: int, row: np.ndarray, size: tuple[float, float]) -> None:
        v.id, v.valid = vid, True
        v.x_m, v.y_m, v.vx_mps, v.vy_mps, v.ax_mps2, v.ay_mps2 = (float(x) for x in row)
        v.x_raw_m, v.y_raw_m, v.v_raw_mps, v.a_raw_mps2 = v.x_m, v.y_m, v.vx_mps, v.ax_mps2
        v.length_m, v.width_m = float(size[0]), float(size[1])

    fill(m.ego, 1, s.ego, ep.ego_size)
    fill(m.object, 2, s.obj, inp.obj_size)
    for vid, name in ((3, 'lead_target'), (4, 'lead_origin')):
        lead = getattr(s, name)
        v = getattr(m, name)
        if lead is None:
            v.valid = False
            for f in ('x_m', 'y_m', 'vx_mps', 'vy_mps', 'ax_mps2', 'ay_mps2', 'x_raw_m',
                      'y_raw_m', 'v_raw_mps', 'a_raw_mps2', 'length_m', 'width_m'):
                setattr(v, f, math.nan)
        else:
            fill(v, vid, np.array([lead[0], lead[1], lead[2], 0.0, 0.0, 0.0]),
                 (lead[3], leader_width_m))
    if s.others is not None:   # further vehicles: x, y, vx, length, width (ids from the names)
        others = []
        for name, o in zip(s.others_ids, s.others):
            v = VehicleState()
            vid = name.rpartition('_')[2]
            fill(v, int(vid) if vid.isdigit() else 0, np.array([o[0], o[1], o[2], 0.0, 0.0, 0.0]),
                 (o[3], o[4]))
            others.append(v)
        m.others = others
    r = inp.road
    m.origin_center_y_m, m.target_center_y_m = r.origin_center_y_m, r.target_center_y_m
    m.lane_width_m = r.lane_width_m
    m.origin_lane_end_x_m, m.target_lane_end_x_m = r.origin_lane_end_x_m, r.target_lane_end_x_m
    return m


def beliefs_dict(b: Any) -> dict[str, Any]:
    """Beliefs msg -> the belief updater's output mapping (core.sim.Episode.set_beliefs)."""
    return {'prior_md': np.asarray(b.theta_md.prior), 'post_md': np.asarray(b.theta_md.posterior),
            'prior_thwf': np.asarray(b.theta_thwf.prior),
            'post_thwf': np.asarray(b.theta_thwf.posterior),
            'prejudice': float(b.prejudice_nats), 'observed': b.status.startswith('observed')}


class Simulator(Node):
    def __init__(self) -> None:
        super().__init__('simulator')
        from comm_planner_msgs.msg import Beliefs, Decision, SceneState
        from rosgraph_msgs.msg import Clock

        from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
        from comm_planner.core.sim import Episode, SimConfig
        self._clock_cls = Clock
        self.p = ParamSet(self, PARAMS)
        self.status = StatusReporter(self)
        self.model, _ = load_sim_model(self.p['weights_path'] or None)
        thwf = str(self.p['true_thwf']).strip()
        try:
            true_thwf = float(thwf) if thwf else None
        except ValueError:
            raise CommPlannerError(f'true_thwf {thwf!r} is not a number.') from None
        self.cfg = SimConfig(object_model=self.p['object_model'],
                             true_thwf=true_thwf,
                             seed=self.p['seed'], duration_s=self.p['duration_s'],
                             belief_mode=self.p['belief_mode'], forgetting=self.p['forgetting'],
                             level1_choice=self.p['level1_choice'])
        world = None
        if self.p['world'] == 'sumo':
            from comm_planner.closed_loop.sumo_world import SumoWorld
            world = SumoWorld()
        self.ep = Episode(load_episode_input(self.p['bag']), self.model, self.cfg, world=world)
        self.t0_ns = self.ep.inp.t0_ns
        self.status.diagnostics.values_from(lambda: {'step': self.ep.current.k,
                                                     'steps': self.ep.n_steps})
        self.pub = self.create_publisher(SceneState, 'scene_state', STREAM_QOS)
        self.clock_pub = self.create_publisher(Clock, '/clock', LATEST_QOS)
        self._lock = threading.Lock()
        self._got = threading.Event()
        self._waiting_ns = -1
        self._decision: Any = None
        self._beliefs: Any = None
        self.create_subscription(Decision, 'decision', self._on_decision, INPUT_QOS)
        self.create_subscription(Beliefs, 'beliefs', self._on_beliefs, INPUT_QOS)
        self.done = False
        self.exit_code = 0
        self._stop = threading.Event()
        self.status.set(OK, f'episode of {self.ep.inp.pair_id}, object {self.cfg.object_model}')
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_decision(self, msg: Any) -> None:
        with self._lock:
            if stamp_ns(msg.header.stamp) == self._waiting_ns:
                self._decision = msg
                self._check()

    def _on_beliefs(self, msg: Any) -> None:
        with self._lock:
            if stamp_ns(msg.header.stamp) == self._waiting_ns:
                self._beliefs = msg
                self._check()

    def _check(self) -> None:
        if self._decision is not None and self._beliefs is not None:
            self._got.set()

    def _wait_for_subscribers(self) -> None:
        n = self.p['wait_for_subscribers']
        t_end = time.monotonic() + self.p['wait_timeout_s']
        while self.pub.get_subscription_count() < n and time.monotonic() < t_end:
            if self._stop.wait(0.02):
                return
        if self.pub.get_subscription_count() < n:
            raise CommPlannerError(f'only {self.pub.get_subscription_count()} of {n} '
                                   'scene_state subscribers; is the suite running?')
        # the answers' publishers too (a decision published before we subscribe is lost)
        while (self.count_publishers('decision') < 1 or self.count_publishers('beliefs') < 1) \
                and time.monotonic() < t_end:
            if self._stop.wait(0.02):
                return

    def _exchange(self) -> tuple[Any, Any]:
        """Publish the current step, return (decision, beliefs) of its stamp."""
        ep = self.ep
        t_ns = self.t0_ns + ep.current.k * int(round(ep.dt * 1e9))
        msg = state_msg(ep, t_ns, self.model.core.features.leader_width_m)
        with self._lock:
            self._got.clear()
            self._decision = self._beliefs = None
            self._waiting_ns = t_ns
        self.clock_pub.publish(self._clock_cls(clock=ns_to_stamp(t_ns)))
        self.pub.publish(msg)
        if not self._got.wait(self.p['answer_timeout_s']):
            raise CommPlannerError(
                f'no decision and beliefs for step {ep.current.k} within '
                f'{self.p["answer_timeout_s"]} s (decision: {self._decision is not None}, '
                f'beliefs: {self._beliefs is not None})')
        return self._decision, self._beliefs

    def _run(self) -> None:
        from comm_planner.nodes.convert import planes_from_decision
        ep = self.ep
        try:
            self._wait_for_subscribers()
            while not ep.done and not self._stop.is_set():
                d, b = self._exchange()
                ep.set_beliefs(beliefs_dict(b))
                if not d.valid:
                    ep.stop_reason = f'planner refused step {ep.current.k}: {d.status}'
                    ep.flags.append('planner_refused')
                    break
                ep.current.plan_s = float(d.compute_time_s)
                ep.record_plan(int(d.chosen_index), float(d.chosen_probability),
                               float(d.top_lateral_fraction[0]),
                               planes_from_decision(d).as_dict(), int(d.n_pruned),
                               str(d.fallback))
                ep.advance(int(d.chosen_index), fallback=str(d.fallback),
                           stop_decel_mps2=float(d.fallback_decel_mps2))
                if ep.current.k % 10 == 0:
                    self.status.set(OK, f'step {ep.current.k}/{ep.n_steps}')
            if ep.done and not ep.flags and not self._stop.is_set():
                _, b = self._exchange()    # beliefs of the last instant, as the offline loop
                ep.set_beliefs(beliefs_dict(b))
            self.ep.close()   # the world (SUMO) ends with the episode
            self.write()
            self.get_logger().info(f'episode over: {ep.stop_reason} after {ep.current.k} steps')
            self.status.set(OK, f'finished: {ep.stop_reason}')
        except CommPlannerError as exc:
            self.get_logger().error(str(exc))
            self.status.set(ERROR, str(exc))
            self.exit_code = 2
        if self.p['exit_at_end']:
            self.status.force_update()   # /diagnostics with the final step
            time.sleep(0.2)
            self.done = True

    def write(self) -> None:
        if not self.p['out_path']:
            return
        from comm_planner.io.files import atomic_write_text, json_ready
        rec = self.ep.record()
        rec['source'] = 'ros'
        atomic_write_text(Path(self.p['out_path']),
                          json.dumps(json_ready(rec), allow_nan=False))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def main(args: list[str] | None = None) -> int:
    return run_node(Simulator, args)


if __name__ == '__main__':
    raise SystemExit(main())
