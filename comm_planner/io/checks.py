"""The arguments of every command, checked before any work (one table, one set of checks).

`check_args(args)` runs from the command dispatcher before the command's own function: every
path of the right kind (a folder of pair bags, each bag's digest checked; an existing file; an
output folder that is not a file or a bag; an output file that is not a folder, in a folder
that exists and is writable), every number in its range, every weights file valid. A bad
argument is one ConfigError line naming the flag, the value and what to do; no work was done
and nothing was written.

The rules are keyed by command and argparse `dest`; a command not in the table is not checked
here (its own code still checks what it reads). The checks themselves are also used directly
(`output_file`, `output_folder`, `pair_bags`) by code that resolves a path later.
"""
from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from comm_planner.errors import BagError, CommPlannerError, ConfigError
from comm_planner.io.files import missing_text

Check = Callable[[Any, str, argparse.Namespace | None], None]


# -- paths --------------------------------------------------------------------------------------
def input_file(value: Any, flag: str, _args: argparse.Namespace | None = None) -> None:
    """An existing, readable regular file."""
    if value is None:
        return
    p = Path(value)
    if not p.exists():
        raise ConfigError(f'{flag} {p}: {missing_text(p, "file")}.')
    if p.is_dir():
        raise ConfigError(f'{flag} {p}: is a folder; give a file.')
    if not os.access(p, os.R_OK):
        raise ConfigError(f'{flag} {p}: not readable (permissions).')


def input_folder(value: Any, flag: str, _args: argparse.Namespace | None = None) -> None:
    """An existing folder."""
    if value is None:
        return
    p = Path(value)
    if not p.exists():
        raise ConfigError(f'{flag} {p}: {missing_text(p)}.')
    if not p.is_dir():
        raise ConfigError(f'{flag} {p}: is a file, not a folder; give the folder that holds '
                          f'it ({p.parent}) or another folder.')


def _writable_folder(folder: Path, flag: str, what: Path) -> None:
    probe = folder
    while not probe.exists():   # the nearest existing ancestor decides whether mkdir can work
        probe = probe.parent
    if not probe.is_dir():
        raise ConfigError(f'{flag} {what}: cannot create the output folder ({probe} is a file); '
                          'choose another location.')
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError(f'{flag} {what}: {probe} is not writable; choose another location.')


def output_file(value: Any, flag: str, _args: argparse.Namespace | None = None) -> None:
    """A file to write: not a folder, in an existing writable folder."""
    if value is None:
        return
    p = Path(value)
    if p.is_dir():
        raise ConfigError(f'{flag} {p}: is a folder; give a file name (e.g. {p / "out"}...).')
    parent = p.parent if str(p.parent) else Path('.')
    if not parent.exists():
        raise ConfigError(f'{flag} {p}: no such folder {parent}; create it first.')
    if not parent.is_dir():
        raise ConfigError(f'{flag} {p}: {parent} is a file, not a folder.')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f'{flag} {p}: the folder {parent} is not writable.')
    if p.exists() and not os.access(p, os.W_OK) and not os.access(parent, os.W_OK):
        raise ConfigError(f'{flag} {p}: not writable.')


FIGURE_SUFFIXES = ('.png', '.pdf', '.svg', '.jpg', '.jpeg')   # what matplotlib writes here


def figure_file(value: Any, flag: str, args: argparse.Namespace | None = None) -> None:
    """An output_file whose suffix names a figure format."""
    output_file(value, flag, args)
    if value is not None and Path(value).suffix.lower() not in FIGURE_SUFFIXES:
        raise ConfigError(f'{flag} {value}: a figure is written as '
                          f'{", ".join(FIGURE_SUFFIXES)}; give a file name with one of these '
                          'suffixes (e.g. planes.png).')


def output_folder(value: Any, flag: str, _args: argparse.Namespace | None = None) -> None:
    """A folder to write into: not a file, creatable and writable."""
    if value is None:
        return
    p = Path(value)
    if p.exists() and not p.is_dir():
        raise ConfigError(f'{flag} {p}: exists and is a file, not a folder; give a folder (an '
                          'earlier result is never replaced by a folder).')
    _writable_folder(p, flag, p)


