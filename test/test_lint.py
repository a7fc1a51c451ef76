"""House lint and type checks run as part of the suite (ruff.toml, mypy.ini at the repo root)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', *args], cwd=REPO, capture_output=True,
                          text=True, timeout=600)


def test_ruff_is_clean() -> None:
    """ruff over the whole repository: line length 99, single quotes, pyflakes, bugbear."""
    proc = _run('ruff', 'check', '--no-cache', '--output-format', 'concise', '.')
    assert proc.returncode == 0, f'ruff found problems:\n{proc.stdout}{proc.stderr}'


def test_mypy_pure_modules() -> None:
    """mypy over the pure modules named in mypy.ini (comm_planner/core, config.py, errors.py)."""
    proc = _run('mypy', '--config-file', 'mypy.ini')
    assert proc.returncode == 0, f'mypy found problems:\n{proc.stdout}{proc.stderr}'
    assert 'Success' in proc.stdout, proc.stdout


def test_core_imports_nothing_above_it() -> None:
    """The pure core imports neither io, calib, nodes, the CLI nor ROS (imports run one way:
    nodes / io / calib -> core -> config). Kills a command or any I/O moved back into core/."""
    import ast
    banned = ('comm_planner.io', 'comm_planner.calib', 'comm_planner.nodes', 'comm_planner.cli',
              'rclpy', 'rosbags', 'mcap')
    found = []
    for path in sorted((REPO / 'comm_planner' / 'core').glob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ''] if isinstance(node, ast.ImportFrom) else [])
            found += [f'{path.name}: {n}' for n in names
                      if any(n == b or n.startswith(b + '.') for b in banned)]
    assert not found, found
