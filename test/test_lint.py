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