def results_folder(value: Any, flag: str, args: argparse.Namespace | None = None) -> None:
    """A results folder (output_folder), and not a pair bag or a folder of them, which its files
    would mix into. An existing results folder is fine: the commands that write one resume in
    it or replace their own files atomically."""
    output_folder(value, flag, args)
    p = Path(value) if value is not None else None
    if p is not None and p.is_dir() and ((p / 'metadata.yaml').is_file() or any(
            (d / 'metadata.yaml').is_file() for d in p.iterdir() if d.is_dir())):
        raise ConfigError(f'{flag} {p}: holds bags; give a folder of its own for the results.')


def new_folder(value: Any, flag: str, _args: argparse.Namespace | None = None) -> None:
    """A folder the command creates (a recording): must not exist yet, its parent writable."""
    if value is None:
        return
    p = Path(value)
    if p.exists():
        raise ConfigError(f'{flag} {p}: exists already; not overwriting it (give a new folder).')
    _writable_folder(p, flag, p)


def pair_bags(value: Any, flag: str, args: argparse.Namespace | None = None) -> None:
    """A pair bag folder or a folder of them; each (of --pairs, when given) passes its digest
    check (io.bagio.verify_pair_bag)."""
    if value is None:
        return
    from comm_planner.io import bagio
    for v in value if isinstance(value, list) else [value]:
        p = Path(v)
        if p.exists() and not p.is_dir():
            raise BagError(f'{flag} {p}: is a file, not a folder; give the pair bag folder that '
                           f'holds it ({p.parent}) or a folder of pair bags.')
        bags = bagio.find_pair_bags(p)
        want = getattr(args, 'pairs', None)
        if isinstance(want, str):
            want = [s.strip() for s in want.split(',') if s.strip()]
        if want:
            names = {b.name for b in bags}
            missing = [w for w in want if w not in names]
            if missing:
                raise BagError(f'--pairs: no pair bag {", ".join(missing)} in {p} (it holds '
                               f'{", ".join(sorted(names)[:8])}{" ..." if len(names) > 8 else ""}'
                               ').')
            bags = [b for b in bags if b.name in set(want)]
        for bag in bags:
            bagio.verify_pair_bag(bag)


def results_input(value: Any, flag: str, args: argparse.Namespace | None = None) -> None:
    """An `evaluate` output folder (run.json and pairs/)."""
    if value is None:
        return
    input_folder(value, flag, args)
    if not (Path(value) / 'run.json').is_file() or not (Path(value) / 'pairs').is_dir():
        raise ConfigError(f'{flag} {value}: not an evaluate output folder (no run.json and '
                          'pairs/); give the --out folder of an earlier `comm-planner evaluate`.')


def weights_file(value: Any, flag: str, _args: argparse.Namespace | None = None) -> None:
    """A valid weights file ('none' and '' pass: the commands read them as 'no file')."""
    if value is None or str(value) in ('', 'none'):
        return
    from comm_planner.io.weights import load_weights
    if '{pair}' in str(value):   # simulate's per-pair pattern: checked per pair by simulate
        return
    input_file(value, flag)
    load_weights(value)


def labelled_weights(value: Any, flag: str, args: argparse.Namespace | None = None) -> None:
    """simulate's [LABEL=]FILE list."""
    for v in value or []:
        weights_file(str(v).partition('=')[2] if '=' in str(v) else v, flag, args)


def input_paths(value: Any, flag: str, _args: argparse.Namespace | None = None) -> None:
    """Existing files or folders."""
    for v in value or []:
        if not Path(v).exists():
            raise ConfigError(f'{flag} {v}: {missing_text(Path(v), "file or folder")}.')


def input_files(value: Any, flag: str, args: argparse.Namespace | None = None) -> None:
    for v in value or []:
        input_file(v, flag, args)


