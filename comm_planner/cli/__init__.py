"""The `comm-planner` command: one module of this package per command group.

A module listed in COMMAND_MODULES defines `register(subparsers)`, which adds its subcommands
with `subparsers.add_parser(name, help=..., description=...)` and sets `func=<callable(args)>`
via `set_defaults`; the callable returns an exit status. Errors derived from CommPlannerError
are printed as one clear line and exit with status 2; anything else is a bug and shows its
traceback. The arguments are checked before the command runs (io/checks.py); a stop signal
ends it cleanly with one line and status 128 + the signal (comm_planner/interrupts.py). An
output folder the command created and left without a file is removed when it fails or stops.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys
import time

from comm_planner import __version__, interrupts
from comm_planner.errors import CommPlannerError
from comm_planner.io import checks

COMMAND_MODULES = (
    'comm_planner.cli.bags',          # convert-ngsim, bag-info
    'comm_planner.cli.plan',          # plan-scene
    'comm_planner.cli.channel',       # diagnose-channel
    'comm_planner.cli.calibration',   # calibrate
    'comm_planner.cli.evaluation',    # evaluate, report, compare-readings
    'comm_planner.cli.nodes',         # run, echo, set-weights, plot-planes
    'comm_planner.cli.simulate',      # simulate
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='comm-planner',
        description='Mutually communicative lane-change planning: NGSIM conversion, the '
                    'level-2 persuasion game, C-MIRL calibration and the ROS 2 node suite.')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    parser.add_argument('-v', '--verbose', action='store_true', help='log debug messages')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format='%(levelname)s %(name)s: %(message)s')
    if not getattr(args, 'func', None):
        parser.print_help(sys.stderr)
        return 2
    t0_s = time.time()
    # output folders the command may create: a refused or stopped command leaves none of them
    # behind empty
    fresh = checks.new_output_folders(args)
    with interrupts.stop_on_signals():   # the except clauses too: a second signal is ignored
        try:
            checks.check_args(args, checks.positional_names(parser, args.command))
            return int(args.func(args) or 0)
        except CommPlannerError as exc:
            checks.remove_empty_folders(fresh)
            print(f'comm-planner {args.command}: error: {exc}', file=sys.stderr)
            return 2
        except KeyboardInterrupt as exc:
            checks.remove_empty_folders(fresh)
            print(interrupts.stop_line(args.command, exc, args, t0_s), file=sys.stderr)
            return interrupts.exit_status(exc)

