"""Maximum-entropy multi-agent IRL: MIRL, then C-MIRL (paper 4-0, 5-5; Huang et al. 2021).

The model is the level-2 game of core/game.py (the only implementation of the weight-dependent
equations); this module only fits its weights to human demonstrations, by autograd through
`game.play`.

Symbols (paper -> code):
    theta_E, theta_O      theta_e, theta_o   (9,) functional weights, FEATURE_NAMES order
    theta_sc              theta_sc           (4,) [si, pride, inquiry, benef] (eq:probs-e)
    P(zeta_E | x0)        result.log_p_ego   (nE,) level-2 ego choice, beta = 1
    P(zeta_O | zeta_E)    result.log_p_obj   (nE, nO) level-1 object response, marginal over the
                                             beliefs (docs/core.md, "Object demo likelihood")
    L_E(s), L_O(s)        ll_ego, ll_obj     log-likelihood of the human ego candidate, and of
                                             the human object candidate given the human ego's
    J                     objective          mean over train scenes of L_E + L_O
                                             - l2 / 2 * ||theta - theta_anchor||^2

Hierarchy (4-0): MIRL fits theta_E and theta_O on both agents' demonstrations with theta_sc fixed
at [1, 0, 0, 0] (pure self-interest). C-MIRL then fits theta_sc with the communication utilities,
starting at [1, 0, 0, 0] with theta_E, theta_O from MIRL. At that start C-MIRL's model *is* MIRL's,
and its L2 penalty is anchored there, so its train log-likelihood can only be equal or better;
`fit_cmirl` checks this and raises CalibrationError otherwise (a bug, not a data problem).
Optionally (`joint_iterations`) C-MIRL then fine-tunes all weights together, from that point.

Start: MIRL starts at init_scale (0.1) times the start weights (core.game.default_weights or a
weights file): a near-uniform, high-entropy choice model.

Optimiser and optimality test: every stage minimises -J with L-BFGS-B (scipy's
bounded limited-memory quasi-Newton method, float64, gradients by autograd through the batched
game). The bounds of the model are exact: the collision weight is not a free variable (fixed at
-10), the thwf_risk and social_impact weights of both agents are bounded above by -0.01 (the cap
of core.game.effective_weights), theta_sc is free. The L2 term is written into J (MIRL anchored at
0, C-MIRL at its start). A stage has CONVERGED when, at its result, both
    ||projected gradient of J||_inf <= gtol      (components at an active bound count 0), and
    |J_k - J_{k-1}| / max(|J_k|, 1)  <= rel_tol  (the last iteration's relative change);
`iterations` is a safety cap only: a stage that stops for any other reason (the cap, a failed
line search) is recorded with converged = False and its reason, and evaluate / report flag it.
Every stage records iterations, function evaluations, seconds, the final gradient norm and
relative change (StageLog). Adam (optimizer='adam', lr 0.05, Huang et al.; stop when the
relative change stays below rel_tol for `patience` steps) is the paper's optimiser, kept for
comparison with L-BFGS-B; its result is the best iterate by J.
No randomness is involved: the same data and settings give the same weights bit for bit (torch
CPU, float64). The stored weights are the effective ones.

Batched scenes: the train scenes of a fit are stacked by lattice size (core.game.stack_tensors)
and every evaluation of J is one call of `game.play` per lattice size (usually one), not one per
scene; the numbers equal the per-scene ones (test_calib_batched.py, 1e-9).
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from comm_planner.core import game as game
from comm_planner.core.features import (
    FEATURE_NAMES, I_COLLISION, I_MD, I_SOCIAL, I_THWF, SceneFeatures, compute_features)
from comm_planner.core.scene import Scene
from comm_planner.errors import CalibrationError

log = logging.getLogger(__name__)

SC_MIRL = (1.0, 0.0, 0.0, 0.0)      # theta_sc of MIRL: self-interest only


OPTIMIZERS = ('lbfgs', 'adam')


@dataclass(frozen=True)
class CalibConfig:
    """Optimiser and optimality test (module docstring)."""

    iterations: int = 500        # MIRL: iteration cap (a safety net; reaching it = not converged)
    sc_iterations: int = 500     # C-MIRL theta_sc stage: iteration cap
    joint_iterations: int = 0    # C-MIRL: optional joint stage of all weights (cap; 0 = off)
    lr: float = 0.05             # Adam only: learning rate (Huang et al.)
    l2: float = 0.01             # L2 weight (Huang et al.), anchored at the stage's start
    rel_tol: float = 1e-9        # converged: last relative change of J <= rel_tol ...
    patience: int = 10           # Adam only: ... for this many steps in a row
    min_train_scenes: int = 3    # fewer usable train scenes: CalibrationError
    init_scale: float = 0.1      # MIRL starts at init_scale * (start weights): near-uniform
    optimizer: str = 'lbfgs'     # 'lbfgs' (L-BFGS-B, bounds exact) | 'adam'
    gtol: float = 1e-6           # converged: ||projected gradient of J||_inf <= gtol (and rel_tol)
    chunk: int = 0               # L-BFGS-B: J and its gradient over groups of at most this many
    #                              scenes, one group's graph at a time (bounded memory; 0 = one
    #                              group per lattice size)

    def __post_init__(self) -> None:
        for name in ('iterations', 'sc_iterations', 'joint_iterations', 'patience',
                     'min_train_scenes', 'chunk'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise CalibrationError(f'{name} must be an integer >= 0, got {v!r}.')
        for name in ('lr', 'l2', 'rel_tol', 'init_scale', 'gtol'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise CalibrationError(f'{name} must be a finite number >= 0, got {v!r}.')
        if not self.lr > 0:
            raise CalibrationError('lr must be > 0.')
        if self.optimizer not in OPTIMIZERS:
            raise CalibrationError(f'optimizer must be one of {OPTIMIZERS}, got '
                                   f'{self.optimizer!r}.')
        if self.chunk and self.optimizer != 'lbfgs':
            raise CalibrationError('chunk (the chunked gradient) needs optimizer lbfgs.')


@dataclass
class CalibScene:
    """One scene prepared for calibration: features computed ONCE, tensors built ONCE."""

    pair_id: str
    index: int
    split: str                      # 'train' | 'test'
    kind: str
    t0_s: float
    features: SceneFeatures
    tensors: Any                    # game.SceneTensors (scales of the calibration set)
    human_ego: int
    human_obj: int
    human_end_xy: np.ndarray        # (2,) human ego position at t0 + 3 s [m]
    human_end_v: float              # human ego speed at t0 + 3 s [m/s] (finite difference)
    ego_end_xy: np.ndarray          # (nE, 2) candidates' end points [m]
    ego_end_v: np.ndarray           # (nE,) candidates' terminal speeds [m/s]
    obj_end_v: np.ndarray           # (nO,) object candidates' terminal speeds [m/s]
    weight: float = 1.0             # the scene's weight in J's weighted mean (rollout scenes)
    obj_weight: float = 1.0         # its L_O's factor on top (0: the ego label only)
    _variants: dict[str, Any] = field(default_factory=dict, repr=False)

    def tensors_for(self, feature_variant: str) -> Any:
        """SceneTensors of a feature variant: '' = all features, 'no_md' = md feature zeroed."""
        if feature_variant == '':
            return self.tensors
        if feature_variant not in self._variants:
            if feature_variant != 'no_md':
                raise CalibrationError(f'unknown feature variant {feature_variant!r}.')
            f = drop_md(self.features)
            self._variants[feature_variant] = game.to_tensors(
                f, self._scales, self.tensors.feature_scales, self._thw_cap_s)
        return self._variants[feature_variant]

    _scales: np.ndarray | None = field(default=None, repr=False)
    _thw_cap_s: float = field(default=10.0, repr=False)


def drop_md(f: SceneFeatures) -> SceneFeatures:
    """The features without R_md (MIRL dis, Table dis ablation): md feature and next_md zeroed."""
    def z(a: np.ndarray) -> np.ndarray:
        a = np.array(a, dtype=np.float64, copy=True)
        a[..., I_MD] = 0.0
        return a
    return dataclasses.replace(f, f_ego=z(f.f_ego), f_ego_l0=z(f.f_ego_l0), f_obj=z(f.f_obj),
                               next_md=np.zeros_like(f.next_md))


@dataclass
class Prepared:
    """Scenes of one calibration set with their common normalisation scales."""

    scenes: list[CalibScene]
    scales: np.ndarray              # (9,) over ALL scenes of the set (features only, no labels)
    feature_s_per_scene: list[float]
    tensor_s_per_scene: list[float]
    dropped: list[str]              # 'pair:index: reason' of scenes that could not be used

    @property
    def train(self) -> list[CalibScene]:
        return [s for s in self.scenes if s.split == 'train']

    @property
    def test(self) -> list[CalibScene]:
        return [s for s in self.scenes if s.split == 'test']


def prepare(items: Sequence[tuple[Scene, str]], lattice_cfg: Any, feature_cfg: Any,
            scales: np.ndarray | None = None,
            features: Sequence[tuple[SceneFeatures, float] | None] | None = None,
            feature_scales: str = 'dataset') -> Prepared:
    """Compute features once per scene, the scales over the whole set, and tensors once.

    items: (scene, 'train' | 'test') pairs. scales: given (e.g. from a weights file, for
    evaluating a fixed model) or None = feature_scales over every scene of `items`.
    A scene whose human motion is not available (no ego_future / obj_future) is dropped and
    reported in `dropped`. features: (SceneFeatures, seconds) per item computed elsewhere
    (scene_features, e.g. on the workers of a cluster), or None = compute them here.
    feature_scales: the normalisation reading (GameConfig.feature_scales) of the tensors.
    """
    from comm_planner.core.features import feature_scales as dataset_scales
    if features is None:
        features = scene_features(items, lattice_cfg, feature_cfg)
    feats, f_times, dropped = usable_features(items, features)
    if not feats:
        raise CalibrationError('no usable scenes: every scene lacks logged human motion or a '
                               'lattice match (' + '; '.join(dropped[:3]) + ').')
    if scales is None:
        scales = np.asarray(dataset_scales([x[2] for x in feats]), dtype=np.float64)
    scales = np.asarray(scales, dtype=np.float64)
    if scales.shape != (len(FEATURE_NAMES),) or not np.all(np.isfinite(scales)) \
            or not np.all(scales > 0):
        raise CalibrationError(f'normalisation scales must be 9 finite positive numbers, got '
                               f'{scales.tolist()}.')
    out: list[CalibScene] = []
    t_times: list[float] = []
    for scene, split, f, h_ego, h_obj in feats:
        t = time.perf_counter()
        tens = game.to_tensors(f, scales, feature_scales, feature_cfg.thw_cap_s)
        t_times.append(time.perf_counter() - t)
        ego, obj = f.ego, f.obj
        fut = np.asarray(scene.ego_future, dtype=np.float64)
        dt = float(ego.t_s[-1] - ego.t_s[-2]) if ego.n_t > 1 else 0.1
        out.append(CalibScene(
            pair_id=scene.pair_id, index=scene.index, split=split, kind=scene.kind,
            t0_s=float(scene.t0_s), features=f, tensors=tens, human_ego=h_ego,
            human_obj=h_obj, human_end_xy=fut[-1].copy(),
            human_end_v=float(np.hypot(*(fut[-1] - fut[-2])) / dt) if len(fut) > 1 else 0.0,
            ego_end_xy=np.stack([ego.x_m[:, -1], ego.y_m[:, -1]], axis=1),
            ego_end_v=np.asarray(ego.vx_mps[:, -1], dtype=np.float64),
            obj_end_v=np.asarray(obj.vx_mps[:, -1], dtype=np.float64), _scales=scales,
            _thw_cap_s=float(feature_cfg.thw_cap_s)))
    return Prepared(out, scales, f_times, t_times, dropped)


def usable_features(items: Sequence[tuple[Scene, str]],
                    features: Sequence[tuple[SceneFeatures, float] | None]
                    ) -> tuple[list[tuple[Scene, str, SceneFeatures, int, int]], list[float],
                               list[str]]:
    """The scenes of `items` a fit can use, with their features and the human's matched
    candidates; the feature seconds of every computed scene; 'pair:index: reason' of the
    others (no logged human motion, human not matched to the lattice)."""
    feats: list[tuple[Scene, str, SceneFeatures, int, int]] = []
    f_times: list[float] = []
    dropped: list[str] = []
    for (scene, split), fx in zip(items, features, strict=True):
        if split not in ('train', 'test'):
            raise CalibrationError(f'{scene.pair_id}:{scene.index}: split must be train or '
                                   f'test, got {split!r}.')
        if fx is None:
            dropped.append(f'{scene.pair_id}:{scene.index}: no logged human motion')
            continue
        f, sec = fx
        f_times.append(sec)
        if f.human_ego is None or f.human_obj is None:
            dropped.append(f'{scene.pair_id}:{scene.index}: human not matched to the lattice')
            continue
        feats.append((scene, split, f, int(f.human_ego), int(f.human_obj)))
    return feats, f_times, dropped


def scene_features(items: Sequence[tuple[Scene, str]], lattice_cfg: Any, feature_cfg: Any
                   ) -> list[tuple[SceneFeatures, float] | None]:
    """(features, seconds) of every scene (None: no logged human motion), the part of `prepare`
    that needs no other scene (so it can run per pair, on any worker)."""
    out: list[tuple[SceneFeatures, float] | None] = []
    for scene, _ in items:
        if scene.ego_future is None or scene.obj_future is None:
            out.append(None)
            continue
        t = time.perf_counter()
        f = compute_features(scene, lattice_cfg, feature_cfg)
        out.append((f, time.perf_counter() - t))
    return out


# ---- weights <-> tensors ---------------------------------------------------------------------

def make_weights(theta_e: Any, theta_o: Any, theta_sc: Any, requires_grad: bool = False
                 ) -> game.Weights:
    def t(v: Any) -> torch.Tensor:
        return torch.tensor(np.asarray(v, dtype=np.float64), dtype=torch.float64,
                            requires_grad=requires_grad)
    return game.Weights(theta_e=t(theta_e), theta_o=t(theta_o), theta_sc=t(theta_sc))


def weights_numpy(w: game.Weights, effective: bool = True) -> tuple[np.ndarray, ...]:
    """(theta_e, theta_o, theta_sc) as float64 arrays; effective=True applies the fixed weights."""
    with torch.no_grad():
        te, to = game.effective_weights(w) if effective else (w.theta_e, w.theta_o)
        return tuple(np.array(v.detach().cpu().numpy(), dtype=np.float64)
                     for v in (te, to, w.theta_sc))


# ---- likelihoods ------------------------------------------------------------------------------

def obj_log_probs(result: Any) -> torch.Tensor:
    """(nE, nO) log P(zeta_O | zeta_E) of a GameResult (the object demo likelihood)."""
    return result.log_p_obj_given_ego


def scene_loglik(result: Any, s: CalibScene) -> tuple[torch.Tensor, torch.Tensor]:
    """(L_E, L_O) of one scene: log P(human ego cand.), log P(human obj cand. | human ego)."""
    return result.log_p_ego[s.human_ego], obj_log_probs(result)[s.human_ego, s.human_obj]


@dataclass
class SceneBatch:
    """Scenes stacked by lattice size for one batched call of game.play per size.

    groups: (stacked SceneTensors, scene positions in the input order, human ego, human object);
    with a chunk size, a lattice size's scenes are cut into groups of at most that many (the
    graph of one group at a time: calib.mirl's chunked gradient). weights: per group the
    scenes' weights (S_g,), None where every weight is 1; total: the weights' sum (= n when all
    are 1), the denominator of the weighted means.
    """

    groups: list[tuple[Any, torch.Tensor, torch.Tensor, torch.Tensor]]
    n: int
    weights: list[torch.Tensor | None] = field(default_factory=list)
    total: float = 0.0
    obj_weights: list[torch.Tensor | None] = field(default_factory=list)

    def weight(self, g: int) -> torch.Tensor | None:
        return self.weights[g] if self.weights else None

    def obj_weight(self, g: int) -> torch.Tensor | None:
        """Group g's weights of L_O (weight x obj_weight), None where every one is 1."""
        return self.obj_weights[g] if self.obj_weights else self.weight(g)


