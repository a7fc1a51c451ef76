"""`comm-planner calibrate` and the flags the calibration commands share (docs/calibration.md).

calibrate BAGS --out WEIGHTS.yaml   one model from the train scenes of every pair in BAGS (pooled)
evaluate BAGS --out RESULTS         per-pair calibration + evaluation of every variant (tables)
report RESULTS --out DIR            Markdown tables (ours beside the paper's) and PNG figures
compare-readings BAGS --out DIR     the channel readings through MIRL / C-MIRL, checks, choice
BAGS is a folder of pair bags or one pair bag (comm-planner convert-ngsim makes them).
"""
from __future__ import annotations

import argparse
import logging
import shlex
import sys
from pathlib import Path
from typing import Any

from comm_planner.resources import config_path, shown_command


log = logging.getLogger(__name__)

DEFAULT_WEIGHTS = config_path('default_weights.yaml')


def register(subparsers: Any) -> None:
    from comm_planner.calib.variants import MODEL_NAMES, PRIORS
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
    add_fit_args(p)
    p.add_argument('--init', type=Path, default=None,
                   help='weights file to start from (default: the core default weights)')
    p.add_argument('--description', default=None,
                   help="text for the weights file's description (default: generated)")
    p.add_argument('--workers', type=int, default=1,
                   help='processes for the per-pair feature computation (default 1)')
    p.add_argument('--chunk', type=int, default=0,
                   help="scenes per chunk of the gradient, one chunk's graph in memory at a "
                        'time (default 0: one chunk per lattice size, per pair on a cluster)')
    add_engine_args(p, 'with --scheduler / --local-cluster the scenes stay on the workers and '
                       'the fit sums their shares of the loss and gradient (data-parallel)')
    p.set_defaults(func=cmd_calibrate)

    from comm_planner.closed_loop.finetune import LABELS, LEADER_VIEWS, ROLLOUTS, FinetuneConfig
    d = FinetuneConfig()
    f = subparsers.add_parser(
        'finetune', help='fine-tune a weights file in closed loop (CAT-K rollouts)',
        description="Closed-loop fine-tuning (docs/calibration.md): roll the planner of "
                    "--weights out from every pair's first frame (object on its log, the gate "
                    'on), executing at each step, among its K most probable safe candidates, '
                    "the one nearest the human's logged position T ahead; label every EVERY-th "
                    "visited state with the human's candidate and refit the model on the logged "
                    'train scenes and those rollout scenes; ROUNDS rounds. Writes a weights '
                    "file atomically, and each round's to OUT_STEM.rounds/.")
    f.add_argument('bags', type=Path, help='a folder of pair bags, or one pair bag')
    f.add_argument('--weights', type=Path, required=True,
                   help='the weights file to fine-tune (its model, priors and scales are kept)')
    f.add_argument('--out', type=Path, required=True, help='weights file to write (YAML)')
    f.add_argument('--k', type=int, default=d.k,
                   help=f'CAT-K: the top K candidates to choose the nearest-to-log among '
                        f'(default {d.k}; 1 = on-policy rollouts)')
    f.add_argument('--rounds', type=int, default=d.rounds,
                   help=f'rounds of rollouts and refits (default {d.rounds})')
    f.add_argument('--every', type=int, default=d.every,
                   help=f'every n-th rollout step becomes a calibration scene (default {d.every})')
    f.add_argument('--rollout-weight', type=float, default=d.rollout_weight,
                   help='weight of a rollout scene relative to a logged scene in the objective '
                        f'(default {d.rollout_weight:g})')
    f.add_argument('--duration', type=float, default=d.duration_s,
                   help=f'rollout length [s] (default {d.duration_s:g})')
    f.add_argument('--leaders', choices=LEADER_VIEWS, default=d.leaders,
                   help="rollout scenes' leaders: as the planner predicts them (default) or "
                        'their logged futures')
    f.add_argument('--rollout', choices=ROLLOUTS, default=d.rollout,
                   help="what a rollout step executes: CAT-K's choice (default), or the "
                        "planner's own by its choice rule (policy: DAgger's on-policy states)")
    f.add_argument('--label', choices=LABELS, default=d.label,
                   help="rollout scenes' labels: the candidate nearest the human's logged "
                        "position T ahead (absolute), or nearest the human's lateral position "
                        "and longitudinal motion from the rollout's own position (relative_x)")
    f.add_argument('--last-round-only', action='store_true',
                   help="fit each round on the logged scenes and that round's rollout scenes "
                        '(default: every round so far)')
    f.add_argument('--ego-labels-only', action='store_true',
                   help="rollout scenes count with their ego label only (the object's logged "
                        "motion answered the human, not the rollout's ego)")
    f.add_argument('--max-label-error', type=float, default=None, metavar='M',
                   help="leave out rollout scenes whose human's position T ahead is farther "
                        'than M metres from every candidate (default: keep all)')
    f.add_argument('--chunk', type=int, default=64,
                   help='scenes per chunk of the gradient (memory; default 64)')
    f.add_argument('--workers', type=int, default=2,
                   help='processes for the rollouts (default 2)')
    add_fit_args(f)
    f.set_defaults(func=cmd_finetune)


