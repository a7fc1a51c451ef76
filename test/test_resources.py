"""The one resource locator (comm_planner/resources.py) in both layouts, and `io.model`.

The install layout is built for real: a prefix with lib/python3.X/site-packages/comm_planner
holding a copy of resources.py and share/comm_planner/config holding the shipped file, as
setup.py's data_files lay it out; the copy is imported from there.
"""
from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path
from typing import Any

import pytest

from comm_planner import resources

REPO = Path(__file__).resolve().parents[1]


def test_checkout_finds_every_shipped_config_file() -> None:
    shipped = sorted(REPO.glob('config/*.yaml')) + sorted(REPO.glob('config/foxglove/*.json'))
    assert len(shipped) >= 5
    for f in shipped:
        name = str(f.relative_to(REPO / 'config'))
        assert resources.config_path(name) == f, name
    assert resources.checkout_root() == REPO


def _installed_copy(prefix: Path) -> Any:
    pkg = prefix / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}' / \
        'site-packages' / 'comm_planner'
    pkg.mkdir(parents=True)
    shutil.copy(Path(resources.__file__), pkg / 'resources.py')
    spec = importlib.util.spec_from_file_location('installed_resources', pkg / 'resources.py')
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_install_tree_finds_the_share_folder(tmp_path: Path) -> None:
    prefix = tmp_path / 'install' / 'comm_planner'
    share = prefix / 'share' / 'comm_planner' / 'config'
    (share / 'foxglove').mkdir(parents=True)
    shutil.copy(REPO / 'config' / 'core.yaml', share / 'core.yaml')
    shutil.copy(REPO / 'config' / 'foxglove' / 'comm_planner.layout.json',
                share / 'foxglove' / 'comm_planner.layout.json')
    installed = _installed_copy(prefix)
    assert installed.share_dir() == prefix / 'share' / 'comm_planner'
    assert installed.config_path('core.yaml') == share / 'core.yaml'
    assert installed.config_path('foxglove/comm_planner.layout.json') == \
        share / 'foxglove' / 'comm_planner.layout.json'
    # in neither place: the checkout-layout path, which the error then names
    missing = installed.config_path('no_such.yaml')
    assert missing.name == 'no_such.yaml' and 'share' not in missing.parts


def test_shown_path_never_shows_a_machine_path(tmp_path: Path) -> None:
    assert resources.shown_path(REPO / 'bags' / 'S001') == 'bags/S001'
    assert resources.shown_path('bags/S001') == 'bags/S001'            # relative: as given
    bags = tmp_path / 'realbags'
    (bags / 'S001').mkdir(parents=True)
    (bags / 'S001' / 'pair.yaml').write_text('pair_id: S001\n')
    assert resources.shown_path(bags) == 'BAGS'
    assert resources.shown_path(bags / 'S001') == 'BAGS/S001'
    assert resources.shown_path(tmp_path / 'run' / 'results') == 'RESULTS/results'


def test_shown_command_replaces_every_absolute_argument(tmp_path: Path) -> None:
    (tmp_path / 'b' / 'S001').mkdir(parents=True)
    (tmp_path / 'b' / 'S001' / 'pair.yaml').write_text('pair_id: S001\n')
    cmd = (f'comm-planner simulate {tmp_path}/b --weights mirl={tmp_path}/w/mirl.yaml '
           f'cmirl=config/default_weights.yaml --out={tmp_path}/cl --notes {REPO}/docs/x.md')
    shown = resources.shown_command(cmd)
    assert shown == ('comm-planner simulate BAGS --weights mirl=RESULTS/mirl.yaml '
                     'cmirl=config/default_weights.yaml --out=RESULTS/cl --notes docs/x.md')
    assert str(tmp_path) not in shown and str(REPO) not in shown


def test_load_model_defaults_to_the_shipped_weights_and_applies_the_file() -> None:
    import yaml

    from comm_planner.io.model import load_core_config, load_model
    m = load_model()
    assert m.path == REPO / 'config' / 'default_weights.yaml'
    raw = yaml.safe_load(m.path.read_text())
    # the file's lattice overrides config/core.yaml key by key
    for key, value in (raw.get('lattice') or {}).items():
        assert getattr(m.core.lattice, key) == (tuple(value) if isinstance(value, list)
                                                else value), key
    assert m.weights.theta_e.tolist() == pytest.approx(
        [raw['theta_e'][k] for k in raw['theta_e']] if isinstance(raw['theta_e'], dict)
        else raw['theta_e'])
    assert load_model(m.path, load_core_config()).core == m.core