_BATCHES: dict[tuple[Any, ...], tuple[SceneBatch, list[Any]]] = {}
_BATCH_CACHE_SIZE = 6


def scene_batch(scenes: Sequence[CalibScene], feature_variant: str = '',
                chunk: int | None = None) -> SceneBatch:
    """Stack `scenes` (their tensors of `feature_variant`) by lattice size (core.game), in
    groups of at most `chunk` scenes (None: one group per lattice size).

    The last few batches are cached (a pair's fits and evaluations stack the same scenes again
    and again); the key is the identity of the scenes' tensors, which the cache keeps alive.
    """
    if chunk is not None and (isinstance(chunk, bool) or not isinstance(chunk, int)
                              or chunk < 1):
        raise CalibrationError(f'the chunk size must be an integer >= 1, got {chunk!r}.')
    tens = [s.tensors_for(feature_variant) for s in scenes]
    key = (tuple(id(t) for t in tens), tuple((s.human_ego, s.human_obj, s.weight, s.obj_weight)
                                             for s in scenes), chunk)
    hit = _BATCHES.get(key)
    if hit is not None:
        return hit[0]
    batch = _stack(scenes, tens, chunk)
    if len(_BATCHES) >= _BATCH_CACHE_SIZE:
        _BATCHES.pop(next(iter(_BATCHES)))
    _BATCHES[key] = (batch, tens)
    return batch


