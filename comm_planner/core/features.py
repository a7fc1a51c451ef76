"""Weight-independent functional features of ego/object candidate pairs (paper 3-1-L_0, 3-2, 3-4).

Everything here is computed once per scene with numpy (float64, vectorised over ego candidates x
object candidates x time, and over next-horizon candidates) and cached; only core/game.py
depends on weights. Features are raw sums over the horizon samples t = 0 .. T (except md, a
terminal value); normalisation scales (feature_scales) are applied by the game.

Symbols (code name: paper / meaning, unit):
    f_E, f_O (f_ego, f_obj): the nine functional features of Table "functional features"
    THW = gap / v_follower, gap = x_front - length_front - x_follower (x = front bumper) [s]
    THWF, THWB: time headway to the vehicle ahead / of the vehicle behind [s]
    THWF'_O (thw_obj_ego): the object's virtual headway to the ego mapped into the target lane
    w_t: lateral progress of the ego, clip((y_t - y_origin) / (y_target - y_origin), 0, 1)
    C_CF, C_LC, C_IF: car-following safety, lane-change safety, incentive conditions (sec 3-4)
    C_SF = C_CF at the trajectory end (eq17); u: urgency (L_C - x_E) / L_T of eq17, see md
    f_riskf(LC) - f_riskf'(LK), f_riskr, f_md of the next horizon (sec 3-2)
    FV1 / FV2: origin / target lane leader (scene.lead_origin / scene.lead_target)

Feature definitions, per agent, per (ego candidate, object candidate), summed over samples:
    speed          sum v_x                                          (efficiency)
    accel_x        sum |a_x|;  accel_y  sum |a_y|;  jerk  sum |j_x|  (comfort)
    thwf_risk      sum exp(-THWF), THWF capped at thw_cap_s (no vehicle -> cap)
    thwb_risk      sum exp(-THWB)
    collision      number of samples whose bounding boxes (plus margins) overlap
    social_impact  sum of IDM-style braking imposed on the vehicle behind,
                   w_t max(0, v_behind - v_front)^2 / (2 max(gap, social_gap_min_m))
    md (eq17)      exp(C_SF) w_T u, u = clip(1 - (L_C - x_E(T)) / L_ref, 0, 1); through lane
                   (discretionary, "similar model" of 3-1-L_0): L_C = x_E(0) + L_ref

Modelling choices (the paper leaves these open; all parameters in FeatureConfig and
config/core.yaml):
- Lanes: the origin lane holds FV1; the target lane holds the object and FV2. At each sample the
  ego's front (rear) vehicle in a lane is the nearest vehicle of that lane whose front bumper is
  strictly ahead of (behind) the ego's front bumper (level bumpers: neither); its THW is the
  minimum over them. The ego's
  THWF / THWB risks blend the lanes by lateral progress: (1 - w_t) origin + w_t target. So if the
  ego ends behind the object, the object is its target-lane leader (a yielding merge) rather than
  a "rear vehicle at negative gap". A negative gap (boxes overlapping) gives THW = 0.
- The object's actual leader: the ego where w_t > obj_lead_switch (0.5) and the ego is ahead,
  or FV2, whichever is nearer (THW minimum). The object's rear vehicle: the ego where
  w_t > obj_lead_switch and the ego is behind it, else none (cap). "w_t > switch" is tested as
  w_t > switch + 1e-9 (W_TIE_TOL): a quintic from rest at the lane centre passes w = 0.5
  exactly at the sample T / 2, and round-off must not decide which side it is on.
- thw_obj_ego, the virtual headway, maps the ego into the target lane regardless of w_t; when
  the ego is not ahead of the object there is no virtual leader (cap).
- Social impact: the ego's on the object (object behind, weight w_t) and, symmetrically, the
  object's on the ego (ego behind the object, weight w_t). The object's md feature is 0.
- C_CF = sigmoid((THWB_T - tau0) / s) sigmoid((THWF_T - tau0) / s) with the ego's target-lane
  rear / front headways at T (the object / FV2 when the ego is ahead of the object); a missing
  vehicle gives the factor 1 exactly. C_LC = w_T sigmoid((x_E - L_E - x_O - d0) / s_d) at T.
  C_IF = min(1, v_LK / v_LC), v_LK = min(v_E(T), v_FV1(T)), v_LC = min(v0, v_FV2(T)) (1 when
  v_LC = 0).
- Leaders are given for the first horizon (scene arrays); over the next horizon they and the
  object (from its candidate's end state) move at constant speed.
- Next horizon (sec 3-2): means over the LC next candidates (fraction 1) of the summed front
  risk to the target lane (FV2 and the extrapolated object), of the summed rear risk (from the
  object, or FV2 once passed) and of md; minus, for next_d_front, the mean over the LK next
  candidates (fraction 0) of the summed front risk to FV1. The midway next candidates are part
  of the lattice but enter none of these features.
- Leaders have no width in the scene arrays: leader_width_m is used for collisions.
- Human matching: nearest candidate end point to the human's (x, y) at t0 + T (euclidean).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.special import expit

from comm_planner.core.lattice import (LatticeConfig, Trajectories, sample_ego,
                                       sample_next_rows, sample_object)
from comm_planner.core.scene import Scene, VehicleState
from comm_planner.errors import ConfigError, SceneError

FEATURE_NAMES = ('speed', 'accel_x', 'accel_y', 'jerk', 'thwf_risk', 'thwb_risk',
                 'collision', 'social_impact', 'md')
N_FEATURES = len(FEATURE_NAMES)
I_SPEED = FEATURE_NAMES.index('speed')
I_ACCEL_X = FEATURE_NAMES.index('accel_x')
I_ACCEL_Y = FEATURE_NAMES.index('accel_y')
I_JERK = FEATURE_NAMES.index('jerk')
I_THWF = FEATURE_NAMES.index('thwf_risk')
I_THWB = FEATURE_NAMES.index('thwb_risk')
I_COLLISION = FEATURE_NAMES.index('collision')
I_SOCIAL = FEATURE_NAMES.index('social_impact')
I_MD = FEATURE_NAMES.index('md')
# A lane change from rest at the lane centre reaches w = 0.5 exactly at T / 2 (a sample):
# "in the target lane" needs w > obj_lead_switch + W_TIE_TOL, so that round-off cannot decide.
W_TIE_TOL = 1e-9
NEXT_CHUNK = 8   # distinct ego end states per chunk of the next-horizon evaluation (cache size)


@dataclass(frozen=True, eq=False)
class ObjectGroups:
    """The object candidates grouped by their longitudinal row (x, v_x bitwise equal; the
    lateral offsets of one terminal speed): first, inverse as `distinct_rows`.

    compute_features computes the headways thw_obj_lead, thw_obj_ego and the next-horizon
    features once per group and copies them to its members, so that for these arrays column o
    equals column first[inverse[o]] bit for bit; the game's virtual front (core.game), which
    reads only them, is then computed once per group. `holds` says whether a SceneFeatures
    still holds the very arrays the groups were made for (a features object changed with
    dataclasses.replace does not, and is then played without the groups)."""

    first: np.ndarray
    inverse: np.ndarray
    _of: tuple[np.ndarray, ...] = field(repr=False)

    def holds(self, features: SceneFeatures) -> bool:
        return all(a is b for a, b in zip(self._of, _grouped_arrays(features), strict=True))


def _grouped_arrays(f: SceneFeatures) -> tuple[np.ndarray, ...]:
    return f.thw_obj_lead, f.thw_obj_ego, f.next_d_front, f.next_rear, f.next_md


@dataclass(frozen=True)
class SceneFeatures:
    """All weight-independent quantities of one scene. nE ego, nO object candidates, n_t steps.

    Time headways are capped at FeatureConfig.thw_cap_s (never inf), so that the game's
    virtual-feature mixing is finite.
    """

    ego: Trajectories               # nE ego candidates
    obj: Trajectories               # nO object candidates
    f_ego: np.ndarray               # (nE, nO, 9) ego features against each object candidate
    f_ego_l0: np.ndarray            # (nE, 9) ego features against the constant-speed object
    f_obj: np.ndarray               # (nE, nO, 9) object features; thwf_risk slot = real leader
    thw_obj_lead: np.ndarray        # (nE, nO, n_t) object time headway to its real leader [s]
    thw_obj_ego: np.ndarray         # (nE, nO, n_t) object virtual time headway to the ego [s]
    next_d_front: np.ndarray        # (nE, nO) next-horizon f_riskf(LC) - f_riskf'(LK), sec 3-2
    next_rear: np.ndarray           # (nE, nO) next-horizon rear risk if the ego changes lane
    next_md: np.ndarray             # (nE, nO) next-horizon md feature
    c_cf: np.ndarray                # (nE, nO) car-following safety condition in [0, 1]
    c_lc: np.ndarray                # (nE, nO) lane-change safety condition in [0, 1]
    c_if: np.ndarray                # (nE,) incentive condition min(1, v_LK / v_LC)
    human_ego: int | None = None    # matched ego candidate of the human (offline)
    human_obj: int | None = None    # matched object candidate of the human (offline)
    # Added by the features engineer (after the contract fields, with defaults):
    human_ego_err_m: float | None = None   # distance human end point -> matched candidate [m]
    human_obj_err_m: float | None = None
    obj_groups: ObjectGroups | None = None  # object candidates of one longitudinal row


def _positive(name: str, value: object, allow_zero: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(f'features.{name} must be a finite number '
                          f'{">= 0" if allow_zero else "> 0"}, got {value!r}.')


@dataclass(frozen=True)
class FeatureConfig:
    """Parameters of the features and affordance conditions (documented in config/core.yaml)."""

    thw_cap_s: float = 10.0               # THW clipped to [0, cap]; no vehicle -> cap [s]
    speed_floor_mps: float = 0.1          # follower speed floor in THW = gap / v [m/s]
    collision_margin_long_m: float = 0.5  # added to the half-lengths' sum [m]
    collision_margin_lat_m: float = 0.2   # added to the half-widths' sum [m]
    leader_width_m: float = 1.9           # width of FV1 / FV2 (not in the scene arrays) [m]
    social_gap_min_m: float = 2.0         # gap floor of the IDM-style braking [m]
    obj_lead_switch: float = 0.5          # w_t above which the ego is in the target lane
    tau0_s: float = 1.0                   # C_CF headway threshold [s]
    s_thw_s: float = 0.3                  # C_CF logistic scale [s]
    d0_m: float = 2.0                     # C_LC: ego rear past the object's front by d0 [m]
    s_d_m: float = 2.0                    # C_LC logistic scale [m]
    v_desired_mps: float = 20.0           # v0 of C_IF (sec 3-4) [m/s]
    l_ref_m: float = 200.0                # L_ref of the md urgency (eq17) [m]

    def __post_init__(self) -> None:
        for name in ('thw_cap_s', 'speed_floor_mps', 'leader_width_m', 'social_gap_min_m',
                     's_thw_s', 's_d_m', 'v_desired_mps', 'l_ref_m'):
            _positive(name, getattr(self, name))
        for name in ('collision_margin_long_m', 'collision_margin_lat_m', 'tau0_s', 'd0_m'):
            _positive(name, getattr(self, name), allow_zero=True)
        _positive('obj_lead_switch', self.obj_lead_switch, allow_zero=True)
        if self.obj_lead_switch >= 1:
            raise ConfigError(f'features.obj_lead_switch must be in [0, 1), got '
                              f'{self.obj_lead_switch}.')


class _Agent(NamedTuple):
    """Broadcastable arrays of one vehicle (or a set of candidates)."""

    x: np.ndarray
    y: float | np.ndarray           # only used for collisions
    v: np.ndarray
    length: float | np.ndarray
    width: float | np.ndarray


# ---------------------------------------------------------------------------------------------
# Elementary geometry (all broadcast)

def _thw(lead: _Agent, fol: _Agent, floor: float) -> np.ndarray:
    """THW of `fol` behind `lead` where lead's front bumper is ahead, else inf (no leader) [s]."""
    gap = lead.x - lead.length - fol.x
    np.maximum(gap, 0.0, out=gap)
    gap /= np.maximum(fol.v, floor)
    return np.where(lead.x > fol.x, gap, np.inf)


