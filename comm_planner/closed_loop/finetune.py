"""Closed-loop fine-tuning: calibration scenes from the planner's own states (CAT-K rollouts).

Calibrated on the logged scenes only, the model meets in closed loop states the humans never
drove through (its own drift: covariate shift) and decides there late, never, or early. Closest
Among Top-K (CAT-K; Zhang et al., "Closed-loop supervised fine-tuning of tokenized traffic
models", CVPR 2025) makes labels for such states from the logs alone:

1. roll the planner out from each train pair's first frame in the pure world (object on its
   log, every other vehicle on its log, the safety gate on); at every 0.1-s step the planner
   plays the game as online (core.sim.Episode: beliefs, plan), and the step executes, among the
   K most probable candidates the gate lets through, the one whose end point at t + T is nearest
   the human's logged position at t + T (the gate's fallback stop when nothing is safe);
2. every `every`-th visited state becomes a calibration scene: the online scene of that step
   (the planner's own ego state, the object's and leaders' as the planner sees them, or the
   leaders' logged futures with leaders='logged'), labelled as the logged scenes are
   (core.features: the ego candidate nearest the human's logged position at the same absolute
   time + T, the object candidate nearest the object's);
3. the model (MIRL, then C-MIRL's theta_sc for a C-MIRL variant) is fitted again, to the
   optimality test, on the logged train scenes and the rollout scenes, a rollout scene counting
   `rollout_weight` of a logged one in the objective (calib.mirl: weighted mean log-likelihood),
   with the normalisation scales of the weights file fine-tuned (so a weight means the same
   thing before and after); R rounds, each rolling out the previous round's weights, the
   rollout scenes of every round kept (DAgger's aggregation) unless `aggregate` is off.

K = 1 is plain on-policy rollouts (DAgger-like: the executed action is the policy's own choice
but the labels come from the log); a large K keeps the rollout on the log (behaviour cloning's
states). The rollout scenes use the weights file's priors, as the logged scenes do.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from comm_planner.core.safety import EMERGENCY_STOPS
from comm_planner.core.scene import Scene
from comm_planner.errors import CalibrationError, ConfigError

log = logging.getLogger('comm_planner.finetune')

LEADER_VIEWS = ('predicted', 'logged')
LABELS = ('absolute', 'relative_x')
ROLLOUTS = ('catk', 'policy')


@dataclass(frozen=True)
class FinetuneConfig:
    """Settings of the closed-loop fine-tuning (module docstring)."""

    k: int = 3                      # CAT-K: executed = nearest the log among the top K
    rounds: int = 3                 # R rounds of rollouts + refit
    every: int = 3                  # every n-th rollout step becomes a calibration scene
    rollout_weight: float = 1.0     # a rollout scene's weight relative to a logged scene
    duration_s: float = 15.0        # rollout length [s]
    leaders: str = 'predicted'      # rollout scenes' leaders: as the planner sees them, or logged
    rollout: str = 'catk'           # executed: CAT-K's nearest-to-log of the top K ('catk'), or
    #                                 the planner's own choice by its choice rule ('policy':
    #                                 DAgger, the deployed planner's states)
    label: str = 'absolute'         # the human's position T ahead as logged ('absolute'), or its
    #                                 longitudinal motion from the rollout's x ('relative_x')
    aggregate: bool = True          # fit on every round's rollout scenes (else the last round's)
    object_labels: bool = True      # rollout scenes' object labels count (L_O; else L_E only)
    max_label_error_m: float = math.inf   # rollout scenes whose human is farther than this
    #                                       from every candidate's end point are left out [m]

    def __post_init__(self) -> None:
        for name in ('k', 'rounds', 'every'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f'closed-loop fine-tuning: {name} must be an integer >= 1, '
                                  f'got {v!r}.')
        if not (isinstance(self.rollout_weight, (int, float)) and
                math.isfinite(self.rollout_weight) and self.rollout_weight > 0):
            raise ConfigError('closed-loop fine-tuning: rollout_weight must be a finite number '
                              f'> 0, got {self.rollout_weight!r}.')
        if not (math.isfinite(self.duration_s) and 0 < self.duration_s <= 600):
            raise ConfigError('closed-loop fine-tuning: duration_s must be in (0, 600] s, got '
                              f'{self.duration_s!r}.')
        if not (self.max_label_error_m > 0):
            raise ConfigError('closed-loop fine-tuning: max_label_error_m must be > 0, got '
                              f'{self.max_label_error_m!r}.')
        if self.rollout not in ROLLOUTS:
            raise ConfigError(f'closed-loop fine-tuning: rollout must be one of {ROLLOUTS}, got '
                              f'{self.rollout!r}.')
        if self.label not in LABELS:
            raise ConfigError(f'closed-loop fine-tuning: label must be one of {LABELS}, got '
                              f'{self.label!r}.')
        if self.leaders not in LEADER_VIEWS:
            raise ConfigError(f'closed-loop fine-tuning: leaders must be one of {LEADER_VIEWS}, '
                              f'got {self.leaders!r}.')


@dataclass
class Rollout:
    """One CAT-K rollout of a pair: its calibration scenes and what the drive did."""

    pair_id: str
    scenes: list[Scene]
    steps: int
    fallback_steps: int
    off_policy_steps: int           # steps whose executed candidate was not the rule's choice
    metrics: dict[str, Any]         # core.sim.episode_metrics of the rollout
    ego_xy: np.ndarray              # (steps + 1, 2) the rollout's ego positions [m]


def catk_choice(order: np.ndarray, end_xy: np.ndarray, target_xy: np.ndarray | None,
                k: int) -> int:
    """CAT-K: among the first k candidates of `order` (most probable first), the one whose end
    point (end_xy (E, 2)) is nearest target_xy; the first of `order` without a target."""
    top = np.asarray(order[:k], dtype=np.int64)
    if target_xy is None or len(top) == 1:
        return int(top[0])
    d = np.hypot(end_xy[top, 0] - target_xy[0], end_xy[top, 1] - target_xy[1])
    return int(top[int(np.argmin(d))])


def catk_rollout(bag: str, weights: str, cfg: FinetuneConfig, core_config: str = '') -> Rollout:
    """Roll the planner of `weights` out on pair bag `bag` (module docstring, steps 1-2)."""
    import torch

    from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
    from comm_planner.core.sim import Episode, SimConfig, episode_metrics
    from comm_planner.io.scenes import leader_track, load_pair
    torch.set_num_threads(1)
    model, _ = load_sim_model(weights or None, core_config or None)
    pair = load_pair(bag)
    inp = load_episode_input(bag)
    k0 = int(np.searchsorted(pair.frames, inp.frame0))
    n_t = model.lattice.n_t
    ego_r, obj_r = pair.roles['ego'], pair.roles['object']
    n_frames = len(pair.frames)
    ep = Episode(inp, model, SimConfig(object_model='log', duration_s=cfg.duration_s))
    scenes: list[Scene] = []
    fallback_steps = off_policy = 0
    try:
        while not ep.done:
            ep.update_beliefs()
            plan, result = ep.plan()
            prep = ep.prepared
            assert prep is not None
            j = k0 + ep.k                       # the pair's sample of this step
            sl = slice(j, j + n_t)
            labelled = (j + n_t <= n_frames and bool(ego_r.valid[sl].all())
                        and bool(obj_r.valid[sl].all())
                        and int(pair.frames[j + n_t - 1] - pair.frames[j]) == n_t - 1)
            ego_fut = (np.stack([ego_r.values['x_m'][sl], ego_r.values['y_m'][sl]], axis=1)
                       if labelled else None)
            if ego_fut is not None and cfg.label == 'relative_x':
                # the human's lateral positions as logged, its longitudinal motion from where
                # the rollout's ego is: the label asks for the human's tactics from here, not
                # for catching up with (or falling back to) the human's position along the road
                ego_fut[:, 0] += float(ep.current.ego[0]) - float(ego_fut[0, 0])
            g = plan.gate
            fallback = '' if g is None else g.fallback
            if fallback in EMERGENCY_STOPS or cfg.rollout == 'policy':
                chosen = plan.chosen
                fallback_steps += int(fallback in EMERGENCY_STOPS)
            else:
                q = plan.probs if g is None else g.probs
                order = np.argsort(-q, kind='stable')
                order = order[q[order] > 0]
                ego_c = prep.features.ego
                end_xy = np.stack([ego_c.x_m[:, -1], ego_c.y_m[:, -1]], axis=1)
                chosen = catk_choice(order, end_xy, None if ego_fut is None else ego_fut[-1],
                                     cfg.k)
                off_policy += int(chosen != plan.chosen)
            if labelled and ep.k % cfg.every == 0:
                scene = prep.scene
                if cfg.leaders == 'logged':
                    scene = dataclasses.replace(
                        scene,
                        lead_target=leader_track(pair.frames, pair.roles['lead_target'], j, n_t),
                        lead_origin=leader_track(pair.frames, pair.roles['lead_origin'], j, n_t))
                scenes.append(dataclasses.replace(
                    scene, ego_future=ego_fut,
                    obj_future=np.stack([obj_r.values['x_m'][sl], obj_r.values['y_m'][sl]],
                                        axis=1)))
            ep.advance(chosen, result, fallback if fallback in EMERGENCY_STOPS else '',
                       0.0 if g is None else g.stop_decel_mps2)
        ep.update_beliefs()
    finally:
        ep.close()
    return Rollout(pair.pair_id, scenes, ep.k, fallback_steps, off_policy, episode_metrics(ep),
                   np.array([s.ego[:2] for s in ep.steps]))


def _rollout_job(bag: str, weights: str, cfg: FinetuneConfig, core_config: str) -> Rollout:
    return catk_rollout(bag, weights, cfg, core_config)


def _rollouts(bags: Sequence[str], weights: str, cfg: FinetuneConfig, core_config: str,
              workers: int) -> list[Rollout]:
    """catk_rollout of every bag (a process pool of `workers`), in the order of `bags`."""
    from comm_planner.interrupts import worker_pool
    if workers <= 1 or len(bags) <= 1:
        return [catk_rollout(b, weights, cfg, core_config) for b in bags]
    with worker_pool(min(workers, len(bags))) as pool:
        return list(pool.map(_rollout_job, bags, [weights] * len(bags), [cfg] * len(bags),
                             [core_config] * len(bags)))


@dataclass(frozen=True)
class FineTuned:
    """What `finetune` wrote."""

    path: Path
    rounds: list[dict[str, Any]]


def check_start(wf: Any, path: Path) -> None:
    """A weights file already fine-tuned is not fine-tuned again: its rollouts were made with
    weights that are not in it, and the rounds would be counted twice."""
    ft = wf.provenance.get('finetune')
    if ft:
        raise CalibrationError(
            f'{path}: already fine-tuned in closed loop ({ft.get("rounds")} round(s), K = '
            f'{ft.get("k")}, from {ft.get("start", "?")}); fine-tune the weights it started '
            'from with more --rounds instead.')


def finetune(bags_path: Path, weights: Path, out: Path, fcfg: FinetuneConfig, ccfg: Any, *,
             pairs: list[str] | None = None, core_config: Path | None = None,
             workers: int = 2, command: str = '', keep_rounds: bool = True) -> FineTuned:
    """Closed-loop fine-tuning of the weights file `weights` on the pair bags under `bags_path`
    (module docstring): R rounds of CAT-K rollouts and refits; writes `out` atomically, and
    each round's weights to `<out stem>.rounds/round<r>.yaml` (the next round's rollouts load
    them; keep_rounds False deletes them at the end)."""
    import torch

    from comm_planner.calib import evaluate as evaluation
    from comm_planner.calib import mirl
    from comm_planner.calib.variants import variant
    from comm_planner.closed_loop.inputs import load_sim_model
    from comm_planner.config import to_mapping
    from comm_planner.io.bagio import select_bags
    from comm_planner.io.weights import WeightsFile, load_weights, save_weights
    torch.set_num_threads(1)
    t_all = time.perf_counter()
    wf0 = load_weights(weights)
    check_start(wf0, weights)
    if out.resolve() == weights.resolve():
        raise CalibrationError(f'--out {out} is the weights file being fine-tuned; write the '
                               'fine-tuned weights to another file.')
    if not out.parent.is_dir():
        raise CalibrationError(f'{out.parent}: no such folder for --out; create it first.')
    if workers < 1:
        raise CalibrationError(f'--workers must be >= 1, got {workers}.')
    v = variant(wf0.model)
    model0, _ = load_sim_model(weights, core_config)   # lattice checked against the simulator
    core, cfg = model0.core, model0.core.game
    n_cand = core.lattice.n_ego
    if fcfg.k > n_cand:
        raise ConfigError(f'--k {fcfg.k}: the lattice has {n_cand} ego candidates; K must be '
                          f'<= {n_cand}.')
    bags = [str(b) for b in select_bags(bags_path, pairs)]
    scales = np.asarray(model0.scales, dtype=np.float64)
    # logged train scenes of every pair (as calibrate pools them), on the file's scales
    items: list[Any] = []
    for b in bags:
        _, its = evaluation.load_items(Path(b))
        items += [it for it in its if it[1] == 'train']
    logged = mirl.prepare(items, core.lattice, core.features, scales=scales,
                          feature_scales=cfg.feature_scales).train
    # a pair too short to be rolled out for one step with a label fails before any work
    short = [Path(b).name for b in bags if _labelled_steps(b, core.lattice.n_t) < 1]
    if short:
        raise CalibrationError(f'{", ".join(short)}: no step of a rollout has the human\'s '
                               f'logged position {core.lattice.horizon_s} s ahead; such pairs '
                               'give no rollout scene (leave them out with --pairs).')
    rounds_dir = out.parent / f'{out.stem}.rounds'
    rounds_dir.mkdir(exist_ok=True)
    fcc = dataclasses.replace(ccfg, init_scale=1.0, chunk=ccfg.chunk or 64)
    te, to, tsc = (wf0.theta_e_array, wf0.theta_o_array, wf0.theta_sc_array)
    current = str(weights)
    pool: list[Any] = []
    rounds: list[dict[str, Any]] = []
    fit = None
    for r in range(1, fcfg.rounds + 1):
        t_r = time.perf_counter()
        mirl.clear_batch_cache()        # the previous round's stacked scenes
        rolls = _rollouts(bags, current, fcfg, str(core_config or ''), workers)
        t_roll = time.perf_counter() - t_r
        scenes = [(sc, 'train') for ro in rolls for sc in ro.scenes]
        new = mirl.prepare(scenes, core.lattice, core.features, scales=scales,
                           feature_scales=cfg.feature_scales).train if scenes else []
        kept = [s for s in new if s.features.human_ego_err_m is not None
                and s.features.human_ego_err_m <= fcfg.max_label_error_m]
        far = len(new) - len(kept)
        new = kept
        for s in new:
            s.weight = float(fcfg.rollout_weight)
            s.obj_weight = 1.0 if fcfg.object_labels else 0.0
        pool = pool + new if fcfg.aggregate else new
        train = logged + pool
        fit = mirl.fit_mirl(train, (te, to), cfg, fcc, v.features)
        if v.stage == 'cmirl':
            fit = mirl.fit_cmirl(train, fit, cfg, fcc, v.features)
        te, to, tsc = fit.theta_e, fit.theta_o, fit.theta_sc
        le_l, lo_l = mirl.train_loglik(logged, (te, to, tsc), cfg, v.features, fcc.chunk)
        rec: dict[str, Any] = {
            'round': r, 'rollout_s': round(t_roll, 2), 'pairs': len(rolls),
            'rollout_scenes': len(new), 'fit_scenes': len(train),
            'dropped': len(scenes) - len(new) - far, 'label_too_far': far,
            'catk': _catk_summary(rolls),
            'fit': {'converged': fit.converged, 'train_ll': fit.train_ll,
                    'logged_ll': le_l + lo_l,
                    'stages': [lg.summary(every=10) for lg in fit.logs]},
            'seconds': round(time.perf_counter() - t_r, 2)}
        rounds.append(rec)
        log.info('round %d/%d: %d rollout scenes (%.1f s of rollouts), fit on %d scenes %s: '
                 'train log-likelihood %.4f, logged scenes %.4f; CAT-K rollouts crossed in %d '
                 'of %d pairs', r, fcfg.rounds, len(new), t_roll, len(train),
                 'converged' if fit.converged else 'NOT CONVERGED', fit.train_ll, le_l + lo_l,
                 rec['catk']['crossed'], len(rolls))
        wf_r = _weights_file(WeightsFile, wf0, (te, to, tsc), scales, weights, fcfg, rounds,
                             bags, command, to_mapping(core.lattice), time.perf_counter() - t_all)
        current = str(rounds_dir / f'round{r}.yaml')
        save_weights(wf_r, current)
    assert fit is not None
    wf = _weights_file(WeightsFile, wf0, (te, to, tsc), scales, weights, fcfg, rounds, bags,
                       command, to_mapping(core.lattice), time.perf_counter() - t_all)
    save_weights(wf, out)
    if not keep_rounds:
        for p in rounds_dir.glob('round*.yaml'):
            p.unlink()
        rounds_dir.rmdir()
    return FineTuned(out, rounds)


def _labelled_steps(bag: str, n_t: int) -> int:
    """How many 0.1-s steps of a rollout of the pair have the human's position T ahead."""
    from comm_planner.closed_loop.inputs import load_episode_input
    from comm_planner.io.scenes import load_pair
    pair = load_pair(bag)
    k0 = int(np.searchsorted(pair.frames, load_episode_input(bag).frame0))
    ok = pair.roles['ego'].valid & pair.roles['object'].valid
    return int(sum(1 for j in range(k0, len(pair.frames) - n_t + 1) if ok[j:j + n_t].all()))


