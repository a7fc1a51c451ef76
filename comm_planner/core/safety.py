"""The safety gate: which ego candidates may be executed (pure: numpy).

The level-2 game (core.game) is a model of *human* choice: a collision there is a soft cost
(theta_E['collision']), so a likely-enough candidate that overlaps another car can win. The
planner, the closed loop, `plan-scene` and `diagnose-channel` therefore execute the game's most
probable candidate among those that pass this gate; calibration and evaluation, which model
humans, never use it. The gate does not change the game: beliefs, prejudice and the planes are
the full game's, read at the gated choice (docs/core.md "The safety gate").

Every ego candidate zeta_E (E, n_t) is checked at every sample t > 0 of the horizon against every
other vehicle of the scene: the origin- and target-lane leaders, `others` (their tracks as the
scene gives them: logged offline, constant speed online), and the object both at constant speed
and under each of its candidate responses that the game gives probability >= obj_min_prob.
Rules (a candidate fails a rule if it fails it at any t, against any vehicle):

    overlap    footprints [x - L - m, x] x [y - W/2 - m_y, y + W/2 + m_y] intersect
               (clearance margins m = long_margin_m, m_y = lat_margin_m);
    rss_front  a vehicle V ahead and laterally overlapping is closer than the RSS safe
               distance (Shalev-Shwartz, Shammah & Shashua 2017, "On a formal model of safe
               and scalable self-driving cars", Definition 1):
                 d_min = v rho + a+ rho^2 / 2 + (v + a+ rho)^2 / (2 b_ego) - v_V^2 / (2 b_V),
               v, a+ = the ego's speed and max(0, acceleration) on its candidate, rho = the
               response time, b_ego = the braking the ego commits to after rho, b_V = the
               worst-case deceleration of V: V may brake at b_V at any moment and the ego,
               responding after rho, still stops behind it;
    b_safe     the deceleration the ego imposes on a new follower (a vehicle behind it that it
               did not overlap laterally at t = 0) exceeds b_safe: the follower's
               acceleration behind the ego (core.idm, follower at its constant-speed
               prediction; `follower_model` 'idm': the IDM, 'acc': the ACC model, which
               does not over-react to a cut-in at the follower's own speed) is < -b_safe
               (MOBIL's safety criterion, Kesting, Treiber & Helbing 2007, Transp. Res.
               Rec. 1999, eq. 2);
    lane_end   any part of the ego's footprint is in a lane beyond that lane's end.

When no candidate passes, the fallback (never "no decision"): the least severe of the lattice's
candidates and an emergency stop (see `gate`). The emergency stop brakes in the lane the ego is
in at constant deceleration b_ego from t = 0 to standstill, with the lattice's lateral quintic
to that lane's centre (`emergency_trajectory`); the lane is the target lane once the ego's
centre has crossed the lane boundary, else the origin lane ("abort" when a lane change had
started, "brake" otherwise). The lattice has no such candidate (its strongest brake loses
3 m/s over the horizon, calibrated on humans), so the stop is executed from its own
trajectory; the game's values reported with it (beliefs, utilities, planes) are those of the
lattice's strongest braking candidate in that lane (`fallback_candidate`). The RSS rule's b_ego
is this manoeuvre's deceleration: a candidate passes it when the ego, keeping it until any
sample and stopping from there, stays behind a leader that brakes at b_V.

Shapes: E ego candidates, O object candidates, V other vehicles, n_t samples; SI units,
road frame of core.scene (x front bumper, y lateral +right).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from comm_planner.core.idm import IdmParams
from comm_planner.core.lattice import Trajectories, quintic_lateral
from comm_planner.core.names import FOLLOWER_MODELS
from comm_planner.core.scene import Scene
from comm_planner.errors import ConfigError

GATE_RULES = ('overlap', 'rss_front', 'b_safe', 'lane_end')
EMERGENCY_STOPS = ('brake', 'abort')            # fallbacks executed as the emergency stop
FALLBACKS = EMERGENCY_STOPS + ('least_risk',)


@dataclass(frozen=True)
class SafetyConfig:
    """Parameters of the safety gate (config/core.yaml `safety`; published values cited)."""

    enabled: bool = True
    response_time_s: float = 0.5        # rho: the ego's response time (RSS) [s]
    ego_brake_mps2: float = 8.0         # b_ego: braking the ego commits to after rho [m/s^2]
    other_brake_max_mps2: float = 8.0   # b_V: worst-case deceleration of another vehicle
    stop_decels_mps2: tuple[float, ...] = (2.0, 4.0, 6.0)   # gentler stops tried before the
                                        # emergency stop at ego_brake_mps2 [m/s^2]
    b_safe_mps2: float = 4.0            # MOBIL: max deceleration imposed on a new follower
    long_margin_m: float = 0.5          # footprint clearance, longitudinal [m]
    lat_margin_m: float = 0.2           # footprint clearance, lateral [m]
    obj_min_prob: float = 1e-3          # object responses below this P(zeta_O | zeta_E) ignored
    leader_width_m: float = 1.9         # width of the leaders (not in the scene arrays) [m]
    follower_idm: IdmParams = field(default_factory=IdmParams)   # the new follower's model
    follower_model: str = 'acc'         # 'idm' | 'acc': how the new follower responds (b_safe);
                                        # acc predicts the NGSIM followers (docs/core.md)

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError(f'safety.enabled must be true or false, got {self.enabled!r}.')
        for name in ('response_time_s', 'long_margin_m', 'lat_margin_m'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) \
                    or not (math.isfinite(v) and v >= 0):
                raise ConfigError(f'safety.{name} must be a finite number >= 0, got {v!r}.')
        for name in ('ego_brake_mps2', 'other_brake_max_mps2', 'b_safe_mps2',
                     'leader_width_m'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) \
                    or not (math.isfinite(v) and v > 0):
                raise ConfigError(f'safety.{name} must be a finite number > 0, got {v!r}.')
        try:
            decels = tuple(float(v) for v in self.stop_decels_mps2)
        except (TypeError, ValueError):
            raise ConfigError(f'safety.stop_decels_mps2 must be a list of numbers, got '
                              f'{self.stop_decels_mps2!r}.') from None
        if any(not (math.isfinite(v) and 0 < v <= self.ego_brake_mps2) for v in decels):
            raise ConfigError(f'safety.stop_decels_mps2 must lie in (0, ego_brake_mps2 = '
                              f'{self.ego_brake_mps2}], got {list(decels)}.')
        object.__setattr__(self, 'stop_decels_mps2', decels)
        if not 0.0 <= self.obj_min_prob < 1.0:
            raise ConfigError(f'safety.obj_min_prob must be in [0, 1), got {self.obj_min_prob}.')
        if not isinstance(self.follower_idm, IdmParams):
            raise ConfigError('safety.follower_idm must be a mapping of IDM parameters.')
        if self.follower_model not in FOLLOWER_MODELS:
            raise ConfigError('safety.follower_model must be one of '
                              f'{", ".join(FOLLOWER_MODELS)}, got {self.follower_model!r}.')


@dataclass(frozen=True)
class GateResult:
    """What the gate decided for one scene."""

    safe: np.ndarray                 # (E,) bool: passes every rule
    failed: np.ndarray               # (E, n_rules) bool: fails rule r (GATE_RULES order)
    chosen: int                      # the executed candidate
    fallback: str                    # '' (the most probable safe candidate) | 'brake' |
                                     # 'abort' (the emergency stop) | 'least_risk'
    probs: np.ndarray                # (E,) the game's P renormalised over the safe set
                                     # (one-hot on the fallback when nothing is safe)
    trajectory: Trajectories | None = None   # the fallback's stop (1 row), or None
    stop_decel_mps2: float = 0.0     # that stop's deceleration [m/s^2] (0: no stop)

    @property
    def n_pruned(self) -> int:
        return int((~self.safe).sum())

    @property
    def pruned_by_rule(self) -> dict[str, int]:
        return {r: int(self.failed[:, i].sum()) for i, r in enumerate(GATE_RULES)}

    @property
    def fallback_used(self) -> bool:
        return bool(self.fallback)


def _vehicles(scene: Scene, cfg: SafetyConfig, t_s: np.ndarray) -> np.ndarray:
    """(V, n_t, 5) x, y, vx, length, width of every other vehicle's nominal prediction:
    leaders and others as the scene gives them, the object at constant speed."""
    n_t = len(t_s)
    rows = []
    for name in ('lead_target', 'lead_origin'):
        tr = getattr(scene, name)
        if tr is not None:
            tr = np.asarray(tr, dtype=np.float64)[:n_t]
            rows.append(np.column_stack([tr, np.full(n_t, cfg.leader_width_m)]))
    o = scene.obj
    rows.append(np.column_stack([o.x_m + o.vx_mps * t_s, np.full(n_t, o.y_m),
                                 np.full(n_t, o.vx_mps), np.full(n_t, o.length_m),
                                 np.full(n_t, o.width_m)]))
    out = np.stack(rows)
    if scene.others is not None and len(scene.others):
        out = np.concatenate([out, np.asarray(scene.others, dtype=np.float64)[:, :n_t]])
    return out


def _lane_end_fail(scene: Scene, ego: Trajectories, cfg: SafetyConfig) -> np.ndarray:
    """(E,) any part of the ego's footprint in a lane beyond that lane's end (t > 0)."""
    r = scene.road
    half = 0.5 * (r.lane_width_m + scene.ego.width_m)
    fail = np.zeros(ego.n, dtype=bool)
    for centre, end in ((r.origin_center_y_m, r.origin_lane_end_x_m),
                        (r.target_center_y_m, r.target_lane_end_x_m)):
        if math.isfinite(end):
            in_lane = np.abs(ego.y_m[:, 1:] - centre) < half
            fail |= (in_lane & (ego.x_m[:, 1:] > end)).any(axis=1)
    return fail


def check(scene: Scene, ego: Trajectories, obj: Trajectories, p_obj_given_ego: np.ndarray,
          cfg: SafetyConfig) -> np.ndarray:
    """(E, n_rules) bool: which rule each ego candidate fails (GATE_RULES order).

    p_obj_given_ego: (E, O) the game's P(zeta_O | zeta_E), marginal over its beliefs.
    """
    return _check(scene, ego, obj, p_obj_given_ego, cfg)[0]


def _check(scene: Scene, ego: Trajectories, obj: Trajectories, p_obj_given_ego: np.ndarray,
           cfg: SafetyConfig) -> tuple[np.ndarray, np.ndarray]:
    """check(), and (E,) the first sample at which each candidate's footprint overlaps a
    vehicle (n_t when never): later is less bad, for the fallback's ranking."""
    t_s = np.asarray(ego.t_s, dtype=np.float64)
    le, we = scene.ego.length_m, scene.ego.width_m
    xe, ye, ve = ego.x_m[:, None, 1:], ego.y_m[:, None, 1:], ego.vx_mps[:, None, 1:]  # (E,1,T)
    vall = _vehicles(scene, cfg, t_s)                                                  # (V,n_t,5)
    veh = vall[None, :, 1:]                                                            # (1,V,T,5)
    xv, yv, vv, lv, wv = (veh[..., i] for i in range(5))
    lat = np.abs(ye - yv) < 0.5 * (we + wv) + cfg.lat_margin_m                         # (E,V,T)
    m = cfg.long_margin_m
    overlap = lat & (xe - le - m < xv) & (xv - lv - m < xe)
    ahead = xv - 0.5 * lv > xe - 0.5 * le
    # RSS safe distance to a vehicle ahead (Definition 1)
    rho, a_plus = cfg.response_time_s, np.maximum(ego.ax_mps2[:, None, 1:], 0.0)
    v_resp = ve + a_plus * rho
    d_min = (ve * rho + 0.5 * a_plus * rho * rho + v_resp * v_resp / (2.0 * cfg.ego_brake_mps2)
             - vv * vv / (2.0 * cfg.other_brake_max_mps2))
    rss = lat & ahead & (xv - lv - xe < d_min)
    # MOBIL: the new follower's deceleration behind the ego (its IDM or ACC response)
    lat0 = (np.abs(scene.ego.y_m - vall[:, 0, 1])
            < 0.5 * (we + vall[:, 0, 4]) + cfg.lat_margin_m)                           # (V,)
    if cfg.follower_model == 'acc':   # behind the ego, which accelerates as its candidate does
        a_fol = cfg.follower_idm.acc_accel_array(vv, xe - le - xv, ve, ego.ax_mps2[:, None, 1:])
    else:
        a_fol = cfg.follower_idm.accel_array(vv, xe - le - xv, ve)
    bsafe = lat & ~ahead & ~lat0[None, :, None] & (a_fol < -cfg.b_safe_mps2)
    # the object under each of its plausible responses (footprint overlap)
    o = scene.obj
    xo, yo = obj.x_m[None, :, 1:], obj.y_m[None, :, 1:]                                # (1,O,T)
    ov_o = ((np.abs(ye - yo) < 0.5 * (we + o.width_m) + cfg.lat_margin_m)
            & (xe - le - m < xo) & (xo - o.length_m - m < xe))                         # (E,O,T)
    plausible = np.asarray(p_obj_given_ego) >= cfg.obj_min_prob
    ov_t = overlap.any(axis=1) | (ov_o & plausible[:, :, None]).any(axis=1)            # (E,T)
    failed = np.zeros((ego.n, len(GATE_RULES)), dtype=bool)
    failed[:, 0] = ov_t.any(axis=1)
    first = np.where(failed[:, 0], np.argmax(ov_t, axis=1) + 1, len(t_s))
    failed[:, 1] = rss.any(axis=(1, 2))
    failed[:, 2] = bsafe.any(axis=(1, 2))
    failed[:, 3] = _lane_end_fail(scene, ego, cfg)
    return failed, first