def _risk_sum(thw: np.ndarray, cap: float) -> np.ndarray:
    """sum_t exp(-min(THW, cap)) over the last axis."""
    return np.exp(-np.minimum(thw, cap)).sum(axis=-1)


def _overlap(a: _Agent, b: _Agent, fc: FeatureConfig) -> np.ndarray:
    """Bounding-box overlap (x = front bumper, y = centre), margins added."""
    dx = np.abs((a.x - 0.5 * a.length) - (b.x - 0.5 * b.length))
    dy = np.abs(a.y - b.y)
    return ((dx < 0.5 * (a.length + b.length) + fc.collision_margin_long_m)
            & (dy < 0.5 * (a.width + b.width) + fc.collision_margin_lat_m))


def _braking(front: _Agent, behind: _Agent, w: np.ndarray, fc: FeatureConfig) -> np.ndarray:
    """IDM-style braking the vehicle behind needs, weighted by w; 0 where `behind` is not behind.

    w max(0, v_behind - v_front)^2 / (2 max(gap, g_min)) [m/s^2].
    """
    closing = np.maximum(behind.v - front.v, 0.0)
    gap = np.maximum(front.x - front.length - behind.x, fc.social_gap_min_m)
    return np.where(front.x > behind.x, w * closing * closing / (2.0 * gap), 0.0)


