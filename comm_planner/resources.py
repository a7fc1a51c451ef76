"""Where the package's shipped files are (the one resource locator), and how generated files show a
path (never as an absolute path of this machine).

Two layouts hold the shipped files. A source checkout has `config/`, `msg_defs/` and `docs/`
beside the `comm_planner` package folder. An ament / colcon install (setup.py's data_files) puts
`config/` into `<prefix>/share/comm_planner/`, with the package in
`<prefix>/lib/pythonX.Y/site-packages/comm_planner`. No ROS import.
"""
from __future__ import annotations

import os
import shlex
from pathlib import Path

PACKAGE = 'comm_planner'
_PACKAGE_DIR = Path(__file__).resolve().parent


def checkout_root() -> Path:
    """The folder holding the package folder: the repository in a source checkout."""
    return _PACKAGE_DIR.parent


def share_dir() -> Path | None:
    """`<prefix>/share/comm_planner` of an install, None when the package is not installed
    under a prefix (site-packages four levels below it)."""
    parents = _PACKAGE_DIR.parents
    if len(parents) < 4:
        return None
    return parents[3] / 'share' / PACKAGE


def config_path(name: str) -> Path:
    """A shipped file of config/ (`name` may hold a subfolder, e.g. foxglove/x.json): the
    checkout's if it is there, else the install's share folder's if it is there, else the
    checkout's path (so that the error that follows names where it was looked for)."""
    src = checkout_root() / 'config' / name
    if src.exists():
        return src
    share = share_dir()
    installed = share / 'config' / name if share is not None else None
    return installed if installed is not None and installed.exists() else src


def _bags_placeholder(p: Path) -> str | None:
    """`BAGS/<pair>` for a pair bag (pair.yaml), `BAGS` for a folder of them (index.yaml, or a
    pair bag inside), None for anything else."""
    if (p / 'pair.yaml').is_file():
        return f'BAGS/{p.name}'
    try:
        if (p / 'index.yaml').is_file() or any((q / 'pair.yaml').is_file()
                                               for q in p.iterdir() if q.is_dir()):
            return 'BAGS'
    except OSError:
        pass
    return None


def shown_path(path: str | Path) -> str:
    """`path` as generated files show it, never an absolute path of this machine: relative to
    the checkout when inside it (`bags/S001`); under the shared data folder beside it
    (`$COMM_PLANNER_SHARED`, else ../shared) as `../shared/...`; else a placeholder: `BAGS`
    for a folder of pair bags, `BAGS/<pair>` for one pair bag, `RESULTS/<name>` (the last name)
    for anything else. A relative path stays as given."""
    p = Path(path)
    if not p.is_absolute():
        return str(path)
    resolved = p.resolve()
    root = checkout_root()
    try:
        return str(resolved.relative_to(root))
    except ValueError:
        pass
    shared = Path(os.environ.get('COMM_PLANNER_SHARED') or root.parent / 'shared').resolve()
    try:
        return str(Path('..') / 'shared' / resolved.relative_to(shared))
    except ValueError:
        pass
    return _bags_placeholder(resolved) or f'RESULTS/{resolved.name}'


def shown_command(command: str) -> str:
    """A recorded command line with every absolute path argument (`/x`, `--flag=/x`,
    `LABEL=/x`) in its shown_path form."""
    if not command:
        return command
    try:
        words = shlex.split(command)
    except ValueError:
        words = command.split()
    out = []
    for w in words:
        head, sep, tail = w.rpartition('=') if '=' in w else ('', '', w)
        if tail.startswith('/'):
            w = f'{head}{sep}{shown_path(tail)}'
        out.append(shlex.quote(w))
    return ' '.join(out)


def code_revision() -> str:
    """The git revision of the checkout the package runs from (short hash), with '+changes'
    when tracked files of the package differ from it; 'unknown' outside a git checkout. A
    results file records it, so that a document citing the file names the code it measured."""
    import subprocess

    def git(*args: str) -> str | None:
        try:
            proc = subprocess.run(['git', '-C', str(checkout_root()), *args],
                                  capture_output=True, text=True, timeout=30)
        except (OSError, subprocess.SubprocessError):
            return None
        return proc.stdout.strip() if proc.returncode == 0 else None

    rev = git('rev-parse', '--short', 'HEAD')
    if not rev:
        return 'unknown'
    changed = git('status', '--porcelain', '--untracked-files=no', '--', PACKAGE)
    return rev + ('+changes' if changed else '')
