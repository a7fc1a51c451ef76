"""Per-pair calibration and evaluation of every model variant (paper 5-2, 5-5 .. 5-7).

Protocol (personalised driver models, as the paper and Huang et al.): each pair is its own
calibration set. Its features are computed once per scene, the normalisation scales over all of
its scenes (features only, no labels), MIRL is fitted on its train scenes, every C-MIRL variant
starts from that MIRL solution, and all are evaluated on the pair's train and test scenes.

Metrics of one scene (symbols: e_h, o_h the human's matched ego / object candidates):
    FDE3   min over the 3 most probable ego candidates k of ||p_k(t0 + 3 s) - p_human(t0 + 3 s)||
           [m] (best-of-3 final displacement error; human position = logged, not the matched
           candidate's, so the lattice resolution is part of the error)
    H      -log P(e_h | x0) [nats] (cross-entropy of the human ego trajectory under the model)
    H_obj  -log P(o_h | e_h) [nats] (the object's demonstration)
Per pair: mean over its train (test) scenes; tables: mean over pairs by kind, with the numbers of
pairs and scenes behind each value.

Runs over many pairs use a process pool (one torch thread per worker), log progress, and resume:
a pair whose result file exists (with the same settings) is not redone.
"""
from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import functools
import hashlib
import json
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from comm_planner.calib import mirl as mirl
from comm_planner.calib.variants import (
    PAPER_MODELS, PRIORS, VARIANTS, check_prior, default_prior, variant)
from comm_planner.core import game as core_game
from comm_planner.core.features import FEATURE_NAMES
from comm_planner.errors import CalibrationError, CommPlannerError
from comm_planner.interrupts import worker_pool
from comm_planner.io.pair_building import DT_S
from comm_planner.io.files import atomic_write_text, json_default
from comm_planner.io.weights import SC_NAMES, WeightsFile, apply_game_settings, game_settings

log = logging.getLogger(__name__)

RESULT_FORMAT = 'comm_planner.calib_result/1'
RUN_FORMAT = 'comm_planner.calib_run/1'
TOP_K = 3


@dataclass(frozen=True)
class EvalSettings:
    """What `evaluate` computes (recorded in every result file; resume needs the same)."""

    models: tuple[str, ...] = PAPER_MODELS
    priors: tuple[str, ...] = PRIORS          # C-MIRL (and MIRL) under each prior
    refit_mirl_per_prior: bool = True         # False: other priors reuse the default-prior MIRL
    calib: mirl.CalibConfig = mirl.CalibConfig()
    init: dict[str, Any] = field(default_factory=dict)   # theta_e/theta_o of the start point
    game: dict[str, Any] = field(default_factory=dict)   # base game settings (weights format)
    fixed: bool = False                       # True: evaluate `init` as is (no calibration)
    core_config: str = ''                     # core YAML (lattice, features, game); '' = repo's
    mirl_from: str = ''                       # results folder: take MIRL's weights from it
    split: str = 'random'                     # 'random' (pair.yaml, the paper's) | 'blocked'

    def __post_init__(self) -> None:
        for m in self.models:
            variant(m)
        for p in self.priors:
            check_prior(p)
        if self.split not in SPLITS:
            raise CalibrationError(f'unknown split {self.split!r}; choose one of '
                                   f'{", ".join(SPLITS)}.')

    def to_json(self) -> dict[str, Any]:
        d = json.loads(json.dumps(dataclasses.asdict(self), default=json_default))
        if not d['mirl_from']:      # absent unless used (keeps older digests, so resume works)
            del d['mirl_from']
        if d['split'] == 'random':
            del d['split']
        return d

    @property
    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_json(), sort_keys=True).encode()).hexdigest()[:16]

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> EvalSettings:
        d = dict(d)
        d['calib'] = mirl.CalibConfig(**d['calib'])
        d['models'] = tuple(d['models'])
        d['priors'] = tuple(d['priors'])
        return cls(**d)


# ---- metrics ----------------------------------------------------------------------------------

def scene_metrics(s: mirl.CalibScene, res: core_game.GameResult) -> dict[str, Any]:
    """FDE3, H, H_obj and the top-3 candidates of one scene (module docstring)."""
    lp = res.log_p_ego.detach().numpy()
    top = np.argsort(-lp, kind='stable')[:TOP_K]
    d = np.hypot(*(s.ego_end_xy[top] - s.human_end_xy).T)
    return {'fde3': float(d.min()), 'fde1': float(d[0]), 'h': float(-lp[s.human_ego]),
            'h_obj': float(-mirl.obj_log_probs(res)[s.human_ego, s.human_obj]),
            'top': [int(i) for i in top]}


