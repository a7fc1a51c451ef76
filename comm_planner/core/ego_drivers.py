"""Rule-based ego drivers: what a user would pick instead of the planner (closed-loop baselines).

Each driver moves the ego by 0.1 s per step of a closed-loop episode (core.sim), from the states
the episode sees at that step (ego, object, the leaders in the two lanes), in place of the
planner's game. They are scored in the same harness and tables as the planner:

  idm_mobil          longitudinal: the IDM (core.idm, the object model's parameters, Treiber,
                     Hennecke & Helbing 2000) behind the nearest vehicle ahead in its lane
                     (leaders, object, further vehicles: whoever is there); lateral: MOBIL
                     (Kesting, Treiber & Helbing 2007, Transp. Res. Rec. 1999, 86-94) decides at
                     every step whether to change into the target lane (below), then the ego
                     follows a minimum-jerk (quintic) lateral profile from its offset to the
                     target lane's centre over `lc_duration_s` and does not turn back;
  constant_velocity  the ego keeps its speed and its lane (the floor);
  log_replay         the ego replays the human's log (the reference every score is read
                     against; constant speed beyond the log).

MOBIL (the paper's eq. 6 and 7; symmetric rules, no keep-right bias): change when no
target-lane vehicle (the object, lead_target) is alongside the ego (their footprints overlap
along the road), the new follower (the object, when it is behind the ego) would not have to
brake harder than b_safe behind the ego, and
    a~_ego - a_ego + p (a~_nf - a_nf) > threshold,
a the IDM accelerations now, a~ after the change (the ego behind the target lane's leader, the
object or lead_target, whichever is the nearer ahead; the new follower behind the ego). The old
follower's term is left out: the episode has no vehicle behind the ego in its own lane. A
mandatory lane change needs no incentive (MOBIL's mandatory case: the safety criterion alone).
Parameters: politeness p = 0.5, threshold 0.1 m/s^2, b_safe 4 m/s^2 (Kesting et al. 2007,
Table 1; p in its range 0 .. 0.5).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from comm_planner.core.idm import IdmParams
from comm_planner.core.names import EGO_DRIVERS
from comm_planner.core.scene import Road
from comm_planner.errors import ConfigError

__all__ = ['EGO_DRIVERS', 'MobilParams', 'IdmMobil', 'constant_velocity_next', 'min_jerk']


@dataclass(frozen=True)
class MobilParams:
    """MOBIL's parameters (module docstring) and the lane change's duration."""

    politeness: float = 0.5          # p [-]
    threshold_mps2: float = 0.1      # Delta a_th [m/s^2]
    b_safe_mps2: float = 4.0         # the new follower's maximum safe deceleration [m/s^2]
    lc_duration_s: float = 3.0       # the lateral move's duration (the lattice's horizon) [s]

    def __post_init__(self) -> None:
        if not 0.0 <= self.politeness <= 1.0:
            raise ConfigError(f'MOBIL politeness must be in [0, 1], got {self.politeness}.')
        for name in ('threshold_mps2', 'b_safe_mps2', 'lc_duration_s'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f'MOBIL {name} must be a finite number > 0, got {v}.')


def min_jerk(tau: float) -> tuple[float, float, float]:
    """(s, ds/dtau, d2s/dtau2) of the minimum-jerk profile s = 10 tau^3 - 15 tau^4 + 6 tau^5
    at tau in [0, 1] (clipped)."""
    t = min(max(tau, 0.0), 1.0)
    return (10 * t ** 3 - 15 * t ** 4 + 6 * t ** 5, 30 * t ** 2 - 60 * t ** 3 + 30 * t ** 4,
            60 * t - 180 * t ** 2 + 120 * t ** 3)


def _longitudinal(ego: np.ndarray, a: float, dt: float) -> tuple[float, float, float]:
    """(x', v', a_eff) of a ballistic step v' = max(0, v + a dt), x' = x + (v + v') dt / 2."""
    v_next = max(0.0, float(ego[2]) + a * dt)
    return (float(ego[0]) + 0.5 * (float(ego[2]) + v_next) * dt, v_next,
            (v_next - float(ego[2])) / dt)


def constant_velocity_next(ego: np.ndarray, dt: float) -> np.ndarray:
    """The ego's state after dt at constant speed in its lane (lateral position kept)."""
    return np.array([ego[0] + ego[2] * dt, ego[1], ego[2], 0.0, 0.0, 0.0])


@dataclass
class IdmMobil:
    """The IDM + MOBIL ego of one episode (module docstring); `step` moves it by dt."""

    road: Road
    kind: str
    ego_length_m: float
    obj_length_m: float
    idm: IdmParams = IdmParams()
    mobil: MobilParams = MobilParams()
    lc_start_t_s: float | None = None     # when MOBIL decided the change
    lc_from_y_m: float = 0.0
    decided: list[float] = field(default_factory=list)

    def _gap(self, follower_x: float, leader: tuple[float, float, float] | None
             ) -> tuple[float | None, float | None]:
        """(bumper gap, leader speed) to leader (x front, length, vx); (None, None) without."""
        if leader is None:
            return None, None
        return leader[0] - leader[1] - follower_x, leader[2]

    def _accel(self, v: float, gap: float | None, v_lead: float | None) -> float:
        return self.idm.accel(v, gap, v_lead)

    def _lane_rows(self, obj: np.ndarray, lead_target: np.ndarray | None,
                   lead_origin: np.ndarray | None, others: np.ndarray | None
                   ) -> dict[str, list[tuple[float, float, float]]]:
        """'origin' / 'target' -> (x front, length, vx) of every vehicle whose centre is in
        that lane: the leaders, the object and the further vehicles."""
        rows = [(float(obj[0]), float(obj[1]), float(obj[2]), self.obj_length_m)]
        for r in (lead_target, lead_origin):
            if r is not None:
                rows.append((float(r[0]), float(r[1]), float(r[2]), float(r[3])))
        if others is not None:
            rows += [(float(o[0]), float(o[1]), float(o[2]), float(o[3])) for o in others]
        half = 0.5 * self.road.lane_width_m
        return {lane: [(xf, ln, vx) for xf, yv, vx, ln in rows if abs(yv - yc) < half]
                for lane, yc in (('origin', self.road.origin_center_y_m),
                                 ('target', self.road.target_center_y_m))}

    def step(self, t_s: float, dt: float, ego: np.ndarray, obj: np.ndarray,
             lead_target: np.ndarray | None, lead_origin: np.ndarray | None,
             others: np.ndarray | None = None) -> np.ndarray:
        """The ego's state (6,) at t_s + dt; others: (m, 5) x, y, vx, length, width of the
        further vehicles (a leader is whatever is nearest ahead in the lane)."""
        x, y, v = float(ego[0]), float(ego[1]), float(ego[2])
        lanes = self._lane_rows(obj, lead_target, lead_origin, others)
        ahead_t = [r for r in lanes['target'] if r[0] > x]    # (x front, length, vx)
        obj_ahead = float(obj[0]) - self.obj_length_m > x - self.ego_length_m and obj[0] > x
        lead_t = min(ahead_t, key=lambda r: r[0]) if ahead_t else None
        ahead_o = [r for r in lanes['origin'] if r[0] > x]
        lead_o = min(ahead_o, key=lambda r: r[0]) if ahead_o else None
        beside = [r for r in lanes['target'] if r[0] > x - self.ego_length_m and r[0] - r[1] < x]
        if self.lc_start_t_s is None and not beside and \
                self._wants_change(x, v, obj, obj_ahead, lead_t, lead_o):
            self.lc_start_t_s, self.lc_from_y_m = t_s, y
            self.decided.append(t_s)
        changing = self.lc_start_t_s is not None
        if changing:
            gap, v_l = self._gap(x, lead_t)
        else:
            gap, v_l = self._gap(x, lead_o)
        x1, v1, a1 = _longitudinal(ego, self._accel(v, gap, v_l), dt)
        y1, vy1, ay1 = y, 0.0, 0.0
        if changing:
            assert self.lc_start_t_s is not None
            d = self.road.target_center_y_m - self.lc_from_y_m
            tl = self.mobil.lc_duration_s
            s, ds, dds = min_jerk((t_s + dt - self.lc_start_t_s) / tl)
            y1, vy1, ay1 = self.lc_from_y_m + d * s, d * ds / tl, d * dds / tl ** 2
        return np.array([x1, y1, v1, vy1, a1, ay1])

    def _wants_change(self, x: float, v: float, obj: np.ndarray, obj_ahead: bool,
                      lead_t: tuple[float, float, float] | None,
                      lo: tuple[float, float, float] | None) -> bool:
        """MOBIL's safety and incentive criteria (module docstring)."""
        xo, vo = float(obj[0]), float(obj[2])
        if not obj_ahead:
            gap_nf = x - self.ego_length_m - xo             # the object behind the ego
            if gap_nf <= 0.0:
                return False                                # footprints overlap
            a_nf_new = self._accel(vo, gap_nf, v)
            if a_nf_new < -self.mobil.b_safe_mps2:
                return False                                # MOBIL's safety criterion
        if lead_t is not None and lead_t[0] - lead_t[1] - x <= 0.0:
            return False
        if self.kind == 'mandatory':
            return True
        a_old = self._accel(v, *self._gap(x, lo))
        a_new = self._accel(v, *self._gap(x, lead_t))
        incentive = a_new - a_old
        if not obj_ahead:
            # the new follower now follows lead_target (or drives free), after the change the ego
            lt_for_obj = [r for r in ([lead_t] if lead_t is not None else []) if r[0] > xo]
            a_nf_old = self._accel(vo, *self._gap(xo, lt_for_obj[0] if lt_for_obj else None))
            incentive += self.mobil.politeness * (a_nf_new - a_nf_old)
        return incentive > self.mobil.threshold_mps2
