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
import logging
from pathlib import Path
from typing import Any

from comm_planner.errors import ConfigError

log = logging.getLogger('comm_planner.simulate')


# as core.sim's BELIEF_MODES / LEVEL1_CHOICES (SimConfig checks them again); not imported here:
# `comm-planner --help` must not load torch
BELIEF_MODES = ('per_scene', 'recursive')
LEVEL1_CHOICES = ('sample', 'mode')
WORLDS = ('pure', 'sumo')
# as closed_loop.sumo_world's TRAFFIC_MODES / LEADER_MODES (SumoSettings checks them again)
TRAFFIC_MODES = ('sumo', 'log')
LEADER_MODES = ('nearest', 'log')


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
                   help='planner settings of a variant (a --weights label): gate=on|off, '
                        "theta_pride=V, theta_inquiry=V (replacing the file's), e.g. "
                        'cmirl_nogate:gate=off cmirl_i3:theta_inquiry=3')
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
    p.add_argument('--figures', type=int, default=3, help='figures for this many pairs (3)')
    p.add_argument('--diff', nargs='*', default=None, metavar='A:B',
                   help='paired differences to tabulate (variant labels), e.g. cmirl:mirl')
    p.add_argument('--out', type=Path, required=True, help='results folder')
    p.add_argument('--title', default='Closed-loop results', help='title of DIR/README.md')
    p.set_defaults(func=cmd_simulate)


def _pair_path(path: str, pair_id: str) -> str:
    """A weights path with '{pair}' replaced by the pair id (each pair's own weights)."""
    return path.replace('{pair}', pair_id)


def _weights(specs: list[str]) -> list[tuple[str, str]]:
    out = []
    for s in specs:
        label, _, path = s.rpartition('=') if '=' in s else ('', '', s)
        if path and '{pair}' not in path and not Path(path).is_file():
            raise ConfigError(f'--weights: {path}: no such file.')
        out.append((label or (Path(path).stem if path else 'default'), path))
    labels = [label for label, _ in out]
    if len(set(labels)) != len(labels):
        raise ConfigError(f'--weights: labels must differ, got {labels}; use LABEL=PATH.')
    return out


def jobs_from_args(args: argparse.Namespace) -> list[Any]:
    from comm_planner.closed_loop.inputs import load_sim_model, parse_planner_settings
    from comm_planner.closed_loop.runner import Job
    from comm_planner.core.sim import OBJECT_MODELS
    from comm_planner.io.bagio import find_pair_bags, load_record
    bad = [o for o in args.objects if o not in OBJECT_MODELS]
    if bad:
        raise ConfigError(f'unknown object model(s) {", ".join(bad)}; known models: '
                          f'{", ".join(OBJECT_MODELS)}.')
    world = getattr(args, 'world', 'pure')
    if 'sumo' in args.objects and world != 'sumo':
        raise ConfigError("--object sumo is SUMO's own driver: it needs --world sumo.")
    settings: tuple[tuple[str, Any], ...] = ()
    if world == 'sumo':
        from comm_planner.closed_loop.sumo_world import check_available
        check_available()   # libsumo and netconvert, before any work
        leaders = args.leaders or ('nearest' if args.traffic == 'sumo' else 'log')
        settings = (('traffic', args.traffic), ('leaders', leaders))
    if args.episodes < 1:
        raise ConfigError(f'--episodes must be >= 1, got {args.episodes}.')
    bags = []
    for b in args.bags:
        found = find_pair_bags(b)
        if not found:
            raise ConfigError(f'{b}: no pair bags found (a pair bag holds pair.yaml).')
        bags += found
    weights = _weights(args.weights)
    planner: dict[str, dict[str, Any]] = {}
    for spec in args.planner:
        label, colon, planner_spec = spec.partition(':')
        if not colon or label not in dict(weights):
            raise ConfigError(f'--planner {spec!r}: expected LABEL:K=V[,K=V] with LABEL one of '
                              f'the --weights labels ({", ".join(dict(weights))}).')
        planner[label] = parse_planner_settings(planner_spec)
    pair_ids = [load_record(b).pair_id for b in bags]
    models = {}
    for label, path in weights:   # lattice mismatch or invalid file: fail before any work
        for p in sorted({_pair_path(path, pid) for pid in pair_ids}):
            models[label] = load_sim_model(p or None, args.core_config, planner.get(label))[0]
    sim = {'duration_s': args.duration, 'belief_mode': args.belief_mode,
           'forgetting': args.forgetting, 'level1_choice': args.level1_choice}
    jobs = []
    for obj in args.objects:
        if obj == 'level1':
            if not args.true_thwf:
                raise ConfigError("--object level1 needs --true-thwf V [V ...] or 'bins'.")
            if args.true_thwf == ['bins']:
                thwfs = [float(v) for v in next(iter(models.values())).core.game.thwf_centers]
            else:
                try:
                    thwfs = [float(v) for v in args.true_thwf]
                except ValueError as exc:
                    raise ConfigError(f'--true-thwf: {exc}') from None
        else:
            thwfs = [None]
        for bag, pid in zip(bags, pair_ids):
            for label, path in weights:
                for v in thwfs:
                    for s in range(args.seed, args.seed + args.episodes):
                        jobs.append(Job(str(bag), pid, label, _pair_path(path, pid), obj, v, s,
                                        sim,
                                        str(args.core_config or ''),
                                        tuple(sorted(planner.get(label, {}).items())),
                                        world=world, world_settings=settings))
    return jobs


def cmd_simulate(args: argparse.Namespace) -> int:
    from comm_planner.closed_loop.report import write_report
    from comm_planner.closed_loop.runner import run_jobs
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = jobs_from_args(args)
    log.info('%d episodes (%d workers) -> %s', len(jobs), args.workers, args.out)
    recs = run_jobs(jobs, args.out, args.workers)
    diffs = []
    for d in args.diff or []:
        a, _, b = d.partition(':')
        if not a or not b:
            raise ConfigError(f'--diff {d!r}: expected A:B (two variant labels).')
        diffs.append((a, b))
    if not recs:   # an empty run never replaces an earlier report
        raise ConfigError(f'no episode finished (see {args.out / "failures.txt"}); no report '
                          'written.')
    write_report(recs, args.out, args.title, diffs, args.figures)
    print(f'{len(recs)} of {len(jobs)} episodes; report: {args.out / "README.md"}')
    return 0 if len(recs) == len(jobs) else 1
