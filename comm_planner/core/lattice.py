"""State-lattice trajectory sampler (paper section 3-methods; Frenet lattice of Huang et al.).

Each candidate is a polynomial in time over the horizon T, sampled at t = 0, dt, ..., T:
- lateral: quintic y(t) from (y0, vy0, ay0) at t = 0 to (y_T, 0, 0) at t = T;
- longitudinal: quartic x(t) from (x0, vx0, ax0) at t = 0 to (vx_T, ax = 0) at t = T (the
  terminal position is free).

Three lattices (docs/design.md, helpers' core spec; sizes follow the paper: 35 x 33 x 33):
- ego: lateral targets as fractions of the lane change (0 = origin-lane centre "LK", partial =
  "LA" lane anticipation, 1 = target-lane centre "LC") x terminal speeds v0 + offsets;
- object: lateral offsets from its start y0 (or from the target-lane centre, config) x terminal
  speeds v0 + offsets;
- ego next horizon (sec 3-2, the object's prediction of the ego's next move): from each ego
  candidate's end state, lateral fractions {0 (LK), 0.5, 1 (LC)} x terminal speeds v_T + offsets.

Symbols (code name: paper / meaning, unit):
    T = horizon_s: planning horizon [s]; N = n_t = T / dt + 1 samples
    zeta_E, zeta_O: ego / object candidate trajectories (Trajectories rows)
    y_O, y_C (road.origin/target_center_y_m): origin / target lane centre [m]
    v_T (terminal_speed_mps): terminal longitudinal speed [m/s]

Modelling choices (documented here and in config/core.yaml):
- terminal speeds are clipped at min_speed_mps (0): a grid row may then hold duplicate
  candidates; the lattice size stays the grid size so that indices are stable across scenes;
- the quartic is not constrained to stay >= 0 in between (only the terminal speed is clipped);
- the object's lateral offsets are taken from its start y0 by default (obj_lateral_reference =
  'start'); 'lane_centre' takes them from the target-lane centre instead;
- the ego's partial fractions (0 < f < 1) are fractions of the whole lane change by default
  (ego_lateral_reference = 'origin'); 'current' takes them as fractions of what remains of it
  from the ego's present lateral progress w0, y_T = y_O + (w0 + f (1 - w0)) (y_C - y_O), so that
  a partial target is always a move towards the target lane and a planner re-planning from a
  partial offset can still progress (docs/features.md, the lattices); 0 (LK, the
  origin centre) and 1 (LC, the target centre) are the same under both;
- next-horizon trajectories are returned flattened, row e * n_next + k = next candidate k of ego
  candidate e, with t_s = T + tau (absolute time since t0).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from comm_planner.core.scene import Scene
from comm_planner.errors import ConfigError, SceneError

OBJ_LATERAL_REFERENCES = ('start', 'lane_centre')
EGO_LATERAL_REFERENCES = ('origin', 'current')
_T = TypeVar('_T')


@dataclass(frozen=True)
class Trajectories:
    """n candidate trajectories sampled at n_t instants t = 0, dt, ..., horizon.

    All arrays (n, n_t) unless noted; SI units, road frame (x longitudinal, y lateral, +right).
    """

    t_s: np.ndarray                 # (n_t,)
    x_m: np.ndarray
    y_m: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    ax_mps2: np.ndarray
    ay_mps2: np.ndarray
    jx_mps3: np.ndarray             # longitudinal jerk
    lateral_target: np.ndarray      # (n,) ego: fraction of the lane change (0 keep .. 1 change);
                                    #       object: lateral offset from its start [m]
    terminal_speed_mps: np.ndarray  # (n,)

    @property
    def n(self) -> int:
        return int(self.x_m.shape[0])

    def cached(self, key: Hashable, make: Callable[[], _T]) -> _T:
        """make(), computed once per lattice and `key`: for what depends on this lattice's
        arrays alone and on the hashable settings in `key` (the arrays are never changed in
        place). The closed loop hands one planning cycle's lattices to a belief update 3 s
        later, which then reuses, e.g., the cycle's grouping of rows and next-horizon rows."""
        memo: dict[Hashable, Any] = self.__dict__.setdefault('_memo', {})
        if key not in memo:
            memo[key] = make()
        return memo[key]

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without the memo of `cached` (recomputed where needed)."""
        return {k: v for k, v in self.__dict__.items() if k != '_memo'}

    @property
    def n_t(self) -> int:
        return int(self.t_s.shape[0])


def _grid(name: str, values: object, lo: float = -math.inf, hi: float = math.inf
          ) -> tuple[float, ...]:
    """Validate one grid (non-empty, finite, within [lo, hi]) and return it as floats."""
    try:
        out = tuple(float(v) for v in values)  # type: ignore[attr-defined]
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'lattice.{name} must be a list of numbers, got {values!r}.') from exc
    if not out:
        raise ConfigError(f'lattice.{name} is empty; give at least one value (an empty grid '
                          'means an empty lattice).')
    bad = [v for v in out if not (math.isfinite(v) and lo <= v <= hi)]
    if bad:
        raise ConfigError(f'lattice.{name} holds {bad}; values must be finite and within '
                          f'[{lo}, {hi}].')
    return out


@dataclass(frozen=True)
class LatticeConfig:
    """Grids of the three lattices (defaults = the paper's sizes 35 x 33 x 33, 3 s at 10 Hz)."""

    horizon_s: float = 3.0                       # T [s]
    dt_s: float = 0.1                            # sample period [s]
    ego_lateral_fractions: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
    ego_lateral_reference: str = 'origin'        # partial fractions of: 'origin' (the whole
                                                 # lane change) | 'current' (what remains)
    ego_speed_offsets_mps: tuple[float, ...] = (-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0)
    obj_lateral_offsets_m: tuple[float, ...] = (-0.3, 0.0, 0.3)
    obj_lateral_reference: str = 'start'         # 'start' (y0) | 'lane_centre' (target centre)
    obj_speed_offsets_mps: tuple[float, ...] = (-5.0, -4.2, -3.4, -2.6, -1.8, -1.0, -0.2, 0.6,
                                                1.4, 2.2, 3.0)   # linspace(-5, 3, 11)
    next_lateral_fractions: tuple[float, ...] = (0.0, 0.5, 1.0)  # must hold 0 (LK) and 1 (LC)
    next_speed_offsets_mps: tuple[float, ...] = (-5.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0,
                                                 3.0, 4.0, 5.0)
    min_speed_mps: float = 0.0                   # terminal speeds are clipped at this [m/s]

    def __post_init__(self) -> None:
        for name in ('horizon_s', 'dt_s', 'min_speed_mps'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ConfigError(f'lattice.{name} must be a finite number, got {value!r}.')
        if not self.horizon_s > 0:
            raise ConfigError(f'lattice.horizon_s must be > 0 s, got {self.horizon_s}.')
        if not self.dt_s > 0:
            raise ConfigError(f'lattice.dt_s must be > 0 s, got {self.dt_s}.')
        steps = self.horizon_s / self.dt_s
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 1:
            raise ConfigError(f'lattice.horizon_s ({self.horizon_s}) must be a whole multiple '
                              f'(>= 1) of lattice.dt_s ({self.dt_s}).')
        if self.min_speed_mps < 0:
            raise ConfigError(f'lattice.min_speed_mps must be >= 0, got {self.min_speed_mps}.')
        if self.ego_lateral_reference not in EGO_LATERAL_REFERENCES:
            raise ConfigError(f'lattice.ego_lateral_reference must be one of '
                              f'{EGO_LATERAL_REFERENCES}, got {self.ego_lateral_reference!r}.')
        if self.obj_lateral_reference not in OBJ_LATERAL_REFERENCES:
            raise ConfigError(f'lattice.obj_lateral_reference must be one of '
                              f'{OBJ_LATERAL_REFERENCES}, got {self.obj_lateral_reference!r}.')
        grids = {'ego_lateral_fractions': (0.0, 1.0), 'ego_speed_offsets_mps': None,
                 'obj_lateral_offsets_m': None, 'obj_speed_offsets_mps': None,
                 'next_lateral_fractions': (0.0, 1.0), 'next_speed_offsets_mps': None}
        for name, bounds in grids.items():
            lo, hi = bounds if bounds else (-math.inf, math.inf)
            object.__setattr__(self, name, _grid(name, getattr(self, name), lo, hi))
        for frac, label in ((0.0, 'LK'), (1.0, 'LC')):
            if frac not in self.next_lateral_fractions:
                raise ConfigError(f'lattice.next_lateral_fractions must contain {frac} (the '
                                  f'{label} next move of sec 3-2), got '
                                  f'{list(self.next_lateral_fractions)}.')

    @property
    def n_t(self) -> int:
        """Samples per trajectory, t = 0 .. T inclusive."""
        return int(round(self.horizon_s / self.dt_s)) + 1

    @property
    def t_s(self) -> np.ndarray:
        """(n_t,) sample times [s] relative to t0."""
        return np.arange(self.n_t, dtype=np.float64) * float(self.dt_s)

    @property
    def n_ego(self) -> int:
        return len(self.ego_lateral_fractions) * len(self.ego_speed_offsets_mps)

    @property
    def n_obj(self) -> int:
        return len(self.obj_lateral_offsets_m) * len(self.obj_speed_offsets_mps)

    @property
    def n_next(self) -> int:
        """Next-horizon candidates per ego candidate."""
        return len(self.next_lateral_fractions) * len(self.next_speed_offsets_mps)

    @property
    def next_lk(self) -> np.ndarray:
        """Indices (within one ego candidate's block) of the LK next candidates (fraction 0)."""
        return self._next_rows(0.0)

    @property
    def next_lc(self) -> np.ndarray:
        """Indices (within one ego candidate's block) of the LC next candidates (fraction 1)."""
        return self._next_rows(1.0)

    def _next_rows(self, frac: float) -> np.ndarray:
        n_v = len(self.next_speed_offsets_mps)
        rows = [i * n_v + j for i, f in enumerate(self.next_lateral_fractions) if f == frac
                for j in range(n_v)]
        return np.asarray(rows, dtype=np.intp)


# ---------------------------------------------------------------------------------------------
# Polynomials (vectorised: boundary values of any broadcast shape S, t of shape (n_t,);
# results S + (n_t,)).

def quartic_longitudinal(x0: np.ndarray, v0: np.ndarray, a0: np.ndarray, v_T: np.ndarray,
                         horizon_s: float, t_s: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Quartic x(t) = x0 + v0 t + a0 t^2 / 2 + c3 t^3 + c4 t^4 with v(T) = v_T, a(T) = 0.

    Solving [3T^2 4T^3; 6T 12T^2] [c3 c4]' = [v_T - v0 - a0 T, -a0]' gives
    c3 = (3 (v_T - v0) - 2 a0 T) / (3 T^2), c4 = (a0 T - 2 (v_T - v0)) / (4 T^3).
    Returns x [m], v [m/s], a [m/s^2], jerk [m/s^3], each S + (n_t,).
    """
    x0, v0, a0, c3, c4, t = _quartic(x0, v0, a0, v_T, horizon_s, t_s)
    x, v = _quartic_xv(x0, v0, a0, c3, c4, t)
    a = a0 + t * (6.0 * c3 + 12.0 * c4 * t)
    j = 6.0 * c3 + 24.0 * c4 * t
    return x, v, a, j


def _quartic(x0: np.ndarray, v0: np.ndarray, a0: np.ndarray, v_T: np.ndarray,
             horizon_s: float, t_s: np.ndarray) -> tuple[np.ndarray, ...]:
    """The boundary values and c3, c4 of quartic_longitudinal, broadcast against t."""
    T = float(horizon_s)
    x0, v0, a0, v_T = (np.asarray(a, dtype=np.float64)[..., None] for a in (x0, v0, a0, v_T))
    dv = v_T - v0
    c3 = (3.0 * dv - 2.0 * a0 * T) / (3.0 * T * T)
    c4 = (a0 * T - 2.0 * dv) / (4.0 * T ** 3)
    return x0, v0, a0, c3, c4, np.asarray(t_s, dtype=np.float64)


def _quartic_xv(x0: np.ndarray, v0: np.ndarray, a0: np.ndarray, c3: np.ndarray,
                c4: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x(t), v(t) of the quartic (Horner form)."""
    x = x0 + t * (v0 + t * (0.5 * a0 + t * (c3 + t * c4)))
    v = v0 + t * (a0 + t * (3.0 * c3 + t * 4.0 * c4))
    return x, v


def quintic_lateral(y0: np.ndarray, vy0: np.ndarray, ay0: np.ndarray, y_T: np.ndarray,
                    horizon_s: float, t_s: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic y(t) from (y0, vy0, ay0) to (y_T, 0, 0) at T (minimum-jerk boundary problem).

    With d = y_T - (y0 + vy0 T + ay0 T^2 / 2), dv = -(vy0 + ay0 T), da = -ay0:
    c3 = (20 d - 8 dv T + da T^2) / (2 T^3), c4 = (-30 d + 14 dv T - 2 da T^2) / (2 T^4),
    c5 = (12 d - 6 dv T + da T^2) / (2 T^5). Returns y [m], vy [m/s], ay [m/s^2].
    """
    T = float(horizon_s)
    y0, vy0, ay0, y_T = (np.asarray(a, dtype=np.float64)[..., None] for a in (y0, vy0, ay0, y_T))
    d = y_T - (y0 + vy0 * T + 0.5 * ay0 * T * T)
    dv = -(vy0 + ay0 * T)
    da = -ay0
    c3 = (20.0 * d - 8.0 * dv * T + da * T * T) / (2.0 * T ** 3)
    c4 = (-30.0 * d + 14.0 * dv * T - 2.0 * da * T * T) / (2.0 * T ** 4)
    c5 = (12.0 * d - 6.0 * dv * T + da * T * T) / (2.0 * T ** 5)
    t = np.asarray(t_s, dtype=np.float64)
    y = y0 + t * (vy0 + t * (0.5 * ay0 + t * (c3 + t * (c4 + t * c5))))
    vy = vy0 + t * (ay0 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
    ay = ay0 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
    return y, vy, ay


# ---------------------------------------------------------------------------------------------
# Samplers

def _check_cfg(cfg: LatticeConfig | None) -> LatticeConfig:
    if cfg is None:
        return LatticeConfig()
    if not isinstance(cfg, LatticeConfig):
        raise ConfigError(f'expected a LatticeConfig, got {type(cfg).__name__}.')
    return cfg


def _state_array(scene: Scene, who: str) -> np.ndarray:
    v = getattr(scene, who)
    s = np.array([v.x_m, v.y_m, v.vx_mps, v.vy_mps, v.ax_mps2, v.ay_mps2], dtype=np.float64)
    if not np.isfinite(s).all():
        raise SceneError(f'scene {scene.pair_id}#{scene.index}: the {who} state holds NaN/inf '
                         f'({s.tolist()}); states must be finite.')
    return s


def _sample(state: np.ndarray, y_targets: np.ndarray, v_targets: np.ndarray,
            lateral_labels: np.ndarray, cfg: LatticeConfig, t_s: np.ndarray) -> Trajectories:
    """Cartesian product lateral x speed (lateral-major) from one or many start states.

    state: (..., 6) = x, y, vx, vy, ax, ay; y_targets (..., n_lat); v_targets (..., n_v).
    Returns Trajectories with the leading dims and the product flattened into rows.
    """
    n_lat, n_v = y_targets.shape[-1], v_targets.shape[-1]
    lead = state.shape[:-1]
    vT = np.broadcast_to(v_targets[..., None, :], lead + (n_lat, n_v))
    s = state[..., None, None, :]
    # the longitudinal motion depends on the terminal speed only, the lateral on the lateral
    # target only: each polynomial is evaluated on its own axis and broadcast below
    x, vx, ax, jx = quartic_longitudinal(s[..., 0], s[..., 2], s[..., 4],
                                         v_targets[..., None, :], cfg.horizon_s, t_s)
    y, vy, ay = quintic_lateral(s[..., 1], s[..., 3], s[..., 5], y_targets[..., :, None],
                                cfg.horizon_s, t_s)
    n = int(np.prod(lead, dtype=np.int64)) * n_lat * n_v
    shape = (n, t_s.shape[0])
    x, vx, ax, jx = (np.broadcast_to(a, lead + (n_lat, n_v, t_s.shape[0])).reshape(shape)
                     for a in (x, vx, ax, jx))
    y, vy, ay = (np.broadcast_to(a, lead + (n_lat, n_v, t_s.shape[0])).reshape(shape)
                 for a in (y, vy, ay))
    labels = np.broadcast_to(lateral_labels[:, None], lead + (n_lat, n_v)).reshape(n)
    return Trajectories(t_s=t_s, x_m=x, y_m=y, vx_mps=vx, vy_mps=vy, ax_mps2=ax, ay_mps2=ay,
                        jx_mps3=jx, lateral_target=np.ascontiguousarray(labels, dtype=float),
                        terminal_speed_mps=np.ascontiguousarray(vT.reshape(n), dtype=float))


def sample_ego(scene: Scene, cfg: LatticeConfig | None = None) -> Trajectories:
    """Ego lattice (n_ego = |fractions| x |speeds|, row = i_frac * n_speeds + i_speed).

    Lateral target y_T = y_origin + g (y_target - y_origin) with g = f, or for a partial f under
    ego_lateral_reference 'current' g = w0 + f (1 - w0), w0 = the ego's lateral progress at t0
    clipped to [0, 1]; terminal speed max(min_speed, v0 + offset). lateral_target holds f.
    """
    cfg = _check_cfg(cfg)
    s = _state_array(scene, 'ego')
    frac = np.asarray(cfg.ego_lateral_fractions)
    road = scene.road
    span = road.target_center_y_m - road.origin_center_y_m
    g = frac
    if cfg.ego_lateral_reference == 'current' and span != 0.0:
        w0 = min(max((float(s[1]) - road.origin_center_y_m) / span, 0.0), 1.0)
        g = np.where((frac > 0.0) & (frac < 1.0), w0 + frac * (1.0 - w0), frac)
    y_T = road.origin_center_y_m + g * span
    v_T = np.maximum(s[2] + np.asarray(cfg.ego_speed_offsets_mps), cfg.min_speed_mps)
    return _sample(s, y_T, v_T, frac, cfg, cfg.t_s)


def sample_object(scene: Scene, cfg: LatticeConfig | None = None) -> Trajectories:
    """Object lattice (n_obj = |offsets| x |speeds|, row = i_offset * n_speeds + i_speed).

    Lateral target y_T = reference + offset (reference = its y0, or the target-lane centre);
    lateral_target holds y_T - y0 [m].
    """
    cfg = _check_cfg(cfg)
    s = _state_array(scene, 'obj')
    ref = s[1] if cfg.obj_lateral_reference == 'start' else scene.road.target_center_y_m
    y_T = ref + np.asarray(cfg.obj_lateral_offsets_m)
    v_T = np.maximum(s[2] + np.asarray(cfg.obj_speed_offsets_mps), cfg.min_speed_mps)
    return _sample(s, y_T, v_T, y_T - s[1], cfg, cfg.t_s)


def end_states(traj: Trajectories) -> np.ndarray:
    """(n, 6) end states x, y, vx, vy, ax, ay of the candidates (t = T)."""
    return np.stack([traj.x_m[:, -1], traj.y_m[:, -1], traj.vx_mps[:, -1], traj.vy_mps[:, -1],
                     traj.ax_mps2[:, -1], traj.ay_mps2[:, -1]], axis=-1)


def sample_next(ego_end_states: np.ndarray | Trajectories, scene: Scene,
                cfg: LatticeConfig | None = None) -> Trajectories:
    """Ego next-horizon lattice (sec 3-2) from each ego candidate's end state.

    ego_end_states: (nE, 6) x, y, vx, vy, ax, ay at T, or the ego Trajectories themselves.
    Lateral targets: fractions of the lane change (0 = LK, origin centre; 1 = LC, target
    centre); terminal speeds max(min_speed, v_T(e) + offset). Returns nE * n_next rows, row
    e * n_next + k (reshape arrays to (nE, n_next, n_t)); t_s = T + tau, tau = 0 .. T.
    """
    cfg = _check_cfg(cfg)
    if isinstance(ego_end_states, Trajectories):
        ego_end_states = end_states(ego_end_states)
    s = np.asarray(ego_end_states, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != 6 or s.shape[0] == 0:
        raise SceneError(f'ego_end_states must have shape (nE >= 1, 6), got {s.shape}.')
    if not np.isfinite(s).all():
        raise SceneError('ego_end_states hold NaN/inf; end states must be finite.')
    frac = np.asarray(cfg.next_lateral_fractions)
    road = scene.road
    y_T = road.origin_center_y_m + frac * (road.target_center_y_m - road.origin_center_y_m)
    y_T = np.broadcast_to(y_T, (s.shape[0], frac.shape[0]))
    v_T = np.maximum(s[:, 2:3] + np.asarray(cfg.next_speed_offsets_mps)[None, :],
                     cfg.min_speed_mps)
    out = _sample(s, y_T, v_T, frac, cfg, cfg.t_s)
    return Trajectories(t_s=cfg.horizon_s + cfg.t_s, x_m=out.x_m, y_m=out.y_m,
                        vx_mps=out.vx_mps, vy_mps=out.vy_mps, ax_mps2=out.ax_mps2,
                        ay_mps2=out.ay_mps2, jx_mps3=out.jx_mps3,
                        lateral_target=out.lateral_target,
                        terminal_speed_mps=out.terminal_speed_mps)


def sample_next_rows(ego_end_states: np.ndarray | Trajectories, scene: Scene,
                     cfg: LatticeConfig | None, fraction: float,
                     longitudinal_rows: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The next-horizon rows of one lateral fraction, only what the features need.

    Equal to sample_next's rows k with next_lateral_fractions[k // n_speeds] == fraction:
    returns x [m] and vx [m/s] (nE, n_speeds, n_t) and the end lateral position y(T) [m]
    (nE, n_speeds). The features call this instead of sample_next (a third of the rows and
    three of the eight arrays). longitudinal_rows: x and vx only for these ego candidates
    ((len(rows), n_speeds, n_t); the features pass one candidate per distinct longitudinal
    end state, which the others share), y(T) for all.
    """
    cfg = _check_cfg(cfg)
    if isinstance(ego_end_states, Trajectories):
        ego_end_states = end_states(ego_end_states)
    s = np.asarray(ego_end_states, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != 6 or s.shape[0] == 0 or not np.isfinite(s).all():
        raise SceneError(f'ego_end_states must be a finite (nE >= 1, 6) array, got {s.shape}.')
    if fraction not in cfg.next_lateral_fractions:
        raise ConfigError(f'lateral fraction {fraction} is not in lattice.next_lateral_fractions '
                          f'{list(cfg.next_lateral_fractions)}.')
    road = scene.road
    y_T = road.origin_center_y_m + fraction * (road.target_center_y_m - road.origin_center_y_m)
    v_T = np.maximum(s[:, 2:3] + np.asarray(cfg.next_speed_offsets_mps)[None, :],
                     cfg.min_speed_mps)
    rows = slice(None) if longitudinal_rows is None else longitudinal_rows
    x, vx = _quartic_xv(*_quartic(s[rows, 0:1], s[rows, 2:3], s[rows, 4:5], v_T[rows],
                                  cfg.horizon_s, cfg.t_s))
    y_end, _, _ = quintic_lateral(s[:, 1:2], s[:, 3:4], s[:, 5:6], np.full_like(v_T, y_T),
                                  cfg.horizon_s, np.array([cfg.horizon_s]))
    return x, vx, y_end[..., 0]
