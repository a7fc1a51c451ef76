"""belief_updater: the two beliefs of the game from the observed motion (paper 3-1, 3-2, 3-4).

For each scene state at time t it publishes `beliefs` (Beliefs):
  theta_md    the object's belief mu(theta_md | zeta_E*) about the ego, where zeta_E* is the ego
              candidate that matches the ego's observed motion over the last horizon [t - T, t];
  theta_thwf  the ego's posterior over the object's theta_THWF after the object's observed
              motion zeta_O* over the same window (eq:preju / eq:obj_clar);
  prejudice   KL(theta_thwf posterior || prior) [nats].
Both come from the core: features (core.features.compute_features, which matches the observed
motion to the lattice) and the game (core.game.play, core.game.prejudice) of the scene that
started at t - T, played with the planner's weights. Until a full window is observed (the first
T seconds of a pair) the posterior equals the prior and `status` says so.

Modes (parameter `mode`):
  per_scene   (default, as the paper) the prior of every window is the weights file's prior;
  recursive   the prior of a window is the previous posterior, flattened towards the weights
              file's prior by `forgetting` in [0, 1]: p ∝ post^(1 - f) * p0^f (f = 1: per_scene).

Subscribes: scene_state.  Publishes: beliefs, status.
"""
from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

import numpy as np

from comm_planner.core.names import BELIEF_MODES
from comm_planner.core.plan import forget
from comm_planner.errors import CommPlannerError
from comm_planner.nodes import convert
from comm_planner.nodes import planner_model
from comm_planner.nodes import checks
from comm_planner.nodes.common import (INPUT_QOS, OK, STATUS_QOS, STREAM_QOS, WARN, InputWatch,
                                       StatusReporter, guarded, run_node, stamp_ns)
from comm_planner.nodes.lifecycle import AUTOSTART, Managed
from comm_planner.nodes.params import Param, ParamSet, Throttle

PARAMS = (
    Param('weights_path', '', 'weights file (as the planner); empty = the shipped '
          'config/default_weights.yaml. Can be changed while unconfigured (lifecycle).'),
    Param('mode', 'per_scene', 'per_scene: fresh prior per window (paper); recursive: carry the '
          'posterior forward with forgetting.', choices=BELIEF_MODES),
    Param('forgetting', 0.1, 'recursive mode: weight of the weights-file prior in the next '
          'prior, p ∝ post^(1-f) p0^f [-].', min=0.0, max=1.0),
    Param('max_input_age_s', 0.35, 'scene states older than this are not used [s].',
          min=0.01, max=600.0),
    Param('future_tolerance_s', 0.5, 'stamps further ahead of the clock are rejected [s].',
          min=0.0, max=60.0),
    Param('stamp_check', 'clock', 'compare stamps with the node clock (sim time / live), or '
          'not at all (receipt).', choices=('clock', 'receipt')),
    Param('window_tolerance_s', 0.02, 'stamp tolerance when assembling the observed window [s].',
          min=0.0, max=0.05),
)