def choice_figures(res: core_game.GameResult, theta_sc: torch.Tensor) -> dict[str, Any]:
    """Where the ego's choice of one scene comes from (docs/calibration.md).

    The ego's log-odds over its candidates are l_e = sum_j u_je + const with
    u_j = theta_sc[j] F_j (eq:probs-e; j = functional R_SI, pride, inquiry, beneficence). Over
    the candidates, Var(l) = sum_j Cov(u_j, l): `cov[j] / var` is the share of the spread of
    the log-odds that utility j carries (the shares sum to 1; a negative share works against
    the choice). `sd[j]` is the standard deviation of u_j alone. `mi_chosen` is the
    information I(e) about theta_THWF (core.channel.candidate_information, before the listening
    affordance) of the chosen (most probable) candidate, `mi_best` the largest over candidates.
    `pvar`, `pcov`: the same decomposition with the candidates weighted by the model's own
    P(e | x0) instead of equally: the spread among the candidates the model actually weighs
    (the equal weighting is dominated by candidates of negligible probability).
    """
    from comm_planner.core.channel import candidate_information
    lp = res.log_p_ego
    u = res.F * theta_sc                                             # (E, 4)
    lc = lp - lp.mean()
    uc = u - u.mean(0)
    n = lp.shape[0]
    p = torch.exp(lp)
    lw = lp - (p * lp).sum()
    uw = u - (p[:, None] * u).sum(0)
    mi = candidate_information(res)
    chosen = int(torch.argmax(lp))
    return {'var': float((lc * lc).sum() / n),
            'cov': [float(x) for x in (uc * lc[:, None]).sum(0) / n],
            'pvar': float((p * lw * lw).sum()),
            'pcov': [float(x) for x in (p[:, None] * uw * lw[:, None]).sum(0)],
            'sd': [float(x) for x in uc.pow(2).mean(0).sqrt()],
            'mi_chosen': float(mi[chosen]), 'mi_best': float(mi.max())}