def clear_batch_cache() -> None:
    """Forget the cached batches (each holds a stacked copy of its scenes' tensors): a caller
    that moves on to other scenes frees their memory."""
    _BATCHES.clear()


def _stack(scenes: Sequence[CalibScene], tens: list[Any], chunk: int | None) -> SceneBatch:
    groups, weights, obj_weights = [], [], []
    for shape_idx in game.group_by_shape(tens):
        step = len(shape_idx) if chunk is None else chunk
        for a in range(0, len(shape_idx), step):
            idx = shape_idx[a:a + step]
            groups.append((game.stack_tensors([tens[i] for i in idx]), torch.tensor(idx),
                           torch.tensor([scenes[i].human_ego for i in idx]),
                           torch.tensor([scenes[i].human_obj for i in idx])))
            w = [float(scenes[i].weight) for i in idx]
            weights.append(None if all(v == 1.0 for v in w)
                           else torch.tensor(w, dtype=torch.float64))
            wo = [float(scenes[i].weight) * float(scenes[i].obj_weight) for i in idx]
            obj_weights.append(None if all(v == 1.0 for v in wo)
                               else torch.tensor(wo, dtype=torch.float64))
    total = float(sum(float(s.weight) for s in scenes))
    if not all(math.isfinite(float(s.weight)) and float(s.weight) > 0
               and math.isfinite(float(s.obj_weight)) and float(s.obj_weight) >= 0
               for s in scenes):
        raise CalibrationError('scene weights must be finite and > 0 (L_O factors >= 0).')
    return SceneBatch(groups, len(scenes), weights, total, obj_weights)


def _wsum(values: torch.Tensor, w: torch.Tensor | None) -> torch.Tensor:
    """sum_s w_s values_s (the plain sum where every weight is 1)."""
    return values.sum() if w is None else (values * w).sum()