# -- numbers ------------------------------------------------------------------------------------
def bound_text(x: float) -> str:
    """A bound as the user reads it: 100000, 4294967295, 0.5, 1e-06."""
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e16 else f'{x:g}'


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           what: str = '') -> Check:
    """A finite number in [lo, hi] ((lo, hi] with lo_open). A non-finite value is refused as
    such; `hi` bounds what a command can do with the value (an episode's length, a count of
    iterations) before anything is allocated from it."""
    def check(value: Any, flag: str, _args: argparse.Namespace | None = None) -> None:
        if value is None:
            return
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f'{flag} must be a number, got {value!r}.') from None
        if not math.isfinite(v):
            raise ConfigError(f'{flag} must be a finite number, got {value}.')
        if lo is not None and hi is not None:
            rng = f'in {"(" if lo_open else "["}{bound_text(lo)}, {bound_text(hi)}]'
        elif lo is not None:
            rng = f'{">" if lo_open else ">="} {bound_text(lo)}'
        else:
            rng = f'<= {bound_text(hi)}' if hi is not None else 'finite'
        bad = (lo is not None and (v <= lo if lo_open else v < lo)) \
            or (hi is not None and v > hi)
        if bad:
            raise ConfigError(f'{flag} must be {rng}{f" ({what})" if what else ""}, got '
                              f'{value}.')
    return check


def thwf_values(value: Any, flag: str, args: argparse.Namespace | None = None) -> None:
    """simulate --true-thwf: 'bins' or finite numbers."""
    for v in value or []:
        if v != 'bins':
            number(-100.0, 100.0)(v, flag, args)


def diff_pairs(value: Any, flag: str, _args: argparse.Namespace | None = None) -> None:
    """simulate --diff: A:B pairs of two labels."""
    for v in value or []:
        a, _, b = str(v).partition(':')
        if not a or not b:
            raise ConfigError(f'{flag} {v!r}: expected A:B (two variant labels, e.g. '
                              'gated:ungated).')


# Upper bounds: far beyond any meaningful use, and low enough that what a command allocates or
# loops over from the value stays small (an episode of 1e12 s, 1e12 iterations).
MAX_COUNT = 1_000_000                # scene indices, messages
MAX_ITERATIONS = 100_000             # iteration caps of a fit
MAX_WORKERS = 256                    # worker processes, local cluster workers
MAX_DURATION_S = 600.0               # a simulated episode [s] (a pair's drive is ~15 s)
MAX_WAIT_S = 86_400.0                # timeouts [s]
SEED = number(0, 2**32 - 1, what='a seed of numpy.random.default_rng')
COUNT = number(0, MAX_COUNT)         # counts, indices (0 allowed)
POSITIVE_INT = number(1, MAX_COUNT)  # every, top, episodes
ITERATIONS = number(1, MAX_ITERATIONS)
WORKERS = number(1, MAX_WORKERS)
DURATION = number(0.0, MAX_DURATION_S, lo_open=True)
WAIT = number(0.0, MAX_WAIT_S)       # 0 = no timeout
TOLERANCE = number(0.0, 1.0, lo_open=True)

_CALIB: dict[str, Check] = {
    'bags': pair_bags, 'core_config': input_file, 'iterations': ITERATIONS,
    'sc_iterations': ITERATIONS, 'joint_iterations': number(0, MAX_ITERATIONS),
    'gtol': number(0.0, 1000.0, lo_open=True), 'tol': TOLERANCE,
    'lr': number(0.0, 10.0, lo_open=True),
    'l2': number(0.0, 1e6), 'patience': number(1, MAX_ITERATIONS), 'workers': WORKERS,
    'local_cluster': number(0, MAX_WORKERS)}

