"""`comm-planner simulate`: closed-loop episodes over pair bags (core/sim.py), in a process pool.

    comm-planner simulate BAGS... --object {log,idm,level1,sumo} [--weights F [F ...]]
        [--true-thwf V [V ...] | --true-thwf bins] [--episodes N --seed S]
        [--world pure|sumo [--traffic sumo|log] [--leaders nearest|log]] --out DIR

Every (pair, weights file, object setting, seed) is one episode; JSON per episode under
DIR/episodes, resumable; DIR/README.md (tables with intervals), DIR/summary.json and
DIR/figures/ at the end. A weights file may be given as LABEL=PATH (label in the tables;
default: the file's stem).
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


from comm_planner.closed_loop import (DEFAULT_BATCH, LEADER_MODES, PLANNER_SETTINGS,  # noqa: F401
                                      TRAFFIC_MODES, WORLDS)
from comm_planner.core.names import BELIEF_MODES, LEVEL1_CHOICES  # noqa: F401 (torch-free)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        'simulate', help='closed-loop episodes: the planner drives, the object reacts',
        description="Closed-loop simulation (docs/closed_loop.md): from each pair's first "
                    'frame the ego executes 0.1 s of its plan and re-plans at 10 Hz; the object '
                    'follows its log, the IDM, or the level-1 model with a hidden theta_THWF.')
    p.add_argument('bags', type=Path, nargs='+', help='pair bag folders or folders of them')
    p.add_argument('--object', dest='objects', nargs='+', required=True, metavar='MODEL',
                   help="object model(s): log, idm, level1; sumo (SUMO's driver, --world sumo)")
    p.add_argument('--weights', nargs='+', default=[''], metavar='[LABEL=]F',
                   help='weights file(s) (default: the shipped config/default_weights.yaml); '
                        "'{pair}' in F is replaced by each pair's id (each pair's own weights, "
                        'e.g. own=W/{pair}.yaml)')
    p.add_argument('--planner', nargs='+', default=[], metavar='LABEL:K=V[,K=V]',
                   help='planner settings of a variant (a --weights label): ' + ', '.join(
                       f'{k}={v} ({what})' for k, (v, what) in PLANNER_SETTINGS.items())
                   + '; e.g. cmirl_nogate:gate=off cmirl_i3:theta_inquiry=3')
    p.add_argument('--baselines', nargs='+', default=[], metavar='DRIVER',
                   choices=('idm_mobil', 'constant_velocity', 'log_replay', 'sumo'),
                   help='rule-based ego drivers run beside the planner, each a variant of its '
                        'name (core/ego_drivers.py): idm_mobil, constant_velocity, log_replay; '
                        "sumo: SUMO's own driver (LC2013; --world sumo)")
    p.add_argument('--true-thwf', nargs='+', default=None, metavar='V',
                   help="level1: hidden theta_THWF value(s), or 'bins' for every bin centre")
    p.add_argument('--episodes', type=int, default=1, help='episodes per setting (seeds S, '
                   'S+1, ...; default 1)')
    p.add_argument('--seed', type=int, default=0, help='first seed (default 0)')
    p.add_argument('--duration', type=float, default=15.0, help='episode length [s] (15)')
    p.add_argument('--belief-mode', choices=BELIEF_MODES, default='recursive',
                   help='belief updater mode (default recursive)')
    p.add_argument('--forgetting', type=float, default=0.1,
                   help='recursive mode forgetting f (default 0.1)')
    p.add_argument('--level1-choice', choices=LEVEL1_CHOICES, default='sample',
                   help='level1 object: sample its response (seeded) or take the most probable')
    p.add_argument('--world', choices=WORLDS, default='pure',
                   help='what moves every vehicle but the ego: pure (the logs; default) or sumo '
                        '(Eclipse SUMO, docs/closed_loop.md)')
    p.add_argument('--traffic', choices=TRAFFIC_MODES, default='sumo',
                   help='--world sumo: SUMO drives the other vehicles (sumo, default) or places '
                        'them on their logs (log)')
    p.add_argument('--leaders', choices=LEADER_MODES, default=None,
                   help='--world sumo: leaders re-found each step (nearest; default with '
                        '--traffic sumo) or the logged ones (log; default with --traffic log)')
    p.add_argument('--core-config', type=Path, default=None,
                   help="the simulator's core configuration (default config/core.yaml)")
    p.add_argument('--workers', type=int, default=2, help='worker processes (default 2)')
    p.add_argument('--batch', type=int, default=DEFAULT_BATCH, metavar='N',
                   help='episodes per batch in each worker, stepped in lock-step with one game '
                        f'per step (core/batch_sim.py; default {DEFAULT_BATCH}; 1: one at a '
                        'time; SUMO episodes always run one at a time)')
    p.add_argument('--figures', type=int, default=3, help='figures for this many pairs (3)')
    p.add_argument('--diff', nargs='*', default=None, metavar='A:B',
                   help='paired differences to tabulate (variant labels), e.g. cmirl:mirl')
    p.add_argument('--out', type=Path, required=True, help='results folder')
    p.add_argument('--title', default='Closed-loop results', help='title of DIR/README.md')
    p.set_defaults(func=cmd_simulate)


def jobs_from_args(args: argparse.Namespace) -> list[Any]:
    """The episodes of the command line (closed_loop.runner.build_jobs)."""
    from comm_planner.closed_loop.runner import build_jobs
    return build_jobs(args.bags, args.objects, args.weights, planner_specs=args.planner,
                      true_thwf=args.true_thwf, episodes=args.episodes, seed=args.seed,
                      duration_s=args.duration, belief_mode=args.belief_mode,
                      forgetting=args.forgetting, level1_choice=args.level1_choice,
                      core_config=args.core_config, world=getattr(args, 'world', 'pure'),
                      traffic=getattr(args, 'traffic', 'sumo'),
                      leaders=getattr(args, 'leaders', None),
                      baselines=getattr(args, 'baselines', []))


def cmd_simulate(args: argparse.Namespace) -> int:
    from comm_planner.closed_loop.runner import simulate
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = jobs_from_args(args)
    recs = simulate(jobs, args.out, args.workers, args.title, args.diff or [], args.figures,
                    args.batch)
    print(f'{len(recs)} of {len(jobs)} episodes; report: {args.out / "README.md"}')
    return 0 if len(recs) == len(jobs) else 1
