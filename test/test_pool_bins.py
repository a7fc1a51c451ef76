"""scripts/pool_bins.py: a level-1 run pooled over its bins, within one run and across runs."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from scripts_support import load_script

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / 'bags' / 'S001'
WEIGHTS = REPO / 'config' / 'default_weights.yaml'


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """Two short level-1 runs (two bins each): 'a' and 'b' in one, 'c' alone in the other."""
    from comm_planner.cli import main
    base = tmp_path_factory.mktemp('pool')
    common = ['--object', 'level1', '--true-thwf', '-3.5', '-0.5', '--duration', '0.3',
              '--workers', '1', '--figures', '0']
    one, two = base / 'one', base / 'two'
    assert main(['simulate', str(BAG), *common, '--weights', f'a={WEIGHTS}', f'b={WEIGHTS}',
                 '--planner', 'b:choice=candidate', '--out', str(one)]) == 0
    assert main(['simulate', str(BAG), *common, '--weights', f'c={WEIGHTS}',
                 '--out', str(two)]) == 0
    return one, two


def test_variants_of_two_runs_pool_as_those_of_one(runs, capsys):
    one, two = runs
    script = load_script('pool_bins')
    assert script.main([str(one), 'a', 'b']) == 0
    within = capsys.readouterr().out
    assert script.main(['--variant', f'a={one}:a', f'b={one}:b']) == 0
    assert capsys.readouterr().out == within
    assert "episodes: {'a': 2, 'b': 2}" in within
    # 'c' is 'a' again (same weights, same default rule, same seeds), run apart: the pairing
    # matches episode by episode, so every paired difference is exactly 0
    assert script.main(['--variant', f'a={one}:a', f'c={two}:c']) == 0
    across = capsys.readouterr().out
    diffs = re.findall(r'c − a (\S+) \[(\S+), (\S+)\]', across)
    assert diffs and all(float(v) == 0.0 for d in diffs for v in d)


def test_bad_requests_are_named(runs, capsys):
    one, two = runs
    script = load_script('pool_bins')
    with pytest.raises(SystemExit, match='expected NAME=RUN:VARIANT'):
        script.main(['--variant', f'{one}:a'])
    assert script.main(['--variant', f'a={one}:a', f'z={two}:zz']) == 1
    assert 'no episodes of' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script.main([str(one), 'a', '--variant', f'c={two}:c'])
