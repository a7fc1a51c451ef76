"""`comm-planner calibrate | evaluate | report` (docs/calibration.md).

calibrate BAGS --out WEIGHTS.yaml   one model from the train scenes of every pair in BAGS (pooled)
evaluate BAGS --out RESULTS         per-pair calibration + evaluation of every variant (tables)
report RESULTS --out DIR            Markdown tables (ours beside the paper's) and PNG figures
compare-readings BAGS --out DIR     the channel readings through MIRL / C-MIRL, checks, choice
BAGS is a folder of pair bags or one pair bag (comm-planner convert-ngsim makes them).
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from comm_planner.errors import BagError, CalibrationError

log = logging.getLogger(__name__)

REPO = Path(__file__).resolve().parents[2]
DEFAULT_WEIGHTS = REPO / 'config' / 'default_weights.yaml'


def register(subparsers: Any) -> None:
    from comm_planner.calib.variants import MODEL_NAMES, PAPER_MODELS, PRIORS
    p = subparsers.add_parser(
        'calibrate', help='calibrate MIRL / C-MIRL weights from pair bags',
        description='Maximum-entropy multi-agent IRL (paper 4-0): MIRL fits the functional '
                    'weights of ego and object, then C-MIRL the social-compatibility weights, '
                    'on the train scenes of every pair in BAGS (pooled). Writes a weights file '
                    'atomically.')
    p.add_argument('bags', type=Path, help='a folder of pair bags, or one pair bag')
    p.add_argument('--out', type=Path, required=True, help='weights file to write (YAML)')
    p.add_argument('--model', default='cmirl', choices=MODEL_NAMES,
                   help='model variant (default cmirl)')
    p.add_argument('--prior', choices=PRIORS, default=None,
                   help='prior of both beliefs (default: uniform for mandatory, bimodal for '
                        'discretionary pairs; uniform for a mix)')
    _common(p)
    p.add_argument('--init', type=Path, default=None,
                   help='weights file to start from (default: the core default weights)')
    p.add_argument('--description', default=None,
                   help="text for the weights file's description (default: generated)")
    p.add_argument('--workers', type=int, default=1,
                   help='processes for the per-pair feature computation (default 1)')
    _engine(p)
    p.set_defaults(func=cmd_calibrate)

    p = subparsers.add_parser(
        'evaluate', help='per-pair calibration and evaluation of every model variant',
        description='For every pair in BAGS: calibrate each model variant on its train scenes '
                    '(personalised, paper 5-5) and measure best-of-3 FDE and cross-entropy on '
                    'train and test scenes. Uses a process pool, shows progress and resumes: '
                    'pairs whose result file exists in RESULTS are not redone.')
    p.add_argument('bags', type=Path, help='a folder of pair bags, or one pair bag')
    p.add_argument('--out', type=Path, required=True, help='results folder')
    p.add_argument('--weights', type=Path, default=None,
                   help='start weights (default: the core default weights); with --fixed, the '
                        'model that is evaluated as is')
    p.add_argument('--fixed', action='store_true',
                   help='evaluate --weights without calibrating (its model, scales and game)')
    p.add_argument('--models', nargs='+', choices=MODEL_NAMES, default=list(PAPER_MODELS),
                   help="variants (default: the paper's nine; mirl_si is a diagnostic)")
    p.add_argument('--priors', nargs='*', choices=PRIORS, default=list(PRIORS),
                   help='priors for the prior comparison (default: all four; none: only the '
                        "kind's default prior)")
    p.add_argument('--refit-priors', action='store_true',
                   help='refit MIRL under every prior (default: the other priors start C-MIRL '
                        "from the MIRL fitted under the kind's default prior)")
    p.add_argument('--mirl-from', type=Path, default=None, metavar='RESULTS',
                   help="take each pair's MIRL weights from an earlier evaluate folder instead "
                        'of refitting (for extra C-MIRL variants on the same MIRL)')
    p.add_argument('--workers', type=int, default=2, help='worker processes (default 2)')
    p.add_argument('--split', nargs='+', default=['random'], metavar='SPLIT',
                   help="random: the pair's stored split (the paper's, default); blocked: the "
                        'last 30 %% of the scenes as test, no train window overlapping them; '
                        '"drivers K": K folds of pairs grouped so that no driver or time window '
                        'is in two folds, each model calibrated on the pooled train scenes of '
                        'the other folds and tested on every scene of the held-out pairs '
                        '(docs/calibration.md)')
    p.add_argument('--shipped-weights', type=Path, default=DEFAULT_WEIGHTS, metavar='WEIGHTS',
                   help='with --split drivers: also evaluate this weights file as is on every '
                        'pair it was not fitted on (default config/default_weights.yaml; '
                        '"none": skip)')
    _engine(p)
    _common(p)
    p.set_defaults(func=cmd_evaluate)

    p = subparsers.add_parser(
        'report', help='tables and figures from evaluate results',
        description="Markdown tables (our numbers beside the paper's, with the pairs and "
                    'scenes behind each) and PNG figures: FDE per model, theta_sc by kind, and '
                    "a case figure like the paper's vehicle-195 example.")
    p.add_argument('results', type=Path, help='an evaluate output folder')
    p.add_argument('--out', type=Path, required=True, help='report folder')
    p.add_argument('--case', default=None, help='pair id of the case figure (default: the '
                   'pair where C-MIRL gains most over MIRL in one scene)')
    p.add_argument('--extra', type=Path, nargs='+', default=[], metavar='RESULTS',
                   help='further evaluate folders whose models are added (e.g. a diagnostic '
                        'run made with --mirl-from RESULTS)')
    p.add_argument('--notes', type=Path, default=None,
                   help='a Markdown file placed after the summary (discussion)')
    p.add_argument('--blocked', type=Path, default=None, metavar='RESULTS',
                   help='an evaluate folder made with --split blocked, reported beside')
    p.add_argument('--timings', type=Path, default=None,
                   help='a Markdown file of measured timings placed after the convergence')
    p.add_argument('--drivers', type=Path, default=None, metavar='RESULTS',
                   help='an evaluate folder made with --split drivers K (new drivers as the '
                        'test), reported beside the per-pair protocol')
    p.set_defaults(func=cmd_report)


    p = subparsers.add_parser(
        'compare-readings', help='run the channel readings through MIRL / C-MIRL (issue 11)',
        description='Every reading of READINGS (a comm_planner.readings/1 YAML, default '
                    'config/readings.yaml) through MIRL and C-MIRL on every pair in BAGS, the '
                    "pair's features computed once for all readings; per reading, the result "
                    'files of `evaluate` (OUT/<reading>/pairs) with the channel figures at the '
                    'fitted weights, then the pre-registered checks and choice '
                    '(OUT/readings.md, OUT/readings.json). Resumes. --summary-only re-reads OUT.')
    p.add_argument('bags', type=Path, help='a folder of pair bags, or one pair bag')
    p.add_argument('--out', type=Path, required=True, help='results folder')
    p.add_argument('--readings', type=Path, default=REPO / 'config' / 'readings.yaml',
                   help='readings file (default config/readings.yaml)')
    p.add_argument('--only', nargs='+', default=None, metavar='READING',
                   help='run only these readings of the file')
    p.add_argument('--workers', type=int, default=2, help='worker processes (default 2)')
    p.add_argument('--summary-only', action='store_true',
                   help='do not fit: summarise what OUT holds')
    _common(p)
    p.set_defaults(func=cmd_compare_readings)


def _engine(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument('--scheduler', default=None, metavar='ADDRESS',
                   help='run the pairs on the Dask cluster whose scheduler is at ADDRESS '
                        '(e.g. tcp://10.0.0.5:8786; docs/calibration.md) instead of --workers')
    g.add_argument('--local-cluster', type=int, default=0, metavar='N',
                   help='start a Dask LocalCluster of N worker processes on 127.0.0.1 and run '
                        'the pairs on it')


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument('--pairs', nargs='+', default=None, metavar='PAIR_ID',
                   help='only these pairs (ids or bag folder names)')
    p.add_argument('--optimizer', choices=('lbfgs', 'adam'), default='lbfgs',
                   help='lbfgs: L-BFGS-B to the optimality test (default); adam: the earlier '
                        'Adam loop (for comparison)')
    p.add_argument('--iterations', type=int, default=500,
                   help='MIRL: iteration cap; a fit that reaches it is flagged not converged '
                        '(default 500)')
    p.add_argument('--sc-iterations', type=int, default=500,
                   help='C-MIRL theta_sc stage: iteration cap (default 500)')
    p.add_argument('--joint-iterations', type=int, default=0,
                   help='C-MIRL: then fit all weights jointly, at most this many iterations '
                        '(default 0: off)')
    p.add_argument('--gtol', type=float, default=1e-6,
                   help='converged: projected gradient inf-norm of the objective <= GTOL '
                        '(default 1e-6) ...')
    p.add_argument('--tol', type=float, default=1e-9,
                   help='... and relative change of the objective in the last iteration <= TOL '
                        '(default 1e-9)')
    p.add_argument('--lr', type=float, default=0.05, help='Adam only: learning rate (0.05)')
    p.add_argument('--l2', type=float, default=0.01, help='L2 weight (default 0.01)')
    p.add_argument('--patience', type=int, default=10,
                   help='Adam only: the relative change stays below TOL this many iterations')
    p.add_argument('--core-config', type=Path, default=None,
                   help='core YAML (lattice, features, game); default config/core.yaml')


def _calib_config(args: argparse.Namespace) -> Any:
    from comm_planner.calib.mirl import CalibConfig
    return CalibConfig(iterations=args.iterations, sc_iterations=args.sc_iterations,
                       joint_iterations=args.joint_iterations, lr=args.lr, l2=args.l2,
                       rel_tol=args.tol, patience=args.patience, optimizer=args.optimizer,
                       gtol=args.gtol)


def select_bags(path: Path, pairs: list[str] | None) -> list[Path]:
    """The pair bags of BAGS (a folder of bags or one bag), optionally only `pairs`."""
    from comm_planner.io.bagio import find_pair_bags
    if not Path(path).exists():
        raise BagError(f'{path}: no such folder; give a folder of pair bags or one pair bag.')
    if Path(path).is_dir() and not any(Path(path).iterdir()):
        raise BagError(f'{path}: the folder is empty; convert NGSIM pairs into it first '
                       '(comm-planner convert-ngsim INPUT --out FOLDER).')
    bags = find_pair_bags(Path(path))
    if pairs:
        want = set(pairs)
        bags = [b for b in bags if b.name in want]
        missing = sorted(want - {b.name for b in bags})
        if missing:
            raise BagError(f'{path}: no pair bag(s) {", ".join(missing)} here.')
    return bags


def _command_line() -> str:
    return 'comm-planner ' + ' '.join(shlex.quote(a) for a in sys.argv[1:])


def cmd_calibrate(args: argparse.Namespace) -> int:
    import torch

    from comm_planner.calib import evaluate as E
    from comm_planner.calib import mirl as M
    from comm_planner.calib.variants import default_prior, variant
    from comm_planner.config import to_mapping
    from comm_planner.io.weights import WeightsFile, game_settings, load_weights, save_weights
    torch.set_num_threads(1)
    v = variant(args.model)
    ccfg = _calib_config(args)
    if not args.out.parent.is_dir():
        raise CalibrationError(f'{args.out.parent}: no such folder for --out; create it first.')
    bags = select_bags(args.bags, args.pairs)
    settings = E.EvalSettings(core_config=str(args.core_config or ''), calib=ccfg)
    core = E.core_config(settings)
    items: list[Any] = []
    scene_feats: list[Any] = []
    split: dict[str, Any] = {}
    kinds: set[str] = set()
    t0 = time.perf_counter()
    if args.workers < 1:
        raise CalibrationError(f'--workers must be >= 1, got {args.workers}.')
    log.info('%d pair(s): computing features once per scene', len(bags))
    for rec, its, fx in E.bag_features(bags, settings, args.workers, args.scheduler,
                                       args.local_cluster):
        items += its
        scene_feats += fx
        kinds.add(rec.kind)
        split[rec.pair_id] = {'kind': rec.kind,
                              'train': [s.index for s, sp in its if sp == 'train'],
                              'test': [s.index for s, sp in its if sp == 'test']}
    prep = M.prepare(items, core.lattice, core.features, features=scene_feats,
                     feature_scales=core.game.feature_scales)
    log.info('features: %.1f ms per scene; %d train, %d test scenes', 1e3 *
             float(np.mean(prep.feature_s_per_scene)), len(prep.train), len(prep.test))
    prior = args.prior or (default_prior(next(iter(kinds))) if len(kinds) == 1 else 'uniform')
    init = E._init_weights(settings)
    if args.init is not None:
        w0 = load_weights(args.init)
        init = (w0.theta_e_array, w0.theta_o_array, w0.theta_sc_array)
    cfg = E._game_cfg(settings, prior, v.game)
    log.info('MIRL: up to %d iterations over %d train scenes', ccfg.iterations, len(prep.train))
    fit = M.fit_mirl(prep.train, init[:2], cfg, ccfg, v.features)
    _log_stage(fit.logs[0], fit.start_ll, fit.train_ll)
    logs = list(fit.logs)
    mirl_ll = fit.train_ll
    if v.stage == 'cmirl':
        fit = M.fit_cmirl(prep.train, fit, cfg, ccfg, v.features)
        logs += fit.logs
        for lg in fit.logs:
            _log_stage(lg, lg.ll_ego[0] + lg.ll_obj[0], lg.ll_ego[-1] + lg.ll_obj[-1])
        log.info('C-MIRL: train log-likelihood %.4f -> %.4f (MIRL %.4f): theta_sc %s',
                 fit.start_ll, fit.train_ll, mirl_ll, np.round(fit.theta_sc, 4).tolist())
    w = (fit.theta_e, fit.theta_o, fit.theta_sc)
    summ, _ = E.evaluate_model(prep.scenes, w, cfg, v.features)
    for sp in ('train', 'test'):
        if summ[sp]['n']:
            log.info('%s: best-of-3 FDE %.3f m, H %.3f nats over %d scenes', sp,
                     summ[sp]['fde3'], summ[sp]['h'], summ[sp]['n'])
    feats = to_mapping(core.features)
    if v.features == 'no_md':
        feats = {**feats}
    wf = WeightsFile.from_arrays(
        args.model, fit.theta_e, fit.theta_o, fit.theta_sc, prep.scales,
        game=game_settings(cfg, prior), lattice=to_mapping(core.lattice), features=feats,
        provenance={'bags': [str(b) for b in bags], 'pairs': sorted(split),
                    'split': split, 'seed': 0, 'command': _command_line(),
                    'scenes': {'train': len(prep.train), 'test': len(prep.test),
                               'dropped': prep.dropped},
                    'settings': {k: v_ for k, v_ in dataclasses.asdict(ccfg).items()},
                    'feature_variant': v.features or 'all'},
        log={'stages': [lg.summary(every=10) for lg in logs], 'mirl_train_ll': mirl_ll,
             'train_ll': fit.train_ll, 'evaluation': summ,
             'seconds': round(time.perf_counter() - t0, 2)},
        description=args.description or
        f'{args.model} calibrated on {len(split)} pair(s) ({", ".join(sorted(split))}) with prior '
        f'{prior}: see provenance and log.')
    save_weights(wf, args.out)
    print(f'wrote {args.out} ({args.model}, {len(prep.train)} train scenes, train '
          f'log-likelihood {fit.train_ll:.4f})')
    return 0


def _log_stage(lg: Any, ll0: float, ll1: float) -> None:
    msg = (f'{lg.stage}: train log-likelihood {ll0:.4f} -> {ll1:.4f} ({lg.optimizer}, '
           f'{lg.iterations} iterations, {lg.evaluations} evaluations, {lg.seconds:.1f} s, '
           f'|grad| {lg.grad_norm:.1e}, rel. change {lg.rel_change:.1e}: {lg.stopped})')
    if lg.converged:
        log.info(msg)
    else:
        log.warning('NOT CONVERGED: %s', msg)


def cmd_evaluate(args: argparse.Namespace) -> int:
    from comm_planner.calib import evaluate as E
    from comm_planner.io.weights import file_game_settings, load_weights
    if args.workers < 1:
        raise CalibrationError(f'--workers must be >= 1, got {args.workers}.')
    bags = select_bags(args.bags, args.pairs)
    init: dict[str, Any] = {}
    game: dict[str, Any] = {}
    if args.weights is not None:
        # with --fixed the file's model is what is evaluated: it must be one of --models
        # (as start weights any model will do; the default weights go with every variant)
        wf = load_weights(args.weights,
                          models=tuple(args.models) + ('default',) if args.fixed else None)
        init = {'theta_e': wf.theta_e_array.tolist(), 'theta_o': wf.theta_o_array.tolist(),
                'theta_sc': wf.theta_sc_array.tolist(), 'scales': wf.scales_array.tolist()}
        if args.fixed:
            game = {k: x for k, x in file_game_settings(wf).items()
                    if k not in ('prior_md', 'prior_thwf')}
    elif args.fixed:
        raise CalibrationError('--fixed evaluates a given model: add --weights WEIGHTS.yaml.')
    split, k = _parse_split(args.split)
    if split == 'drivers':
        return _evaluate_drivers(args, bags, k, init, game)
    settings = E.EvalSettings(models=tuple(args.models), priors=tuple(args.priors),
                              refit_mirl_per_prior=args.refit_priors, calib=_calib_config(args),
                              init=init, game=game, fixed=args.fixed,
                              core_config=str(args.core_config or ''),
                              mirl_from=str(args.mirl_from or ''), split=split)
    args.out.mkdir(parents=True, exist_ok=True)
    log.info('%d pair bag(s) -> %s (%d worker(s)); models %s; priors %s', len(bags), args.out,
             args.workers, ', '.join(settings.models), ', '.join(settings.priors))
    files = E.run_many(bags, args.out, settings, workers=args.workers,
                       provenance={'command': _command_line()}, scheduler=args.scheduler,
                       local_cluster=args.local_cluster)
    bad = []
    import json
    for f in files:
        r = json.loads(f.read_text())
        if r.get('error'):
            bad.append(f'{r["pair_id"]}: {r["error"]}')
    print(f'{len(files) - len(bad)} pair(s) evaluated into {args.out}'
          + (f'; {len(bad)} failed:\n  ' + '\n  '.join(bad) if bad else ''))
    return 0 if len(bad) < len(files) else 2


def _parse_split(words: list[str]) -> tuple[str, int]:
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


def _evaluate_drivers(args: argparse.Namespace, bags: list[Path], k: int, init: dict[str, Any],
                      game: dict[str, Any]) -> int:
    """evaluate --split drivers K: the K folds (calib/drivers.py), then the shipped weights."""
    from comm_planner.calib import drivers as D
    from comm_planner.calib import evaluate as E
    if args.fixed or args.mirl_from:
        raise CalibrationError('--split drivers calibrates every fold itself: leave out --fixed '
                               'and --mirl-from.')
    if args.scheduler or args.local_cluster:
        raise CalibrationError('--split drivers runs its folds in a local process pool '
                               '(--workers); the Dask engine is for the per-pair protocol.')
    settings = E.EvalSettings(models=tuple(args.models), priors=(), refit_mirl_per_prior=False,
                              calib=_calib_config(args), init=init, game=game,
                              core_config=str(args.core_config or ''))
    log.info('%d pair bag(s) -> %s: driver split, %d folds (%d worker(s)); models %s', len(bags),
             args.out, k, args.workers, ', '.join(settings.models))
    D.run_driver_folds(bags, args.out, settings, k, workers=args.workers,
                       provenance={'command': _command_line()})
    if str(args.shipped_weights) != 'none':
        D.shipped_weights_eval(args.shipped_weights, bags, args.out / 'shipped.json')
    print(f'driver split ({k} folds) evaluated into {args.out}')
    return 0


def cmd_compare_readings(args: argparse.Namespace) -> int:
    from comm_planner.calib import evaluate as E
    from comm_planner.calib import readings as RD
    readings = RD.load_readings(args.readings)
    if args.only:
        unknown = sorted(set(args.only) - set(readings))
        if unknown:
            raise CalibrationError(f'--only: unknown reading(s) {unknown}; the file has '
                                   f'{", ".join(readings)}.')
        readings = {n: readings[n] for n in args.only}
    if not args.summary_only:
        if args.workers < 1:
            raise CalibrationError(f'--workers must be >= 1, got {args.workers}.')
        bags = select_bags(args.bags, args.pairs)
        base = E.EvalSettings(models=('mirl', 'cmirl'), priors=(), refit_mirl_per_prior=False,
                              calib=_calib_config(args),
                              core_config=str(args.core_config or ''))
        log.info('%d pair bag(s) x %d reading(s) -> %s (%d worker(s))', len(bags),
                 len(readings), args.out, args.workers)
        RD.run_readings(bags, args.out, base, readings, workers=args.workers)
    doc = RD.summarise_readings(args.out)
    print((args.out / 'readings.md').read_text())
    print(f'chosen: {doc["chosen"]}')
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from comm_planner.calib import report as R
    out = R.write_report(args.results, args.out, case=args.case, command=_command_line(),
                         notes=args.notes, extra=args.extra, blocked=args.blocked,
                         timings=args.timings, drivers=args.drivers)
    print(f'wrote {out}')
    return 0
