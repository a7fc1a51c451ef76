"""plan_scene(): features + game + planes for one scene, numpy out (paper 3-methods .. 3-4).

Used by the `plan-scene` command, the planner node and evaluation. The work is split so that a
caller that re-plans the same scene (new weights or priors) reuses the weight-independent part:

    prep = prepare_scene(scene, core_cfg, scales)        # features + tensors (cached, ~30 ms)
    plan = plan_prepared(prep, weights, core_cfg.game)   # game + beliefs + planes (~5 ms)
    plan_scene(scene, weights, core_cfg, scales)         # both

Choices (docs/core.md): the chosen ego action is the most probable candidate under
P(zeta_E | x0) (eq:probs-e), or with `planner.choice: manoeuvre` the most probable candidate of
the more probable manoeuvre (`choose`), or with `hazard` the manoeuvre rule until the lane
change is decided over successive cycles (`TacticalState`); the theta_md belief reported is
mu(. | zeta_E*) of that action; the theta_THWF posterior and the prejudice are those after the
observed object motion `observed_obj` (an object-candidate index, e.g. the candidate matched to
the logged object);
without an observation they are the prior and the expected prejudice
sum_o P(o | zeta_E*) KL(post_o || P0) (the expected posterior equals the prior: Bayesian
plausibility).

For these small shapes torch's intra-op threads only add overhead; callers in a hot loop should
run `torch.set_num_threads(1)` (bench/bench_game.py measures both).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from comm_planner.core import info
from comm_planner.core.features import (FEATURE_NAMES, FeatureConfig, SceneFeatures,
                                        compute_features, observed_features)
from comm_planner.core.game import (SC_NAMES, GameConfig, GameResult, SceneTensors, Weights,
                                    observed_posteriors, play, prejudice, scales_vector,
                                    to_tensors)
from comm_planner.core.lattice import LatticeConfig, Trajectories
from comm_planner.core.names import CHOICE_RULES
from comm_planner.core.planes import Planes, compute_planes
from comm_planner.core.safety import GateResult, SafetyConfig, gate
from comm_planner.core.scene import Scene
from comm_planner.errors import ConfigError, SceneError, WeightsError


@dataclass(frozen=True)
class PlannerConfig:
    """How the planner turns the game's distribution into the executed candidate
    (config/core.yaml `planner`; see `choose`)."""

    choice: str = 'hazard'              # 'candidate' | 'manoeuvre' | 'hazard'
    hazard_period_s: float | None = None  # 'hazard': period of the model's choice [s];
                                          # None: the lattice horizon
    change_min_fraction: float = 0.0    # 'hazard': a candidate is a lane change when its
    # lateral fraction exceeds this (0: any lateral move; 0.5: it crosses the lane line within
    # the horizon, so that a drift inside the lane is not taken for the change)

    def __post_init__(self) -> None:
        if self.choice not in CHOICE_RULES:
            raise ConfigError(f'planner.choice must be one of {", ".join(CHOICE_RULES)}, got '
                              f'{self.choice!r}.')
        p = self.hazard_period_s
        if p is not None and (isinstance(p, bool) or not isinstance(p, (int, float))
                              or not math.isfinite(p) or p <= 0):
            raise ConfigError(f'planner.hazard_period_s must be a positive number of seconds '
                              f'or null (the lattice horizon), got {p!r}.')
        c = self.change_min_fraction
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not 0.0 <= c < 1.0:
            raise ConfigError('planner.change_min_fraction must be a number in [0, 1), got '
                              f'{c!r}.')


def change_probability(probs: np.ndarray, lateral_target: np.ndarray) -> float:
    """P(change) of a distribution `probs` (E,) over the ego lattice: the total probability of
    the lane-changing candidates (lateral fraction > 0), normalised and clipped to [0, 1]."""
    p = np.asarray(probs, dtype=np.float64)
    total = float(p.sum())
    pc = float(p[np.asarray(lateral_target) > 0].sum()) / total if total > 0 else 0.0
    return min(max(pc, 0.0), 1.0)


@dataclass
class TacticalState:
    """The memory of the 'hazard' choice rule over the planning cycles of one drive.

    The game's P(change) at a cycle is the model's probability that the human's motion over
    the next horizon is a lane change (the total probability of the candidates with a lateral
    fraction > 0). Read as a constant hazard over the model's choice period T (the lattice
    horizon by default), P(no change begun within dt) = (1 - P(change))^(dt / T); the
    survival S = prod over cycles of that factor is the model's probability that the human
    has not begun the change by now. The change is decided when P(change) >= 1/2 at a cycle
    (the manoeuvre rule) or when S <= 1/2 (the median human's decision time under the model),
    and stays decided: the per-cycle mode of the manoeuvre rule never decides where P(change)
    stays below 1/2, which a human, choosing again and again, eventually does
    (docs/results/closed_loop.md, "The choice rule"). A new drive (another pair, time going
    back, or a gap longer than `max_gap_s`) starts afresh."""

    period_s: float
    max_gap_s: float = 1.0
    change_min: float = 0.0             # lane change = lateral fraction above this
    survival: float = 1.0
    decided: bool = False
    p_change: float = math.nan          # the last cycle's P(change)
    pair_id: str | None = None
    t_s: float | None = None            # the last cycle's time [s]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ConfigError(f'TacticalState.period_s must be > 0 s, got {self.period_s!r}.')

    @classmethod
    def for_config(cls, core_cfg: CoreConfig) -> TacticalState:
        p = core_cfg.planner.hazard_period_s
        return cls(period_s=float(core_cfg.lattice.horizon_s if p is None else p),
                   change_min=float(core_cfg.planner.change_min_fraction))

    def changing(self, lateral_target: np.ndarray) -> np.ndarray:
        """The lateral fractions with those at or below change_min set to 0 (lane keeping), as
        `update` and `choose` read them."""
        lat = np.asarray(lateral_target, dtype=np.float64)
        return np.where(lat > self.change_min, lat, 0.0)

    def update(self, pair_id: str, t_s: float, probs: np.ndarray,
               lateral_target: np.ndarray) -> None:
        """One cycle at time t_s [s] with the game's distribution `probs` (E,)."""
        if not math.isfinite(t_s):
            raise SceneError(f'TacticalState.update: the cycle time must be finite, got {t_s}.')
        fresh = self.pair_id != pair_id or self.t_s is None or t_s < self.t_s \
            or t_s - self.t_s > self.max_gap_s
        if fresh:
            self.survival, self.decided, self.pair_id, dt = 1.0, False, pair_id, 0.0
        else:
            dt = t_s - float(self.t_s)    # type: ignore[arg-type]
        self.t_s = float(t_s)
        self.p_change = change_probability(probs, lateral_target)
        self.survival *= (1.0 - self.p_change) ** (dt / self.period_s)
        if self.p_change >= 0.5 or self.survival <= 0.5:
            self.decided = True


def choose(probs: np.ndarray, lateral_target: np.ndarray, rule: str = 'candidate',
           tactical: TacticalState | None = None) -> int:
    """The executed candidate of a distribution `probs` (E,) over the ego lattice (the game's
    P(zeta_E | x0), or the gate's renormalised over the safe set).

    'candidate': arg max over the candidates (ties: the lowest index).
    'manoeuvre': first the manoeuvre, lane keeping (lateral target 0: the origin-lane centre) or
    lane changing (every fraction > 0), by its total probability (ties: keeping), then the most
    probable candidate within it. The tactical decision is then the model's P(change) >= 1/2,
    whatever the number of candidates each manoeuvre has: the lattice has one lateral target for
    keeping and four for changing, so the single most probable candidate favours keeping
    whenever the change's probability is spread over its partial fractions.
    'hazard': once `tactical` (TacticalState, updated with this cycle's game) has decided the
    change, the most probable lane-changing candidate (the most probable candidate when none
    is left, e.g. the gate pruned them all); before, the manoeuvre rule.
    """
    p = np.asarray(probs, dtype=np.float64)
    if rule == 'candidate':
        return int(np.argmax(p))
    if rule not in ('manoeuvre', 'hazard'):
        raise ConfigError(f'choice rule must be one of {", ".join(CHOICE_RULES)}, got {rule!r}.')
    change = np.asarray(lateral_target) > 0
    if rule == 'hazard':
        if tactical is None:
            raise ConfigError("choice rule 'hazard' needs the drive's TacticalState.")
        if tactical.decided:
            return int(np.argmax(np.where(change, p, -np.inf))) if p[change].sum() > 0 \
                else int(np.argmax(p))
    keep_mass, change_mass = float(p[~change].sum()), float(p[change].sum())
    group = change if change_mass > keep_mass else ~change
    return int(np.argmax(np.where(group, p, -np.inf)))


@dataclass(frozen=True)
class CoreConfig:
    """The core's configuration: config/core.yaml (io.model.load_core_config reads it), one
    section per dataclass."""

    lattice: LatticeConfig = LatticeConfig()
    features: FeatureConfig = FeatureConfig()
    game: GameConfig = GameConfig()
    safety: SafetyConfig = SafetyConfig()
    planner: PlannerConfig = PlannerConfig()

    def __post_init__(self) -> None:
        for name, cls in (('lattice', LatticeConfig), ('features', FeatureConfig),
                          ('game', GameConfig), ('safety', SafetyConfig),
                          ('planner', PlannerConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(f'core config: {name} must be a mapping of '
                                  f'{cls.__name__} settings.')


# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PreparedScene:
    """The weight-independent part of one scene: features (numpy) and game tensors (torch)."""

    scene: Scene
    features: SceneFeatures
    tensors: SceneTensors
    scales: np.ndarray          # (9,) the scales the tensors were normalised with
    features_s: float           # wall time of the features + tensors [s]


@dataclass(frozen=True)
class BeliefOut:
    """A histogram belief (Belief.msg fields)."""

    name: str
    bin_centers: np.ndarray
    bin_edges: np.ndarray
    prior: np.ndarray
    posterior: np.ndarray
    kl_nats: float
    entropy_nats: float


@dataclass(frozen=True)
class ScenePlan:
    """Everything one planning cycle produces, as numpy arrays and floats.

    E ego candidates, O object candidates, n_t samples, K = top-k.
    """

    pair_id: str
    scene_index: int
    chosen: int                         # executed ego candidate: the most probable one that
                                        # passes the safety gate (or its fallback), else the
                                        # most probable (gate off)
    probs: np.ndarray                   # (E,) P(zeta_E | x0), the game's (ungated)
    top_indices: np.ndarray             # (K,) most probable executable first
    top_probs: np.ndarray               # (K,) their P(zeta_E | x0)
    entropy_nats: float                 # H(P(zeta_E | x0))
    t_s: np.ndarray                     # (n_t,)
    path_x_m: np.ndarray                # (n_t,) chosen trajectory
    path_y_m: np.ndarray
    path_vx_mps: np.ndarray
    lateral_target: np.ndarray          # (E,) lateral fraction of each ego candidate
    terminal_speed_mps: np.ndarray      # (E,)
    utilities: np.ndarray               # (E, 4) F = [si, pride, inquiry, benef]
    chosen_utilities: dict[str, float]  # F of the chosen action, by SC_NAMES
    theta_sc: np.ndarray                # (4,)
    functional: np.ndarray              # (9,) theta_E[k] E[f_E,k] of the chosen action
    obj_probs: np.ndarray               # (O,) P(zeta_O | zeta_E*), marginal over beliefs
    theta_md: BeliefOut                 # object's belief over the ego's md preference
    theta_thwf: BeliefOut               # ego's belief over the object's THWF preference
    prejudice_nats: float               # eq:preju (observed) or its expectation
    prejudice_source: str               # 'observed' | 'expected'
    obj_prejudice_nats: np.ndarray      # (O,) prejudice after each object candidate (bounds)
    observed_obj: int | None
    planes: Planes
    human_ego: int | None               # matched candidates of the logged humans (offline)
    human_obj: int | None
    features_s: float                   # wall times [s]
    game_s: float
    feature_names: tuple[str, ...] = FEATURE_NAMES
    sc_names: tuple[str, ...] = SC_NAMES
    gate: GateResult | None = None      # the safety gate's result (None: gate off)
    game_chosen: int = -1               # the game's choice without the gate (same rule)

    def as_dict(self) -> dict[str, Any]:
        """Plain (JSON/YAML-ready) mapping: arrays become lists."""
        def plain(v: Any) -> Any:
            if isinstance(v, np.ndarray):
                return v.tolist()
            if isinstance(v, (np.integer, np.floating)):
                return v.item()
            if dataclasses.is_dataclass(v) and not isinstance(v, type):
                return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            if isinstance(v, tuple):
                return [plain(x) for x in v]
            return v
        return plain(self)


def prepare_scene(scene: Scene, core_cfg: CoreConfig, scales: Any) -> PreparedScene:
    """Features of `scene` (core.features.compute_features) and their normalised tensors:
    those the game of core_cfg.game's channel reading reads (to_tensors for_game; play them
    with a GameConfig of that reading, any priors)."""
    t0 = time.perf_counter()
    sc = scales_vector(scales)
    feats = compute_features(scene, core_cfg.lattice, core_cfg.features)
    tens = to_tensors(feats, sc, core_cfg.game.feature_scales, core_cfg.features.thw_cap_s,
                      core_cfg.game)
    return PreparedScene(scene, feats, tens, sc, time.perf_counter() - t0)


def _belief(name: str, bins: Any, log_prior: torch.Tensor, log_post: torch.Tensor) -> BeliefOut:
    return BeliefOut(name=name, bin_centers=bins.centers, bin_edges=bins.edges,
                     prior=torch.exp(log_prior).numpy(), posterior=torch.exp(log_post).numpy(),
                     kl_nats=float(info.kl(log_post, log_prior)),
                     entropy_nats=float(info.entropy(log_post)))


def summarise(prep: PreparedScene, result: GameResult, w: Weights, game_cfg: GameConfig,
              observed_obj: int | None = None, top_k: int = 3, game_s: float = math.nan,
              safety: SafetyConfig | None = None, choice: str = 'candidate',
              tactical: TacticalState | None = None) -> ScenePlan:
    """Turn a GameResult into a ScenePlan (chosen action, beliefs, prejudice, planes).

    safety: the safety gate (core.safety); None or disabled: the game's choice is executed.
    With the gate, the executed candidate is chosen among the safe ones (the game's
    probabilities renormalised over them), or is the gate's fallback; beliefs, prejudice and
    the planes are the full game's, read at the executed candidate. choice: the rule of
    `choose` ('candidate': the most probable candidate; 'manoeuvre': the most probable
    candidate of the more probable manoeuvre; 'hazard': `tactical`, the drive's TacticalState,
    is updated with this scene's game (at scene.t0_s) and decides the manoeuvre; None: a fresh
    one, which decides as the manoeuvre rule does at a drive's first cycle).
    """
    n_e, n_o = prep.tensors.n_ego, prep.tensors.n_obj
    if isinstance(top_k, bool) or not isinstance(top_k, int) or top_k < 1:
        raise ConfigError(f'top_k must be a positive integer, got {top_k!r}.')
    if observed_obj is not None and not 0 <= observed_obj < n_o:
        raise SceneError(f'observed_obj {observed_obj} outside the {n_o} object candidates.')
    probs = torch.exp(result.log_p_ego).numpy()
    check_finite(w, 'choice probabilities', probs)
    lateral = np.asarray(prep.features.ego.lateral_target)
    order = np.argsort(-probs, kind='stable')
    if choice == 'hazard':
        if tactical is None:
            tactical = TacticalState(period_s=float(prep.features.ego.t_s[-1]))
        lateral_rule = tactical.changing(lateral)
        tactical.update(prep.scene.pair_id, float(prep.scene.t0_s), probs, lateral_rule)
    else:
        lateral_rule = lateral
    game_chosen = int(order[0]) if choice == 'candidate' \
        else choose(probs, lateral_rule, choice, tactical)
    gated: GateResult | None = None
    if safety is not None and safety.enabled:
        gated = gate(prep.scene, prep.features.ego, prep.features.obj, probs,
                     torch.exp(result.log_p_obj_given_ego).numpy(), safety)
        order = np.lexsort((-probs, -gated.probs))     # executable first, then by P
    if choice == 'candidate':
        chosen = int(order[0])
    else:
        chosen = choose(probs if gated is None else gated.probs, lateral_rule, choice, tactical)
    top = order[:min(top_k, n_e)]
    log_post_all, kl_all = prejudice(result, chosen)                    # (O, Q), (O,)
    obj_probs = torch.exp(result.log_p_obj_given_ego[chosen]).numpy()
    kl_o = kl_all.numpy()
    if observed_obj is None:
        prej, source = float(obj_probs @ kl_o), 'expected'
        log_post_thwf = result.log_p0_thwf
    else:
        prej, source = float(kl_o[observed_obj]), 'observed'
        log_post_thwf = log_post_all[observed_obj]
    big_f = result.F.numpy()
    planes = compute_planes(big_f[:, 1], big_f[:, 2], chosen, kl_o, prej)
    ego = prep.features.ego
    path, row = (ego, chosen) if gated is None or gated.trajectory is None \
        else (gated.trajectory, 0)
    return ScenePlan(
        pair_id=prep.scene.pair_id, scene_index=prep.scene.index, chosen=chosen, probs=probs,
        top_indices=top, top_probs=probs[top],
        entropy_nats=float(info.entropy(result.log_p_ego)), t_s=np.asarray(ego.t_s),
        path_x_m=np.asarray(path.x_m[row]), path_y_m=np.asarray(path.y_m[row]),
        path_vx_mps=np.asarray(path.vx_mps[row]),
        lateral_target=np.asarray(ego.lateral_target),
        terminal_speed_mps=np.asarray(ego.terminal_speed_mps), utilities=big_f,
        chosen_utilities=dict(zip(SC_NAMES, big_f[chosen].tolist())),
        theta_sc=w.theta_sc.detach().numpy().copy(),
        functional=result.functional[chosen].numpy(), obj_probs=obj_probs,
        theta_md=_belief('theta_md', game_cfg.md_bins, result.log_p0_md,
                         result.log_mu_md[chosen]),
        theta_thwf=_belief('theta_thwf', game_cfg.thwf_bins, result.log_p0_thwf, log_post_thwf),
        prejudice_nats=prej, prejudice_source=source, obj_prejudice_nats=kl_o,
        observed_obj=observed_obj, planes=planes,
        human_ego=prep.features.human_ego, human_obj=prep.features.human_obj,
        features_s=prep.features_s, game_s=game_s, gate=gated, game_chosen=game_chosen)


def check_finite(w: Weights, what: str, *values: Any) -> None:
    """WeightsError naming the largest weight when a result of the game is not finite: no plan
    or belief with NaN or inf leaves the core (a weight far beyond the calibrated magnitudes
    overflows the utilities; io/weights.py bounds what a weights file may hold)."""
    if all(np.isfinite(np.asarray(v, dtype=np.float64)).all() for v in values):
        return
    raise WeightsError(f'the game is not finite with these weights: its {what} hold NaN or inf '
                       f'(largest weight: {w.largest()}); use weights of calibrated magnitude '
                       '(|weight| <= 1e6, scales in [1e-6, 1e6]).')


def plan_prepared(prep: PreparedScene, weights: Weights, game_cfg: GameConfig,
                  observed_obj: int | None = None, top_k: int = 3,
                  safety: SafetyConfig | None = None, choice: str = 'candidate',
                  tactical: TacticalState | None = None) -> ScenePlan:
    """Game + beliefs + planes for a prepared scene (no gradients); `safety`, `choice` and
    `tactical` as summarise."""
    t0 = time.perf_counter()
    with torch.inference_mode():
        result = play(prep.tensors, weights, game_cfg)
        game_s = time.perf_counter() - t0
        return summarise(prep, result, weights, game_cfg, observed_obj, top_k, game_s, safety,
                         choice, tactical)


def plan_scene(scene: Scene, weights: Weights, core_cfg: CoreConfig, scales: Any,
               observed_obj: int | None = None, top_k: int = 3) -> ScenePlan:
    """One full planning cycle: features + level-2 game + safety gate (core_cfg.safety) +
    the choice rule (core_cfg.planner) + beliefs + planes (numpy out)."""
    return plan_prepared(prepare_scene(scene, core_cfg, scales), weights, core_cfg.game,
                         observed_obj, top_k, core_cfg.safety, core_cfg.planner.choice)


def override_theta_sc(weights: Weights, **values: float | None) -> Weights:
    """`weights` with some theta_sc entries replaced (by SC_NAMES: si, pride, inquiry,
    benef); None keeps the file's value. For a planner whose designer wants more (or less)
    inquiry or pride than the calibrated, human, weights (docs/core.md)."""
    unknown = sorted(set(values) - set(SC_NAMES))
    if unknown:
        raise ConfigError(f'unknown theta_sc name(s) {unknown}; known: {list(SC_NAMES)}.')
    sc = weights.theta_sc.detach().clone()
    for name, v in values.items():
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f'theta_{name} must be a finite number, got {v!r}.')
        sc[SC_NAMES.index(name)] = float(v)
    return dataclasses.replace(weights, theta_sc=sc)


# --------------------------------------------------------------------------------------------
# beliefs from observed motion (the belief updater)

def observed_beliefs(scene: Scene, weights: Weights, core_cfg: CoreConfig, scales: Any,
                     game_cfg: GameConfig | None = None,
                     lattices: tuple[Trajectories, Trajectories] | None = None
                     ) -> dict[str, Any]:
    """Beliefs after observing the motion of `scene` (its ego_future / obj_future are the
    observed window t - T .. t), with the priors of `game_cfg` (default core_cfg.game).
    lattices: the scene's ego and object lattices when the caller has them (the closed loop:
    those of the planning cycle at the window's first instant), else sampled here.

    mu(theta_md | zeta_E*) (sec 3-1) and the ego's posterior over theta_THWF after zeta_O*
    (eq:preju, eq:obj_clar), zeta_E*, zeta_O* = the candidates matched to the observed motion.
    Keys: prior_md, post_md (M,), prior_thwf, post_thwf (Q,), prejudice [nats], human_ego,
    human_obj.
    """
    game_cfg = core_cfg.game if game_cfg is None else game_cfg
    if game_cfg.feature_scales != 'dataset':
        return _observed_beliefs_full(scene, weights, core_cfg, scales, game_cfg, lattices)
    # Only the matched ego candidate's row and the level-0 features of all candidates enter the
    # two beliefs (core.game.observed_posteriors): 1/nE of the level-1 work, the same numbers.
    rows = observed_rows(scene, core_cfg, scales, game_cfg, lattices)
    with torch.inference_mode():
        log_md, log_post, kl = observed_posteriors(rows.t_row, rows.f_e0, rows.human_ego, 0,
                                                   rows.human_obj, weights, game_cfg)
        out = beliefs_out(rows, game_cfg, log_md, log_post, kl)
    check_finite(weights, 'beliefs', out['post_md'], out['post_thwf'], out['prejudice'])
    return out


@dataclass(frozen=True)
class ObservedRows:
    """The weight-independent part of `observed_beliefs` (the reading feature_scales =
    'dataset'): the matched ego candidate's row of the scene tensors (1, O, ...), the level-0
    features of every ego candidate (E, 9), normalised, and the matched candidates."""

    t_row: SceneTensors
    f_e0: torch.Tensor
    human_ego: int
    human_obj: int


def observed_rows(scene: Scene, core_cfg: CoreConfig, scales: Any, game_cfg: GameConfig,
                  lattices: tuple[Trajectories, Trajectories] | None = None) -> ObservedRows:
    """What `observed_beliefs` plays (core.features.observed_features, to_tensors of its
    row); the closed loop's batch of episodes stacks these and plays them at once
    (core.game.observed_posteriors_batch)."""
    sc = scales_vector(scales)
    obs = observed_features(scene, core_cfg.lattice, core_cfg.features, lattices)
    with torch.inference_mode():
        t_row = to_tensors(obs.row, sc, 'dataset', core_cfg.features.thw_cap_s, game_cfg)
        f_e0 = torch.as_tensor(obs.f_ego_l0 / sc, dtype=torch.float64)
    return ObservedRows(t_row, f_e0, obs.human_ego, obs.human_obj)


def beliefs_out(rows: ObservedRows, game_cfg: GameConfig, log_md: torch.Tensor,
                log_post: torch.Tensor, kl: torch.Tensor) -> dict[str, Any]:
    """The mapping `observed_beliefs` returns, from the posteriors of `rows`."""
    return {'prior_md': np.asarray(game_cfg.p0_md), 'post_md': torch.exp(log_md).numpy().copy(),
            'prior_thwf': np.asarray(game_cfg.p0_thwf),
            'post_thwf': torch.exp(log_post).numpy().copy(),
            'prejudice': float(kl), 'human_ego': rows.human_ego, 'human_obj': rows.human_obj}


def _observed_beliefs_full(scene: Scene, weights: Weights, core_cfg: CoreConfig, scales: Any,
                           game_cfg: GameConfig,
                           lattices: tuple[Trajectories, Trajectories] | None
                           ) -> dict[str, Any]:
    """observed_beliefs through the whole game (the reading feature_scales = 'scene', whose
    normalisation needs every candidate pair of the scene)."""
    feats = compute_features(scene, core_cfg.lattice, core_cfg.features, lattices)
    if feats.human_ego is None or feats.human_obj is None:
        raise SceneError('observed beliefs need the observed motion: give the scene ego_future '
                         'and obj_future (the last horizon of logged positions).')
    he, ho = int(feats.human_ego), int(feats.human_obj)
    with torch.inference_mode():
        res = play(to_tensors(feats, scales, game_cfg.feature_scales,
                              core_cfg.features.thw_cap_s, game_cfg), weights, game_cfg)
        log_post, kl = prejudice(res, he, ho)
        post_md = torch.exp(res.log_mu_md[he]).numpy().copy()
        post_thwf = torch.exp(log_post).numpy().copy()
    check_finite(weights, 'beliefs', post_md, post_thwf, float(kl))
    return {'prior_md': np.asarray(game_cfg.p0_md), 'post_md': post_md,
            'prior_thwf': np.asarray(game_cfg.p0_thwf), 'post_thwf': post_thwf,
            'prejudice': float(kl), 'human_ego': he, 'human_obj': ho}


def forget(post: np.ndarray, p0: np.ndarray, forgetting: float) -> np.ndarray:
    """Next prior of the recursive belief mode: p ∝ post^(1 - f) p0^f (geometric forgetting
    towards the base prior p0; f = 1 restarts from p0, f = 0 carries the posterior over)."""
    if forgetting >= 1.0:
        return np.asarray(p0, dtype=np.float64).copy()
    with np.errstate(divide='ignore'):
        log_p = torch.as_tensor((1.0 - forgetting) * np.log(np.asarray(post, dtype=np.float64))
                                + forgetting * np.log(np.asarray(p0, dtype=np.float64)))
    return torch.exp(info.log_normalize(log_p)).numpy().copy()

