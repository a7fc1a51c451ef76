"""`comm-planner evaluate | report | compare-readings` (docs/calibration.md).

evaluate BAGS --out RESULTS         per-pair calibration + evaluation of every variant (tables)
report RESULTS --out DIR            Markdown tables (ours beside the paper's) and PNG figures
compare-readings BAGS --out DIR     the channel readings through MIRL / C-MIRL, checks, choice
BAGS is a folder of pair bags or one pair bag (comm-planner convert-ngsim makes them).
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from comm_planner.resources import config_path
from comm_planner.cli.calibration import (DEFAULT_WEIGHTS, add_engine_args, add_fit_args,
                                          calib_config, command_line)


def register(subparsers: Any) -> None:
    from comm_planner.calib.variants import MODEL_NAMES, PAPER_MODELS, PRIORS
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
    add_engine_args(p)
    add_fit_args(p)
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
        'compare-readings', help='run the channel readings through MIRL / C-MIRL',
        description='Every reading of READINGS (a comm_planner.readings/1 YAML, default '
                    'config/readings.yaml) through MIRL and C-MIRL on every pair in BAGS, the '
                    "pair's features computed once for all readings; per reading, the result "
                    'files of `evaluate` (OUT/<reading>/pairs) with the channel figures at the '
                    'fitted weights, then the pre-registered checks and choice '
                    '(OUT/readings.md, OUT/readings.json). Resumes. --summary-only re-reads OUT.')
    p.add_argument('bags', type=Path, help='a folder of pair bags, or one pair bag')
    p.add_argument('--out', type=Path, required=True, help='results folder')
    p.add_argument('--readings', type=Path, default=config_path('readings.yaml'),
                   help='readings file (default config/readings.yaml)')
    p.add_argument('--only', nargs='+', default=None, metavar='READING',
                   help='run only these readings of the file')
    p.add_argument('--workers', type=int, default=2, help='worker processes (default 2)')
    p.add_argument('--summary-only', action='store_true',
                   help='do not fit: summarise what OUT holds')
    add_fit_args(p)
    p.set_defaults(func=cmd_compare_readings)


def cmd_evaluate(args: argparse.Namespace) -> int:
    from comm_planner.calib.pipeline import evaluate
    r = evaluate(args.bags, args.out, models=tuple(args.models), priors=tuple(args.priors),
                 refit_priors=args.refit_priors, ccfg=calib_config(args),
                 split_words=args.split, pairs=args.pairs, weights=args.weights,
                 fixed=args.fixed, core_config=args.core_config, mirl_from=args.mirl_from,
                 workers=args.workers, scheduler=args.scheduler,
                 local_cluster=args.local_cluster, shipped_weights=args.shipped_weights,
                 command=command_line())
    if r.folds:
        print(f'driver split ({r.folds} folds) evaluated into {r.out}')
        return 0
    bad = r.failed
    print(f'{r.n_files - len(bad)} pair(s) evaluated into {r.out}'
          + (f'; {len(bad)} failed:\n  ' + '\n  '.join(bad) if bad else ''))
    return 0 if len(bad) < r.n_files else 2


def cmd_compare_readings(args: argparse.Namespace) -> int:
    from comm_planner.calib.pipeline import compare_readings
    doc = compare_readings(args.bags, args.out, args.readings, ccfg=calib_config(args),
                           only=args.only, pairs=args.pairs, core_config=args.core_config,
                           workers=args.workers, summary_only=args.summary_only)
    print((args.out / 'readings.md').read_text())
    print(f'chosen: {doc["chosen"]}')
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from comm_planner.calib.report import write_report
    out = write_report(args.results, args.out, case=args.case, command=command_line(),
                       notes=args.notes, extra=args.extra, blocked=args.blocked,
                       timings=args.timings, drivers=args.drivers)
    print(f'wrote {out}')
    return 0