def add_engine_args(p: argparse.ArgumentParser, what: str = '') -> None:
    """--scheduler | --local-cluster: where the pairs run (docs/calibration.md); `what`: the
    command's own use of the cluster, for its help."""
    g = (p.add_argument_group('cluster', what) if what else p).add_mutually_exclusive_group()
    g.add_argument('--scheduler', default=None, metavar='ADDRESS',
                   help='run the pairs on the Dask cluster whose scheduler is at ADDRESS '
                        '(e.g. tcp://10.0.0.5:8786; docs/calibration.md) instead of --workers')
    g.add_argument('--local-cluster', type=int, default=0, metavar='N',
                   help='start a Dask LocalCluster of N worker processes on 127.0.0.1 and run '
                        'the pairs on it')


def add_fit_args(p: argparse.ArgumentParser) -> None:
    """The fit's settings (calib.mirl.CalibConfig) and --pairs, --core-config."""
    p.add_argument('--pairs', nargs='+', default=None, metavar='PAIR_ID',
                   help='only these pairs (ids or bag folder names)')
    p.add_argument('--optimizer', choices=('lbfgs', 'adam'), default='lbfgs',
                   help='lbfgs: L-BFGS-B to the optimality test (default); adam: the Adam loop '
                        'of Huang et al. (for comparison)')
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


def calib_config(args: argparse.Namespace) -> Any:
    """The CalibConfig of add_fit_args' flags."""
    from comm_planner.calib.mirl import CalibConfig
    return CalibConfig(iterations=args.iterations, sc_iterations=args.sc_iterations,
                       joint_iterations=args.joint_iterations, lr=args.lr, l2=args.l2,
                       rel_tol=args.tol, patience=args.patience, optimizer=args.optimizer,
                       gtol=args.gtol)


def command_line() -> str:
    """This invocation, for the provenance of what it writes (paths as resources.shown_path
    shows them: no absolute path of this machine)."""
    return shown_command('comm-planner ' + ' '.join(shlex.quote(a) for a in sys.argv[1:]))


def cmd_calibrate(args: argparse.Namespace) -> int:
    import dataclasses

    from comm_planner.calib.pipeline import calibrate
    c = calibrate(args.bags, args.out, args.model,
                  dataclasses.replace(calib_config(args), chunk=args.chunk), pairs=args.pairs,
                  core_config=args.core_config, prior=args.prior, init_path=args.init,
                  description=args.description, workers=args.workers,
                  scheduler=args.scheduler, local_cluster=args.local_cluster,
                  command=command_line())
    print(f'wrote {c.path} ({c.model}, {c.n_train} train scenes, train '
          f'log-likelihood {c.train_ll:.4f})')
    return 0


def cmd_finetune(args: argparse.Namespace) -> int:
    import dataclasses
    import math

    from comm_planner.closed_loop.finetune import FinetuneConfig, finetune
    fcfg = FinetuneConfig(k=args.k, rounds=args.rounds, every=args.every,
                          rollout_weight=args.rollout_weight, duration_s=args.duration,
                          leaders=args.leaders, label=args.label, rollout=args.rollout,
                          aggregate=not args.last_round_only,
                          object_labels=not args.ego_labels_only,
                          max_label_error_m=(math.inf if args.max_label_error is None
                                             else args.max_label_error))
    ccfg = dataclasses.replace(calib_config(args), chunk=args.chunk)
    r = finetune(args.bags, args.weights, args.out, fcfg, ccfg, pairs=args.pairs,
                 core_config=args.core_config, workers=args.workers, command=command_line())
    last = r.rounds[-1]
    print(f'wrote {r.path} ({len(r.rounds)} round(s), {last["fit_scenes"]} scenes in the last '
          f'fit, {"converged" if last["fit"]["converged"] else "NOT CONVERGED"}; train '
          f'log-likelihood {last["fit"]["train_ll"]:.4f}, logged scenes '
          f'{last["fit"]["logged_ll"]:.4f})')
    return 0