def fallback_lane(scene: Scene) -> tuple[float, str]:
    """(lateral fraction of the lane to stop in: 0 origin, 1 target; 'brake' | 'abort')."""
    r = scene.road
    w = (scene.ego.y_m - r.origin_center_y_m) / (r.target_center_y_m - r.origin_center_y_m)
    lane = 1.0 if w >= 0.5 else 0.0
    return lane, ('abort' if lane == 0.0 and abs(w) > 0.05 else 'brake')


def emergency_trajectory(scene: Scene, t_s: np.ndarray, decel_mps2: float,
                         lane: float) -> Trajectories:
    """A fallback stop (1 row over the samples t_s = 0 .. T of the lattice): constant
    deceleration decel_mps2 from t = 0 until standstill; laterally the lattice's quintic from
    the ego's state to the centre of lane fraction `lane` (0 origin, 1 target) at T."""
    t = np.asarray(t_s, dtype=np.float64)
    e, r = scene.ego, scene.road
    b = float(decel_mps2)
    v0 = max(e.vx_mps, 0.0)
    t_stop = v0 / b
    tc = np.minimum(t, t_stop)
    x = e.x_m + v0 * tc - 0.5 * b * tc * tc
    vx = v0 - b * tc
    ax = np.where(t < t_stop, -b, 0.0)
    y_t = r.origin_center_y_m + lane * (r.target_center_y_m - r.origin_center_y_m)
    y, vy, ay = quintic_lateral(np.array(e.y_m), np.array(e.vy_mps), np.array(e.ay_mps2),
                                np.array(y_t), float(t[-1]), t)
    jx = np.zeros_like(t)
    return Trajectories(t_s=t, x_m=x[None], y_m=np.asarray(y)[None], vx_mps=vx[None],
                        vy_mps=np.asarray(vy)[None], ax_mps2=ax[None],
                        ay_mps2=np.asarray(ay)[None], jx_mps3=jx[None],
                        lateral_target=np.array([lane]), terminal_speed_mps=vx[-1:].copy())


