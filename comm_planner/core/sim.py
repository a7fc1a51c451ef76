"""Closed-loop simulation: the planner drives the ego, the object reacts (pure: numpy/torch).

One episode starts from a pair's logged state at its first frame and runs at the lattice rate
(10 Hz, dt = lattice.dt_s). Every step k (t_k = k dt):

1. beliefs (the belief updater, nodes/belief_updater.py, with the same core functions): once
   the last horizon T of simulated motion is known, core.plan.observed_beliefs on the window
   t_k - T .. t_k gives mu(theta_md | zeta_E*) and the ego's posterior over theta_THWF
   (eq:preju / eq:obj_clar); `belief_mode` 'per_scene' uses the weights file's priors for every
   window, 'recursive' carries the posterior forward with core.plan.forget;
2. plan (the planner node, nodes/planner.py): core.plan on the online scene of step k (leaders
   extrapolated at constant speed, core.scene.snapshot_scene), with the priors the beliefs of
   step k carry (as the planner's use_belief_priors);
3. execute: the ego moves to the state of its chosen candidate at t = dt (sample_ego, the first
   0.1 s of the plan); leaders follow their logged motion (constant speed beyond the log); the
   object moves by its model:
     log     its logged trajectory (non-reactive; constant speed beyond the log);
     idm     the Intelligent Driver Model (Treiber, Hennecke, Helbing 2000, Phys. Rev. E 62,
             1805, parameters of that paper, IdmParams) following the nearer of its logged
             leader (lead_target) and the ego, the ego counting once its footprint overlaps the
             target lane and its front bumper is ahead of the object's; ballistic update
             v' = max(0, v + a dt), x' = x + (v + v') dt / 2; lateral position kept;
     level1  the paper's level-1 object (sec 3-2) with a hidden true theta_THWF: it answers the
             ego's chosen candidate zeta_E* (the expressed plan) with
             P(zeta_O) = sum_m b(m) P_L1(zeta_O | zeta_E*, m, theta_THWF_true), where b is its
             belief over theta_md, updated from the ego's executed motion (step 1's mu); a
             theta_THWF between bin centres is evaluated exactly, P_L1 ∝ exp(R_O) with R_O
             linear in theta_THWF (core.game.play, step 4). It samples its response with the
             episode's seed (level1_choice 'sample') or takes the most probable ('mode'), and
             moves to that candidate's state at t = dt (sample_object).
   The level-1 object uses the weights file's model of the object (theta_O) and the same
   inference as the ego's model of it: the well-specified case, only theta_THWF is hidden.

The world (`World`): everything but the ego and our object models. The default, `PureWorld`,
replays the logs: leaders (lead_target, lead_origin) on their logged tracks (constant speed
beyond the log), the further vehicles (`others`, EpisodeInput.others) on theirs (absent before
their first and after their last logged frame unless the log ends with them, then constant
speed; gaps at constant speed). Another world (closed_loop/sumo_world.py: SUMO) may drive them,
and the object too (object model 'sumo'); the Episode hands it the ego's next state (and our
object model's, when the object is ours) and takes back every other vehicle's.

Stop: at duration_s, at the first collision (our footprint check, or a collision of the ego
the world reports), or when the ego leaves the road (flagged).
Metrics per episode (docs/closed_loop.md has the formulas): see `episode_metrics`.

Road frame and units as core.scene (x front bumper, y lateral +right, SI).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from comm_planner.core.game import GameConfig, GameResult, Weights, play
from comm_planner.core.idm import IdmParams
from comm_planner.core.lattice import LatticeConfig, Trajectories, sample_ego, sample_object
from comm_planner.core.ego_drivers import IdmMobil, constant_velocity_next
from comm_planner.core.names import (BELIEF_MODES, EGO_DRIVERS, LEVEL1_CHOICES,  # noqa: F401
                                     OBJECT_MODELS)
from comm_planner.core.plan import (CoreConfig, PreparedScene, ScenePlan, TacticalState,
                                    forget, observed_beliefs, prepare_scene, summarise)
from comm_planner.core.safety import (EMERGENCY_STOPS, FALLBACKS, emergency_trajectory,
                                      fallback_lane)
from comm_planner.core.scene import Road, Scene, VehicleState, fill_track, snapshot_scene
from comm_planner.errors import ConfigError, SceneError

STATE_COLS = ('x_m', 'y_m', 'vx_mps', 'vy_mps', 'ax_mps2', 'ay_mps2')


@dataclass(frozen=True)
class SimConfig:
    """Settings of one closed-loop episode."""

    object_model: str = 'idm'
    duration_s: float = 15.0
    true_thwf: float | None = None      # level1: the object's hidden theta_THWF [-]
    level1_choice: str = 'sample'
    seed: int = 0
    belief_mode: str = 'recursive'
    forgetting: float = 0.1             # recursive mode: p ∝ post^(1-f) p0^f
    idm: IdmParams = IdmParams()
    road_margin_m: float = 0.5          # ego centre beyond the two lanes by this = off the road
    hard_brake_mps2: float = -3.0       # object a_x below this is hard braking [m/s^2]
    complete_tol_m: float | None = None  # lane change complete: |y - y_target| <= this
    # (None: (lane_width - ego width) / 2, the whole footprint inside the target lane)
    ego: str = 'planner'                # who drives the ego: the planner or a rule-based
    # driver (core.ego_drivers: idm_mobil, constant_velocity, log_replay; 'sumo': the SUMO
    # world's own driver)

    def __post_init__(self) -> None:
        if self.object_model not in OBJECT_MODELS:
            raise ConfigError(f'unknown object model {self.object_model!r}; known models: '
                              f'{", ".join(OBJECT_MODELS)}.')
        if self.belief_mode not in BELIEF_MODES:
            raise ConfigError(f'belief_mode must be one of {BELIEF_MODES}, '
                              f'got {self.belief_mode!r}.')
        if self.ego not in EGO_DRIVERS:
            raise ConfigError(f'unknown ego driver {self.ego!r}; known: '
                              f'{", ".join(EGO_DRIVERS)}.')
        if self.ego != 'planner' and self.object_model == 'level1':
            raise ConfigError(f"the level1 object answers the planner's expressed plan; the "
                              f'{self.ego} ego has none (use the log, idm or sumo object).')
        if self.level1_choice not in LEVEL1_CHOICES:
            raise ConfigError(f'level1_choice must be one of {LEVEL1_CHOICES}, '
                              f'got {self.level1_choice!r}.')
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError(f'duration_s must be > 0, got {self.duration_s}.')
        if not 0.0 <= self.forgetting <= 1.0:
            raise ConfigError(f'forgetting must be in [0, 1], got {self.forgetting}.')
        if self.object_model == 'level1':
            if self.true_thwf is None or not math.isfinite(self.true_thwf):
                raise ConfigError('the level1 object needs a finite hidden true theta_THWF '
                                  '(--true-thwf V, within the theta_THWF bins).')
        elif self.true_thwf is not None:
            raise ConfigError(f'true_thwf is only used by the level1 object, not by '
                              f'{self.object_model!r}.')


@dataclass(frozen=True)
class SimModel:
    """The planner's model (a weights file via io.weights.to_core)."""

    weights: Weights
    core: CoreConfig
    scales: np.ndarray

    @property
    def lattice(self) -> LatticeConfig:
        return self.core.lattice


