"""The calibration layer's pipelines, one per command (`comm-planner calibrate | evaluate |
compare-readings`, docs/calibration.md): each takes paths and settings, does the work through
calib/evaluate.py, calib/mirl.py, calib/drivers.py and calib/readings.py, writes its files and
returns what the command prints.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from comm_planner.calib.mirl import CalibConfig
from comm_planner.errors import CalibrationError
from comm_planner.io.bagio import select_bags

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Calibrated:
    """The weights file `calibrate` wrote."""

    path: Path
    model: str
    n_train: int
    train_ll: float


@dataclass(frozen=True)
class Evaluated:
    """What `evaluate` wrote: result files and the failed pairs (per-pair protocol), or the
    number of driver folds."""

    out: Path
    n_files: int
    failed: list[str] = field(default_factory=list)
    folds: int = 0


def calibrate(bags_path: Path, out: Path, model: str, ccfg: CalibConfig, *,
              pairs: list[str] | None = None, core_config: Path | None = None,
              prior: str | None = None, init_path: Path | None = None,
              description: str | None = None, workers: int = 1, scheduler: str | None = None,
              local_cluster: int = 0, command: str = '') -> Calibrated:
    """One `model` from the train scenes of every pair bag under `bags_path` (pooled): MIRL,
    then C-MIRL for a cmirl variant; writes the weights file `out` atomically."""
    import torch

    from comm_planner.calib import evaluate as evaluation
    from comm_planner.calib import mirl, shards
    from comm_planner.calib.variants import default_prior, variant
    from comm_planner.config import to_mapping
    from comm_planner.io.weights import WeightsFile, game_settings, load_weights, save_weights
    torch.set_num_threads(1)
    v = variant(model)
    if not out.parent.is_dir():
        raise CalibrationError(f'{out.parent}: no such folder for --out; create it first.')
    bags = select_bags(bags_path, pairs)
    settings = evaluation.EvalSettings(core_config=str(core_config or ''), calib=ccfg)
    core = evaluation.core_config(settings)
    t0 = time.perf_counter()
    if workers < 1:
        raise CalibrationError(f'--workers must be >= 1, got {workers}.')
    if (scheduler or local_cluster) and ccfg.optimizer != 'lbfgs':
        raise CalibrationError("a pooled fit on a cluster sums the shares' gradients for "
                               'L-BFGS-B: use --optimizer lbfgs (or no cluster for adam).')
    log.info('%d pair(s): computing features once per scene', len(bags))
    if scheduler or local_cluster:      # the scenes stay on the workers: a data-parallel fit
        pooled = shards.dask_pooled(bags, settings, v.features, ccfg.chunk or None,
                                    scheduler, local_cluster)
    else:
        pooled = shards.local_pooled(bags, settings, workers)
    try:
        log.info('features: %.1f ms per scene; %d train, %d test scenes', pooled.feature_ms,
                 pooled.n_train, pooled.n_test)
        kinds = pooled.kinds
        prior = prior or (default_prior(next(iter(kinds))) if len(kinds) == 1 else 'uniform')
        init = evaluation.init_weights(settings)
        if init_path is not None:
            w0 = load_weights(init_path)
            init = (w0.theta_e_array, w0.theta_o_array, w0.theta_sc_array)
        cfg = evaluation.game_cfg(settings, prior, v.game)
        log.info('MIRL: up to %d iterations over %d train scenes', ccfg.iterations,
                 pooled.n_train)
        fit = mirl.fit_mirl(pooled.train, init[:2], cfg, ccfg, v.features)
        _log_stage(fit.logs[0], fit.start_ll, fit.train_ll)
        logs = list(fit.logs)
        mirl_ll = fit.train_ll
        if v.stage == 'cmirl':
            fit = mirl.fit_cmirl(pooled.train, fit, cfg, ccfg, v.features)
            logs += fit.logs
            for lg in fit.logs:
                _log_stage(lg, lg.ll_ego[0] + lg.ll_obj[0], lg.ll_ego[-1] + lg.ll_obj[-1])
            log.info('C-MIRL: train log-likelihood %.4f -> %.4f (MIRL %.4f): theta_sc %s',
                     fit.start_ll, fit.train_ll, mirl_ll, np.round(fit.theta_sc, 4).tolist())
        w = (fit.theta_e, fit.theta_o, fit.theta_sc)
        summ = pooled.evaluate(w, cfg, v.features)
    finally:
        pooled.close()
    split = pooled.split
    for sp in ('train', 'test'):
        if summ[sp]['n']:
            log.info('%s: best-of-3 FDE %.3f m, H %.3f nats over %d scenes', sp,
                     summ[sp]['fde3'], summ[sp]['h'], summ[sp]['n'])
    feats = to_mapping(core.features)
    if v.features == 'no_md':
        feats = {**feats}
    wf = WeightsFile.from_arrays(
        model, fit.theta_e, fit.theta_o, fit.theta_sc, pooled.scales,
        game=game_settings(cfg, prior), lattice=to_mapping(core.lattice), features=feats,
        provenance={'bags': [str(b) for b in bags], 'pairs': sorted(split),
                    'split': split, 'seed': 0, 'command': command,
                    'scenes': {'train': pooled.n_train, 'test': pooled.n_test,
                               'dropped': pooled.dropped},
                    'settings': {k: v_ for k, v_ in dataclasses.asdict(ccfg).items()},
                    'feature_variant': v.features or 'all'},
        log={'stages': [lg.summary(every=10) for lg in logs], 'mirl_train_ll': mirl_ll,
             'train_ll': fit.train_ll, 'evaluation': summ,
             'seconds': round(time.perf_counter() - t0, 2)},
        description=description or
        f'{model} calibrated on {len(split)} pair(s) ({", ".join(sorted(split))}) with prior '
        f'{prior}: see provenance and log.')
    save_weights(wf, out)
    return Calibrated(out, model, pooled.n_train, float(fit.train_ll))


def _log_stage(lg: Any, ll0: float, ll1: float) -> None:
    msg = (f'{lg.stage}: train log-likelihood {ll0:.4f} -> {ll1:.4f} ({lg.optimizer}, '
           f'{lg.iterations} iterations, {lg.evaluations} evaluations, {lg.seconds:.1f} s, '
           f'|grad| {lg.grad_norm:.1e}, rel. change {lg.rel_change:.1e}: {lg.stopped})')
    if lg.converged:
        log.info(msg)
    else:
        log.warning('NOT CONVERGED: %s', msg)


def evaluate(bags_path: Path, out: Path, *, models: tuple[str, ...], priors: tuple[str, ...],
             refit_priors: bool, ccfg: CalibConfig, split_words: list[str],
             pairs: list[str] | None = None, weights: Path | None = None, fixed: bool = False,
             core_config: Path | None = None, mirl_from: Path | None = None, workers: int = 2,
             scheduler: str | None = None, local_cluster: int = 0,
             shipped_weights: Path | None = None, command: str = '') -> Evaluated:
    """Per-pair calibration and evaluation of every model variant (`--split random|blocked`,
    calib/evaluate.py), or the driver folds (`drivers K`, calib/drivers.py), into `out`."""
    from comm_planner.calib import evaluate as evaluation
    from comm_planner.io.weights import file_game_settings, load_weights
    if workers < 1:
        raise CalibrationError(f'--workers must be >= 1, got {workers}.')
    bags = select_bags(bags_path, pairs)
    init: dict[str, Any] = {}
    game: dict[str, Any] = {}
    if weights is not None:
        # with --fixed the file's model is what is evaluated: it must be one of --models
        # (as start weights any model will do; the default weights go with every variant)
        wf = load_weights(weights, models=models + ('default',) if fixed else None)
        init = {'theta_e': wf.theta_e_array.tolist(), 'theta_o': wf.theta_o_array.tolist(),
                'theta_sc': wf.theta_sc_array.tolist(), 'scales': wf.scales_array.tolist()}
        if fixed:
            game = {k: x for k, x in file_game_settings(wf).items()
                    if k not in ('prior_md', 'prior_thwf')}
    elif fixed:
        raise CalibrationError('--fixed evaluates a given model: add --weights WEIGHTS.yaml.')
    split, k = parse_split(split_words)
    if split == 'drivers':
        return _evaluate_drivers(bags, out, k, init, game, models=models, ccfg=ccfg,
                                 core_config=core_config, workers=workers,
                                 shipped_weights=shipped_weights, command=command,
                                 engine=bool(fixed or mirl_from),
                                 dask=bool(scheduler or local_cluster))
    settings = evaluation.EvalSettings(models=models, priors=priors,
                                       refit_mirl_per_prior=refit_priors, calib=ccfg,
                                       init=init, game=game, fixed=fixed,
                                       core_config=str(core_config or ''),
                                       mirl_from=str(mirl_from or ''), split=split)
    out.mkdir(parents=True, exist_ok=True)
    log.info('%d pair bag(s) -> %s (%d worker(s)); models %s; priors %s', len(bags), out,
             workers, ', '.join(settings.models), ', '.join(settings.priors))
    files = evaluation.run_many(bags, out, settings, workers=workers,
                                provenance={'command': command}, scheduler=scheduler,
                                local_cluster=local_cluster)
    bad = []
    for f in files:
        r = json.loads(f.read_text())
        if r.get('error'):
            bad.append(f'{r["pair_id"]}: {r["error"]}')
    return Evaluated(out, len(files), bad)


def parse_split(words: list[str]) -> tuple[str, int]:
    """--split random | blocked | drivers K -> (split, K or 0)."""
    if words in (['random'], ['blocked']):
        return words[0], 0
    if len(words) == 2 and words[0] == 'drivers':
        try:
            k = int(words[1])
        except ValueError:
            k = 0
        if k >= 2:
            return 'drivers', k
    raise CalibrationError(f'--split {" ".join(words)}: give random, blocked or "drivers K" '
                           'with K >= 2 folds (e.g. --split drivers 3).')


def _evaluate_drivers(bags: list[Path], out: Path, k: int, init: dict[str, Any],
                      game: dict[str, Any], *, models: tuple[str, ...], ccfg: CalibConfig,
                      core_config: Path | None, workers: int, shipped_weights: Path | None,
                      command: str, engine: bool, dask: bool) -> Evaluated:
    """evaluate --split drivers K: the K folds (calib/drivers.py), then the shipped weights."""
    from comm_planner.calib import drivers
    from comm_planner.calib import evaluate as evaluation
    if engine:
        raise CalibrationError('--split drivers calibrates every fold itself: leave out --fixed '
                               'and --mirl-from.')
    if dask:
        raise CalibrationError('--split drivers runs its folds in a local process pool '
                               '(--workers); the Dask engine is for the per-pair protocol.')
    settings = evaluation.EvalSettings(models=models, priors=(), refit_mirl_per_prior=False,
                                       calib=ccfg, init=init, game=game,
                                       core_config=str(core_config or ''))
    log.info('%d pair bag(s) -> %s: driver split, %d folds (%d worker(s)); models %s', len(bags),
             out, k, workers, ', '.join(settings.models))
    drivers.run_driver_folds(bags, out, settings, k, workers=workers,
                             provenance={'command': command})
    if shipped_weights is not None and str(shipped_weights) != 'none':
        drivers.shipped_weights_eval(shipped_weights, bags, out / 'shipped.json')
    return Evaluated(out, 0, [], folds=k)


def compare_readings(bags_path: Path, out: Path, readings_path: Path, *, ccfg: CalibConfig,
                     only: list[str] | None = None, pairs: list[str] | None = None,
                     core_config: Path | None = None, workers: int = 2,
                     summary_only: bool = False) -> dict[str, Any]:
    """Every reading of `readings_path` through MIRL and C-MIRL on the pair bags, then the
    checks and choice (calib/readings.py); returns the summary (out/readings.md beside it)."""
    from comm_planner.calib import evaluate as evaluation
    from comm_planner.calib import readings
    chosen = readings.load_readings(readings_path)
    if only:
        unknown = sorted(set(only) - set(chosen))
        if unknown:
            raise CalibrationError(f'--only: unknown reading(s) {unknown}; the file has '
                                   f'{", ".join(chosen)}.')
        chosen = {n: chosen[n] for n in only}
    if not summary_only:
        if workers < 1:
            raise CalibrationError(f'--workers must be >= 1, got {workers}.')
        bags = select_bags(bags_path, pairs)
        base = evaluation.EvalSettings(models=('mirl', 'cmirl'), priors=(),
                                       refit_mirl_per_prior=False, calib=ccfg,
                                       core_config=str(core_config or ''))
        log.info('%d pair bag(s) x %d reading(s) -> %s (%d worker(s))', len(bags),
                 len(chosen), out, workers)
        readings.run_readings(bags, out, base, chosen, workers=workers)
    return readings.summarise_readings(out)
