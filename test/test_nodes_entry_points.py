"""Every node of the suite is a ROS executable: docs/nodes.md's node table, the node modules and
setup.py's console scripts agree (what `ros2 run comm_planner <node>` and colcon rely on).

The entry points are read from setup.py itself (run with `setuptools.setup` replaced by a
recorder), not from an installed distribution: the venv's editable install may be another
checkout's.
"""
from __future__ import annotations

import ast
import configparser
import re
import runpy
from pathlib import Path
from typing import Any

import pytest
import setuptools

REPO = Path(__file__).resolve().parents[1]
NODES_DIR = REPO / 'comm_planner' / 'nodes'


def setup_kwargs() -> dict[str, Any]:
    """The keyword arguments setup.py passes to setuptools.setup."""
    got: dict[str, Any] = {}
    real = setuptools.setup
    setuptools.setup = lambda **kw: got.update(kw)   # type: ignore[assignment]
    try:
        runpy.run_path(str(REPO / 'setup.py'), run_name='__main__')
    finally:
        setuptools.setup = real
    return got


def console_scripts() -> dict[str, str]:
    """exe name -> 'module:function' of setup.py's console scripts."""
    out = {}
    for line in setup_kwargs()['entry_points']['console_scripts']:
        name, target = (s.strip() for s in line.split('='))
        out[name] = target
    return out


def documented_nodes() -> dict[str, str]:
    """node name -> module path of the node table of docs/nodes.md."""
    rows = re.findall(r'^\| `(\w+)` \| `(comm_planner/nodes/\w+\.py)` \|',
                      (REPO / 'docs' / 'nodes.md').read_text(), re.MULTILINE)
    return dict(rows)


def node_modules() -> set[str]:
    """Modules of comm_planner/nodes that define an rclpy node class (Node, LifecycleNode,
    lifecycle.Managed) and a main() to run it."""
    out = set()
    for path in NODES_DIR.glob('*.py'):
        tree = ast.parse(path.read_text())
        for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
            bases = {b.id if isinstance(b, ast.Name) else getattr(b, 'attr', '')
                     for b in cls.bases}
            if bases & {'Node', 'LifecycleNode', 'Managed'} and any(
                    isinstance(f, ast.FunctionDef) and f.name == 'main' for f in tree.body):
                out.add(path.stem)
    return out


def test_the_node_table_lists_every_node_module():
    documented = documented_nodes()
    assert len(documented) >= 6, documented   # the table is there and parsed
    for name, module in documented.items():
        assert module == f'comm_planner/nodes/{name}.py', (name, module)
        assert (REPO / module).is_file(), module
    assert node_modules() == set(documented), \
        'a node module is missing from the node table of docs/nodes.md (or listed wrongly)'


@pytest.mark.parametrize('name', sorted(documented_nodes()))
def test_every_documented_node_is_an_entry_point(name):
    scripts = console_scripts()
    assert scripts.get(name) == f'comm_planner.nodes.{name}:main', \
        f'{name}: not a console script of setup.py; `ros2 run comm_planner {name}` would fail'
    tree = ast.parse((NODES_DIR / f'{name}.py').read_text())
    funcs = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'main' in funcs, f'{name}.py has no main()'
    mains = [n for n in tree.body if isinstance(n, ast.If)
             and ast.unparse(n.test) == "__name__ == '__main__'"]
    assert mains, f'{name}.py cannot run as python -m comm_planner.nodes.{name}'


def test_scripts_go_where_ros2_run_looks():
    cfg = configparser.ConfigParser()
    cfg.read(REPO / 'setup.cfg')
    assert cfg['develop']['script_dir'] == '$base/lib/comm_planner'
    assert cfg['install']['install_scripts'] == '$base/lib/comm_planner'