@dataclass(frozen=True)
class EpisodeInput:
    """A pair's logged motion from the episode's first frame, sampled at dt (n frames).

    obj: (n, 6) x, y, vx, vy, ax, ay of the logged object (the `log` model; row 0 = the
    object's initial state for every model); obj_valid (n,); leaders (n, 4) x, y, vx, length
    with validity (n,), None when absent. Frames beyond n are extrapolated at constant speed.
    others: the further logged vehicles near the pair (SceneState.others), one track per
    vehicle: others_ids (m,) logged ids, others (n, m, 8) x, y, vx, vy, ax, ay, length, width,
    others_valid (n, m); None when there are none.
    """

    pair_id: str
    kind: str
    road: Road
    t0_s: float
    frame0: int
    ego: VehicleState
    obj_size: tuple[float, float]        # length, width [m]
    obj: np.ndarray
    obj_valid: np.ndarray
    lead_target: np.ndarray | None = None
    lead_target_valid: np.ndarray | None = None
    lead_origin: np.ndarray | None = None
    lead_origin_valid: np.ndarray | None = None
    t0_ns: int = 0                       # log stamp of the first frame [ns]
    human_cross_t_s: float | None = None  # the logged ego's crossing (crossing_time) [s]
    human_gap: str | None = None         # its gap at the crossing ('ahead' | 'behind' object)
    others_ids: np.ndarray | None = None
    others: np.ndarray | None = None
    others_valid: np.ndarray | None = None
    ego_log: np.ndarray | None = None    # (n, 6) the logged ego (the log_replay driver)
    ego_log_valid: np.ndarray | None = None

    def __post_init__(self) -> None:
        obj = np.asarray(self.obj, dtype=float)
        if obj.ndim != 2 or obj.shape[1] != 6 or obj.shape[0] < 1:
            raise SceneError(f'{self.pair_id}: the logged object must be (n >= 1, 6), '
                             f'got {obj.shape}.')
        if not bool(np.asarray(self.obj_valid)[0]):
            raise SceneError(f'{self.pair_id}: the object is missing at the first frame.')
        if self.others is not None:
            o = np.asarray(self.others)
            ids = np.asarray(self.others_ids)
            ok = np.asarray(self.others_valid)
            if o.ndim != 3 or o.shape[2] != 8 or ids.shape != (o.shape[1],) or \
                    ok.shape != o.shape[:2]:
                raise SceneError(f'{self.pair_id}: others must be (n, m, 8) with (m,) ids and '
                                 f'(n, m) validity, got {o.shape}, {ids.shape}, {ok.shape}.')
            if not np.isfinite(o[ok]).all():
                raise SceneError(f'{self.pair_id}: a further vehicle has a non-finite logged '
                                 'state where it is marked valid.')


@dataclass
class Step:
    """One simulated instant: the states at t_k and what was decided there."""

    k: int
    t_s: float
    ego: np.ndarray                       # (6,) x, y, vx, vy, ax, ay
    obj: np.ndarray                       # (6,)
    lead_target: np.ndarray | None        # (4,) x, y, vx, length
    lead_origin: np.ndarray | None
    chosen: int = -1
    chosen_prob: float = math.nan
    lateral_target: float = math.nan
    post_thwf: np.ndarray | None = None   # ego's posterior over theta_THWF
    prior_thwf: np.ndarray | None = None
    post_md: np.ndarray | None = None     # mu(theta_md | zeta_E*): the object's belief
    prior_md: np.ndarray | None = None
    prejudice: float = 0.0                # observed prejudice of the window [nats]
    beliefs_observed: bool = False
    pride: float = math.nan
    inquiry: float = math.nan
    pi_tendency: float = math.nan
    pi_intensity: float = math.nan
    pp_tendency: float = math.nan
    pp_intensity: float = math.nan
    obj_choice: int = -1                  # level1: the object's candidate
    plan_s: float = math.nan              # wall time of the planning cycle [s]
    n_pruned: int = 0                     # ego candidates the safety gate removed
    fallback: str = ''                    # the gate's fallback used: '' | 'brake' | 'abort'
    game_chosen: int = -1                 # the game's choice without the gate
    others: np.ndarray | None = None      # (m, 5) x, y, vx, length, width of the further vehicles
    others_ids: tuple[str, ...] = ()      # their names ('other_<logged id>')
    world_collisions: tuple[tuple[str, str, str], ...] = ()   # (collider, victim, kind) the
    # world reported in the step that led here (SUMO); our footprint check is `collisions`


@dataclass
class WorldState:
    """Every vehicle but the ego at one step, as the world moved it."""

    obj: np.ndarray                               # (6,) x, y, vx, vy, ax, ay
    lead_target: np.ndarray | None                # (4,) x, y, vx, length
    lead_origin: np.ndarray | None
    others: np.ndarray | None = None              # (m, 5) x, y, vx, length, width
    others_ids: tuple[str, ...] = ()
    collisions: tuple[tuple[str, str, str], ...] = ()
    flags: tuple[str, ...] = ()                   # the episode is flagged with these
    stop: str = ''                                # the world cannot go on: why (flagged)
    ego: np.ndarray | None = None                 # (6,) the ego, when the world drives it


class World(Protocol):
    """What moves every vehicle but the ego (and the object when it is the world's).

    reset(ep) is called once by Episode.__init__ and returns the state at k = 0; step(ep,
    ego_next, obj_next) the state at ep.k + 1, given the ego's next state (None when the world
    drives the ego: ego driver 'sumo'; then WorldState.ego holds it) and the object's when
    our model moves it (None for object model 'sumo'); close() ends the world and returns its
    summary for the episode record (idempotent)."""

    name: str
    object_models: tuple[str, ...]

    def reset(self, ep: Episode) -> WorldState: ...

    def step(self, ep: Episode, ego_next: np.ndarray | None, obj_next: np.ndarray | None
             ) -> WorldState: ...

    def close(self) -> dict[str, Any]: ...

    def reacts(self, name: str) -> bool:
        """Whether the world drives vehicle `name` with a model that reacts to the ego."""
        ...