def evaluate_model(scenes: Sequence[mirl.CalibScene], w: tuple[Any, Any, Any],
                   cfg: core_game.GameConfig, feature_variant: str = ''
                   ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Play every scene at weights w; (summary by split, per-scene metrics with their
    `choice_figures` under 'choice')."""
    wt = mirl.make_weights(*w)
    per: list[dict[str, Any] | None] = [None] * len(scenes)
    with torch.inference_mode():
        batch = mirl.scene_batch(scenes, feature_variant)
        for tens, idx, _, _ in batch.groups:     # one batched game per lattice size
            res = core_game.play(tens, wt, cfg)
            for k, i in enumerate(idx.tolist()):
                rk = scene_result(res, k)
                m = scene_metrics(scenes[i], rk)
                m.update(index=scenes[i].index, split=scenes[i].split,
                         choice=choice_figures(rk, wt.theta_sc))
                per[i] = m
    done = [p for p in per if p is not None]
    return summarise(done), done


def scene_result(res: core_game.GameResult, k: int) -> core_game.GameResult:
    """Scene k of a batched GameResult (the per-scene fields; the priors are shared)."""
    return core_game.GameResult(**{f.name: (getattr(res, f.name) if f.name.startswith('log_p0')
                                    else getattr(res, f.name)[k])
                           for f in dataclasses.fields(res)})


def summarise(per: Sequence[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for split in ('train', 'test'):
        rows = [p for p in per if p['split'] == split]
        if rows:
            out[split] = {k: float(np.mean([r[k] for r in rows]))
                          for k in ('fde3', 'fde1', 'h', 'h_obj')}
        else:
            out[split] = {k: None for k in ('fde3', 'fde1', 'h', 'h_obj')}
        out[split]['n'] = len(rows)
    return out


def compact_scenes(per: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-scene metrics and choice figures of one model as columns (for the result file):
    index, split, fde3, h, var, cov (S, 4), pvar, pcov (S, 4), sd (S, 4), mi_chosen, mi_best."""
    def r(x: float) -> float:
        return float(f'{x:.6g}')
    return {'index': [int(p['index']) for p in per], 'split': [p['split'] for p in per],
            'fde3': [r(p['fde3']) for p in per], 'h': [r(p['h']) for p in per],
            **{k: [r(p['choice'][k]) for p in per] for k in ('var', 'pvar', 'mi_chosen',
                                                             'mi_best')},
            **{k: [[r(x) for x in p['choice'][k]] for p in per] for k in ('cov', 'pcov', 'sd')}}


# ---- one pair ---------------------------------------------------------------------------------

SPLITS = ('random', 'blocked')
BLOCKED_TEST_FRACTION = 0.3


def blocked_split(t0_s: Sequence[float], horizon_s: float,
                  test_fraction: float = BLOCKED_TEST_FRACTION) -> list[str | None]:
    """The blocked split of a pair's scenes: no test window overlaps a train window.

    Scenes are 3-s windows whose starts are a few frames apart, so the paper's random split tests
    interpolation between overlapping windows. Here the last `test_fraction` of the scenes (by
    start time, at least one) are test; a train scene is one whose window [t0, t0 + horizon] ends
    at or before the first test scene starts; the scenes in between are left out (None).
    """
    t = np.asarray(t0_s, dtype=np.float64)
    n = len(t)
    if n == 0:
        return []
    order = np.argsort(t, kind='stable')
    n_test = max(1, int(round(test_fraction * n)))
    test = set(order[n - n_test:].tolist())
    t_first = float(t[order[n - n_test]])
    out: list[str | None] = []
    for i in range(n):
        if i in test:
            out.append('test')
        elif t[i] + horizon_s <= t_first + 1e-6:
            out.append('train')
        else:
            out.append(None)
    return out


def load_items(bag_dir: Path, split: str = 'random') -> tuple[Any, list[tuple[Any, str]]]:
    """(pair record, [(core Scene, split)]) of one pair bag (io.scenes.load_pair).

    split 'random': the split stored in pair.yaml (the paper's random 70/30 split, seeded at
    conversion); 'blocked': `blocked_split` (scenes between train and test left out).
    """
    from comm_planner.io.scenes import load_pair
    if split not in SPLITS:
        raise CalibrationError(f'unknown split {split!r}; choose one of {", ".join(SPLITS)}.')
    pair = load_pair(bag_dir)
    rec = pair.record
    if not rec.scenes:
        raise CalibrationError(f'{bag_dir}: the pair {rec.pair_id} has no scenes (its window is '
                               'shorter than one 3-s scene); convert a longer window or leave '
                               'the pair out.')
    scenes = [pair.scene(i) for i in range(len(rec.scenes))]
    if split == 'random':
        return rec, [(sc, str(r['split'])) for sc, r in zip(scenes, rec.scenes, strict=True)]
    horizon = max(float(len(sc.ego_future) - 1) * DT_S if sc.ego_future is not None else 3.0
                  for sc in scenes)
    labels = blocked_split([sc.t0_s for sc in scenes], horizon)
    return rec, [(sc, lab) for sc, lab in zip(scenes, labels, strict=True) if lab is not None]


def core_config(settings: EvalSettings) -> Any:
    """The core configuration (lattice, features, base game) the settings name."""
    return _core(settings.core_config)


@functools.lru_cache(maxsize=4)
def _core(path: str) -> Any:
    from comm_planner.io.model import load_core_config
    return load_core_config(path or None)


def game_cfg(settings: EvalSettings, prior: str,
             overrides: dict[str, Any]) -> core_game.GameConfig:
    return apply_game_settings(core_config(settings).game,
                               {**settings.game, 'prior': prior, **overrides})


def init_weights(settings: EvalSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    d = core_game.default_weights()
    te = settings.init.get('theta_e', d.theta_e.tolist())
    to = settings.init.get('theta_o', d.theta_o.tolist())
    tsc = settings.init.get('theta_sc', list(mirl.SC_MIRL))
    return (np.asarray(te, float), np.asarray(to, float), np.asarray(tsc, float))


@dataclass
class PairRun:
    """What the steps of `run_pair` share: the pair's prepared scenes, the result being built
    and the per-scene evaluations of each model entry (for the case figure)."""

    prep: mirl.Prepared
    out: dict[str, Any]
    per_scene: dict[str, list[dict[str, Any]]] = field(default_factory=dict)

    def record(self, key: str, name: str, prior: str, w: tuple[Any, Any, Any],
               cfg: core_game.GameConfig, fv: str, fit: mirl.FitResult | None,
               extra: dict[str, Any] | None = None) -> None:
        """Evaluate weights `w` on every scene and store the model entry `key`."""
        summ, per = evaluate_model(self.prep.scenes, w, cfg, fv)
        self.per_scene[key] = per
        entry = {'model': name, 'prior': prior, 'feature_variant': fv,
                 'theta_e': dict(zip(FEATURE_NAMES, np.asarray(w[0]).tolist())),
                 'theta_o': dict(zip(FEATURE_NAMES, np.asarray(w[1]).tolist())),
                 'theta_sc': dict(zip(SC_NAMES, np.asarray(w[2]).tolist())),
                 'game': game_settings(cfg, prior), **summ,
                 'scenes': compact_scenes(per)}
        if fit is not None:
            entry['train_ll'] = fit.train_ll
            entry['start_ll'] = fit.start_ll
            entry['log'] = [lg.summary(every=10) for lg in fit.logs]
            entry['converged'] = fit.converged
        if extra:
            entry.update(extra)
        self.out['models'][key] = entry


def pair_header(rec: Any, bag_dir: Path, settings: EvalSettings, prep: mirl.Prepared,
                base_prior: str) -> dict[str, Any]:
    """The result of one pair before any model: what it was made from and with."""
    return {
        'format': RESULT_FORMAT, 'pair_id': rec.pair_id, 'kind': rec.kind, 'bag': str(bag_dir),
        'settings_digest': settings.digest, 'base_prior': base_prior,
        'n_scenes': len(prep.scenes), 'n_train': len(prep.train), 'n_test': len(prep.test),
        'split': settings.split,
        'dropped': prep.dropped, 'scales': dict(zip(FEATURE_NAMES, prep.scales.tolist())),
        'timing': {'features_s_per_scene': float(np.mean(prep.feature_s_per_scene)),
                   'tensors_s_per_scene': float(np.mean(prep.tensor_s_per_scene))},
        'models': {},
    }


def mirl_weights(settings: EvalSettings, pair_id: str, prior: str, base_prior: str,
                 train: Sequence[mirl.CalibScene], cfg: core_game.GameConfig,
                 init: tuple[Any, Any, Any], mirl_fits: dict[str, mirl.FitResult]
                 ) -> tuple[mirl.FitResult | None, tuple[Any, Any, Any]]:
    """MIRL's fit and weights under `prior`: the initial weights (--fixed), read from an
    earlier run (--mirl-from), fitted, or the base prior's fit with its likelihood under this
    prior (no refit per prior)."""
    is_base = prior == base_prior
    if settings.fixed:
        return None, (init[0], init[1], np.asarray(mirl.SC_MIRL))
    if settings.mirl_from and (is_base or settings.refit_mirl_per_prior):
        fit = _mirl_from(settings.mirl_from, pair_id, prior, train, cfg)
    elif is_base or settings.refit_mirl_per_prior:
        fit = mirl.fit_mirl(train, init[:2], cfg, settings.calib)
    else:
        b = mirl_fits[base_prior]
        le, lo = mirl.train_loglik(train, (b.theta_e, b.theta_o, b.theta_sc),
                                   mirl.mirl_game_config(cfg))
        fit = dataclasses.replace(b, train_ll=le + lo, start_ll=le + lo, logs=[])
    return fit, (fit.theta_e, fit.theta_o, fit.theta_sc)


def fit_prior(run: PairRun, settings: EvalSettings, pair_id: str, prior: str,
              base_prior: str, init: tuple[Any, Any, Any],
              mirl_fits: dict[str, mirl.FitResult]) -> None:
    """Every requested model under one prior (under a prior other than the base one, MIRL and
    C-MIRL only): MIRL first, then each variant from MIRL's fit (C-MIRL stages) or on its own
    (MIRL-stage variants)."""
    train = run.prep.train
    cfg_p = game_cfg(settings, prior, {})
    names = [m for m in settings.models if prior == base_prior or m in ('mirl', 'cmirl')]
    if not names:
        return
    if any(VARIANTS[m].stage == 'cmirl' for m in names) or 'mirl' in names:
        fit, w_m = mirl_weights(settings, pair_id, prior, base_prior, train, cfg_p, init,
                                mirl_fits)
        if fit is not None:
            mirl_fits[prior] = fit
        if 'mirl' in names:
            run.record(f'mirl@{prior}', 'mirl', prior, w_m, cfg_p, '', fit)
    for name in names:
        v = VARIANTS[name]
        key = f'{name}@{prior}'
        if name == 'mirl':
            continue
        if v.stage == 'mirl':     # mirl_no_md
            fit = None if settings.fixed else mirl.fit_mirl(train, init[:2], cfg_p,
                                                         settings.calib, v.features)
            w = (init[0], init[1], np.asarray(mirl.SC_MIRL)) if fit is None else \
                (fit.theta_e, fit.theta_o, fit.theta_sc)
            run.record(key, name, prior, w, cfg_p, v.features, fit)
            continue
        cfg_v = game_cfg(settings, prior, v.game)
        if settings.fixed:
            run.record(key, name, prior, init, cfg_v, v.features, None)
            continue
        base = mirl_fits[prior]
        fit = mirl.fit_cmirl(train, base, cfg_v, settings.calib, v.features)
        run.record(key, name, prior, (fit.theta_e, fit.theta_o, fit.theta_sc), cfg_v,
                   v.features, fit, {'mirl_train_ll': base.train_ll,
                                     'nests': bool(fit.train_ll >= base.train_ll - 1e-9),
                                     'mirl_converged': base.converged,
                                     'converged': fit.converged and base.converged})


def close_result(out: dict[str, Any], wall_s: float, cpu_s: float) -> None:
    """The pair's timings (wall, this process's CPU, MIRL's time per evaluation) and the
    models whose fit did not converge."""
    out['timing']['total_s'] = wall_s
    out['timing']['cpu_s'] = cpu_s
    ep = [lg['seconds'] / max(1, lg.get('evaluations', lg['iterations']))
          for m in out['models'].values()
          for lg in m.get('log', []) if lg['stage'] == 'mirl' and lg['iterations']]
    out['timing']['mirl_epoch_s'] = float(np.median(ep)) if ep else None
    out['not_converged'] = sorted(k for k, m in out['models'].items()
                                  if not m.get('converged', True))


def run_pair(bag_dir: str | Path, settings: EvalSettings,
             features: Sequence[Any] | None = None, keep: dict[str, Any] | None = None
             ) -> dict[str, Any]:
    """Calibrate and evaluate every requested model on one pair; a JSON-ready result.

    features: the pair's scene features (mirl.scene_features of load_items' items) when the caller
    has them already (compare-readings: once per pair for every reading), else computed here.
    keep: if given, receives 'prep' (the mirl.Prepared scenes), for callers that go on playing
    them.
    """
    t_all, c_all = time.perf_counter(), time.process_time()
    bag_dir = Path(bag_dir)
    rec, items = load_items(bag_dir, settings.split)
    core = core_config(settings)
    scales = None
    if settings.fixed and 'scales' in settings.init:
        scales = np.asarray(settings.init['scales'], float)
    prep = mirl.prepare(items, core.lattice, core.features, scales, features=features,
                        feature_scales=apply_game_settings(core.game,
                                                           settings.game).feature_scales)
    if keep is not None:
        keep['prep'] = prep
    base_prior = settings.game.get('prior') or default_prior(rec.kind)
    run = PairRun(prep, pair_header(rec, bag_dir, settings, prep, base_prior))
    init = init_weights(settings)
    mirl_fits: dict[str, mirl.FitResult] = {}
    for prior in [base_prior] + [p for p in settings.priors if p != base_prior]:
        fit_prior(run, settings, rec.pair_id, prior, base_prior, init, mirl_fits)
    out = run.out
    mk, ck = f'mirl@{base_prior}', f'cmirl@{base_prior}'
    if mk in out['models'] and ck in out['models']:
        out['case'] = case_data(prep, out['models'][mk], out['models'][ck], run.per_scene[mk],
                                run.per_scene[ck], game_cfg(settings, base_prior, {}))
    close_result(out, time.perf_counter() - t_all, time.process_time() - c_all)
    return out


def _mirl_from(results_dir: str, pair_id: str, prior: str, train: Sequence[mirl.CalibScene],
               cfg: core_game.GameConfig) -> mirl.FitResult:
    """MIRL's weights of `pair_id` under `prior` from an earlier evaluate run (no refit)."""
    f = Path(results_dir) / 'pairs' / f'{pair_id}.json'
    if not f.is_file():
        raise CalibrationError(f'{f}: no earlier result of pair {pair_id} to take MIRL from.')
    m = json.loads(f.read_text()).get('models', {}).get(f'mirl@{prior}')
    if m is None:
        raise CalibrationError(f'{f}: no mirl@{prior} weights to take MIRL from.')
    w = (np.array([m['theta_e'][k] for k in FEATURE_NAMES]),
         np.array([m['theta_o'][k] for k in FEATURE_NAMES]), np.asarray(mirl.SC_MIRL))
    le, lo = mirl.train_loglik(train, w, mirl.mirl_game_config(cfg))
    return mirl.FitResult(w[0], w[1], w[2], [], le + lo, le + lo)


def _label(lateral_fraction: float, dv: float) -> str:
    lat = 'LK' if lateral_fraction <= 0 else ('LC' if lateral_fraction >= 1 else 'LA')
    return f'{lat}(v0{dv:+.0f})' if abs(dv) > 0.05 else f'{lat}(v0)'


def case_data(prep: mirl.Prepared, mirl_m: dict[str, Any], cmirl_m: dict[str, Any],
              per_m: list[dict[str, Any]], per_c: list[dict[str, Any]], cfg: core_game.GameConfig
              ) -> dict[str, Any]:
    """The data of a vehicle-195-like case figure (5-2): per scene the human's and the models'
    (top-1) end lateral position and speed; for the scene where C-MIRL gains most over MIRL
    (best-of-3 FDE) among those where the two choose different actions,
    the object's response distributions P_L1(zeta_O | zeta_E*, theta_md*, theta_THWF = q) for
    each model's chosen ego action, at the perceived theta_md* = argmax mu(. | zeta_E*), and the
    weighted functional / social-compatibility rewards of the chosen actions (Tables 3, 4)."""
    scenes = prep.scenes
    order = np.argsort([s.t0_s for s in scenes], kind='stable')
    rows = []
    for i in order:
        s, pm, pc = scenes[i], per_m[i], per_c[i]
        rows.append({'index': s.index, 't0_s': s.t0_s, 'split': s.split,
                     'human_y': float(s.human_end_xy[1]), 'human_v': s.human_end_v,
                     'mirl_y': float(s.ego_end_xy[pm['top'][0], 1]),
                     'mirl_v': float(s.ego_end_v[pm['top'][0]]),
                     'cmirl_y': float(s.ego_end_xy[pc['top'][0], 1]),
                     'cmirl_v': float(s.ego_end_v[pc['top'][0]]),
                     'fde3_mirl': pm['fde3'], 'fde3_cmirl': pc['fde3']})
    gain = np.array([per_m[i]['fde3'] - per_c[i]['fde3'] for i in range(len(scenes))])
    differ = np.array([per_m[i]['top'][0] != per_c[i]['top'][0] for i in range(len(scenes))])
    k = int(np.argmax(np.where(differ, gain, -np.inf))) if differ.any() else int(np.argmax(gain))
    s = scenes[k]
    detail: dict[str, Any] = {'index': s.index, 't0_s': s.t0_s, 'split': s.split,
                              'v0_mps': float(s.features.ego.vx_mps[0, 0]),
                              'obj_end_v': s.obj_end_v.tolist(),
                              'thwf_bins': cfg.thwf_centers.tolist(),
                              'md_bins': cfg.md_centers.tolist(),
                              'fde_gain_m': float(gain[k])}
    for name, m, per in (('mirl', mirl_m, per_m), ('cmirl', cmirl_m, per_c)):
        w = mirl.make_weights([m['theta_e'][f] for f in FEATURE_NAMES],
                           [m['theta_o'][f] for f in FEATURE_NAMES],
                           [m['theta_sc'][n] for n in SC_NAMES])
        cfg_full = apply_game_settings(cfg, m['game'])
        with torch.inference_mode():
            res = core_game.play(s.tensors, w, cfg_full)
        e = per[k]['top'][0]
        m_star = int(torch.argmax(res.log_mu_md[e]))
        ego = s.features.ego
        detail[name] = {
            'ego_index': e,
            'label': _label(float(ego.lateral_target[e]),
                            float(ego.terminal_speed_mps[e] - ego.vx_mps[e, 0])),
            'theta_md_perceived': float(cfg.md_centers[m_star]),
            'p_obj_by_thwf': torch.exp(res.log_p_l1[e, m_star]).tolist(),      # (Q, nO)
            'functional': dict(zip(FEATURE_NAMES, res.functional[e].tolist())),
            'social': dict(zip(SC_NAMES, (res.F[e] * w.theta_sc).tolist())),
            'human_ego_index': s.human_ego,
        }
    return {'scenes': rows, 'detail': detail}


# ---- many pairs -------------------------------------------------------------------------------

def _worker_init() -> None:
    torch.set_num_threads(1)


def _job(bag_dir: str, settings_json: dict[str, Any], out_file: str | None
         ) -> dict[str, Any]:
    """One pair: run_pair, its result file written atomically (out_file None: returned whole,
    for the Dask engine, whose client writes it). A CommPlannerError becomes an error record."""
    torch.set_num_threads(1)
    settings = EvalSettings.from_json(settings_json)
    try:
        res = run_pair(bag_dir, settings)
    except CommPlannerError as exc:
        res = {'format': RESULT_FORMAT, 'bag': bag_dir, 'pair_id': Path(bag_dir).name,
               'settings_digest': settings.digest, 'error': f'{type(exc).__name__}: {exc}'}
    info = {'pair_id': res.get('pair_id'), 'kind': res.get('kind'), 'error': res.get('error'),
            'seconds': res.get('timing', {}).get('total_s'), 'n_scenes': res.get('n_scenes'),
            'not_converged': res.get('not_converged', [])}
    if out_file is None:
        return {**info, 'result': res}
    atomic_write_text(out_file, json.dumps(res, indent=1, default=json_default))
    return info


def run_many(bags: Sequence[Path], out_dir: Path, settings: EvalSettings, workers: int = 2,
             provenance: dict[str, Any] | None = None, scheduler: str | None = None,
             local_cluster: int = 0, retries: int = 2) -> list[Path]:
    """Calibrate/evaluate every pair bag into out_dir/pairs/<pair_id>.json (resumable).

    Engine: a local process pool of `workers` (default), or Dask distributed (docs/calibration.md)
    on the cluster at `scheduler` (an address such as tcp://host:8786) or on a LocalCluster of
    `local_cluster` worker processes started here (bound to 127.0.0.1). Both give the same result
    files; a pair whose worker dies is rerun on another worker (Dask; `retries` more times for
    errors raised in the task), and only that pair is redone.
    """
    out_dir = Path(out_dir)
    pairs_dir = out_dir / 'pairs'
    pairs_dir.mkdir(parents=True, exist_ok=True)
    run_file = out_dir / 'run.json'
    run = {'format': RUN_FORMAT, 'settings': settings.to_json(), 'digest': settings.digest,
           'bags': [str(b) for b in bags], 'code': code_version(), **(provenance or {})}
    if run_file.is_file():
        old = json.loads(run_file.read_text())
        if old.get('digest') != settings.digest:
            raise CalibrationError(f'{out_dir} holds results made with other settings (digest '
                                   f'{old.get("digest")} != {settings.digest}); give another '
                                   '--out folder, or delete it to start again.')
        run['bags'] = sorted(set(old.get('bags', [])) | set(run['bags']))
    atomic_write_text(run_file, json.dumps(run, indent=1, default=json_default))
    todo, files = [], []
    for b in bags:
        f = pairs_dir / f'{Path(b).name}.json'
        files.append(f)
        if f.is_file():
            try:
                done = json.loads(f.read_text()).get('settings_digest') == settings.digest
            except json.JSONDecodeError:
                done = False
            if done:
                continue
        todo.append((str(b), str(f)))
    n_skip = len(bags) - len(todo)
    if n_skip:
        log.info('resuming: %d of %d pair(s) already done in %s', n_skip, len(bags), pairs_dir)
    if not todo:
        return files
    t0 = time.perf_counter()
    sj = settings.to_json()
    done_n = 0
    if scheduler or local_cluster:
        _run_dask(todo, sj, t0, scheduler, local_cluster, retries)
        return files
    if workers <= 1:
        _worker_init()
        results = (_job(b, sj, f) for b, f in todo)
        for r in results:
            done_n += 1
            _progress(r, done_n, len(todo), t0)
        return files
    with worker_pool(workers, _worker_init) as pool:   # workers end with an interrupt
        futs = [pool.submit(_job, b, sj, f) for b, f in todo]
        for fut in cf.as_completed(futs):
            done_n += 1
            _progress(fut.result(), done_n, len(todo), t0)
    return files


def pair_features(bag_dir: str, settings_json: dict[str, Any]) -> tuple[Any, list[Any], Any]:
    """(pair record, items, features) of one pair bag: calibrate's per-pair job, in a process
    pool (bag_features) or on a Dask worker (calib.shards)."""
    torch.set_num_threads(1)
    settings = EvalSettings.from_json(settings_json)
    rec, items = load_items(Path(bag_dir), settings.split)
    core = core_config(settings)
    return rec, items, mirl.scene_features(items, core.lattice, core.features)


def bag_features(bags: Sequence[Path], settings: EvalSettings, workers: int = 1
                 ) -> list[tuple[Any, list[Any], Any]]:
    """`pair_features` of every bag, in the order of `bags`: in this process (workers 1) or a
    process pool. Used by `calibrate`'s local pooled fit (calib.shards; on a cluster the
    features stay on the workers)."""
    sj = settings.to_json()
    if workers <= 1:
        return [pair_features(str(b), sj) for b in bags]
    with worker_pool(workers, _worker_init) as pool:
        return list(pool.map(pair_features, [str(b) for b in bags], [sj] * len(bags)))


def dask_client(scheduler: str | None, local_cluster: int) -> tuple[Any, Any]:
    """(client, cluster or None): connect to `scheduler`, or start a LocalCluster of
    `local_cluster` single-threaded worker processes bound to 127.0.0.1 (no dashboard)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:        # pragma: no cover - in requirements
        raise CalibrationError('the Dask engine needs the distributed package (pip install '
                               '"dask[distributed]"; scripts/setup.sh installs it).') from exc
    if scheduler:
        try:
            client = Client(scheduler, timeout='30s')
        except OSError as exc:
            raise CalibrationError(f'--scheduler {scheduler}: no Dask scheduler answers there '
                                   f'({exc}); start one (dask scheduler) or use '
                                   '--local-cluster N.') from exc
        client.register_plugin(_malloc_plugin(), name='comm-planner-malloc')
        return client, None
    if local_cluster < 1:
        raise CalibrationError(f'--local-cluster must be >= 1, got {local_cluster}.')
    cluster = LocalCluster(n_workers=local_cluster, threads_per_worker=1, processes=True,
                           host='127.0.0.1', dashboard_address=None)
    client = Client(cluster)
    client.register_plugin(_malloc_plugin(), name='comm-planner-malloc')
    return client, cluster


# glibc's M_MMAP_THRESHOLD (mallopt): allocations above it are mmapped and returned on free.
# Dask starts workers with MALLOC_TRIM_THRESHOLD_=65536, and a game over a batch of scenes
# allocates and frees tens of MB of temporaries per call: with glibc's defaults in a worker's
# thread each call then pays page faults again, about 3x the CPU of the same call in a plain
# process (bench/bench_pooled_fit.py). Setting the threshold fixes glibc's dynamic threshold
# at its largest value (32 MiB on 64-bit), so the temporaries stay in the heap.
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024


def set_malloc_threshold() -> bool:
    """Fix glibc's mmap threshold in this process (above); False where there is no glibc."""
    import ctypes
    import ctypes.util
    name = ctypes.util.find_library('c')
    if not name:
        return False
    try:
        return bool(ctypes.CDLL(name).mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES))
    except (OSError, AttributeError):
        return False


def _malloc_plugin() -> Any:
    """A Dask WorkerPlugin that runs set_malloc_threshold on every worker, present and future
    (one restarted after a crash too)."""
    from distributed import WorkerPlugin

    class MallocThreshold(WorkerPlugin):
        def setup(self, worker: Any) -> None:
            set_malloc_threshold()
    return MallocThreshold()


def _run_dask(todo: Sequence[tuple[str, str]], sj: dict[str, Any], t0: float,
              scheduler: str | None, local_cluster: int, retries: int) -> None:
    """The Dask engine of run_many: one task per pair; the client writes each result file as
    it arrives (so workers need to read the bags, not to write the results folder)."""
    from distributed import as_completed
    client, cluster = dask_client(scheduler, local_cluster)
    try:
        tag = hashlib.sha256(json.dumps(sj, sort_keys=True).encode()).hexdigest()[:8]
        futs = {client.submit(_job, b, sj, None, key=f'comm-planner-{Path(b).name}-{tag}',
                              pure=False, retries=retries): f for b, f in todo}
        for done_n, fut in enumerate(as_completed(list(futs)), start=1):
            r = fut.result()
            res = r.pop('result')
            atomic_write_text(futs[fut], json.dumps(res, indent=1, default=json_default))
            _progress(r, done_n, len(todo), t0)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def code_version() -> str:
    """`git describe --always --dirty` of the repository (or 'unknown')."""
    import subprocess

    from comm_planner.resources import checkout_root
    try:
        return subprocess.run(['git', 'describe', '--always', '--dirty'], capture_output=True,
                              text=True, cwd=checkout_root(), timeout=10,
                              check=True).stdout.strip() or 'unknown'
    except (OSError, subprocess.SubprocessError):
        return 'unknown'


def _progress(r: dict[str, Any], k: int, n: int, t0: float) -> None:
    el = time.perf_counter() - t0
    eta = el / k * (n - k)
    if r.get('error'):
        log.warning('[%d/%d] %s: FAILED: %s', k, n, r['pair_id'], r['error'])
    elif r.get('not_converged'):
        log.warning('[%d/%d] %s: %.0f s; NOT CONVERGED: %s; elapsed %.0f s, ETA %.0f s', k, n,
                    r['pair_id'], r['seconds'] or 0, ', '.join(r['not_converged']), el, eta)
    else:
        log.info('[%d/%d] %s (%s, %s scenes): %.0f s; elapsed %.0f s, ETA %.0f s', k, n,
                 r['pair_id'], r['kind'], r['n_scenes'], r['seconds'] or 0, el, eta)


def load_results(results_dir: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(run.json, [per-pair results]) of an evaluate output folder."""
    results_dir = Path(results_dir)
    run_file = results_dir / 'run.json'
    if not run_file.is_file():
        raise CalibrationError(f'{results_dir}: no run.json; this is not an evaluate output '
                               'folder (make one with `comm-planner evaluate BAGS --out DIR`).')
    run = json.loads(run_file.read_text())
    pairs = []
    for f in sorted((results_dir / 'pairs').glob('*.json')):
        try:
            pairs.append(json.loads(f.read_text()))
        except json.JSONDecodeError as exc:
            raise CalibrationError(f'{f}: not valid JSON ({exc}); delete it and re-run '
                                   'evaluate to redo that pair.') from exc
    if not pairs:
        raise CalibrationError(f'{results_dir}/pairs: no pair results yet; run evaluate.')
    return run, pairs


def weights_file_from(entry: dict[str, Any], scales: dict[str, float], provenance: dict[str, Any],
                      description: str) -> WeightsFile:
    """A WeightsFile of one model entry of a result (per-pair weights)."""
    return WeightsFile(model=entry['model'], theta_e=entry['theta_e'], theta_o=entry['theta_o'],
                       theta_sc=entry['theta_sc'], scales=scales, game=entry['game'],
                       provenance=provenance, log={'stages': entry.get('log', [])},
                       description=description)


__all__ = ['EvalSettings', 'run_pair', 'run_many', 'load_results', 'evaluate_model',
           'scene_metrics', 'weights_file_from']
