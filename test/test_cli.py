"""The installed `comm-planner` command: help that explains each subcommand, clear errors.

Runs the real console script that scripts/setup.sh installs on the venv's bin/ (next to the
interpreter running the tests), in a subprocess.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from comm_planner.cli import build_parser

EXE = Path(sys.executable).parent / 'comm-planner'
MISSING = '/nonexistent/comm_planner_test/no_such_input'
# Subcommands that read a file or folder, and an invocation that names a missing one.
FILE_INVOCATIONS = {
    'convert-ngsim': ['convert-ngsim', MISSING, '--out', '{tmp}/bags'],
    'bag-info': ['bag-info', MISSING],
    'plan-scene': ['plan-scene', MISSING, '--scene', '0'],
    'diagnose-channel': ['diagnose-channel', MISSING, '--out', '{tmp}/diag'],
    'calibrate': ['calibrate', MISSING, '--out', '{tmp}/weights.yaml'],
    'evaluate': ['evaluate', MISSING, '--out', '{tmp}/results'],
    'report': ['report', MISSING, '--out', '{tmp}/report'],
    'run': ['run', '--bag', MISSING, '--once', '--timeout', '20'],
    'plot-planes': ['plot-planes', MISSING, '--out', '{tmp}/planes.png'],
}


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def subcommand_help() -> dict[str, str]:
    parser = build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return {a.dest: a.help or '' for a in action._choices_actions}
    return {}


def cli(*args: str, env: dict[str, str] | None = None,
        timeout: float = 60) -> subprocess.CompletedProcess[str]:
    assert EXE.is_file(), f'{EXE} is missing: run bash scripts/setup.sh'
    return subprocess.run([str(EXE), *args], capture_output=True, text=True, env=env,
                          timeout=timeout)


def test_console_script_is_installed_in_the_venv() -> None:
    assert EXE.is_file() and EXE.stat().st_mode & 0o111, f'{EXE} missing or not executable'
    proc = cli('--version')
    assert proc.returncode == 0 and proc.stdout.startswith('comm-planner 0.'), proc


def test_help_lists_every_subcommand_with_its_explanation() -> None:
    helps = subcommand_help()
    assert helps, 'comm-planner registers no subcommand'
    proc = cli('--help')
    assert proc.returncode == 0, proc.stderr
    # argparse wraps long help lines at spaces and after hyphens, where the terminal width
    # (COLUMNS) says: compare without any whitespace
    out = ''.join(proc.stdout.split())
    for name, text in helps.items():
        assert name in out, f'--help does not list {name}'
        assert text, f'subcommand {name} has no help text'
        assert ''.join(text.split()) in out, f'--help lacks the explanation of {name}'


@pytest.mark.parametrize('name', sorted(subcommands()))
def test_each_subcommand_has_help(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    """In-process (one start of the command costs seconds): `comm-planner NAME --help`."""
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args([name, '--help'])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert f'usage: comm-planner {name}' in out
    assert len(out.splitlines()) > 3, f'{name} --help explains nothing:\n{out}'


def test_every_subcommand_help_names_its_flags(capsys: pytest.CaptureFixture[str]) -> None:
    """`comm-planner NAME --help` exits 0 and names every flag NAME takes (each group's
    module registers them: a flag added without help text or lost in a move shows here)."""
    parsers = subcommands()
    assert {'compare-readings', 'simulate', 'calibrate', 'run', 'convert-ngsim'} <= set(parsers)
    for name, sub in sorted(parsers.items()):
        with pytest.raises(SystemExit) as exit_info:
            build_parser().parse_args([name, '--help'])
        assert exit_info.value.code == 0, name
        out = capsys.readouterr().out
        flags = [o for a in sub._actions for o in a.option_strings if o != '-h']
        assert flags, f'{name} takes no flag'
        missing = [f for f in flags if f not in out]
        assert not missing, f'{name} --help does not name {missing}:\n{out}'


def test_command_modules_are_the_cli_package() -> None:
    """Every command group is a module of comm_planner/cli, and each one registers."""
    from comm_planner import cli
    assert all(m.startswith('comm_planner.cli.') for m in cli.COMMAND_MODULES)
    files = {p.stem for p in Path(cli.__file__).parent.glob('*.py')} - {'__init__', '__main__'}
    assert {m.rsplit('.', 1)[1] for m in cli.COMMAND_MODULES} == files


def test_no_subcommand_prints_usage_and_fails() -> None:
    proc = cli()
    assert proc.returncode == 2
    assert 'usage: comm-planner' in proc.stderr


def test_unknown_subcommand_is_a_clear_error() -> None:
    proc = cli('frobnicate')
    assert proc.returncode == 2
    assert "invalid choice: 'frobnicate'" in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_unknown_option_is_a_clear_error() -> None:
    proc = cli('--frobnicate')
    assert proc.returncode == 2
    assert 'unrecognized arguments: --frobnicate' in proc.stderr


def _file_cases() -> list[Any]:
    known = subcommands()
    cases = [pytest.param(name, argv, id=name) for name, argv in FILE_INVOCATIONS.items()
             if name in known]
    return cases or [pytest.param(None, None, id='none-registered')]


@pytest.mark.parametrize(('name', 'argv'), _file_cases())
def test_missing_input_file_is_a_clear_error(name: str | None, argv: list[str] | None,
                                             tmp_path: Path, ros_env: Any) -> None:
    assert name is not None and argv is not None, (
        f'none of the file-reading subcommands {sorted(FILE_INVOCATIONS)} is registered')
    proc = cli(*(a.format(tmp=tmp_path) for a in argv), env=ros_env.env, timeout=90)
    assert proc.returncode != 0, f'{name} on a missing file exited 0: {proc.stdout}'
    assert 'Traceback' not in proc.stderr, proc.stderr
    assert 'no_such_input' in proc.stderr, f'{name}: the message does not name the file: ' \
                                           f'{proc.stderr!r}'
