"""Input checks of the nodes: scene states and beliefs in range (the reason when not), and the
stamp timeline (Timeline, check_stamp) that judges a state's stamp against the clock.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    pass

from comm_planner.nodes.messages import finite_or_nan  # noqa: F401


# Plausibility limits of a scene state (beyond them the state is a sensor / log error).
SPEED_RANGE_MPS = (-1.0, 70.0)      # longitudinal speed [m/s]
LAT_SPEED_LIMIT_MPS = 10.0          # |vy| [m/s]
ACCEL_LIMIT_MPS2 = 20.0             # |ax|, |ay| [m/s^2]
POSITION_LIMIT_M = 1.0e6            # |x|, |y| [m]
LANE_WIDTH_RANGE_M = (2.0, 7.0)     # [m]
SIZE_RANGE_M = (0.5, 30.0)          # vehicle length / width [m]


def check_vehicle(v: Any, what: str) -> str:
    """Reason why vehicle state `v` (VehicleState msg) cannot be planned with ('' if fine)."""
    if not v.valid:
        return f'{what} missing (valid=false)'
    for name in ('x_m', 'y_m', 'vx_mps', 'vy_mps', 'ax_mps2', 'ay_mps2', 'length_m', 'width_m'):
        value = getattr(v, name)
        if not math.isfinite(value):
            return f'{what}.{name} is {value}'
    if abs(v.x_m) > POSITION_LIMIT_M or abs(v.y_m) > POSITION_LIMIT_M:
        return f'{what} position ({v.x_m:.1f}, {v.y_m:.1f}) m out of range'
    if not SPEED_RANGE_MPS[0] <= v.vx_mps <= SPEED_RANGE_MPS[1]:
        return f'{what}.vx_mps = {v.vx_mps:.2f} outside {SPEED_RANGE_MPS} m/s'
    if abs(v.vy_mps) > LAT_SPEED_LIMIT_MPS:
        return f'{what}.vy_mps = {v.vy_mps:.2f} beyond +-{LAT_SPEED_LIMIT_MPS} m/s'
    if max(abs(v.ax_mps2), abs(v.ay_mps2)) > ACCEL_LIMIT_MPS2:
        return f'{what} acceleration ({v.ax_mps2:.1f}, {v.ay_mps2:.1f}) m/s^2 beyond ' \
               f'+-{ACCEL_LIMIT_MPS2}'
    for name in ('length_m', 'width_m'):
        value = getattr(v, name)
        if not SIZE_RANGE_M[0] <= value <= SIZE_RANGE_M[1]:
            return f'{what}.{name} = {value:.2f} outside {SIZE_RANGE_M} m'
    return ''


def check_state(msg: Any) -> str:
    """Reason why a SceneState cannot be planned with ('' if fine). Missing leaders are fine."""
    if msg.kind not in ('mandatory', 'discretionary'):
        return f'kind {msg.kind!r} is neither mandatory nor discretionary'
    for what in ('ego', 'object'):
        reason = check_vehicle(getattr(msg, what), what)
        if reason:
            return reason
    for what in ('lead_target', 'lead_origin'):
        v = getattr(msg, what)
        if v.valid:
            reason = check_vehicle(v, what)
            if reason:
                return reason
    for name in ('origin_center_y_m', 'target_center_y_m', 'lane_width_m'):
        if not math.isfinite(getattr(msg, name)):
            return f'{name} is {getattr(msg, name)}'
    if not LANE_WIDTH_RANGE_M[0] <= msg.lane_width_m <= LANE_WIDTH_RANGE_M[1]:
        return f'lane_width_m = {msg.lane_width_m:.2f} outside {LANE_WIDTH_RANGE_M} m'
    if msg.origin_center_y_m == msg.target_center_y_m:
        return 'origin and target lane centres coincide'
    for name in ('origin_lane_end_x_m', 'target_lane_end_x_m'):
        value = getattr(msg, name)
        if math.isnan(value) or value == -math.inf:
            return f'{name} is {value} (use +inf for a through lane)'
    return ''


NEW_TIMELINE_GRACE = 10   # at most this many states in a row go unjudged against the clock
CLOCK_NEAR_S = 2.0        # a state within this of its pair's previous one continues the pair


class Timeline:
    """Whether a node should compare a scene state's stamp with its (sim) clock.

    /clock and scene_state are separate topics with no ordering between them. When a replay
    moves on to the next pair (or loops back), it publishes that pair's /clock first; a node
    can process it before the last scene states of the previous pair, and the first state of
    the new pair can arrive while the clock still shows the previous pair's time. Either way
    the clock is minutes away from a stamp that is perfectly in sequence, and the state would be
    refused as 'from the future' or as stale although nothing is wrong (always the last state of
    a pair or the first of the next).

    So a state is not compared with the clock when it is the first of a pair, or when it
    continues its pair's own sequence (newer than the pair's previous state by at most
    CLOCK_NEAR_S) while the clock is farther than that from it: then the clock, not the stamp,
    is on another timeline, and the state's age is judged by the time since receipt. At most
    NEW_TIMELINE_GRACE states in a row go unjudged; after that (a clock that stays off the
    stamps) every state is judged. A stamp that jumps ahead of its own pair (10 s, say) is
    judged, and refused if it is ahead of the clock.

    A state more than CLOCK_NEAR_S older than the newest state of its pair the node accepted
    (`accepted_ns`) starts a new pass of the pair (a replay that looped or restarted;
    `new_pass` is then True until the next state): it is not judged against the clock either,
    since the replay's rewound /clock may arrive after it, and the nodes accept it as the start
    of a new timeline instead of 'out of order'. A smaller step back stays 'out of order'.
    """

    def __init__(self) -> None:
        self.pair_id: str | None = None
        self.last_ns = 0
        self.unjudged = 0
        self.new_pass = False   # the last judged state started a new pass of its pair

    def judge(self, msg: Any, now_ns: int, tolerance_s: float,
              accepted_ns: int | None = None) -> bool:
        """True: compare msg's stamp with the clock (now_ns). Call once per received state.
        accepted_ns: the stamp of the newest state of msg's pair the node accepted (None:
        none)."""
        t_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        near_ns = max(CLOCK_NEAR_S, tolerance_s) * 1e9
        self.new_pass = (msg.pair_id == self.pair_id and accepted_ns is not None
                         and t_ns < accepted_ns - CLOCK_NEAR_S * 1e9)
        if msg.pair_id != self.pair_id or self.new_pass:
            self.pair_id, self.last_ns, self.unjudged = msg.pair_id, t_ns, 1
            return False
        continues = 0 < t_ns - self.last_ns <= CLOCK_NEAR_S * 1e9
        self.last_ns = max(self.last_ns, t_ns)
        if continues and abs(now_ns - t_ns) > near_ns and self.unjudged < NEW_TIMELINE_GRACE:
            self.unjudged += 1
            return False
        self.unjudged = 0
        return True


def check_stamp(t_ns: int, last_ns: int | None, same_pair: bool, now_ns: int | None,
                future_tolerance_s: float) -> str:
    """Reason to reject a message stamped `t_ns` ('' to accept).

    now_ns: the node clock (None: do not compare stamps with the clock). A stamp more than
    `future_tolerance_s` ahead of the clock is 'from the future'. A stamp not newer than the
    newest accepted one of the same pair is 'out of order', unless the clock itself went back
    behind that stamp (a replay that restarted or looped: accepted, history starts afresh).
    """
    if now_ns is not None and t_ns > now_ns + future_tolerance_s * 1e9:
        return (f'from the future: stamp {(t_ns - now_ns) * 1e-9:.2f} s ahead of the clock '
                f'(> future_tolerance_s {future_tolerance_s})')
    if last_ns is not None and t_ns <= last_ns:
        restarted = now_ns is not None and now_ns < last_ns
        if (same_pair or now_ns is not None) and not restarted:
            return (f'out of order: stamp {(last_ns - t_ns) * 1e-9:.2f} s older than the newest '
                    'accepted one')
    return ''


def check_belief(b: Any, n_bins: int, what: str) -> str:
    """Reason why a Belief message is unusable ('' if fine)."""
    for name in ('prior', 'posterior'):
        p = np.asarray(getattr(b, name), dtype=float)
        if p.shape != (n_bins,):
            return f'{what}.{name} has {p.size} bins, the game has {n_bins}'
        if not np.isfinite(p).all() or (p < 0).any() or abs(p.sum() - 1.0) > 1e-6:
            return f'{what}.{name} is not a probability vector'
    return ''