def _catk_summary(rolls: Sequence[Rollout]) -> dict[str, Any]:
    m = [ro.metrics for ro in rolls]
    return {'crossed': sum(1 for x in m if x['cross_t_s'] is not None),
            'tactical_agreement': sum(1 for x in m if x['tactical_agreement']),
            'collisions': sum(1 for x in m if x['collision']),
            'off_policy_share': float(sum(ro.off_policy_steps for ro in rolls)
                                      / max(1, sum(ro.steps for ro in rolls))),
            'fallback_steps': sum(ro.fallback_steps for ro in rolls)}


def _weights_file(cls: Any, wf0: Any, w: tuple[Any, Any, Any], scales: np.ndarray,
                  start: Path, fcfg: FinetuneConfig, rounds: list[dict[str, Any]],
                  bags: Sequence[str], command: str, lattice: dict[str, Any],
                  seconds: float) -> Any:
    """The fine-tuned weights file: the start file's game, lattice, features and scales, its
    provenance with a `finetune` record (settings, start file, pairs, rounds)."""
    prov = dict(wf0.provenance)
    prov['finetune'] = {
        'method': 'catk', 'k': fcfg.k, 'rounds': len(rounds), 'every': fcfg.every,
        'rollout_weight': fcfg.rollout_weight, 'duration_s': fcfg.duration_s,
        'leaders': fcfg.leaders, 'label': fcfg.label, 'rollout': fcfg.rollout,
        'aggregate': fcfg.aggregate,
        'object_labels': fcfg.object_labels,
        'max_label_error_m': (None if math.isinf(fcfg.max_label_error_m)
                              else fcfg.max_label_error_m),
        'start': str(start),
        'pairs': sorted(Path(b).name for b in bags), 'command': command,
        'rollout_scenes': [r['rollout_scenes'] for r in rounds],
        'converged': all(r['fit']['converged'] for r in rounds)}
    log_ = {'stages': rounds[-1]['fit']['stages'], 'train_ll': rounds[-1]['fit']['train_ll'],
            'finetune_rounds': [{k: v for k, v in r.items() if k != 'fit'} |
                                {'converged': r['fit']['converged'],
                                 'train_ll': r['fit']['train_ll'],
                                 'logged_ll': r['fit']['logged_ll']} for r in rounds],
            'seconds': round(seconds, 2)}
    return cls.from_arrays(
        wf0.model, w[0], w[1], w[2], scales, game=dict(wf0.game), lattice=lattice,
        features=dict(wf0.features), provenance=prov, log=log_,
        description=f'{wf0.model} fine-tuned in closed loop (CAT-K, K = {fcfg.k}, '
                    f'{len(rounds)} round(s)) on {len(bags)} pair(s), from {start.name}.')