class BeliefUpdater(Managed):
    """The belief updater as a managed node (nodes/lifecycle.py): configure loads the weights
    and creates the endpoints, activate starts answering, deactivate stops publishing."""

    def __init__(self) -> None:
        super().__init__('belief_updater')
        from comm_planner_msgs.msg import Beliefs
        self._beliefs_cls = Beliefs
        self.p = ParamSet(self, (*PARAMS, AUTOSTART), self._on_change,
                          before_change=self._before_change)
        self.status = StatusReporter(self)
        self.counts = {'cycles': 0, 'misses': 0, 'inactive_ignored': 0}
        self.cycle_time_s = math.nan
        self.status.diagnostics.values_from(self.diagnostic_values)
        self.watch = InputWatch(self, 'scene_state')
        self.status.age_from(self.watch.age_s)
        self.status.stale_when(lambda: self.watch.stale(self.p['max_input_age_s'])
                               if self.active else '')
        self.timeline = checks.Timeline()
        self.throttle = Throttle(self)
        self.model: Any = None
        self.endpoints: tuple[Any, ...] = ()
        self.start()

    def configure_node(self) -> None:
        """Load and validate the weights (CommPlannerError with the reason), warm up, create
        the publisher and the subscription."""
        from comm_planner_msgs.msg import Beliefs, PlannerStatus, SceneState
        self.model = planner_model.load_planner_model(self.p['weights_path'] or None)
        g = self.model.game
        self.p0_md = np.asarray(g.p0_md, dtype=np.float64)
        self.p0_thwf = np.asarray(g.p0_thwf, dtype=np.float64)
        self.prior_md, self.prior_thwf = self.p0_md.copy(), self.p0_thwf.copy()
        self.history: deque = deque(maxlen=4 * self.model.n_t)
        convert.warm_up(self.model, beliefs=True)
        self.pub = self.create_publisher(Beliefs, 'beliefs', STREAM_QOS)
        # deep queue: every frame belongs to an observed window, none may be dropped in a burst
        self.endpoints = (self.pub, self.create_subscription(SceneState, 'scene_state',
                                                             self.on_state, INPUT_QOS),
                          # the replay's 'finished': no more input is expected (InputWatch)
                          self.create_subscription(PlannerStatus, 'status', self.on_status,
                                                   STATUS_QOS))

    def activated(self) -> None:
        self.status.set(OK, f'waiting for scene_state (mode {self.p["mode"]})')

    def cleanup_node(self) -> None:
        """Free what configure made: endpoints, weights, the observed history."""
        self.destroy_entities(*self.endpoints)
        self.endpoints = ()
        self.model = None
        self.history = deque()

    def diagnostic_values(self) -> dict[str, Any]:
        """Key values on /diagnostics (diagnostics.VALUE_KEYS['belief_updater'])."""
        from comm_planner.nodes.diagnostics import model_values
        return {'cycle_time_s': self.cycle_time_s, **self.counts, 'mode': self.p['mode'],
                **model_values(self.model)}

    def _before_change(self, changed: dict[str, Any]) -> str | None:
        if 'weights_path' in changed and self.model is not None:
            return ('weights_path can be changed while unconfigured only: deactivate and clean '
                    'up the node first, then configure it again.')
        return None

    def _on_change(self, changed: dict) -> None:
        if 'mode' in changed and self.model is not None:
            self.prior_md, self.prior_thwf = self.p0_md.copy(), self.p0_thwf.copy()

    @guarded
    def on_status(self, msg: Any) -> None:
        self.watch.on_status(msg)

    @guarded
    def on_state(self, msg: Any) -> None:
        self.watch.seen()
        if not self.active:   # inactive: nothing is published; the history held stays
            self.counts['inactive_ignored'] += 1
            return
        t_ns = stamp_ns(msg.header.stamp)
        last = self.history[-1] if self.history else None
        # a pair's first states: the clock may still show the previous pair's time
        now = self.get_clock().now().nanoseconds
        accepted = stamp_ns(last.header.stamp) if last is not None and \
            last.pair_id == msg.pair_id else None
        judge = self.timeline.judge(msg, now, self.p['future_tolerance_s'], accepted)
        clock = self.p['stamp_check'] == 'clock' and judge
        now_ns = now if clock else None
        reason = checks.check_stamp(t_ns, None if last is None else stamp_ns(last.header.stamp),
                                     last is not None and last.pair_id == msg.pair_id
                                     and not self.timeline.new_pass, now_ns,
                                     self.p['future_tolerance_s'])
        if not reason:
            reason = checks.check_state(msg)
        if reason:
            self.throttle.warn(None, f'{msg.pair_id}: {reason}')
            self.publish(msg, None, reason)
            return
        if last is not None and (last.pair_id != msg.pair_id
                                 or t_ns <= stamp_ns(last.header.stamp)):
            self.history.clear()   # another pair, or the replay restarted
            self.prior_md, self.prior_thwf = self.p0_md.copy(), self.p0_thwf.copy()
        self.history.append(msg)   # stale states still belong to the observed motion
        if now_ns is not None and (now_ns - t_ns) * 1e-9 > self.p['max_input_age_s']:
            reason = f'stale: scene_state {(now_ns - t_ns) * 1e-9:.2f} s old'
            self.throttle.warn('stale', f'{msg.pair_id} frame {msg.frame}: {reason}')
            self.publish(msg, None, reason)
            return
        try:
            t0 = time.perf_counter()
            out = self.update(msg)
            self.cycle_time_s = time.perf_counter() - t0
            self.publish(msg, out, '')
        except CommPlannerError as exc:
            self.throttle.warn('core', f'{msg.pair_id} frame {msg.frame}: belief update failed: '
                                       f'{exc}')
            self.publish(msg, None, f'belief update failed: {exc}')

    def window(self, msg: Any) -> list[Any] | None:
        """The n_t states t - T .. t (one per lattice step) of this pair, or None if incomplete."""
        n_t, dt_ns = self.model.n_t, int(round(self.model.lattice.dt_s * 1e9))
        t_ns = stamp_ns(msg.header.stamp)
        tol = self.p['window_tolerance_s'] * 1e9
        by_step: dict[int, Any] = {}
        for m in self.history:
            k = (stamp_ns(m.header.stamp) - t_ns) / dt_ns + (n_t - 1)
            kr = round(k)
            if 0 <= kr < n_t and abs(k - kr) * dt_ns <= tol:
                by_step[kr] = m
        return [by_step[k] for k in range(n_t)] if len(by_step) == n_t else None

    def update(self, msg: Any) -> dict[str, Any] | None:
        """Posteriors from the observed window, or None (prior only) while it is incomplete."""
        win = self.window(msg)
        if win is None:
            return None
        if self.p['mode'] == 'recursive':
            prior_md, prior_thwf = self.prior_md, self.prior_thwf
        else:
            prior_md, prior_thwf = self.p0_md, self.p0_thwf
        out = convert.observed_beliefs(win, self.model, prior_md, prior_thwf)
        if self.p['mode'] == 'recursive':
            f = self.p['forgetting']
            self.prior_md = forget(out['post_md'], self.p0_md, f)
            self.prior_thwf = forget(out['post_thwf'], self.p0_thwf, f)
        return out

    def publish(self, msg: Any, out: dict[str, Any] | None, reason: str) -> None:
        b = self._beliefs_cls()
        b.header = msg.header
        b.pair_id = msg.pair_id
        b.valid = not reason
        g = self.model.game
        if out is None:
            prior_md = self.prior_md if self.p['mode'] == 'recursive' else self.p0_md
            prior_thwf = self.prior_thwf if self.p['mode'] == 'recursive' else self.p0_thwf
            out = {'prior_md': prior_md, 'post_md': prior_md, 'prior_thwf': prior_thwf,
                   'post_thwf': prior_thwf, 'prejudice': 0.0}
            b.status = reason or (f'prior only: less than {self.model.lattice.horizon_s:g} s of '
                                  'motion observed')
        else:
            b.status = f'observed {self.model.lattice.horizon_s:g} s ({self.p["mode"]})'
        b.theta_md = convert.belief_msg('theta_md', g.md_centers, g.md_bins.edges,
                                        out['prior_md'], out['post_md'])
        b.theta_thwf = convert.belief_msg('theta_thwf', g.thwf_centers, g.thwf_bins.edges,
                                          out['prior_thwf'], out['post_thwf'], out['prejudice'])
        b.prejudice_nats = float(out['prejudice'])
        self.pub.publish(b)
        self.counts['cycles'] += 1
        self.counts['misses'] += bool(reason)
        if reason:
            self.status.set(WARN, f'invalid input: {reason}', log=False)   # logged throttled
        else:
            self.status.set(OK, b.status)


def main(args: list[str] | None = None) -> int:
    return run_node(BeliefUpdater, args)


if __name__ == '__main__':
    raise SystemExit(main())