def _min_thw(*arrays: np.ndarray | None) -> np.ndarray:
    present = [a for a in arrays if a is not None]
    out = present[0]
    for a in present[1:]:
        out = np.minimum(out, a)
    return out


def _sigmoid_thw(thw: np.ndarray, fc: FeatureConfig) -> np.ndarray:
    """Logistic factor of C_CF; inf (no vehicle) gives exactly 1."""
    return expit((thw - fc.tau0_s) / fc.s_thw_s)


# ---------------------------------------------------------------------------------------------
# Validation

def _check_scene(scene: Scene, lc: LatticeConfig) -> None:
    if not isinstance(scene, Scene):
        raise SceneError(f'expected a core.scene.Scene, got {type(scene).__name__}.')
    where = f'scene {scene.pair_id}#{scene.index}'
    for who in ('ego', 'obj'):
        v = getattr(scene, who)
        vals = (v.x_m, v.y_m, v.vx_mps, v.vy_mps, v.ax_mps2, v.ay_mps2, v.length_m, v.width_m)
        if not all(math.isfinite(float(a)) for a in vals):
            raise SceneError(f'{where}: the {who} state holds NaN/inf; states must be finite.')
        if not (v.length_m > 0 and v.width_m > 0):
            raise SceneError(f'{where}: the {who} size must be positive.')
    for name in ('lead_target', 'lead_origin', 'ego_future', 'obj_future'):
        arr = getattr(scene, name)
        if arr is None:
            continue
        arr = np.asarray(arr, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[0] != lc.n_t or not np.isfinite(arr).all():
            raise SceneError(f'{where}: {name} must be a finite array with {lc.n_t} rows (the '
                             f'lattice has horizon {lc.horizon_s} s at dt {lc.dt_s} s), got '
                             f'shape {arr.shape}.')
        if name.startswith('lead') and not (arr[:, 3] > 0).all():
            raise SceneError(f'{where}: {name} lengths (column 3) must be positive.')


def _leader(arr: np.ndarray | None, fc: FeatureConfig) -> _Agent | None:
    if arr is None:
        return None
    a = np.asarray(arr, dtype=np.float64)
    return _Agent(a[:, 0], a[:, 1], a[:, 2], a[:, 3], fc.leader_width_m)   # length per sample


def _extrapolate(lead: _Agent | None, tau: np.ndarray) -> _Agent | None:
    """Constant-speed continuation of a leader from its last sample, tau = 0 .. T."""
    if lead is None:
        return None
    return _Agent(lead.x[-1] + lead.v[-1] * tau, np.full_like(tau, np.asarray(lead.y)[-1]),
                  np.full_like(tau, lead.v[-1]), float(np.asarray(lead.length)[-1]), lead.width)


# ---------------------------------------------------------------------------------------------
# Blocks

class _EgoBlock(NamedTuple):
    f: np.ndarray            # (nE, nO', 9)
    thw_obj_ego: np.ndarray  # (nU, nOU, n_t) object's THW behind the ego (inf = none), per
                             # distinct longitudinal pair (ge, go groups)
    thw_ego_obj: np.ndarray  # (nU, nOU, n_t) ego's THW behind the object (inf = none)
    c_cf: np.ndarray         # (nE, nO')
    c_lc: np.ndarray         # (nE, nO')
    hit_obj: np.ndarray      # (nE, nO', n_t) the ego's and the object's boxes overlap


def _kinematic_features(traj: Trajectories) -> np.ndarray:
    """(n, 4): sum v_x, sum |a_x|, sum |a_y|, sum |j_x| over the samples (once per lattice)."""
    return traj.cached('kinematic', lambda: np.stack(
        [traj.vx_mps.sum(-1), np.abs(traj.ax_mps2).sum(-1), np.abs(traj.ay_mps2).sum(-1),
         np.abs(traj.jx_mps3).sum(-1)], axis=-1))


def _urgency(x_end: np.ndarray, l_c: float, fc: FeatureConfig) -> np.ndarray:
    """u = clip(1 - (L_C - x_E) / L_ref, 0, 1) of eq17."""
    return np.clip(1.0 - (l_c - x_end) / fc.l_ref_m, 0.0, 1.0)


def _ego_block(ev: _Agent, w: np.ndarray, kin: np.ndarray, ov: _Agent, lt: _Agent | None,
               lo: _Agent | None, l_c: float, fc: FeatureConfig, ge: Groups, go: Groups
               ) -> _EgoBlock:
    """Ego features against object candidates. E arrays (nE, 1, n_t), O arrays (1, nO', n_t).

    The headways and their risks depend on the candidates only through their longitudinal
    motion: they are computed once per distinct pair (ge: groups of the ego rows, go: of the
    object rows, `distinct_rows`) and spread to every pair; what needs the lateral motion (w,
    the boxes) is computed per pair.
    """
    cap, floor = fc.thw_cap_s, fc.speed_floor_mps
    nE, nO = ev.x.shape[0], ov.x.shape[1]
    # origin lane (FV1), object-independent: (nE, 1, n_t)
    if lo is not None:
        risk_f_o = ((1.0 - w) * np.exp(-np.minimum(_thw(lo, ev, floor), cap))).sum(-1)
        risk_b_o = ((1.0 - w) * np.exp(-np.minimum(_thw(ev, lo, floor), cap))).sum(-1)
    else:
        risk_f_o = risk_b_o = (1.0 - w).sum(-1) * math.exp(-cap)
    # target lane: the object and FV2, per distinct longitudinal pair (nU, nOU, n_t)
    eu = _Agent(ev.x[ge[0]], 0.0, ev.v[ge[0]], ev.length, ev.width)
    ou = _Agent(ov.x[:, go[0]], 0.0, np.broadcast_to(ov.v, ov.x.shape)[:, go[0]], ov.length,
                ov.width)
    ei, oi = ge[1], go[1]
    spread = np.ix_(ei, oi)
    thw_ego_obj = _thw(ou, eu, floor)            # ego behind the object
    thw_obj_ego = _thw(eu, ou, floor)            # object behind the ego
    front_t = _min_thw(thw_ego_obj, _thw(lt, eu, floor) if lt is not None else None)
    rear_t = _min_thw(thw_obj_ego, _thw(eu, lt, floor) if lt is not None else None)
    # what is weighted by w (per ego candidate) is summed per (ego candidate, distinct object
    # row) and then spread over the object candidates of each row
    risk_f = risk_f_o + (w * np.exp(-np.minimum(front_t, cap))[ei]).sum(-1)[:, oi]
    risk_b = risk_b_o + (w * np.exp(-np.minimum(rear_t, cap))[ei]).sum(-1)[:, oi]
    hit_obj = _overlap(ev, ov, fc)
    hit = hit_obj
    for lead in (lt, lo):
        if lead is not None:
            hit = hit | _overlap(ev, lead, fc)
    collision = hit.sum(-1)
    social = _braking(ev, ou, w, fc).sum(-1)[:, oi]
    c_cf = (_sigmoid_thw(rear_t[..., -1], fc) * _sigmoid_thw(front_t[..., -1], fc))[spread]
    w_T = w[..., -1]
    x_T = ev.x[..., -1]
    c_lc = w_T * expit((x_T - ev.length - ov.x[..., -1] - fc.d0_m) / fc.s_d_m)
    md = np.exp(c_cf) * w_T * _urgency(x_T, l_c, fc)
    f = np.empty((nE, nO, N_FEATURES))
    f[..., :4] = kin[:, None, :]
    f[..., I_THWF] = risk_f
    f[..., I_THWB] = risk_b
    f[..., I_COLLISION] = collision
    f[..., I_SOCIAL] = social
    f[..., I_MD] = md
    return _EgoBlock(f, thw_obj_ego, thw_ego_obj, c_cf, c_lc, hit_obj)


Groups = tuple[np.ndarray, np.ndarray]   # (first, inverse) of distinct_rows


def distinct_rows(*arrays: np.ndarray) -> Groups:
    """(first, inverse): indices of the first of each group of bitwise-equal rows (over the
    rows of all `arrays` side by side, leading axis n) and, per row, its group, so that
    a[first][inverse] == a. Work done on a[first] and spread with [inverse] is exactly the work
    done on a (the same operations on the same numbers)."""
    key = np.concatenate([np.ascontiguousarray(a, dtype=np.float64).reshape(a.shape[0], -1)
                          for a in arrays], axis=1)
    rows = key.view(np.dtype((np.void, key.dtype.itemsize * key.shape[1]))).reshape(-1)
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    return first, inverse.reshape(-1)


def _long_groups(traj: Trajectories, accel: bool) -> Groups:
    """distinct_rows of a lattice's longitudinal rows, (x, v_x, a_x) or (x, v_x); once per
    lattice (Trajectories.cached)."""
    if traj.n == 1:
        return np.zeros(1, dtype=np.intp), np.zeros(1, dtype=np.intp)
    arrays = (traj.x_m, traj.vx_mps, traj.ax_mps2) if accel else (traj.x_m, traj.vx_mps)
    return traj.cached(('long_groups', accel), lambda: distinct_rows(*arrays))


def _next_lc_rows(ego: Trajectories, scene: Scene, lc: LatticeConfig
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """sample_next_rows(ego, scene, lc, 1.0, ...) of the LC next rows: x, v_x (nU, nLC, n_t)
    of each distinct longitudinal end state (the first ego candidate of each group of
    _long_groups(ego, True)) and y at the end (nE, nLC) of every candidate; once per lattice
    and road (they depend on the candidates' end states and the lane centres)."""
    road = scene.road
    first = _long_groups(ego, accel=True)[0]
    return ego.cached(('next_lc', road.origin_center_y_m, road.target_center_y_m, lc),
                      lambda: sample_next_rows(ego, scene, lc, 1.0, first))


def _next_block(ego: Trajectories, scene: Scene, lc: LatticeConfig, ego_len: float,
                ov: _Agent, lt: _Agent | None, lo: _Agent | None, l_c: float,
                fc: FeatureConfig, ge: Groups, go: Groups,
                next_rows: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                chunk: int = NEXT_CHUNK) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """next_d_front, next_rear, next_md (nE, nO) of sec 3-2 (see the module docstring).

    Once per distinct end state: the next horizon's longitudinal motion (a quartic from the
    ego candidate's x, v_x, a_x at T, for every lateral fraction alike) and so every headway and
    risk of it depend on the candidate only through its longitudinal end state, which the ego
    candidates of one terminal speed share (5 lateral fractions x 7 speeds: 7 distinct states);
    likewise the object, continued at constant speed from its candidate's longitudinal end (3
    lateral offsets x 11 speeds: 11 distinct). The LC part is (nU, nOU, nLC, n_t) samples per
    quantity for nU x nOU distinct pairs of end states, evaluated in
    chunks of `chunk` states so that the temporaries stay in cache, with in-place operations;
    only the lateral end (w at the next end, in md) is per candidate. next_rows: the LC next
    rows of `ego` (_next_lc_rows: x, v_x per group of ge, y at the end per candidate),
    computed here when None.
    """
    cap, floor = fc.thw_cap_s, fc.speed_floor_mps
    n_t = lc.n_t
    tau = lc.t_s
    lt_n, lo_n = _extrapolate(lt, tau), _extrapolate(lo, tau)
    # LC next rows (fraction 1) of every ego candidate: x, v_x (nE, nLC, n_t), y at the end
    x_e, v_e, y_end = _next_lc_rows(ego, scene, lc) if next_rows is None else next_rows
    first, inv = ge           # rows of equal (x, v_x, a_x): equal end states
    nU = first.shape[0]       # x_e, v_e: (nU, nLC, n_t)
    # LK: front risk to FV1 (object-independent), (nU,). The LK rows' longitudinal motion is
    # the LC rows' (the quartic does not depend on the lateral fraction).
    if lo_n is not None:
        risk_lk = _risk_sum(_thw(lo_n, _Agent(x_e, 0.0, v_e, ego_len, 0.0), floor),
                            cap).mean(-1)
    else:
        risk_lk = np.full(nU, n_t * math.exp(-cap))
    # LC: ego (nU, nLC, n_t) against FV2 (object-independent) and the object continued at
    # constant speed from its candidate's end, (nO, n_t)
    inv_v_e = 1.0 / np.maximum(v_e, floor)
    y0, yc = scene.road.origin_center_y_m, scene.road.target_center_y_m
    w_end = np.clip((y_end - y0) / (yc - y0), 0.0, 1.0)                       # (nE, nLC)
    u_end = _urgency(x_e[inv, :, -1], l_c, fc)                                # (nE, nLC)
    ecap = math.exp(-cap)
    if lt_n is not None:
        ev = _Agent(x_e, 0.0, v_e, ego_len, 0.0)
        thw_f_lt, thw_r_lt = _thw(lt_n, ev, floor), _thw(ev, lt_n, floor)   # (nU, nLC, n_t)
        risk_f_lt = np.exp(-np.minimum(thw_f_lt, cap))[:, None]              # (nU, 1, nLC, n_t)
        risk_r_lt = np.exp(-np.minimum(thw_r_lt, cap))[:, None]
        front_lt_T, rear_lt_T = thw_f_lt[:, None, :, -1], thw_r_lt[:, None, :, -1]
    else:
        risk_f_lt = risk_r_lt = np.full((1, 1, 1, 1), ecap)
        front_lt_T = rear_lt_T = np.full((1, 1, 1), np.inf)
    # the object continues from its candidate's end at constant speed: only its longitudinal
    # end (x, v_x at T) matters, which the candidates of one terminal speed share
    first_o, inv_o = go
    x_oT, v_oT = ov.x[0, first_o, -1], ov.v[0, first_o, -1]
    x_o = (x_oT[:, None] + v_oT[:, None] * tau)[None, :, None, :]             # (1, nOU, 1, n_t)
    inv_v_o = (1.0 / np.maximum(v_oT, floor))[None, :, None, None]
    len_o = ov.length
    nO = x_oT.shape[0]
    risk_lc = np.empty((nU, nO))
    next_rear = np.empty((nU, nO))
    z_T = np.empty((nU, nO, x_e.shape[1]))
    ahead_T = np.empty((nU, nO, x_e.shape[1]), dtype=bool)
    behind_T = np.empty_like(ahead_T)
    # One exponential serves both roles of the object: where its front bumper is ahead of the
    # ego's (d > 0) it is the ego's leader, THW (d - L_O) / v_E; where behind (d < 0) its
    # follower, THW (-d - L_E) / v_O. The other expression is then negative, so max(.) then
    # clip to [0, cap] gives the right headway in both cases (0 for overlapping boxes); the
    # masks then pick the role (level bumpers, d = 0: neither).
    for s in range(0, nU, chunk):
        sl = slice(s, min(s + chunk, nU))
        d = x_o - x_e[sl, None]                     # x_O - x_E, (c, nO, nLC, n_t)
        ahead = d > 0.0
        behind = d < 0.0                            # level bumpers: neither role
        z = d - len_o
        z *= inv_v_e[sl, None]
        np.subtract(-ego_len, d, out=d)
        d *= inv_v_o
        np.maximum(z, d, out=z)
        np.clip(z, 0.0, cap, out=z)
        z_T[sl] = z[..., -1]
        ahead_T[sl] = ahead[..., -1]
        behind_T[sl] = behind[..., -1]
        np.negative(z, out=z)
        np.exp(z, out=z)                            # exp(-THW) of the object (either role)
        np.multiply(z, ahead, out=d)
        np.maximum(d, risk_f_lt[sl] if lt_n is not None else ecap, out=d)
        risk_lc[sl] = d.sum(-1).mean(-1)
        np.multiply(z, behind, out=d)
        np.maximum(d, risk_r_lt[sl] if lt_n is not None else ecap, out=d)
        next_rear[sl] = d.sum(-1).mean(-1)
    front_T = np.minimum(np.where(ahead_T, z_T, np.inf), front_lt_T)
    rear_T = np.minimum(np.where(behind_T, z_T, np.inf), rear_lt_T)
    # C_CF at the next end uses uncapped headways (no vehicle -> factor 1)
    c_cf = _sigmoid_thw(rear_T, fc) * _sigmoid_thw(front_T, fc)               # (nU, nO, nLC)
    md = (np.exp(c_cf)[np.ix_(inv, inv_o)] * (w_end * u_end)[:, None, :]).mean(-1)  # (nE, nO)
    return ((risk_lc - risk_lk[:, None])[np.ix_(inv, inv_o)], next_rear[np.ix_(inv, inv_o)],
            md)


def _match(traj: Trajectories, future: np.ndarray | None) -> tuple[int | None, float | None]:
    """Index of the candidate whose end point is nearest the human's (x, y) at t0 + T."""
    if future is None:
        return None, None
    end = np.asarray(future, dtype=np.float64)[-1]
    d = np.hypot(traj.x_m[:, -1] - end[0], traj.y_m[:, -1] - end[1])
    i = int(np.argmin(d))
    return i, float(d[i])


def _configs(lattice_cfg: LatticeConfig | None, feature_cfg: FeatureConfig | None
             ) -> tuple[LatticeConfig, FeatureConfig]:
    lc = LatticeConfig() if lattice_cfg is None else lattice_cfg
    fc = FeatureConfig() if feature_cfg is None else feature_cfg
    if not isinstance(lc, LatticeConfig):
        raise ConfigError(f'lattice_cfg must be a LatticeConfig, got {type(lc).__name__}.')
    if not isinstance(fc, FeatureConfig):
        raise ConfigError(f'feature_cfg must be a FeatureConfig, got {type(fc).__name__}.')
    return lc, fc


def _rows(traj: Trajectories, rows: np.ndarray) -> Trajectories:
    """The candidates `rows` of a lattice (same order)."""
    return Trajectories(t_s=traj.t_s, x_m=traj.x_m[rows], y_m=traj.y_m[rows],
                        vx_mps=traj.vx_mps[rows], vy_mps=traj.vy_mps[rows],
                        ax_mps2=traj.ax_mps2[rows], ay_mps2=traj.ay_mps2[rows],
                        jx_mps3=traj.jx_mps3[rows], lateral_target=traj.lateral_target[rows],
                        terminal_speed_mps=traj.terminal_speed_mps[rows])


def _ego_agent(ego: Trajectories, scene: Scene) -> tuple[_Agent, np.ndarray]:
    """The ego candidates as (nE, 1, n_t) arrays and their lateral progress w_t."""
    y0, yC = scene.road.origin_center_y_m, scene.road.target_center_y_m
    ev = _Agent(ego.x_m[:, None], ego.y_m[:, None], ego.vx_mps[:, None],
                scene.ego.length_m, scene.ego.width_m)
    return ev, np.clip((ev.y - y0) / (yC - y0), 0.0, 1.0)


def _lane_end(scene: Scene, fc: FeatureConfig) -> float:
    """L_C of eq17: the origin lane's end, or x_E(0) + L_ref on a through lane."""
    road = scene.road
    return (road.origin_lane_end_x_m if math.isfinite(road.origin_lane_end_x_m)
            else scene.ego.x_m + fc.l_ref_m)


def _level0_features(ev: _Agent, w: np.ndarray, kin_e: np.ndarray, scene: Scene,
                     lc: LatticeConfig, lt: _Agent | None, lo: _Agent | None, l_c: float,
                     fc: FeatureConfig, ge: Groups) -> np.ndarray:
    """(nE, 9) the ego's features against the object at constant speed from its t0 state
    (eq:3, the level-0 object)."""
    t = lc.t_s
    o = scene.obj
    ov0 = _Agent((o.x_m + o.vx_mps * t)[None, None], np.full((1, 1, t.size), o.y_m),
                 np.full((1, 1, t.size), o.vx_mps), o.length_m, o.width_m)
    one = (np.zeros(1, dtype=np.intp), np.zeros(1, dtype=np.intp))
    return _ego_block(ev, w, kin_e, ov0, lt, lo, l_c, fc, ge, one).f[:, 0, :]


def _features(scene: Scene, lc: LatticeConfig, fc: FeatureConfig, ego: Trajectories,
              obj: Trajectories, f_ego_l0: np.ndarray | None = None,
              next_rows: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
              matches: tuple[tuple[int | None, float | None], ...] | None = None
              ) -> SceneFeatures:
    """SceneFeatures of the ego candidates `ego` (the whole lattice, or some of its rows)
    against the object lattice `obj`; f_ego_l0, the LC next rows of `ego` and the matches of
    the logged futures ((index, error) of the ego, of the object: _match) computed here
    unless given."""
    cap, floor = fc.thw_cap_s, fc.speed_floor_mps
    l_c = _lane_end(scene, fc)
    lt, lo = _leader(scene.lead_target, fc), _leader(scene.lead_origin, fc)

    ev, w = _ego_agent(ego, scene)                                            # (nE, 1, n_t)
    ov = _Agent(obj.x_m[None], obj.y_m[None], obj.vx_mps[None],
                scene.obj.length_m, scene.obj.width_m)
    kin_e = _kinematic_features(ego)
    ge = _long_groups(ego, accel=True)                                       # (x, v, a) rows
    go = _long_groups(obj, accel=False)
    blk = _ego_block(ev, w, kin_e, ov, lt, lo, l_c, fc, ge, go)
    if f_ego_l0 is None:
        f_ego_l0 = _level0_features(ev, w, kin_e, scene, lc, lt, lo, l_c, fc, ge)

    # object features (nE, nO, 9). Its headways and braking depend on the object candidate
    # through its longitudinal row alone: computed per (ego candidate, distinct object row) and
    # spread over the object candidates of each row; only the boxes need the lateral motion
    # (the ego-object overlap is the ego block's: the test is symmetric)
    ei, oi = ge[1], go[1]
    ou = _Agent(ov.x[:, go[0]], 0.0, ov.v[:, go[0]], ov.length, ov.width)
    # the object's leader is the ego where the ego is in the target lane (w_t > switch), and
    # FV2: its headway min(THW to the ego, THW to FV2, cap) there, min(THW to FV2, cap)
    # elsewhere; both, and their risks, per distinct longitudinal pair (ge, go), picked per
    # ego candidate and sample by in_target (the same numbers as taking the minimum and the
    # exponential per candidate)
    in_target = w > fc.obj_lead_switch + W_TIE_TOL                          # (nE, 1, n_t)
    lead_in = blk.thw_obj_ego                                                # (nU, nOU, n_t)
    lead_out = np.full((1, 1, 1), np.inf)
    if lt is not None:
        thw_lt = _thw(lt, ou, floor)                                         # (1, nOU, n_t)
        lead_in = np.minimum(lead_in, thw_lt)
        lead_out = thw_lt
    lead_in = np.minimum(lead_in, cap)
    lead_out = np.minimum(lead_out, cap)
    thw_lead = np.where(in_target, lead_in[ei], lead_out)                    # (nE, nOU, n_t)
    risk_lead = np.where(in_target, np.exp(-lead_in)[ei], np.exp(-lead_out)).sum(-1)
    # the object's rear vehicle: the ego where it is in the target lane (behind), else none
    risk_rear = np.where(in_target, np.exp(-np.minimum(blk.thw_ego_obj, cap))[ei],
                         np.exp(-np.minimum(np.full((1, 1, 1), np.inf), cap))).sum(-1)
    hit = blk.hit_obj
    if lt is not None:
        hit = hit | _overlap(ov, lt, fc)
    nE, nO = ego.n, obj.n
    f_obj = np.empty((nE, nO, N_FEATURES))
    f_obj[..., :4] = _kinematic_features(obj)[None]
    f_obj[..., I_THWF] = risk_lead[:, oi]
    f_obj[..., I_THWB] = risk_rear[:, oi]
    f_obj[..., I_COLLISION] = hit.sum(-1)
    f_obj[..., I_SOCIAL] = _braking(ou, ev, w, fc).sum(-1)[:, oi]
    f_obj[..., I_MD] = 0.0
    thw_obj_lead = thw_lead[:, oi]
    thw_obj_ego = np.minimum(blk.thw_obj_ego, cap)[np.ix_(ei, oi)]

    # incentive condition (sec 3-4), (nE,)
    v_e_T = ego.terminal_speed_mps
    v_lk = np.minimum(v_e_T, lo.v[-1]) if lo is not None else v_e_T
    v_lc = min(fc.v_desired_mps, float(lt.v[-1])) if lt is not None else fc.v_desired_mps
    c_if = np.divide(v_lk, v_lc, out=np.ones(nE), where=v_lk < v_lc)   # min(1, v_LK / v_LC)

    next_d_front, next_rear, next_md = _next_block(ego, scene, lc, scene.ego.length_m, ov, lt,
                                                   lo, l_c, fc, ge, go, next_rows)
    (human_ego, err_e), (human_obj, err_o) = (
        (_match(ego, scene.ego_future), _match(obj, scene.obj_future)) if matches is None
        else matches)
    grouped = (thw_obj_lead, thw_obj_ego, next_d_front, next_rear, next_md)
    return SceneFeatures(
        ego=ego, obj=obj, f_ego=blk.f, f_ego_l0=f_ego_l0, f_obj=f_obj,
        thw_obj_lead=thw_obj_lead, thw_obj_ego=thw_obj_ego,
        next_d_front=next_d_front, next_rear=next_rear, next_md=next_md,
        c_cf=blk.c_cf, c_lc=blk.c_lc, c_if=c_if, human_ego=human_ego, human_obj=human_obj,
        human_ego_err_m=err_e, human_obj_err_m=err_o,
        obj_groups=ObjectGroups(go[0], go[1], grouped))


def compute_features(scene: Scene, lattice_cfg: LatticeConfig | None = None,
                     feature_cfg: FeatureConfig | None = None,
                     lattices: tuple[Trajectories, Trajectories] | None = None
                     ) -> SceneFeatures:
    """All weight-independent features of one scene (sec 3-1-L_0 eq:6, 3-2, 3-4, eq17).

    Returns SceneFeatures with f_ego, f_obj (nE, nO, 9), f_ego_l0 (nE, 9), headways
    (nE, nO, n_t) [s] capped at thw_cap_s, next-horizon features and affordance conditions
    (nE, nO), c_if (nE,), and the matched human candidates when the scene has logged futures.
    lattices: (sample_ego, sample_object) of `scene` when the caller has them (checked as in
    observed_features), else sampled here.
    """
    lc, fc = _configs(lattice_cfg, feature_cfg)
    _check_scene(scene, lc)
    ego, obj = _lattices(scene, lc, lattices)
    return _features(scene, lc, fc, ego, obj)


def _lattices(scene: Scene, lc: LatticeConfig,
              lattices: tuple[Trajectories, Trajectories] | None
              ) -> tuple[Trajectories, Trajectories]:
    """The scene's ego and object lattices: sampled, or the given ones checked."""
    if lattices is None:
        return sample_ego(scene, lc), sample_object(scene, lc)
    ego, obj = lattices
    _check_lattice(ego, scene.ego, lc.n_ego, lc.n_t, 'ego')
    _check_lattice(obj, scene.obj, lc.n_obj, lc.n_t, 'object')
    return ego, obj


@dataclass(frozen=True)
class ObservedFeatures:
    """What the belief update needs of a scene whose futures are the observed motion.

    row: the SceneFeatures of the matched ego candidate alone (every ego axis of length 1, its
    human_ego = 0), equal to row `human_ego` of compute_features; f_ego_l0: (nE, 9) the level-0
    features of every ego candidate (the decoder of theta_md normalises over all of them).
    """

    row: SceneFeatures
    f_ego_l0: np.ndarray
    human_ego: int                  # the matched ego candidate in the whole lattice
    human_obj: int


def observed_features(scene: Scene, lattice_cfg: LatticeConfig | None = None,
                      feature_cfg: FeatureConfig | None = None,
                      lattices: tuple[Trajectories, Trajectories] | None = None
                      ) -> ObservedFeatures:
    """The features of `scene` that the beliefs after its observed motion depend on: the
    level-0 features of every ego candidate and all features of the matched one (1/nE of the
    object and next-horizon work of compute_features, the same numbers).

    lattices: (sample_ego, sample_object) of `scene` when the caller has them already (the
    closed loop keeps those of its planning cycle at the window's first instant, whose start
    states and road are the window's); sampled here when None. Raises SceneError when the
    scene has no ego_future / obj_future (nothing observed) or when given lattices do not start
    at the scene's ego and object states."""
    lc, fc = _configs(lattice_cfg, feature_cfg)
    _check_scene(scene, lc)
    if scene.ego_future is None or scene.obj_future is None:
        raise SceneError('observed beliefs need the observed motion: give the scene ego_future '
                         'and obj_future (the last horizon of logged positions).')
    ego, obj = _lattices(scene, lc, lattices)
    he, err_e = _match(ego, scene.ego_future)
    ho, err_o = _match(obj, scene.obj_future)
    assert he is not None and ho is not None
    lt, lo = _leader(scene.lead_target, fc), _leader(scene.lead_origin, fc)
    ev, w = _ego_agent(ego, scene)
    f_l0 = _level0_features(ev, w, _kinematic_features(ego), scene, lc, lt, lo,
                            _lane_end(scene, fc), fc, _long_groups(ego, accel=True))
    rows = np.array([he])
    x_u, v_u, y_end = _next_lc_rows(ego, scene, lc)
    g = _long_groups(ego, accel=True)[1][rows]
    nxt = (x_u[g], v_u[g], y_end[rows])
    # the row's matches: candidate 0 of the one-row lattice, at the whole lattice's distance
    row = _features(scene, lc, fc, _rows(ego, rows), obj, f_l0[rows], nxt,
                    ((0, err_e), (ho, err_o)))
    return ObservedFeatures(row, f_l0, he, ho)


def _check_lattice(traj: Trajectories, state: VehicleState, n: int, n_t: int, who: str) -> None:
    """A lattice handed in for a scene: its shape, and every candidate starting at the scene's
    state (x, y, vx at t = 0), else SceneError."""
    x = np.asarray(traj.x_m)
    if x.shape != (n, n_t):
        raise SceneError(f'the given {who} lattice has shape {x.shape}, the lattice config '
                         f'makes ({n}, {n_t}); pass the lattices of this scene.')
    if not ((x[:, 0] == state.x_m).all() and (np.asarray(traj.y_m)[:, 0] == state.y_m).all()
            and (np.asarray(traj.vx_mps)[:, 0] == state.vx_mps).all()):
        raise SceneError(f"the given {who} lattice does not start at the scene's {who} state; "
                         'pass the lattices sampled from this scene (or none).')


def feature_scales(features: Sequence[SceneFeatures]) -> np.ndarray:
    """(9,) per-feature scale: mean |f| over all (ego, object) candidate pairs of all scenes.

    Pools both agents' features (f_ego and f_obj, the same scale normalises both in the game);
    a feature that is 0 everywhere gets scale 1. Computed over a whole calibration set.
    """
    feats = list(features)
    if not feats:
        raise SceneError('feature_scales needs at least one SceneFeatures (got none).')
    return scales_from_sums(*feature_scale_sums(feats))


def feature_scale_sums(features: Sequence[SceneFeatures]) -> tuple[np.ndarray, int]:
    """(sum of |f| per feature, number of candidate pairs) over `features`: feature_scales'
    reduction, which parts of a data set (the pairs on a cluster's workers) add up."""
    total = np.zeros(N_FEATURES)
    count = 0
    for sf in features:
        if not isinstance(sf, SceneFeatures):
            raise SceneError(f'feature_scales expects SceneFeatures, got {type(sf).__name__}.')
        for f in (sf.f_ego, sf.f_obj):
            total += np.abs(f).reshape(-1, N_FEATURES).sum(0)
            count += f.shape[0] * f.shape[1]
    return total, count


def scales_from_sums(total: np.ndarray, count: int) -> np.ndarray:
    """feature_scales from its sums (feature_scale_sums, added over the parts of a set)."""
    if count < 1:
        raise SceneError('feature_scales needs at least one candidate pair (got none).')
    scale = np.asarray(total, dtype=np.float64) / count
    if not np.isfinite(scale).all():
        raise SceneError('feature_scales: features hold NaN/inf; recompute the features.')
    return np.where(scale > 0, scale, 1.0)
