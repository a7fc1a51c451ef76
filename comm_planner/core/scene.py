"""One planning problem at t0: the state of ego, object and leaders (paper section 3-methods).

Road frame: x longitudinal (direction of travel, front bumper) [m], y lateral, positive to the
right from the left road edge [m]. All values SI. The core never sees feet, frames or messages.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from comm_planner.errors import SceneError

KINDS = ('mandatory', 'discretionary')


@dataclass(frozen=True)
class VehicleState:
    """State of one vehicle at t0."""

    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float = 0.0
    ax_mps2: float = 0.0
    ay_mps2: float = 0.0
    length_m: float = 4.8
    width_m: float = 1.9

    def __post_init__(self) -> None:
        for name in ('x_m', 'y_m', 'vx_mps', 'vy_mps', 'ax_mps2', 'ay_mps2'):
            if not math.isfinite(getattr(self, name)):
                raise SceneError(f'VehicleState.{name} is {getattr(self, name)}; '
                                 'states must be finite (drop or repair the frame).')
        if not (self.length_m > 0 and self.width_m > 0):
            raise SceneError(f'vehicle size must be positive, got length {self.length_m} m, '
                             f'width {self.width_m} m.')


@dataclass(frozen=True)
class Road:
    """Lane geometry seen by the ego at t0."""

    origin_center_y_m: float
    target_center_y_m: float
    lane_width_m: float = 3.6
    origin_lane_end_x_m: float = math.inf   # where the origin lane ends; inf = through lane
    target_lane_end_x_m: float = math.inf

    def __post_init__(self) -> None:
        if not (math.isfinite(self.origin_center_y_m) and math.isfinite(self.target_center_y_m)):
            raise SceneError('lane centres must be finite.')
        if not self.lane_width_m > 0:
            raise SceneError(f'lane width must be positive, got {self.lane_width_m} m.')
        if self.origin_center_y_m == self.target_center_y_m:
            raise SceneError('origin and target lane centres coincide; no lane change to plan.')


@dataclass(frozen=True)
class Scene:
    """Everything the core needs to plan one scene (see docs/design.md, "Core contract").

    lead_target / lead_origin: (n_t, 4) arrays of x [m], y [m], vx [m/s], length [m] over the
    horizon (logged, or extrapolated at constant speed online); None when there is no leader.
    ego_future / obj_future: (n_t, 2) logged x, y of the humans (offline only).
    others: (n_others, n_t, 5) arrays of x [m], y [m], vx [m/s], length [m], width [m] of the
    further vehicles near the pair over the horizon; the game's features ignore them, the
    safety gate (core.safety) checks every candidate against them. None or (0, n_t, 5): none.
    """

    pair_id: str
    index: int
    t0_s: float
    kind: str
    ego: VehicleState
    obj: VehicleState
    road: Road
    lead_target: np.ndarray | None = None
    lead_origin: np.ndarray | None = None
    ego_future: np.ndarray | None = None
    obj_future: np.ndarray | None = None
    others: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise SceneError(f'scene kind must be one of {KINDS}, got {self.kind!r}.')
        for name in ('lead_target', 'lead_origin'):
            arr = getattr(self, name)
            if arr is not None:
                arr = np.asarray(arr, dtype=float)
                if arr.ndim != 2 or arr.shape[1] != 4:
                    raise SceneError(f'{name} must have shape (n_t, 4), got {arr.shape}.')
                if not np.isfinite(arr).all():
                    raise SceneError(f'{name} holds NaN/inf; extrapolate or drop the leader.')
        for name in ('ego_future', 'obj_future'):
            arr = getattr(self, name)
            if arr is not None:
                arr = np.asarray(arr, dtype=float)
                if arr.ndim != 2 or arr.shape[1] != 2 or not np.isfinite(arr).all():
                    raise SceneError(f'{name} must be a finite (n_t, 2) array.')
        if self.others is not None:
            arr = np.asarray(self.others, dtype=float)
            if arr.ndim != 3 or arr.shape[2] != 5 or not np.isfinite(arr).all():
                raise SceneError(f'others must be a finite (n_others, n_t, 5) array of x, y, '
                                 f'vx, length, width, got shape {arr.shape}.')

    @property
    def direction(self) -> float:
        """+1 when the target lane is to the right (larger y), -1 when to the left."""
        return 1.0 if self.road.target_center_y_m > self.road.origin_center_y_m else -1.0


# ---------------------------------------------------------------------------------------------
# Leader tracks and the online (snapshot) scene: shared by io.scenes, the nodes and core.sim.

def constant_speed_track(x_m: float, y_m: float, vx_mps: float, length_m: float,
                         t_s: np.ndarray) -> np.ndarray:
    """(len(t_s), 4) [x, y, vx, length] of a vehicle moving at constant speed: x + vx t."""
    t_s = np.asarray(t_s, dtype=float)
    out = np.empty((len(t_s), 4))
    out[:, 0] = x_m + vx_mps * t_s
    out[:, 1] = y_m
    out[:, 2] = vx_mps
    out[:, 3] = length_m
    return out


def fill_track(frames: np.ndarray, valid: np.ndarray, x: np.ndarray, y: np.ndarray,
               vx: np.ndarray, length: np.ndarray, k: int, h: int, dt_s: float = 0.1
               ) -> np.ndarray | None:
    """A leader's (h, 4) track over frames k .. k+h-1 from per-frame logged arrays (n,).

    Logged where valid; elsewhere extrapolated at constant speed from the nearest valid state
    before that frame (forwards), or, if none, from the first valid state after it
    (backwards). None when the leader is never valid at or before the horizon's last frame.
    """
    last = k + h - 1
    vi = np.flatnonzero(valid[:last + 1])
    if len(vi) == 0:
        return None
    out = np.empty((h, 4))
    for j, kk in enumerate(range(k, k + h)):
        if valid[kk]:
            out[j] = (x[kk], y[kk], vx[kk], length[kk])
            continue
        prev = vi[vi < kk]
        src = prev[-1] if len(prev) else vi[vi > kk][0]
        dt = float(frames[kk] - frames[src]) * dt_s
        out[j] = (x[src] + vx[src] * dt, y[src], vx[src], length[src])
    return out


def snapshot_scene(pair_id: str, index: int, t0_s: float, kind: str, ego: VehicleState,
                   obj: VehicleState, road: Road,
                   lead_target: tuple[float, float, float, float] | None,
                   lead_origin: tuple[float, float, float, float] | None,
                   n_t: int = 31, dt_s: float = 0.1,
                   others: np.ndarray | None = None) -> Scene:
    """Online scene from one instant: leaders (x, y, vx, length) extrapolated at constant speed.

    others: (n, 5) x, y, vx, length, width of further vehicles at this instant, extrapolated
    at constant speed like the leaders (None: none). The pure part of the planner node's
    SceneState -> Scene conversion; no humans' futures.
    """
    t = np.arange(n_t) * dt_s
    lt = None if lead_target is None else constant_speed_track(*lead_target, t)
    lo = None if lead_origin is None else constant_speed_track(*lead_origin, t)
    oth = None
    if others is not None and len(others):
        o = np.asarray(others, dtype=float).reshape(-1, 5)
        oth = np.empty((len(o), n_t, 5))
        oth[:, :, 0] = o[:, None, 0] + o[:, None, 2] * t[None, :]
        oth[:, :, 1:] = o[:, None, 1:]
    return Scene(pair_id=pair_id, index=index, t0_s=t0_s, kind=kind, ego=ego, obj=obj,
                 road=road, lead_target=lt, lead_origin=lo, others=oth)