class PureWorld:
    """The logs: leaders and further vehicles replay their tracks (Episode's replay arrays)."""

    name: str = 'pure'
    object_models: tuple[str, ...] = ('log', 'idm', 'level1')

    def reset(self, ep: Episode) -> WorldState:
        return self._state(ep, 0, ep.obj_log[0].copy())

    def step(self, ep: Episode, ego_next: np.ndarray | None, obj_next: np.ndarray | None
             ) -> WorldState:
        if ego_next is None:
            raise ConfigError("the pure world cannot drive the ego; ego driver 'sumo' needs "
                              'the SUMO world (--world sumo).')
        if obj_next is None:
            raise ConfigError("the pure world cannot drive the object; object model 'sumo' "
                              'needs the SUMO world (--world sumo).')
        return self._state(ep, ep.k + 1, obj_next)

    @staticmethod
    def _state(ep: Episode, k: int, obj: np.ndarray) -> WorldState:
        others, ids = ep.logged_others(k)
        return WorldState(
            obj=obj, lead_target=None if ep.lead_target is None else ep.lead_target[k].copy(),
            lead_origin=None if ep.lead_origin is None else ep.lead_origin[k].copy(),
            others=others, others_ids=ids)

    def close(self) -> dict[str, Any]:
        return {'name': self.name}

    def reacts(self, name: str) -> bool:
        return False


def _vs(row: np.ndarray, size: tuple[float, float]) -> VehicleState:
    x, y, vx, vy, ax, ay = (float(v) for v in row)
    return VehicleState(x, y, vx, vy, ax, ay, length_m=float(size[0]), width_m=float(size[1]))


def _leader4(v: np.ndarray | None) -> tuple[float, float, float, float] | None:
    if v is None:
        return None
    return float(v[0]), float(v[1]), float(v[2]), float(v[3])


def _row(v: VehicleState) -> np.ndarray:
    return np.array([v.x_m, v.y_m, v.vx_mps, v.vy_mps, v.ax_mps2, v.ay_mps2], dtype=np.float64)


def _extend(track: np.ndarray | None, valid: np.ndarray | None, n: int, dt_s: float
            ) -> np.ndarray | None:
    """(n, 4) leader track over the episode (core.scene.fill_track: gaps and the time after
    the log extrapolated at constant speed); None when the leader is never there."""
    if track is None or valid is None:
        return None
    m = min(len(track), n)
    x = np.zeros((n, 4))
    x[:m] = np.asarray(track, dtype=float)[:m]
    ok = np.zeros(n, dtype=bool)
    ok[:m] = np.asarray(valid, dtype=bool)[:m]
    return fill_track(np.arange(n), ok, x[:, 0], x[:, 1], x[:, 2], x[:, 3], 0, n, dt_s)