def batch_loglik(batch: SceneBatch, w: game.Weights, cfg: Any
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """Weighted mean (L_E, L_O) over the batch's scenes (the plain mean when every scene's
    weight is 1): one game.play per group."""
    le = lo = torch.zeros((), dtype=torch.float64)
    for g, (tens, _, he, ho) in enumerate(batch.groups):
        r = game.play(tens, w, cfg)
        k = torch.arange(len(he))
        le = le + _wsum(r.log_p_ego[k, he], batch.weight(g))
        lo = lo + _wsum(r.log_p_obj_given_ego[k, he, ho], batch.obj_weight(g))
    return le / batch.total, lo / batch.total


def batch_utilities(batch: SceneBatch, w: game.Weights, cfg: Any
                    ) -> tuple[list[torch.Tensor], torch.Tensor]:
    """Per group the utilities F (S_g, E, 4) at w (no gradient), and the weighted mean L_O
    over the batch."""
    out, lo = [], torch.zeros((), dtype=torch.float64)
    with torch.no_grad():
        for g, (tens, _, he, ho) in enumerate(batch.groups):
            r = game.play(tens, w, cfg)
            out.append(r.F.detach())
            lo = lo + _wsum(r.log_p_obj_given_ego[torch.arange(len(he)), he, ho],
                            batch.obj_weight(g))
    return out, lo / batch.total


# ---- the train scenes in shares: the loss and its gradient summed share by share --------------

WeightArrays = dict[str, np.ndarray]     # 'theta_e' (9,), 'theta_o' (9,), 'theta_sc' (4,)
W_NAMES = ('theta_e', 'theta_o', 'theta_sc')


class Shard:
    """One share of a fit's train scenes, stacked by lattice size in groups of at most `chunk`
    scenes: the unnormalised weighted sums of L_E and L_O over its scenes and their gradients
    with respect to the full weight vectors, one group's graph at a time (the memory holds one
    group's graph, not the share's).

    A share lives where its scenes are: in this process (Shards.local) or on a Dask worker
    (calib.shards), where it also keeps its pairs' other scenes for the evaluation after the
    fit (`scenes`).
    """

    def __init__(self, train: Sequence[CalibScene], feature_variant: str = '',
                 chunk: int | None = None, scenes: Sequence[CalibScene] = ()) -> None:
        self.train = list(train)
        self.scenes = list(scenes)
        self.feature_variant = feature_variant
        self.batch = scene_batch(self.train, feature_variant, chunk) if self.train else None
        self.n = len(self.train)
        self.total = self.batch.total if self.batch is not None else 0.0

    def sums(self, wd: WeightArrays, cfg: Any, grad: bool = True
             ) -> tuple[float, float, WeightArrays | None]:
        """(sum_s w_s L_E(s), sum_s w_s o_s L_O(s), their gradient w.r.t. wd or None)."""
        zero = {k: np.zeros(len(v)) for k, v in wd.items()}
        if self.batch is None:
            return 0.0, 0.0, zero if grad else None
        wt = {k: torch.tensor(np.asarray(v, np.float64), dtype=torch.float64,
                              requires_grad=grad) for k, v in wd.items()}
        le = lo = 0.0
        g = {k: torch.zeros(len(v), dtype=torch.float64) for k, v in wd.items()}
        with torch.set_grad_enabled(grad):
            for gi, (tens, _, he, ho) in enumerate(self.batch.groups):
                r = game.play(tens, game.Weights(**wt), cfg)
                k = torch.arange(len(he))
                le_g = _wsum(r.log_p_ego[k, he], self.batch.weight(gi))
                lo_g = _wsum(r.log_p_obj_given_ego[k, he, ho], self.batch.obj_weight(gi))
                if grad:
                    gs = torch.autograd.grad(le_g + lo_g, [wt[n] for n in W_NAMES],
                                             allow_unused=True)
                    for n, gn in zip(W_NAMES, gs, strict=True):
                        if gn is not None:
                            g[n] = g[n] + gn
                le, lo = le + float(le_g.detach()), lo + float(lo_g.detach())
        return le, lo, ({k: v.numpy() for k, v in g.items()} if grad else None)

    def fixed(self, wd: WeightArrays, cfg: Any) -> FixedShard:
        """The share at fixed theta_E, theta_O (C-MIRL's theta_sc stage): each group's
        utilities F at wd, computed once; raises CalibrationError for a scene whose F is not
        finite."""
        if self.batch is None:
            return FixedShard([], [], [], 0.0)
        w = make_weights(wd['theta_e'], wd['theta_o'], wd['theta_sc'])
        utilities, lo = [], 0.0
        with torch.no_grad():
            for g, (tens, _, he, ho) in enumerate(self.batch.groups):
                r = game.play(tens, w, cfg)
                utilities.append(r.F.detach())
                lo += float(_wsum(r.log_p_obj_given_ego[torch.arange(len(he)), he, ho],
                                  self.batch.obj_weight(g)))
        for (_, idx, _, _), u in zip(self.batch.groups, utilities, strict=True):
            bad = ~torch.isfinite(u).reshape(len(idx), -1).all(1)
            if bool(bad.any()):
                s = self.train[int(idx[int(torch.nonzero(bad)[0])])]
                raise CalibrationError(f'C-MIRL: non-finite utilities F in train scene '
                                       f'{s.pair_id}:{s.index}; check its features.')
        return FixedShard(utilities, [he for _, _, he, _ in self.batch.groups],
                          [self.batch.weight(g) for g in range(len(self.batch.groups))], lo)


@dataclass
class FixedShard:
    """A share's utilities F at fixed theta_E, theta_O (Shard.fixed): its sum of w_s L_E(s) is
    a function of theta_sc alone (eq:probs-e, game.ego_log_probs); lo_sum: its fixed L_O sum."""

    utilities: list[torch.Tensor]
    human_ego: list[torch.Tensor]
    weights: list[torch.Tensor | None]
    lo_sum: float

    def sums(self, wd: WeightArrays, cfg: Any = None, grad: bool = True
             ) -> tuple[float, float, WeightArrays | None]:
        """As Shard.sums, differentiable in theta_sc only (the other gradients are 0)."""
        sc = torch.tensor(np.asarray(wd['theta_sc'], np.float64), dtype=torch.float64,
                          requires_grad=grad)
        le = 0.0
        g_sc = torch.zeros(len(sc), dtype=torch.float64)
        with torch.set_grad_enabled(grad):
            for u, he, wt in zip(self.utilities, self.human_ego, self.weights, strict=True):
                le_g = _wsum(game.ego_log_probs(u, sc)[torch.arange(len(he)), he], wt)
                if grad:
                    (gg,) = torch.autograd.grad(le_g, sc)
                    g_sc = g_sc + gg
                le += float(le_g.detach())
        if not grad:
            return le, self.lo_sum, None
        return le, self.lo_sum, {'theta_e': np.zeros(9), 'theta_o': np.zeros(9),
                                 'theta_sc': g_sc.numpy()}


class Shards:
    """A fit's train scenes in one or more shares (Shard): the weighted means of L_E and L_O and
    their gradients are the shares' sums added in a fixed order and divided by the total
    weight, so one share in this process (chunked) and many on a cluster give the same J
    and gradient up to the order of the additions.

    call(method, args) -> each share's result of `method(*args)`, in the shares' order;
    derive(method, args) -> the Shards of those results kept where the shares are (None: made
    here from `call`'s results). Local (Shards.local) or on Dask workers (calib.shards).
    """

    def __init__(self, call: Callable[[str, tuple[Any, ...]], list[Any]], n: int,
                 total: float,
                 derive: Callable[[str, tuple[Any, ...]], Shards] | None = None) -> None:
        self.call, self.n, self.total, self.derive = call, n, total, derive

    @classmethod
    def local(cls, train: Sequence[CalibScene], feature_variant: str = '',
              chunk: int | None = None) -> Shards:
        return cls.of([Shard(train, feature_variant, chunk)])

    @classmethod
    def of(cls, shares: Sequence[Shard | FixedShard], n: int | None = None,
           total: float | None = None) -> Shards:
        """Shares held in this process."""
        items = list(shares)

        def call(method: str, args: tuple[Any, ...]) -> list[Any]:
            return [getattr(s, method)(*args) for s in items]
        return cls(call, sum(getattr(s, 'n', 0) for s in items) if n is None else n,
                   sum(getattr(s, 'total', 0.0) for s in items) if total is None else total)

    def loglik(self, wd: WeightArrays, cfg: Any, grad: bool = True
               ) -> tuple[float, float, WeightArrays | None]:
        """(weighted mean L_E, weighted mean L_O, their gradient w.r.t. wd or None)."""
        le = lo = 0.0
        g = {k: np.zeros(len(v)) for k, v in wd.items()} if grad else None
        for le_s, lo_s, g_s in self.call('sums', (wd, cfg, grad)):
            le, lo = le + le_s, lo + lo_s
            if g is not None:
                for k in g:
                    g[k] = g[k] + g_s[k]
        if g is not None:
            g = {k: v / self.total for k, v in g.items()}
        return le / self.total, lo / self.total, g

    def fixed(self, wd: WeightArrays, cfg: Any) -> Shards:
        """The shares at fixed theta_E, theta_O (Shard.fixed), for the theta_sc stage."""
        if self.derive is not None:
            return self.derive('fixed', (wd, cfg))
        return Shards.of(self.call('fixed', (wd, cfg)), self.n, self.total)


@dataclass
class StageLog:
    """Record of one calibration stage, with its optimality test (module docstring)."""

    stage: str
    objective: list[float] = field(default_factory=list)    # J per iteration (incl. start)
    ll_ego: list[float] = field(default_factory=list)       # mean L_E per iteration
    ll_obj: list[float] = field(default_factory=list)       # mean L_O per iteration
    best_iteration: int = 0
    iterations: int = 0
    stopped: str = ''            # converged | max_iterations | no progress: .. | (Adam) tolerance
    seconds: float = 0.0
    n_scenes: int = 0
    optimizer: str = 'lbfgs'
    evaluations: int = 0          # objective + gradient evaluations (batched game calls)
    grad_norm: float = math.nan   # ||projected gradient of J||_inf at the result
    rel_change: float = math.nan  # |J_k - J_{k-1}| / max(|J_k|, 1) of the last iteration
    converged: bool = False       # grad_norm <= gtol and rel_change <= rel_tol
    gtol: float = math.nan
    rel_tol: float = math.nan

    def summary(self, every: int = 10) -> dict[str, Any]:
        """Compact mapping for the weights file: start/best/end and every `every`-th value."""
        idx = sorted(set(range(0, len(self.objective), max(1, every)))
                     | {len(self.objective) - 1, self.best_iteration})
        return {
            'stage': self.stage, 'optimizer': self.optimizer, 'iterations': self.iterations,
            'evaluations': self.evaluations, 'stopped': self.stopped,
            'converged': bool(self.converged), 'grad_norm': _r(self.grad_norm),
            'rel_change': _r(self.rel_change), 'gtol': self.gtol, 'rel_tol': self.rel_tol,
            'best_iteration': self.best_iteration, 'seconds': round(self.seconds, 4),
            'train_scenes': self.n_scenes,
            'll_start': _r(self.ll_ego[0] + self.ll_obj[0]),
            'll_best': _r(self.ll_ego[self.best_iteration] + self.ll_obj[self.best_iteration]),
            'trace': {'iteration': idx, 'objective': [_r(self.objective[i]) for i in idx],
                      'll_ego': [_r(self.ll_ego[i]) for i in idx],
                      'll_obj': [_r(self.ll_obj[i]) for i in idx]},
        }


def _r(x: float) -> float:
    return float(f'{x:.10g}')


def _check_finite(values: dict[str, torch.Tensor | None], what: str, stage: str, it: int) -> None:
    for k, v in values.items():
        if v is not None and not bool(torch.isfinite(v).all()):
            raise CalibrationError(f'{stage}: non-finite {what} of {k} at iteration {it} '
                                   f'({v.detach().numpy().round(4).tolist()}); the game produced '
                                   "NaN/inf (check the scenes' features and scales, or lower "
                                   'the learning rate).')


# ---- parameter vector <-> weights (the bounds of the model) -----------------------------------

@dataclass(frozen=True)
class ParamSpace:
    """Free variables x of a stage and their exact bounds (module docstring).

    names: which of theta_e / theta_o / theta_sc are free; the collision weights are not in x,
    thwf_risk and social_impact (both agents) have upper bound RISK_WEIGHT_CAP. held: entries of
    those vectors that are not in x either (kept at their value in `fixed` of `unpack`).
    """

    names: tuple[str, ...]
    held: frozenset[tuple[str, int]] = frozenset()   # (name, slot) kept at its start value

    def slots(self, name: str) -> list[int]:
        if name == 'theta_sc':
            return [i for i in range(len(game.SC_NAMES)) if (name, i) not in self.held]
        return [i for i in range(len(FEATURE_NAMES))
                if i != I_COLLISION and (name, i) not in self.held]

    def upper(self) -> np.ndarray:
        ub = []
        for n in self.names:
            for i in self.slots(n):
                capped = n != 'theta_sc' and i in (I_THWF, I_SOCIAL)
                ub.append(game.RISK_WEIGHT_CAP if capped else np.inf)
        return np.asarray(ub, dtype=np.float64)

    def pack(self, vals: dict[str, np.ndarray]) -> np.ndarray:
        x = np.concatenate([np.asarray(vals[n], np.float64)[self.slots(n)] for n in self.names])
        return np.minimum(x, self.upper())      # a start outside the bounds is projected

    def unpack(self, x: torch.Tensor, fixed: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        """Full weight vectors from x (differentiable); non-free entries from `fixed`."""
        out, k = {}, 0
        for n in ('theta_e', 'theta_o', 'theta_sc'):
            base = torch.tensor(np.asarray(fixed[n], np.float64), dtype=torch.float64)
            if n in self.names:
                sl = self.slots(n)
                base = base.index_put((torch.tensor(sl),), x[k:k + len(sl)])
                k += len(sl)
            out[n] = base
        return out


LogLik = Callable[[WeightArrays], tuple[float, float, WeightArrays | None]]


def _lbfgs_stage(space: ParamSpace, start: dict[str, np.ndarray], loglik: LogLik,
                 anchor: dict[str, np.ndarray], ccfg: CalibConfig, max_iter: int, stage: str,
                 n_scenes: int) -> tuple[dict[str, np.ndarray], StageLog]:
    """Minimise -J by L-BFGS-B to the optimality test (module docstring).

    loglik(full weight vectors) -> (mean L_E, mean L_O, their gradient w.r.t. the full
    vectors): Shards.loglik, summed share by share and group by group (the memory holds one
    group's graph at a time). The gradient of -J w.r.t. the free variables x follows by the
    chain rule through ParamSpace.unpack and the L2 term.
    Returns the weights at the result (full vectors, numpy) and the stage's record.
    """
    from scipy.optimize import minimize
    rec = StageLog(stage=stage, n_scenes=n_scenes, optimizer='lbfgs', gtol=ccfg.gtol,
                   rel_tol=ccfg.rel_tol)
    x0 = space.pack(start)
    ub = space.upper()
    anc = torch.tensor(np.concatenate([np.asarray(anchor[n], np.float64)[space.slots(n)]
                                       for n in space.names]))
    evals: dict[bytes, tuple[float, float, float, np.ndarray]] = {}
    t_start = time.perf_counter()

    def value_grad(xt: torch.Tensor) -> tuple[float, float, float, torch.Tensor]:
        """(J, mean L_E, mean L_O, gradient of -J w.r.t. x) at xt."""
        pen = 0.5 * ccfg.l2 * ((xt - anc) ** 2).sum()
        wd = space.unpack(xt, start)
        le, lo, g_w = loglik({k: v.detach().numpy() for k, v in wd.items()})
        j = le + lo - float(pen.detach())
        if not math.isfinite(j) or g_w is None:
            return j, le, lo, torch.zeros_like(xt)
        outs = [wd[n] for n in space.names] + [pen]
        seeds = [torch.as_tensor(-g_w[n], dtype=torch.float64) for n in space.names]
        one = torch.ones((), dtype=torch.float64)
        (g,) = torch.autograd.grad(outs, xt, grad_outputs=seeds + [one])
        return j, le, lo, g

    def fg(x: np.ndarray) -> tuple[float, np.ndarray]:
        xt = torch.tensor(x, dtype=torch.float64, requires_grad=True)
        j, le, lo, g = value_grad(xt)
        jv = float(j)
        if not math.isfinite(jv):
            raise CalibrationError(f'{stage}: the objective is {jv} at evaluation '
                                   f'{rec.evaluations}; the game produced NaN/inf (check the '
                                   "scenes' features and scales).")
        _check_finite({'x': g}, 'gradient', stage, rec.iterations)
        rec.evaluations += 1
        gn = g.numpy().copy()
        evals[x.tobytes()] = (jv, float(le), float(lo), gn)
        return -jv, gn

    def note(x: np.ndarray) -> None:
        if x.tobytes() not in evals:       # not evaluated at exactly this point: evaluate
            fg(x)
        jv, le, lo, _ = evals[x.tobytes()]
        rec.objective.append(jv)
        rec.ll_ego.append(le)
        rec.ll_obj.append(lo)

    def test(x: np.ndarray) -> tuple[float, float]:
        """(||projected gradient of J||_inf, last relative change of J) at iterate x."""
        g = evals[x.tobytes()][3]           # gradient of -J at x
        # a component at its upper bound whose descent direction points outwards (g < 0: -J
        # falls when x grows) is not a violation of optimality
        pg = np.where((x >= ub) & (g < 0), 0.0, g)
        o = rec.objective
        rel = abs(o[-1] - o[-2]) / max(abs(o[-1]), 1.0) if len(o) > 1 else math.inf
        return (float(np.max(np.abs(pg))) if pg.size else 0.0), rel

    def callback(xk: np.ndarray) -> None:
        x = np.asarray(xk, dtype=np.float64)
        note(x)
        gn, rel = test(x)
        if gn <= ccfg.gtol and rel <= ccfg.rel_tol:
            raise StopIteration             # the optimality test holds: stop here (scipy)

    note(x0)
    bounds = [(None, None if not np.isfinite(u) else float(u)) for u in ub]
    # scipy's own tests are switched off (0): the stage stops when OUR test holds (callback),
    # at the cap, or when the line search can make no further progress
    res = minimize(fg, x0, jac=True, method='L-BFGS-B', bounds=bounds, callback=callback,
                   options={'maxiter': max(1, max_iter), 'gtol': 0.0, 'ftol': 0.0,
                            'maxcor': 20, 'maxls': 40})
    x = np.minimum(np.asarray(res.x, dtype=np.float64), ub)
    if x.tobytes() not in evals:
        fg(x)
    jv, le, lo, _ = evals[x.tobytes()]
    if not rec.objective or rec.objective[-1] != jv:
        rec.objective.append(jv)
        rec.ll_ego.append(le)
        rec.ll_obj.append(lo)
    o = rec.objective
    rec.iterations = len(o) - 1
    rec.grad_norm, rec.rel_change = test(x)
    if len(o) == 1:
        rec.rel_change = 0.0
    rec.converged = bool(rec.grad_norm <= ccfg.gtol and rec.rel_change <= ccfg.rel_tol)
    rec.best_iteration = len(o) - 1          # the result (L-BFGS-B never goes down in J)
    if rec.converged:
        rec.stopped = 'converged'
    elif rec.iterations >= max_iter:
        rec.stopped = 'max_iterations'
    else:
        rec.stopped = 'no progress: ' + str(res.message)
    rec.seconds = time.perf_counter() - t_start
    w = space.unpack(torch.tensor(x), start)
    return {k: v.detach().numpy().copy() for k, v in w.items()}, rec


def _adam_loop(params: dict[str, torch.Tensor], closure: Callable[[], tuple[torch.Tensor, ...]],
               anchor: dict[str, torch.Tensor], ccfg: CalibConfig, iterations: int,
               stage: str, n_scenes: int) -> tuple[dict[str, torch.Tensor], StageLog]:
    """Adam on -J = -(mean L_E + mean L_O) + l2/2 ||theta - anchor||^2; keeps the best iterate.

    closure() -> (mean L_E, mean L_O) as differentiable scalars of `params`. Converged when the
    relative change stayed below rel_tol for `patience` steps (no gradient test: Adam's own).
    """
    opt = torch.optim.Adam(list(params.values()), lr=ccfg.lr)
    rec = StageLog(stage=stage, n_scenes=n_scenes, optimizer='adam', gtol=math.nan,
                   rel_tol=ccfg.rel_tol)
    best = {k: v.detach().clone() for k, v in params.items()}
    best_j = -math.inf
    calm = 0
    t_start = time.perf_counter()
    for it in range(iterations + 1):
        opt.zero_grad(set_to_none=True)
        ll_e, ll_o = closure()
        rec.evaluations += 1
        pen = sum(((params[k] - anchor[k]) ** 2).sum() for k in params)
        j = ll_e + ll_o - 0.5 * ccfg.l2 * pen
        jv = float(j.detach())
        if not math.isfinite(jv):
            raise CalibrationError(f'{stage}: the objective is {jv} at iteration {it}; the game '
                                   'produced NaN/inf (check the features and scales, or lower '
                                   'the learning rate).')
        rec.objective.append(jv)
        rec.ll_ego.append(float(ll_e.detach()))
        rec.ll_obj.append(float(ll_o.detach()))
        if jv > best_j:
            best_j, rec.best_iteration = jv, it
            best = {k: v.detach().clone() for k, v in params.items()}
        (-j).backward()
        _check_finite({k: v.grad for k, v in params.items()}, 'gradient', stage, it)
        rec.grad_norm = float(max(float(v.grad.abs().max()) for v in params.values()
                                  if v.grad is not None))
        if it > 0:
            prev = rec.objective[-2]
            rec.rel_change = abs(jv - prev) / max(abs(prev), 1.0)
            calm = calm + 1 if abs(jv - prev) <= ccfg.rel_tol * max(abs(prev), 1e-12) else 0
            if calm >= ccfg.patience:
                rec.stopped = 'tolerance'
                rec.converged = True
                break
        if it == iterations:
            rec.stopped = 'max_iterations'
            break
        opt.step()
        rec.iterations = it + 1
    rec.seconds = time.perf_counter() - t_start
    return best, rec


# ---- the two stages ---------------------------------------------------------------------------

def _usable_train(train: Sequence[CalibScene] | Shards, ccfg: CalibConfig, what: str) -> None:
    n = train.n if isinstance(train, Shards) else len(train)
    if n < max(1, ccfg.min_train_scenes):
        raise CalibrationError(f'{what}: {n} usable train scene(s), need at least '
                               f'{max(1, ccfg.min_train_scenes)}; the pair is too short for '
                               'calibration (convert a longer window or pool pairs).')


@dataclass
class FitResult:
    theta_e: np.ndarray
    theta_o: np.ndarray
    theta_sc: np.ndarray
    logs: list[StageLog]
    train_ll: float                 # mean L_E + L_O over the train scenes at the result
    start_ll: float                 # the same at the stage's start

    @property
    def converged(self) -> bool:
        """Every stage of the fit met its optimality test."""
        return all(lg.converged for lg in self.logs)


def _shards(train: Sequence[CalibScene] | Shards, feature_variant: str, ccfg: CalibConfig,
            what: str) -> Shards:
    """The train scenes as Shards (one local share, groups of at most ccfg.chunk scenes)."""
    if isinstance(train, Shards):
        if ccfg.optimizer != 'lbfgs':
            raise CalibrationError(f'{what}: scenes in shares (a cluster) need optimizer lbfgs.')
        return train
    return Shards.local(train, feature_variant, ccfg.chunk or None)


def fit_mirl(train: Sequence[CalibScene] | Shards, init: tuple[Any, Any], cfg: Any,
             ccfg: CalibConfig, feature_variant: str = '', held: Sequence[str] = ()
             ) -> FitResult:
    """MIRL: fit theta_E, theta_O with theta_sc = [1, 0, 0, 0] (module docstring).

    train: the train scenes, or Shards of them (e.g. held by the workers of a cluster: the
    shares' feature variant is theirs). held: weights that are not fitted, named
    'theta_e.<feature>' / 'theta_o.<feature>': they keep their `init` value (not scaled by
    init_scale) while the others start at init_scale * init. For weights the demonstrations do
    not identify (parameter recovery, test_calib_recovery_mirl.py); L-BFGS-B only.
    """
    _usable_train(train, ccfg, 'MIRL')
    cfg_m = mirl_game_config(cfg)
    hold = _held_slots(held)
    if hold and ccfg.optimizer != 'lbfgs':
        raise CalibrationError('MIRL: held weights need optimizer lbfgs.')
    te0 = np.asarray(init[0], float) * ccfg.init_scale
    to0 = np.asarray(init[1], float) * ccfg.init_scale
    for n, i in hold:
        (te0 if n == 'theta_e' else to0)[i] = float(init[0 if n == 'theta_e' else 1][i])
    sc = np.asarray(SC_MIRL, dtype=np.float64)
    if ccfg.optimizer == 'lbfgs':
        space = ParamSpace(('theta_e', 'theta_o'), hold)
        start = {'theta_e': te0, 'theta_o': to0, 'theta_sc': sc}

        zero = {'theta_e': np.zeros(9), 'theta_o': np.zeros(9), 'theta_sc': sc}
        shards = _shards(train, feature_variant, ccfg, 'MIRL')
        wd, rec = _lbfgs_stage(space, start, lambda w_: shards.loglik(w_, cfg_m), zero, ccfg,
                               ccfg.iterations, 'mirl', shards.n)
        wb = game.Weights(theta_e=torch.tensor(wd['theta_e']), theta_o=torch.tensor(wd['theta_o']),
                       theta_sc=torch.tensor(sc))
    else:
        assert not isinstance(train, Shards)
        batch = scene_batch(train, feature_variant)
        w = make_weights(te0, to0, SC_MIRL, requires_grad=True)
        w.theta_sc.requires_grad_(False)
        params = {'theta_e': w.theta_e, 'theta_o': w.theta_o}
        anchor = {k: torch.zeros_like(v) for k, v in params.items()}

        def closure() -> tuple[torch.Tensor, torch.Tensor]:
            return batch_loglik(batch, game.Weights(theta_e=params['theta_e'],
                                                 theta_o=params['theta_o'],
                                                 theta_sc=w.theta_sc), cfg_m)
        best, rec = _adam_loop(params, closure, anchor, ccfg, ccfg.iterations, 'mirl',
                               len(train))
        wb = game.Weights(theta_e=best['theta_e'], theta_o=best['theta_o'], theta_sc=w.theta_sc)
    te, to, tsc = weights_numpy(wb)
    i = rec.best_iteration
    return FitResult(te, to, tsc, [rec], rec.ll_ego[i] + rec.ll_obj[i],
                     rec.ll_ego[0] + rec.ll_obj[0])


def _held_slots(held: Sequence[str]) -> frozenset[tuple[str, int]]:
    """{(vector, slot)} of weight names 'theta_e.<feature>' / 'theta_o.<feature>'."""
    out = set()
    for h in held:
        vec, _, feat = str(h).partition('.')
        if vec not in ('theta_e', 'theta_o') or feat not in FEATURE_NAMES \
                or FEATURE_NAMES.index(feat) == I_COLLISION:
            raise CalibrationError(f'held weight {h!r}: expected theta_e.<feature> or '
                                   f'theta_o.<feature>, feature one of {FEATURE_NAMES} except '
                                   'collision (fixed anyway).')
        out.add((vec, FEATURE_NAMES.index(feat)))
    return frozenset(out)


def mirl_game_config(cfg: Any) -> Any:
    """MIRL's game: the communication utilities and beneficence are weighted 0, so switch their
    computation off (same ego choice probabilities, less work)."""
    return dataclasses.replace(cfg, use_pride=False, use_inquiry=False, use_benef=False)


def fit_cmirl(train: Sequence[CalibScene] | Shards, mirl: FitResult, cfg: Any,
              ccfg: CalibConfig, feature_variant: str = '', check_nesting: bool = True
              ) -> FitResult:
    """C-MIRL: fit theta_sc from [1, 0, 0, 0] with MIRL's theta_E, theta_O (then optionally all).

    With theta_E, theta_O fixed, the utilities F (nE, 4) of each scene do not depend on theta_sc:
    they are computed once by game.play (batched) and the theta_sc stage differentiates only the
    level-2 choice (eq:probs-e, ego_log_probs). L_O does not depend on theta_sc either.
    train: as fit_mirl.
    """
    _usable_train(train, ccfg, 'C-MIRL')
    sc0 = np.asarray(SC_MIRL, dtype=np.float64)
    n_train = train.n if isinstance(train, Shards) else len(train)
    if ccfg.optimizer == 'lbfgs':
        shards = _shards(train, feature_variant, ccfg, 'C-MIRL')
        start = {'theta_e': np.asarray(mirl.theta_e), 'theta_o': np.asarray(mirl.theta_o),
                 'theta_sc': sc0}
        fixed = shards.fixed(start, cfg)
        wd, rec = _lbfgs_stage(ParamSpace(('theta_sc',)), start,
                               lambda w_: fixed.loglik(w_, None), {'theta_sc': sc0}, ccfg,
                               ccfg.sc_iterations, 'cmirl_sc', n_train)
        tsc = wd['theta_sc']
    else:
        assert not isinstance(train, Shards)
        batch = scene_batch(train, feature_variant)
        utilities, ll_o_fixed = batch_utilities(
            batch, make_weights(mirl.theta_e, mirl.theta_o, SC_MIRL), cfg)

        def ll_sc(theta_sc: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            le = torch.zeros((), dtype=torch.float64)
            for g, ((_, _, he, _), u) in enumerate(zip(batch.groups, utilities, strict=True)):
                le = le + _wsum(game.ego_log_probs(u, theta_sc)[torch.arange(len(he)), he],
                                batch.weight(g))
            return le / batch.total, ll_o_fixed

        theta_sc = torch.tensor(SC_MIRL, dtype=torch.float64, requires_grad=True)
        params = {'theta_sc': theta_sc}
        anchor = {'theta_sc': torch.tensor(SC_MIRL, dtype=torch.float64)}
        best, rec = _adam_loop(params, lambda: ll_sc(params['theta_sc']), anchor, ccfg,
                               ccfg.sc_iterations, 'cmirl_sc', n_train)
        tsc = best['theta_sc'].numpy().copy()
    logs = [rec]
    te, to = mirl.theta_e, mirl.theta_o
    start_ll = rec.ll_ego[0] + rec.ll_obj[0]
    end_ll = rec.ll_ego[rec.best_iteration] + rec.ll_obj[rec.best_iteration]
    if check_nesting:
        check_nests(start_ll, mirl.train_ll, end_ll, 'theta_sc stage')
    if ccfg.joint_iterations > 0:
        start_j = {'theta_e': np.asarray(te), 'theta_o': np.asarray(to),
                   'theta_sc': np.asarray(tsc)}
        if ccfg.optimizer == 'lbfgs':
            wj, rec_j = _lbfgs_stage(ParamSpace(('theta_e', 'theta_o', 'theta_sc')), start_j,
                                     lambda w_: shards.loglik(w_, cfg), start_j, ccfg,
                                     ccfg.joint_iterations, 'cmirl_joint', n_train)
            te, to, tsc = weights_numpy(game.Weights(**{k: torch.tensor(v)
                                                     for k, v in wj.items()}))
        else:
            w = make_weights(te, to, tsc, requires_grad=True)
            params_j = {'theta_e': w.theta_e, 'theta_o': w.theta_o, 'theta_sc': w.theta_sc}
            anchor_j = {k: v.detach().clone() for k, v in params_j.items()}
            def ll_joint(wd: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
                return batch_loglik(batch, game.Weights(**wd), cfg)
            best_j, rec_j = _adam_loop(params_j, lambda: ll_joint(params_j), anchor_j, ccfg,
                                       ccfg.joint_iterations, 'cmirl_joint', n_train)
            te, to, tsc = weights_numpy(game.Weights(**best_j))
        logs.append(rec_j)
        joint_end = rec_j.ll_ego[rec_j.best_iteration] + rec_j.ll_obj[rec_j.best_iteration]
        if check_nesting:
            check_nests(rec_j.ll_ego[0] + rec_j.ll_obj[0], end_ll, joint_end, 'joint stage')
        end_ll = joint_end
    return FitResult(np.asarray(te), np.asarray(to), np.asarray(tsc), logs, end_ll, start_ll)


def check_nests(start_ll: float, mirl_ll: float, end_ll: float, what: str,
                tol: float = 1e-9) -> None:
    """C-MIRL nests MIRL: its start reproduces MIRL's train log-likelihood and its end is >= it."""
    scale = max(1.0, abs(mirl_ll))
    if abs(start_ll - mirl_ll) > 1e-7 * scale:
        raise CalibrationError(f'C-MIRL {what}: at theta_sc = [1, 0, 0, 0] the train '
                               f'log-likelihood is {start_ll:.10g}, but MIRL reached '
                               f'{mirl_ll:.10g}; the two models do not nest (a bug: the game '
                               'settings of MIRL and C-MIRL differ in more than the utilities).')
    if end_ll < start_ll - tol * scale:
        raise CalibrationError(f'C-MIRL {what}: train log-likelihood fell from {start_ll:.10g} '
                               f'to {end_ll:.10g}; C-MIRL nests MIRL, so this is a bug.')


def train_loglik(scenes: Sequence[CalibScene], w: tuple[Any, Any, Any], cfg: Any,
                 feature_variant: str = '', chunk: int | None = None) -> tuple[float, float]:
    """Mean (L_E, L_O) of `scenes` at weights w (no gradients); chunk: as scene_batch (the
    fits' own batch is reused from the cache when it is the same)."""
    with torch.no_grad():
        le, lo = batch_loglik(scene_batch(scenes, feature_variant, chunk), make_weights(*w),
                              cfg)
    return float(le), float(lo)
