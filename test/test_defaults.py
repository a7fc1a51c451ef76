"""One default per setting: where a default is written twice (a node's Param table and its
config/*.params.yaml, a dataclass and config/core.yaml, the channel reading in the game, the
readings file and the shipped weights), the copies are equal; name tuples are not copied.
"""
from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
PARAMS_FILES = sorted((REPO / 'config').glob('*.params.yaml'))


@pytest.mark.parametrize('path', PARAMS_FILES, ids=lambda p: p.name)
def test_params_file_equals_the_param_table(path: Path) -> None:
    """Every parameter of config/<node>.params.yaml is declared by the node (nodes/<node>.py
    PARAMS) with the same default, of the same type (the file's type is the ROS type)."""
    node = path.name.split('.')[0]
    specs = {p.name: p for p in importlib.import_module(f'comm_planner.nodes.{node}').PARAMS}
    data = yaml.safe_load(path.read_text())
    assert list(data) == [node], f'{path.name}: one section, named {node}'
    values = data[node]['ros__parameters']
    unknown = sorted(set(values) - set(specs))
    assert not unknown, f'{path.name}: {unknown} are not parameters of {node}'
    differ = {k: (v, specs[k].default) for k, v in values.items()
              if v != specs[k].default or type(v) is not type(specs[k].default)}
    assert not differ, f'{path.name}: file vs Param default: {differ}'


def test_core_yaml_equals_the_dataclass_defaults() -> None:
    """config/core.yaml and the dataclass defaults of every section are one default."""
    from comm_planner.core.plan import CoreConfig
    from comm_planner.io.model import load_core_config
    assert load_core_config() == CoreConfig()


def test_the_default_reading_is_the_shipped_one() -> None:
    """The channel reading of GameConfig's defaults (= config/core.yaml) is the reading
    s30_raw of config/readings.yaml and the reading the shipped weights were calibrated under."""
    from comm_planner.core.game import GameConfig
    from comm_planner.core.readings import LEGACY_READING
    game = GameConfig()
    ours = {k: getattr(game, k) for k in LEGACY_READING}
    readings = yaml.safe_load((REPO / 'config' / 'readings.yaml').read_text())['readings']
    assert {**LEGACY_READING, **readings['s30_raw']} == ours
    shipped = yaml.safe_load((REPO / 'config' / 'default_weights.yaml').read_text())['game']
    assert {k: shipped[k] for k in LEGACY_READING} == ours


def _name_tuples() -> dict[tuple[str, ...], str]:
    from comm_planner import closed_loop
    from comm_planner.core import names
    out = {}
    for module, where in ((names, 'core/names.py'), (closed_loop, 'closed_loop/__init__.py')):
        for attr, value in vars(module).items():
            if attr.isupper() and isinstance(value, tuple) and len(value) >= 2:
                out[value] = f'{where}:{attr}'
    return out


def test_name_tuples_are_imported_not_copied() -> None:
    """No module spells out a tuple of names that core/names.py (or closed_loop's world modes)
    owns: it imports it, so that adding a name changes every list."""
    owned = _name_tuples()
    assert ('si', 'pride', 'inquiry', 'benef') in owned
    homes = {REPO / 'comm_planner' / 'core' / 'names.py',
             REPO / 'comm_planner' / 'closed_loop' / '__init__.py'}
    found = []
    for path in sorted((REPO / 'comm_planner').rglob('*.py')):
        if path in homes:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Tuple) and node.elts and all(
                    isinstance(e, ast.Constant) and isinstance(e.value, str) for e in node.elts):
                value = tuple(e.value for e in node.elts)   # type: ignore[attr-defined]
                if value in owned:
                    found.append(f'{path.relative_to(REPO)}:{node.lineno} copies {owned[value]}')
    assert not found, found