def replay_others(inp: EpisodeInput, n: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The further vehicles over n steps: (n, m, 8) states and (n, m) presence.

    Logged where valid; inside a gap, at constant speed from the last logged state (vy, ax, ay
    0); absent before the first logged frame and after the last one, unless the log ends with
    the vehicle still there (then constant speed on). m = 0 when the input has none."""
    if inp.others is None or np.asarray(inp.others).shape[1] == 0:
        return np.zeros((n, 0, 8)), np.zeros((n, 0), dtype=bool)
    logged = np.asarray(inp.others, dtype=float)
    ok_log = np.asarray(inp.others_valid, dtype=bool)
    n_log, m = ok_log.shape
    out = np.zeros((n, m, 8))
    present = np.zeros((n, m), dtype=bool)
    for j in range(m):
        vk = np.flatnonzero(ok_log[:, j])
        if len(vk) == 0:
            continue
        first, last = int(vk[0]), int(vk[-1])
        end = n if last == n_log - 1 else min(last + 1, n)
        src = first
        for k in range(first, end):
            if k < n_log and ok_log[k, j]:
                out[k, j], src = logged[k, j], k
            else:
                r = logged[src, j]
                out[k, j] = (r[0] + r[2] * (k - src) * dt_s, r[1], r[2], 0.0, 0.0, 0.0,
                             r[6], r[7])
            present[k, j] = True
    return out, present


def custom_priors(core: CoreConfig, prior_md: np.ndarray, prior_thwf: np.ndarray) -> GameConfig:
    """GameConfig with explicit priors (as the planner and belief updater build from the
    Beliefs message): GameConfig.with_priors, as the nodes do."""
    return core.game.with_priors(prior_md, prior_thwf)


def thwf_bin(core: CoreConfig, value: float) -> int:
    """Index of the theta_THWF bin holding `value` (ConfigError outside the bins)."""
    edges = core.game.thwf_bins.edges
    if not edges[0] <= value <= edges[-1]:
        raise ConfigError(f'true theta_THWF {value} lies outside the theta_THWF bins '
                          f'[{edges[0]:g}, {edges[-1]:g}] of the weights file.')
    return min(int(np.searchsorted(edges, value, side='right')) - 1, len(edges) - 2)


def level1_response(result: GameResult, chosen: int, belief_md: np.ndarray, true_thwf: float,
                    thwf_centers: np.ndarray) -> np.ndarray:
    """(O,) the level-1 object's response distribution to ego candidate `chosen`.

    P(o) = sum_m b(m) P_L1(o | zeta_E*, m, theta), with log P_L1(. | m, theta) =
    log_softmax(R_O), R_O = base + theta vf (core.game.play step 4): from the nearest bin q,
    R_O(theta) = log P_L1(. | m, q) + lse + (theta - theta_q) vf, the softmax drops the lse.
    """
    q = int(np.argmin(np.abs(np.asarray(thwf_centers) - true_thwf)))
    lp = result.log_p_l1[chosen, :, q, :]                              # (M, O)
    vf = result.vf[chosen]                                             # (M, O)
    log_p = torch.log_softmax(lp + (true_thwf - float(thwf_centers[q])) * vf, dim=-1)
    b = torch.as_tensor(np.asarray(belief_md, dtype=np.float64))
    p = (b[:, None] * torch.exp(log_p)).sum(0)
    return (p / p.sum()).numpy().copy()


class Episode:
    """One closed-loop episode, stepwise (the offline loop `run` and the ROS simulator node
    call the same methods: state -> beliefs -> plan -> advance)."""

    def __init__(self, inp: EpisodeInput, model: SimModel, cfg: SimConfig,
                 world: World | None = None) -> None:
        self.inp, self.model, self.cfg = inp, model, cfg
        self.world: World = PureWorld() if world is None else world
        if cfg.object_model not in self.world.object_models:
            raise ConfigError(f'object model {cfg.object_model!r} needs another world: the '
                              f'{self.world.name} world runs {", ".join(self.world.object_models)}'
                              " (object 'sumo' needs --world sumo).")
        lat = model.lattice
        self.dt = float(lat.dt_s)
        self.n_t = lat.n_t
        self.n_steps = int(round(cfg.duration_s / self.dt))
        n = self.n_steps + 1
        self.lead_target = _extend(inp.lead_target, inp.lead_target_valid, n, self.dt)
        self.lead_origin = _extend(inp.lead_origin, inp.lead_origin_valid, n, self.dt)
        self.obj_log = self._object_log(n)
        self.others, self.others_present = replay_others(inp, n, self.dt)
        ids = [] if inp.others_ids is None else np.asarray(inp.others_ids).tolist()
        self.others_names = tuple(f'other_{int(v)}' for v in ids)
        self.ego_size = (inp.ego.length_m, inp.ego.width_m)
        g = model.core.game
        self.p0_md = np.asarray(g.p0_md, dtype=np.float64)
        self.p0_thwf = np.asarray(g.p0_thwf, dtype=np.float64)
        self.prior_md, self.prior_thwf = self.p0_md.copy(), self.p0_thwf.copy()
        self.true_bin = (thwf_bin(model.core, cfg.true_thwf)
                         if cfg.true_thwf is not None else None)
        self.rng = np.random.default_rng(cfg.seed)
        self.steps: list[Step] = []
        self.ego = _row(inp.ego)
        self.k = 0
        self.stop_reason = ''
        self.flags: list[str] = []
        self.world_summary: dict[str, Any] | None = None
        # what the planning cycle of step k computed and later parts of the loop reuse: the
        # prepared scene (advance: the online scene, the ego and object lattices) and, for the
        # observed windows starting at step k, the two lattices (a window's start states and
        # road are those of the cycle at its first instant, so are its lattices)
        self._prep: tuple[int, PreparedScene] | None = None
        self._lattices: dict[int, tuple[Trajectories, Trajectories]] = {}
        # the choice rule 'hazard' decides the lane change over the episode's cycles
        self.tactical = TacticalState.for_config(model.core) \
            if model.core.planner.choice == 'hazard' else None
        self.rule_driver = (IdmMobil(inp.road, inp.kind, inp.ego.length_m, inp.obj_size[0])
                            if cfg.ego == 'idm_mobil' else None)
        if cfg.ego == 'sumo' and self.world.name != 'sumo':
            raise ConfigError("ego driver 'sumo' is SUMO's own driver: it needs the SUMO world "
                              '(--world sumo).')
        if cfg.ego == 'log_replay' and inp.ego_log is None:
            raise ConfigError(f'{inp.pair_id}: the log_replay ego needs the logged ego '
                              '(EpisodeInput.ego_log).')
        self.ego_log = (self._log_track(inp.ego_log, inp.ego_log_valid, n)
                        if inp.ego_log is not None else None)
        ws = self.world.reset(self)
        self.obj = ws.obj.copy()
        self._push(ws)
        self._world_flags(ws)

    # -- inputs ----------------------------------------------------------------------------
    def _object_log(self, n: int) -> np.ndarray:
        return self._log_track(self.inp.obj, self.inp.obj_valid, n)

    def _log_track(self, track: np.ndarray, valid: np.ndarray | None, n: int) -> np.ndarray:
        """(n, 6) a logged track from the first frame, constant speed beyond its last valid
        sample."""
        obj = np.asarray(track, dtype=float)
        ok = (np.ones(len(obj), dtype=bool) if valid is None
              else np.asarray(valid, dtype=bool))
        out = np.empty((n, 6))
        last = 0
        for k in range(n):
            if k < len(obj) and ok[k]:
                out[k], last = obj[k], k
            else:   # constant speed from the last logged state
                out[k] = (obj[last, 0] + obj[last, 2] * (k - last) * self.dt, obj[last, 1],
                          obj[last, 2], 0.0, 0.0, 0.0)
        return out

    def logged_others(self, k: int) -> tuple[np.ndarray | None, tuple[str, ...]]:
        """(m_k, 5) x, y, vx, length, width and names of the further vehicles present at step k
        of the replay (None, () when none)."""
        if self.others.shape[1] == 0:
            return None, ()
        j = np.flatnonzero(self.others_present[k])
        if len(j) == 0:
            return None, ()
        rows = self.others[k, j]
        return rows[:, [0, 1, 2, 6, 7]].copy(), tuple(self.others_names[i] for i in j)

    def _push(self, ws: WorldState) -> None:
        k = self.k
        self.steps.append(Step(
            k=k, t_s=k * self.dt, ego=self.ego.copy(), obj=self.obj.copy(),
            lead_target=ws.lead_target, lead_origin=ws.lead_origin, others=ws.others,
            others_ids=tuple(ws.others_ids), world_collisions=tuple(ws.collisions)))

    def _world_flags(self, ws: WorldState) -> None:
        for f in ws.flags:
            if f not in self.flags:
                self.flags.append(f)
        if ws.stop and not self.stop_reason:
            self.stop_reason = ws.stop
            if 'world_stopped' not in self.flags:
                self.flags.append('world_stopped')

    @property
    def current(self) -> Step:
        return self.steps[-1]

    @property
    def done(self) -> bool:
        return bool(self.stop_reason)

    def scene(self, step: Step | None = None) -> Scene:
        """The online scene of a step (what the planner plans from)."""
        s = self.current if step is None else step
        lt, lo = _leader4(s.lead_target), _leader4(s.lead_origin)
        return snapshot_scene(self.inp.pair_id, self.inp.frame0 + s.k, self.inp.t0_s + s.t_s,
                              self.inp.kind, _vs(s.ego, self.ego_size),
                              _vs(s.obj, self.inp.obj_size), self.inp.road, lt, lo,
                              self.n_t, self.dt, others=s.others)

    def observed_scene(self) -> Scene | None:
        """Scene starting T before now with the simulated motion as the observed futures
        (nodes.convert.observed_scene of the belief updater's window), None before T."""
        k = self.k
        if k < self.n_t - 1:
            return None
        win = self.steps[k - self.n_t + 1:k + 1]
        s0 = win[0]
        n = len(win)

        def track(name: str) -> np.ndarray | None:
            # steps without the leader (a world whose leaders come and go, e.g. SUMO's nearest
            # leader) are gaps, extrapolated as the belief updater node does
            # (nodes.convert.observed_scene); the pure world's leaders are always or never there
            rows = [getattr(s, name) for s in win]
            ok = np.array([r is not None for r in rows])
            if not ok.any():
                return None
            a = np.array([r if r is not None else np.full(4, np.nan) for r in rows],
                         dtype=np.float64)
            return fill_track(np.arange(n), ok, a[:, 0], a[:, 1], a[:, 2], a[:, 3], 0, n)

        return Scene(pair_id=self.inp.pair_id, index=self.inp.frame0 + s0.k,
                     t0_s=self.inp.t0_s + s0.t_s, kind=self.inp.kind,
                     ego=_vs(s0.ego, self.ego_size), obj=_vs(s0.obj, self.inp.obj_size),
                     road=self.inp.road, lead_target=track('lead_target'),
                     lead_origin=track('lead_origin'),
                     ego_future=np.array([s.ego[:2] for s in win]),
                     obj_future=np.array([s.obj[:2] for s in win]))

    # -- step 1: beliefs ---------------------------------------------------------------------
    def update_beliefs(self) -> dict[str, Any]:
        """The belief updater's output for the current step (and the recursive carry-over)."""
        window = self.belief_window()
        if isinstance(window, dict):
            out = window
        else:
            m = self.model
            scene, game_cfg, lattices = window
            out = observed_beliefs(scene, m.weights, m.core, m.scales, game_cfg, lattices)
        return self.take_beliefs(out)

    def belief_window(self) -> dict[str, Any] | tuple[Scene, GameConfig, Any]:
        """The belief update of the current step, up to the game: before T its output (the
        priors, 'observed' False); after, the observed window's scene, the GameConfig of the
        priors it starts from and the window's lattices (those of the planning cycle at its
        first step; older ones are dropped), for core.plan.observed_beliefs, whose output
        goes to `take_beliefs` (update_beliefs, and core/batch_sim.py for a batch)."""
        prior_md, prior_thwf = self.prior_md, self.prior_thwf
        if self.cfg.belief_mode == 'per_scene':
            prior_md, prior_thwf = self.p0_md, self.p0_thwf
        scene = self.observed_scene()
        if scene is None:
            return {'prior_md': prior_md, 'post_md': prior_md, 'prior_thwf': prior_thwf,
                    'post_thwf': prior_thwf, 'prejudice': 0.0, 'observed': False}
        k0 = self.k - self.n_t + 1                  # the window's first step
        for old in [j for j in self._lattices if j < k0]:
            del self._lattices[old]
        return (scene, custom_priors(self.model.core, prior_md, prior_thwf),
                self._lattices.get(k0))

    def take_beliefs(self, out: dict[str, Any]) -> dict[str, Any]:
        """Record the belief update's output for the current step (`belief_window`; an
        observed window's output is marked 'observed') and carry the posterior over
        (recursive mode)."""
        out.setdefault('observed', True)
        if out['observed'] and self.cfg.belief_mode == 'recursive':
            f = self.cfg.forgetting
            self.prior_md = forget(np.asarray(out['post_md']), self.p0_md, f)
            self.prior_thwf = forget(np.asarray(out['post_thwf']), self.p0_thwf, f)
        self.set_beliefs(out)
        return out

    def set_beliefs(self, out: dict[str, Any]) -> None:
        s = self.current
        s.prior_md = np.asarray(out['prior_md'], dtype=np.float64).copy()
        s.post_md = np.asarray(out['post_md'], dtype=np.float64).copy()
        s.prior_thwf = np.asarray(out['prior_thwf'], dtype=np.float64).copy()
        s.post_thwf = np.asarray(out['post_thwf'], dtype=np.float64).copy()
        s.prejudice = float(out['prejudice'])
        s.beliefs_observed = bool(out.get('observed', True))

    # -- step 2: plan ----------------------------------------------------------------------
    def plan(self) -> tuple[ScenePlan, GameResult]:
        """core.plan on the current scene with the priors of the current beliefs (as
        nodes.convert.plan: prepare_scene, then the game and summarise of plan_prepared)."""
        import time
        s = self.current
        t0 = time.perf_counter()
        prep, game_cfg = self.prepare_plan()
        with torch.inference_mode():
            t1 = time.perf_counter()
            result = play(prep.tensors, self.model.weights, game_cfg)
            p = self.finish_plan(prep, game_cfg, result, time.perf_counter() - t1)
        s.plan_s = time.perf_counter() - t0
        return p, result

    def prepare_plan(self) -> tuple[PreparedScene, GameConfig]:
        """The planning cycle of the current step up to the game: the prepared online scene
        (kept for advance and for the belief window that starts here) and the GameConfig of
        the current beliefs' priors. `plan` plays it and hands the result to `finish_plan`
        (core/batch_sim.py plays a batch of them at once)."""
        s = self.current
        if s.prior_md is None or s.prior_thwf is None:
            raise SceneError('plan() before update_beliefs(): the planner plans with the '
                             'priors of the current beliefs.')
        m = self.model
        game_cfg = custom_priors(m.core, s.prior_md, s.prior_thwf)
        prep = prepare_scene(self.scene(s), m.core, m.scales)
        self._prep = (s.k, prep)
        self._lattices[s.k] = (prep.features.ego, prep.features.obj)
        return prep, game_cfg

    def finish_plan(self, prep: PreparedScene, game_cfg: GameConfig, result: GameResult,
                    game_s: float = math.nan) -> ScenePlan:
        """The planning cycle after the game (`prepare_plan`'s scene, played): summarise with
        the safety gate and the choice rule (the drive's TacticalState), recorded on the
        current step."""
        m = self.model
        with torch.inference_mode():
            p = summarise(prep, result, m.weights, game_cfg, None, 5, game_s, m.core.safety,
                          m.core.planner.choice, self.tactical)
        g = p.gate
        self.record_plan(p.chosen, float(p.probs[p.chosen]), float(p.lateral_target[p.chosen]),
                         p.planes.as_dict(), 0 if g is None else g.n_pruned,
                         '' if g is None else g.fallback, p.game_chosen)
        return p

    def record_plan(self, chosen: int, prob: float, lateral: float,
                    planes: dict[str, float], n_pruned: int = 0, fallback: str = '',
                    game_chosen: int = -1) -> None:
        s = self.current
        s.chosen, s.chosen_prob, s.lateral_target = int(chosen), prob, lateral
        s.n_pruned, s.fallback, s.game_chosen = int(n_pruned), str(fallback), int(game_chosen)
        for name in ('pride', 'inquiry', 'pi_tendency', 'pi_intensity', 'pp_tendency',
                     'pp_intensity'):
            setattr(s, name, float(planes[name]))

    @property
    def prepared(self) -> PreparedScene | None:
        """The prepared scene (features, lattices, tensors) of the current step's plan, None
        before plan() was called at this step."""
        return self._prep[1] if self._prep is not None and self._prep[0] == self.k else None

    # -- step 3: execute ---------------------------------------------------------------------
    def advance(self, chosen: int, result: GameResult | None = None, fallback: str = '',
                stop_decel_mps2: float = 0.0) -> None:
        """Execute the first dt of ego candidate `chosen`, step the object and the leaders.

        result: the game of the current scene (level1 only; played here when not given, with
        the weights file's priors: P_L1 does not depend on the priors). fallback: the safety
        gate's fallback (core.safety): 'brake' | 'abort' execute its stop at stop_decel_mps2
        instead of the candidate (whose game values it reports); '' | 'least_risk' the
        candidate itself."""
        if self.done:
            raise SceneError(f'episode already stopped: {self.stop_reason}')
        s = self.current
        lat = self.model.lattice
        prep = self._prep[1] if self._prep is not None and self._prep[0] == s.k else None
        scene = self.scene(s) if prep is None else prep.scene
        n_ego = lat.n_ego
        if not 0 <= chosen < n_ego:
            raise SceneError(f'chosen ego candidate {chosen} outside the {n_ego} candidates.')
        s.chosen = int(chosen)
        if fallback and fallback not in FALLBACKS:
            raise SceneError(f'unknown fallback {fallback!r}; known: {FALLBACKS}.')
        if fallback in EMERGENCY_STOPS:
            if not stop_decel_mps2 > 0:
                raise SceneError(f'the fallback {fallback!r} needs its deceleration, got '
                                 f'{stop_decel_mps2}.')
            ego_c = emergency_trajectory(scene, lat.t_s, stop_decel_mps2,
                                         fallback_lane(scene)[0])
            row = 0
        else:
            ego_c = sample_ego(scene, lat) if prep is None else prep.features.ego
            row = chosen
        ego_next = np.array([getattr(ego_c, c)[row, 1] for c in STATE_COLS])
        obj_next = (None if self.cfg.object_model == 'sumo'
                    else self._object_next(s, scene, chosen, result, prep))
        self._move(ego_next, obj_next)

    def advance_rule(self) -> None:
        """Move the ego by its rule-based driver (SimConfig.ego, core.ego_drivers) for dt, step
        the object and the leaders."""
        if self.done:
            raise SceneError(f'episode already stopped: {self.stop_reason}')
        s = self.current
        ego_next: np.ndarray | None = None         # 'sumo': the world drives the ego
        if self.cfg.ego == 'constant_velocity':
            ego_next = constant_velocity_next(s.ego, self.dt)
        elif self.cfg.ego == 'log_replay':
            assert self.ego_log is not None
            ego_next = self.ego_log[self.k + 1].copy()
        elif self.rule_driver is not None:
            ego_next = self.rule_driver.step(s.t_s, self.dt, s.ego, s.obj, s.lead_target,
                                             s.lead_origin, s.others)
        elif self.cfg.ego != 'sumo':
            raise SceneError('advance_rule() needs a rule-based ego (SimConfig.ego); the '
                             'planner drives by plan() and advance().')
        obj_next = None
        if self.cfg.object_model == 'log':
            obj_next = self.obj_log[self.k + 1].copy()
        elif self.cfg.object_model == 'idm':
            obj_next = self._idm_next(s)
        self._move(ego_next, obj_next)

    def _move(self, ego_next: np.ndarray | None, obj_next: np.ndarray | None) -> None:
        ws = self.world.step(self, ego_next, obj_next)
        if ego_next is None:
            if ws.ego is None and ws.stop:      # the world stopped: the ego stays put
                ws.ego = self.ego.copy()
            if ws.ego is None:
                raise SceneError(f'the {self.world.name} world drives the ego but returned no '
                                 'ego state.')
            ego_next = ws.ego.copy()
        self.ego, self.obj = ego_next, ws.obj.copy()
        self.k += 1
        self._push(ws)
        self._world_flags(ws)
        if not self.stop_reason:
            self._check_stop()

    def _object_next(self, s: Step, scene: Scene, chosen: int, result: GameResult | None,
                     prep: PreparedScene | None) -> np.ndarray:
        model = self.cfg.object_model
        if model == 'log':
            return self.obj_log[self.k + 1].copy()
        if model == 'idm':
            return self._idm_next(s)
        if result is None:
            m = self.model
            if prep is None:
                prep = prepare_scene(scene, m.core, m.scales)
            with torch.inference_mode():
                result = play(prep.tensors, m.weights, m.core.game)
        belief = s.post_md if s.post_md is not None else self.p0_md
        assert self.cfg.true_thwf is not None
        p = level1_response(result, chosen, belief, self.cfg.true_thwf,
                            self.model.core.game.thwf_centers)
        if self.cfg.level1_choice == 'mode':
            o = int(np.argmax(p))
        else:
            o = int(self.rng.choice(len(p), p=p))
        s.obj_choice = o
        oc = sample_object(scene, self.model.lattice) if prep is None else prep.features.obj
        return np.array([getattr(oc, c)[o, 1] for c in STATE_COLS])

    def ego_in_target_lane(self, ego: np.ndarray) -> bool:
        """Whether any part of the ego's footprint is inside the target lane."""
        r = self.inp.road
        return abs(ego[1] - r.target_center_y_m) < 0.5 * (r.lane_width_m + self.ego_size[1])

    def _idm_next(self, s: Step) -> np.ndarray:
        """IDM step of the object behind the nearer of lead_target and the ego."""
        o = s.obj
        leaders = []
        if s.lead_target is not None and s.lead_target[0] > o[0]:
            leaders.append((s.lead_target[0] - s.lead_target[3] - o[0], s.lead_target[2]))
        if self.ego_in_target_lane(s.ego) and s.ego[0] > o[0]:
            leaders.append((s.ego[0] - self.ego_size[0] - o[0], s.ego[2]))
        gap, v_lead = min(leaders) if leaders else (None, None)
        a = self.cfg.idm.accel(float(o[2]), gap, v_lead)
        v_next = max(0.0, o[2] + a * self.dt)
        a_eff = (v_next - o[2]) / self.dt
        x_next = o[0] + 0.5 * (o[2] + v_next) * self.dt
        return np.array([x_next, o[1], v_next, 0.0, a_eff, 0.0])

    def _check_stop(self) -> None:
        s = self.current
        hit = collisions(s, self.ego_size, self.inp.obj_size,
                         self.model.core.features.leader_width_m)
        if hit:
            self.stop_reason = f'collision with {hit[0]} at t = {s.t_s:.1f} s'
            return
        hit = ego_world_collisions(s)
        if hit:
            self.stop_reason = (f'collision with {hit[0]} at t = {s.t_s:.1f} s (reported by the '
                                f'{self.world.name} world only)')
            return
        r = self.inp.road
        lo = min(r.origin_center_y_m, r.target_center_y_m) - 0.5 * r.lane_width_m
        hi = max(r.origin_center_y_m, r.target_center_y_m) + 0.5 * r.lane_width_m
        m = self.cfg.road_margin_m
        if not lo - m <= s.ego[1] <= hi + m:
            self.stop_reason = f'ego left the road at t = {s.t_s:.1f} s (y = {s.ego[1]:.2f} m)'
            self.flags.append('ego_left_road')
            return
        if not np.isfinite(s.ego).all() or not np.isfinite(s.obj).all():
            self.stop_reason = f'non-finite state at t = {s.t_s:.1f} s'
            self.flags.append('non_finite_state')
            return
        if self.k >= self.n_steps:
            self.stop_reason = 'duration'

    # -- the offline loop --------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Run to the end and return the episode record (metrics + trace)."""
        try:
            while not self.done:
                if self.cfg.ego != 'planner':   # a rule-based ego plays no game, needs no beliefs
                    self.advance_rule()
                    continue
                self.update_beliefs()
                p, result = self.plan()
                g = p.gate
                self.advance(p.chosen, result, '' if g is None else g.fallback,
                             0.0 if g is None else g.stop_decel_mps2)
            if self.cfg.ego == 'planner':
                self.update_beliefs()   # beliefs of the last instant (metrics)
        finally:
            self.close()
        return self.record()

    def close(self) -> dict[str, Any]:
        """End the world (idempotent; record() calls it) and keep its summary."""
        if self.world_summary is None:
            self.world_summary = self.world.close()
        return self.world_summary

    def record(self) -> dict[str, Any]:
        return {'pair_id': self.inp.pair_id, 'config': config_dict(self.cfg),
                'stop_reason': self.stop_reason, 'flags': list(self.flags),
                'world': self.close(), 'metrics': episode_metrics(self), 'trace': trace(self)}


# --------------------------------------------------------------------------------------------
# metrics

TACTICAL_WINDOW_S = 3.0     # a crossing within this of the human's agrees in time [s]


def crossing(ego_x: np.ndarray, ego_y: np.ndarray, obj_x: np.ndarray, road: Road,
             ego_len: float, obj_len: float, dt_s: float) -> tuple[float | None, str | None]:
    """(t of the first sample at which the ego's centre passes from the origin side to the
    target side of the line between the two lanes, the gap it entered: 'ahead' of the object
    (the ego's centre ahead of the object's) or 'behind'); (None, None) when it never does.
    A start already on the target side is no crossing. The same definition serves the
    planner's and the logged human's motion (NaN samples are on neither side)."""
    line = 0.5 * (road.origin_center_y_m + road.target_center_y_m)
    sign = 1.0 if road.target_center_y_m > road.origin_center_y_m else -1.0
    d = (np.asarray(ego_y, dtype=np.float64) - line) * sign
    past = d >= 0
    before = d < 0
    k_all = np.flatnonzero(past[1:] & before[:-1]) + 1
    if len(k_all) == 0:
        return None, None
    k = int(k_all[0])
    ahead = ego_x[k] - 0.5 * ego_len > obj_x[k] - 0.5 * obj_len
    return k * dt_s, 'ahead' if ahead else 'behind'

def _boxes(s: Step, ego_size: tuple[float, float], obj_size: tuple[float, float],
           leader_width: float) -> dict[str, tuple[float, float, float, float, float]]:
    """name -> (x front, y, vx, length, width) of every vehicle at a step."""
    out = {'ego': (s.ego[0], s.ego[1], s.ego[2], ego_size[0], ego_size[1]),
           'object': (s.obj[0], s.obj[1], s.obj[2], obj_size[0], obj_size[1])}
    for name in ('lead_target', 'lead_origin'):
        v = getattr(s, name)
        if v is not None:
            out[name] = (v[0], v[1], v[2], v[3], leader_width)
    if s.others is not None:
        for name, o in zip(s.others_ids, s.others):
            out[name] = (o[0], o[1], o[2], o[3], o[4])
    return out


def ego_world_collisions(s: Step) -> list[str]:
    """The vehicles the world reported in a collision with the ego at step s."""
    return [v if c == 'ego' else c for c, v, _ in s.world_collisions if 'ego' in (c, v)]


def collisions(s: Step, ego_size: tuple[float, float], obj_size: tuple[float, float],
               leader_width: float) -> list[str]:
    """Vehicles whose footprint overlaps the ego's at step s (axis-aligned rectangles
    [x - L, x] x [y - W/2, y + W/2], no margins)."""
    b = _boxes(s, ego_size, obj_size, leader_width)
    e = b['ego']
    hit = []
    for name, v in b.items():
        if name == 'ego':
            continue
        if abs(e[1] - v[1]) < 0.5 * (e[4] + v[4]) and e[0] - e[3] < v[0] and v[0] - v[3] < e[0]:
            hit.append(name)
    return hit


def headways(s: Step, ego_size: tuple[float, float], obj_size: tuple[float, float],
             leader_width: float) -> dict[str, tuple[float, float]]:
    """For each other vehicle laterally overlapping the ego: (THW, TTC) of the follower of the
    two, THW = gap / v_follower, TTC = gap / (v_follower - v_leader) when closing (else inf);
    gap = x_front - L_front - x_follower [m]."""
    b = _boxes(s, ego_size, obj_size, leader_width)
    e = b['ego']
    out = {}
    for name, v in b.items():
        if name == 'ego' or not abs(e[1] - v[1]) < 0.5 * (e[4] + v[4]):
            continue
        lead, fol = (v, e) if v[0] >= e[0] else (e, v)
        gap = max(lead[0] - lead[3] - fol[0], 0.0)
        thw = gap / fol[2] if fol[2] > 0 else math.inf
        closing = fol[2] - lead[2]
        ttc = gap / closing if closing > 0 else math.inf
        out[name] = (thw, ttc)
    return out


def collision_cause(ep: Episode, k: int, name: str) -> str:
    """Who ran into whom at the first collision (step k, with vehicle `name`): a contact that
    began laterally (not overlapping laterally one step before) is a side contact by whichever
    moved sideways more; otherwise the vehicle behind ran into the one ahead. Says whether the
    other vehicle reacts to the ego (the idm / level1 object) or replays its log."""
    cur, prev = ep.steps[k], ep.steps[max(k - 1, 0)]
    lw = ep.model.core.features.leader_width_m
    b1 = _boxes(cur, ep.ego_size, ep.inp.obj_size, lw)
    b0 = _boxes(prev, ep.ego_size, ep.inp.obj_size, lw)
    e1, v1 = b1['ego'], b1[name]
    reactive = (name == 'object' and ep.cfg.object_model in ('idm', 'level1')) or \
        ep.world.reacts(name)
    who = f'{name} ({"reacts to the ego" if reactive else "replays its log"})'
    if name in b0:
        e0, v0 = b0['ego'], b0[name]
        if not abs(e0[1] - v0[1]) < 0.5 * (e0[4] + v0[4]):
            ego_dy, v_dy = abs(e1[1] - e0[1]), abs(v1[1] - v0[1])
            return (f'side contact: the ego moved into {who}' if ego_dy >= v_dy
                    else f'side contact: {who} moved into the ego')
    if v1[0] - 0.5 * v1[3] > e1[0] - 0.5 * e1[3]:
        return f'the ego ran into the back of {who}'
    return f'{who} ran into the back of the ego'


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def episode_metrics(ep: Episode) -> dict[str, Any]:
    """Per-episode metrics (formulas in docs/closed_loop.md)."""
    st = ep.steps
    dt = ep.dt
    lw = ep.model.core.features.leader_width_m
    ego = np.array([s.ego for s in st])
    obj = np.array([s.obj for s in st])
    r = ep.inp.road
    tol = ep.cfg.complete_tol_m
    if tol is None:
        tol = 0.5 * (r.lane_width_m - ep.ego_size[1])
    done = np.abs(ego[:, 1] - r.target_center_y_m) <= tol
    k_done = int(np.argmax(done)) if done.any() else None
    cross_t, cross_gap = crossing(ego[:, 0], ego[:, 1], obj[:, 0], r, ep.ego_size[0],
                                  ep.inp.obj_size[0], dt)
    h_t, h_gap = ep.inp.human_cross_t_s, ep.inp.human_gap
    hit = [(s.t_s, collisions(s, ep.ego_size, ep.inp.obj_size, lw)) for s in st]
    first_hit = next(((t, h) for t, h in hit if h), None)
    thw: dict[str, float] = {}
    ttc: dict[str, float] = {}
    for s in st:
        for name, (a, b) in headways(s, ep.ego_size, ep.inp.obj_size, lw).items():
            thw[name] = min(thw.get(name, math.inf), a)
            ttc[name] = min(ttc.get(name, math.inf), b)
    ax = ego[:, 4]
    jerk = np.diff(ax) / dt if len(ax) > 1 else np.zeros(0)
    obj_ax = obj[:, 4]
    m: dict[str, Any] = {
        'duration_s': st[-1].t_s, 'steps': len(st) - 1,
        'collision': first_hit is not None,
        'collision_t_s': None if first_hit is None else first_hit[0],
        'collision_with': [] if first_hit is None else first_hit[1],
        'collision_cause': None if first_hit is None else '; '.join(
            collision_cause(ep, next(i for i, (_, h) in enumerate(hit) if h), n)
            for n in first_hit[1]),
        'lane_change_completed': k_done is not None,
        'lane_change_t_s': None if k_done is None else st[k_done].t_s,
        'cross_t_s': cross_t, 'cross_gap': cross_gap,
        'human_cross_t_s': h_t, 'human_gap': h_gap,
        'cross_dt_s': None if cross_t is None or h_t is None else cross_t - h_t,
        # the human's tactical decision: the lane change made (the human made one in every
        # pair), into the human's gap, within TACTICAL_WINDOW_S of the human's crossing
        'tactical_agreement': (h_t is not None and cross_t is not None and cross_gap == h_gap
                               and abs(cross_t - h_t) <= TACTICAL_WINDOW_S),
        'same_gap': h_gap is not None and cross_gap == h_gap,
        'progress_m': float(ego[-1, 0] - ego[0, 0]),
        'mean_speed_mps': float(ego[:, 2].mean()),
        'min_thw_s': _finite_or_none(min(thw.values(), default=math.inf)),
        'min_ttc_s': _finite_or_none(min(ttc.values(), default=math.inf)),
        'min_thw_by_vehicle_s': {k: _finite_or_none(v) for k, v in thw.items()},
        'min_ttc_by_vehicle_s': {k: _finite_or_none(v) for k, v in ttc.items()},
        'rms_jerk_mps3': float(np.sqrt(np.mean(jerk ** 2))) if len(jerk) else 0.0,
        'max_abs_jerk_mps3': float(np.abs(jerk).max()) if len(jerk) else 0.0,
        'max_abs_lat_accel_mps2': float(np.abs(ego[:, 5]).max()),
        'rms_lat_accel_mps2': float(np.sqrt(np.mean(ego[:, 5] ** 2))),
        'obj_min_accel_mps2': float(obj_ax.min()),
        'obj_hard_brake': bool((obj_ax < ep.cfg.hard_brake_mps2).any()),
        'obj_hard_brake_s': float((obj_ax < ep.cfg.hard_brake_mps2).sum() * dt),
        'fallback_steps': sum(1 for s in st[:-1] if s.fallback),
        'gated_steps': sum(1 for s in st[:-1] if s.game_chosen >= 0 and s.chosen != s.game_chosen),
        'mean_pruned': float(np.mean([s.n_pruned for s in st[:-1]])) if len(st) > 1 else 0.0,
        'mean_plan_s': float(np.nanmean([s.plan_s for s in st])) if any(
            math.isfinite(s.plan_s) for s in st) else None,
        # what the world itself detected (SUMO: simulation.getCollisions), every vehicle
        'world_collisions': [{'t_s': s.t_s, 'collider': c, 'victim': v, 'kind': kind}
                             for s in st for c, v, kind in s.world_collisions],
        'world_collision_ego': any(ego_world_collisions(s) for s in st),
    }
    if ep.world_summary is not None:   # the world's own measures (SUMO: SSM TTC, DRAC, PET)
        m.update(ep.world_summary.get('metrics', {}))
    if ep.true_bin is not None:
        q = ep.true_bin
        posts = [(s, s.post_thwf) for s in st if s.post_thwf is not None]
        obs = [s for s, _ in posts]
        p_true = np.array([p[q] for _, p in posts])
        top = np.array([int(np.argmax(p)) == q for _, p in posts])
        ident = [s.t_s for s, pt, tp in zip(obs, p_true, top) if tp and pt >= 0.5]
        m.update({
            'true_thwf': ep.cfg.true_thwf, 'true_bin': q,
            'p_true_final': float(p_true[-1]), 'p_true_mean': float(p_true.mean()),
            'kl_truth_final_nats': float(-math.log(max(p_true[-1], 1e-300))),
            'info_cumulative_nats': float(sum(s.prejudice for s in obs)),
            'identified_t_s': ident[0] if ident else None,
        })
    return m


def trace(ep: Episode) -> dict[str, Any]:
    """Per-step arrays of the episode (JSON-ready lists)."""
    st = ep.steps

    def col(name: str) -> list[Any]:
        out = []
        for s in st:
            v = getattr(s, name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, float) and not math.isfinite(v):
                v = None
            out.append(v)
        return out

    d = {name: col(name) for name in ('t_s', 'ego', 'obj', 'lead_target', 'lead_origin',
                                       'chosen', 'chosen_prob', 'lateral_target', 'post_thwf',
                                       'post_md', 'prior_thwf', 'prejudice', 'pride', 'inquiry',
                                       'pi_tendency', 'pi_intensity', 'pp_tendency',
                                       'pp_intensity', 'obj_choice', 'plan_s', 'n_pruned',
                                       'fallback', 'game_chosen')}
    if ep.true_bin is not None:
        q = ep.true_bin
        d['p_true'] = [None if s.post_thwf is None else float(s.post_thwf[q]) for s in st]
        d['kl_truth_nats'] = [None if s.post_thwf is None else
                              float(-math.log(max(float(s.post_thwf[q]), 1e-300))) for s in st]
        d['info_cumulative_nats'] = np.cumsum([s.prejudice for s in st]).tolist()
    return d


def config_dict(cfg: SimConfig) -> dict[str, Any]:
    d = dataclasses.asdict(cfg)
    return d


__all__ = ['BELIEF_MODES', 'Episode', 'EpisodeInput', 'IdmParams', 'OBJECT_MODELS', 'PureWorld',
           'SimConfig', 'SimModel', 'World', 'WorldState', 'collisions', 'ego_world_collisions',
           'episode_metrics', 'headways', 'level1_response', 'replay_others', 'thwf_bin']