RULES: dict[str, dict[str, Check]] = {
    'convert-ngsim': {'out': output_folder, 'inputs': input_paths, 'seed': SEED},
    'bag-info': {'path': input_folder},
    'plan-scene': {'bag': pair_bags, 'scene': COUNT, 'weights': weights_file,
                   'top': number(1, 1000), 'config': input_file},
    'diagnose-channel': {'bags': pair_bags, 'weights': weights_file, 'config': input_file,
                         'every': POSITIVE_INT, 'out': results_folder},
    'calibrate': {**_CALIB, 'out': output_file, 'init': weights_file,
                  'chunk': number(0, 100_000)},
    'finetune': {**_CALIB, 'out': output_file, 'weights': weights_file,
                 'k': number(1, 10_000), 'rounds': number(1, 100), 'every': number(1, 10_000),
                 'rollout_weight': number(0.0, 1e6, lo_open=True),
                 'duration': number(0.0, 600.0, lo_open=True), 'chunk': number(1, 100_000),
                 'max_label_error': number(0.0, 1000.0, lo_open=True)},
    'evaluate': {**_CALIB, 'out': results_folder, 'weights': weights_file,
                 'mirl_from': results_input, 'shipped_weights': weights_file},
    'compare-readings': {**_CALIB, 'out': results_folder, 'readings': input_file},
    'report': {'results': input_folder, 'out': results_folder},
    'simulate': {'bags': pair_bags, 'weights': labelled_weights,
                 'episodes': number(1, 10_000), 'seed': SEED, 'duration': DURATION,
                 'forgetting': number(0.0, 1.0), 'workers': WORKERS,
                 'batch': number(1, 10_000), 'figures': number(0, 1000),
                 'core_config': input_file, 'out': results_folder,
                 'true_thwf': thwf_values, 'diff': diff_pairs},
    'run': {'bag': pair_bags, 'rate': number(0.0, 100.0, lo_open=True),
            'weights': weights_file, 'params': input_files, 'record': new_folder,
            'respawn_delay': number(0.0, 3600.0), 'duration': DURATION,
            'episode_out': output_file, 'timeout': WAIT, 'foxglove_port': number(0, 65535),
            'true_thwf': number(-100.0, 100.0)},
    'echo': {'count': COUNT, 'timeout': WAIT},
    'set-weights': {'weights': weights_file, 'timeout': number(0.0, MAX_WAIT_S, lo_open=True)},
    'plot-planes': {'bag': input_folder, 'out': figure_file},
}


def new_output_folders(args: argparse.Namespace) -> list[Path]:
    """The output folders of `args.command` (RULES: output_folder, results_folder, new_folder)
    that do not exist yet, each as its topmost folder that does not exist: what the command
    may create before it fails."""
    rules = RULES.get(getattr(args, 'command', '') or '', {})
    kinds = (output_folder, results_folder, new_folder)
    out = []
    for d, c in rules.items():
        if c not in kinds or getattr(args, d, None) is None:
            continue
        p = Path(getattr(args, d)).absolute()
        if os.path.lexists(p):
            continue
        while not os.path.lexists(p.parent):   # the topmost folder that would be created
            p = p.parent
        out.append(p)
    return out


def remove_empty_folders(folders: list[Path]) -> None:
    """Remove each folder that holds no file (only empty folders, if any): what a refused or
    stopped command created and did not use; a folder with a result in it stays."""
    for folder in folders:
        if not folder.is_dir() or folder.is_symlink():
            continue
        if any(not p.is_dir() for p in folder.rglob('*')):
            continue
        for d in sorted((p for p in folder.rglob('*')), key=lambda p: -len(p.parts)):
            d.rmdir()
        folder.rmdir()


def flag_name(dest: str, parser_dests: dict[str, str] | None = None) -> str:
    """How the user wrote the argument: '--sc-iterations', or the metavar of a positional."""
    if parser_dests and dest in parser_dests:
        return parser_dests[dest]
    return '--' + dest.replace('_', '-')


def check_args(args: argparse.Namespace, positionals: dict[str, str] | None = None) -> None:
    """Check every argument of `args.command` that RULES names (CommPlannerError on the first
    bad one). `positionals`: dest -> the name to show for a positional argument."""
    rules = RULES.get(getattr(args, 'command', '') or '', {})
    reads = (pair_bags, weights_file, labelled_weights)   # these read files: after the rest
    for dest, check in sorted(rules.items(), key=lambda kv: kv[1] in reads):
        if not hasattr(args, dest):
            continue
        try:
            check(getattr(args, dest), flag_name(dest, positionals), args)
        except CommPlannerError:
            raise
        except (TypeError, ValueError) as exc:   # a value of another type than the rule's
            raise ConfigError(f'{flag_name(dest, positionals)}: {exc}') from exc


def positional_names(parser: argparse.ArgumentParser, command: str) -> dict[str, str]:
    """dest -> metavar (or dest in capitals) of the positional arguments of `command`."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and command in action.choices:
            sub = action.choices[command]
            return {a.dest: (a.metavar if isinstance(a.metavar, str) else a.dest.upper())
                    for a in sub._actions if not a.option_strings}
    return {}