def fallback_candidate(scene: Scene, ego: Trajectories) -> tuple[int, str]:
    """The lattice's strongest braking candidate in the fallback's lane (whose game values
    are reported with the fallback): (index, 'brake' | 'abort')."""
    lane, kind = fallback_lane(scene)
    frac = np.asarray(ego.lateral_target)
    rows = np.flatnonzero(frac == lane)
    if len(rows) == 0:       # a lattice without a pure LK / LC row: the nearest fraction
        rows = np.flatnonzero(frac == frac[np.argmin(np.abs(frac - lane))])
    best = rows[np.argmin(np.asarray(ego.terminal_speed_mps)[rows], axis=0)]
    return int(best), kind


def _severity(failed: np.ndarray, first_overlap: np.ndarray) -> np.ndarray:
    """(n, 5) rank keys of candidates that fail some rule, most severe first: an overlap, how
    soon it comes (later is better), the RSS distance, a lane end, MOBIL's b_safe."""
    return np.column_stack([failed[:, 0], -first_overlap, failed[:, 1], failed[:, 3],
                            failed[:, 2]]).astype(np.float64)


def gate(scene: Scene, ego: Trajectories, obj: Trajectories, p_ego: np.ndarray,
         p_obj_given_ego: np.ndarray, cfg: SafetyConfig) -> GateResult:
    """The gated choice: the most probable safe candidate under p_ego (E,), the game's
    P(zeta_E | x0), renormalised over the safe set; when none is safe, the fallback.

    Fallback: the least severe of the lattice's candidates and the stops in the lane of
    `fallback_lane` (`emergency_trajectory` at each of stop_decels_mps2 and ego_brake_mps2),
    ranked by `_severity`: a footprint overlap is worst (the later the better), then the RSS
    distance, then a lane end, then the deceleration imposed on a new follower (which RSS makes
    the follower's to avoid). Ties go to the lattice (among its candidates to the most
    probable), then to the gentlest stop. A stop is 'brake' or 'abort' (a started lane change
    given up), a lattice candidate 'least_risk'.
    """
    failed, first = _check(scene, ego, obj, p_obj_given_ego, cfg)
    safe = np.asarray(~failed.any(axis=1))
    p = np.asarray(p_ego, dtype=np.float64)
    if safe.any():
        q = np.where(safe, p, 0.0)
        total = q.sum()
        q = q / total if total > 0 else safe / safe.sum()
        order = np.argsort(-q, kind='stable')
        return GateResult(safe, failed, int(order[0]), '', q)
    proxy, kind = fallback_candidate(scene, ego)
    sev = _severity(failed, first)
    best = int(np.lexsort((-p,) + tuple(sev[:, i] for i in range(sev.shape[1] - 1, -1, -1)))[0])
    best_key, stop = tuple(sev[best]), None
    lane = float(ego.lateral_target[proxy])
    p_obj = np.asarray(p_obj_given_ego)[proxy:proxy + 1]
    for b in sorted(set(cfg.stop_decels_mps2) | {cfg.ego_brake_mps2}):
        traj = emergency_trajectory(scene, ego.t_s, b, lane)
        key = tuple(_severity(*_check(scene, traj, obj, p_obj, cfg))[0])
        if key < best_key:                 # strictly better: a gentler stop keeps ties
            best_key, stop = key, (traj, b)
    q = np.zeros_like(p)
    if stop is not None:
        q[proxy] = 1.0
        return GateResult(safe, failed, proxy, kind, q, stop[0], stop[1])
    q[best] = 1.0
    return GateResult(safe, failed, best, 'least_risk', q)
