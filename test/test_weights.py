"""Weights files (comm_planner/io/weights.py): round trip, validation, atomic save."""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from comm_planner.core.features import FEATURE_NAMES
from comm_planner.errors import WeightsError
from comm_planner.io import weights as W

REPO = Path(__file__).resolve().parents[1]


def _sample(model: str = 'cmirl') -> W.WeightsFile:
    rng = np.random.default_rng(3)
    return W.WeightsFile.from_arrays(
        model, rng.normal(size=9), rng.normal(size=9), [1.0, -0.1, 0.2, 0.05],
        rng.uniform(0.5, 5, size=9), game={'prior': 'uniform', 'use_pride': True,
                                           'inquiry_mode': 'mi'},
        lattice={}, features={}, provenance={'pairs': ['S001'], 'seed': 0},
        log={'stages': [{'stage': 'mirl', 'll': [-3.5, -3.1, -3.0]}]},
        description='test')


def test_round_trip_keeps_every_value(tmp_path: Path) -> None:
    wf = _sample()
    out = W.save_weights(wf, tmp_path / 'w.yaml')
    back = W.load_weights(out)
    assert back == wf
    np.testing.assert_array_equal(back.theta_e_array, wf.theta_e_array)
    assert back.theta_sc_array.tolist() == [1.0, -0.1, 0.2, 0.05]
    assert list(yaml.safe_load(out.read_text())) == list(W.TOP_KEYS)


def test_missing_file_and_not_yaml(tmp_path: Path) -> None:
    with pytest.raises(WeightsError, match='no such weights file'):
        W.load_weights(tmp_path / 'nope.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('theta_e: [1, 2\n')
    with pytest.raises(WeightsError, match='not a YAML file'):
        W.load_weights(bad)
    scalar = tmp_path / 'scalar.yaml'
    scalar.write_text('42\n')
    with pytest.raises(WeightsError, match='expected a YAML mapping'):
        W.load_weights(scalar)


def _write(tmp_path: Path, data: dict) -> Path:
    p = tmp_path / 'w.yaml'
    p.write_text(yaml.safe_dump(data))
    return p


def test_older_and_foreign_format(tmp_path: Path) -> None:
    data = _sample().to_mapping()
    data['format'] = 'comm_planner.weights/0'
    with pytest.raises(WeightsError, match='older than'):
        W.load_weights(_write(tmp_path, data))
    data['format'] = 'something/else'
    with pytest.raises(WeightsError, match='not a comm_planner weights file'):
        W.load_weights(_write(tmp_path, data))


def test_wrong_model_for_the_caller(tmp_path: Path) -> None:
    p = W.save_weights(_sample('mirl'), tmp_path / 'w.yaml')
    assert W.load_weights(p, models=('mirl', 'cmirl')).model == 'mirl'
    with pytest.raises(WeightsError, match="model 'mirl'.*--model cmirl"):
        W.load_weights(p, models=('cmirl',))


def test_missing_and_extra_keys(tmp_path: Path) -> None:
    data = _sample().to_mapping()
    del data['scales']
    data['bogus'] = 1
    with pytest.raises(WeightsError, match='missing key.*scales.*unknown key.*bogus'):
        W.load_weights(_write(tmp_path, data))
    data = _sample().to_mapping()
    del data['theta_e']['jerk']
    data['theta_e']['jerkk'] = 0.0
    with pytest.raises(WeightsError, match='theta_e: missing jerk; unknown jerkk'):
        W.load_weights(_write(tmp_path, data))
    data = _sample().to_mapping()
    data['game']['use_prid'] = True
    with pytest.raises(WeightsError, match='game: unknown key.*use_prid'):
        W.load_weights(_write(tmp_path, data))


@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf])
def test_non_finite_values(tmp_path: Path, value: float) -> None:
    data = _sample().to_mapping()
    data['theta_o']['speed'] = value
    with pytest.raises(WeightsError, match=r'theta_o\.speed is .*must be finite'):
        W.load_weights(_write(tmp_path, data))
    with pytest.raises(WeightsError, match='must be finite'):
        W.WeightsFile.from_arrays('cmirl', [value] + [0.0] * 8, [0.0] * 9, [1, 0, 0, 0],
                                  [1.0] * 9)


def test_bad_values(tmp_path: Path) -> None:
    data = _sample().to_mapping()
    data['scales']['md'] = 0.0
    with pytest.raises(WeightsError, match='scales.md is 0.0; scales must be > 0'):
        W.load_weights(_write(tmp_path, data))
    data = _sample().to_mapping()
    data['theta_sc']['pride'] = 'high'
    with pytest.raises(WeightsError, match='theta_sc.pride: expected a number'):
        W.load_weights(_write(tmp_path, data))
    data = _sample().to_mapping()
    data['game']['prior'] = 'cauchy'
    with pytest.raises(WeightsError, match='known priors'):
        W.load_weights(_write(tmp_path, data))
    with pytest.raises(WeightsError, match='expected 9 values'):
        W.WeightsFile.from_arrays('cmirl', [0.0] * 8, [0.0] * 9, [1, 0, 0, 0], [1.0] * 9)


def test_save_is_atomic_when_writing_fails(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                           ) -> None:
    target = W.save_weights(_sample('mirl'), tmp_path / 'w.yaml')
    before = target.read_bytes()

    def boom(src: str, dst: str) -> None:
        raise OSError('disk full')
    monkeypatch.setattr(os, 'replace', boom)
    with pytest.raises(OSError, match='disk full'):
        W.save_weights(_sample('cmirl'), target)
    assert target.read_bytes() == before          # the old file is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ['w.yaml']   # no temp file left


def test_save_into_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(WeightsError, match='no such folder'):
        W.save_weights(_sample(), tmp_path / 'no' / 'w.yaml')


def test_shipped_default_weights_load() -> None:
    p = REPO / 'config' / 'default_weights.yaml'
    wf = W.load_weights(p)
    assert set(wf.theta_e) == set(FEATURE_NAMES)
    assert 'shipped sample' in wf.description
    assert wf.provenance['pairs'] == sorted(d.name for d in (REPO / 'bags').iterdir()
                                            if (d / 'pair.yaml').is_file())
    assert wf.theta_e['collision'] == -10.0
    assert wf.log['train_ll'] >= wf.log['mirl_train_ll']     # C-MIRL nests MIRL


@pytest.mark.parametrize('what,key,value,words', [
    ('theta_e', 'speed', 1e308, r'theta_e\.speed is 1e\+308; \|weights\| must be <= 1e\+06'),
    ('theta_sc', 'pride', -1e300, r'theta_sc\.pride is -1e\+300; \|weights\| must be <= 1e'),
    ('scales', 'speed', 1e300, r'scales\.speed is 1e\+300, outside \[1e-06, 1e\+06\]'),
    ('scales', 'md', 1e-300, r'scales\.md is 1e-300, outside \[1e-06, 1e\+06\]'),
    ('scales', 'jerk', 5e-7, r'scales\.jerk is 5e-07, outside'),
])
def test_magnitudes_beyond_a_finite_game_are_refused(tmp_path: Path, what: str, key: str,
                                                     value: float, words: str) -> None:
    """Kills: a finite but huge weight (1e308: the game's probabilities NaN, `plan-scene`
    printing P = nan and exit 0) or scale (1e300, 1e-300) passing validation. The bounds are
    read by every weights reader (load_weights, parse_weights, WeightsFile)."""
    data = _sample().to_mapping()
    data[what][key] = value
    with pytest.raises(WeightsError, match=words):
        W.load_weights(_write(tmp_path, data))
    ok = _sample().to_mapping()
    ok[what][key] = 1e6 if what != 'scales' else 1e-6   # the bounds themselves load
    W.load_weights(_write(tmp_path, ok))


def test_a_game_that_is_not_finite_leaves_the_core_as_an_error_naming_the_weight() -> None:
    """Weights that bypass the file's bounds (built in code) and overflow the game: plan_scene
    raises WeightsError naming the largest weight instead of returning NaN probabilities.
    (observed_beliefs carries the same check; no weight of 1e308 was found that makes the
    beliefs NaN, so it has no case here.)

    Kills: plan_scene returning probs of NaN for theta_e.speed = 1e308 (the planner published
    p=nan at every plan and reported OK)."""
    import dataclasses

    from comm_planner.core.game import Weights, default_weights
    from comm_planner.core.plan import plan_scene
    from comm_planner.io.model import load_core_config
    from comm_planner.io.scenes import load_pair
    m = default_weights().to_mappings()
    huge = Weights.from_values({**m['theta_e'], 'speed': 1e308}, m['theta_o'], m['theta_sc'])
    core = load_core_config()
    wf = W.load_weights(REPO / 'config' / 'default_weights.yaml')
    scene = load_pair(REPO / 'bags' / 'S001').scene(3)
    with pytest.raises(WeightsError, match=r'not finite.*theta_e\.speed = 1e\+308'):
        plan_scene(scene, huge, core, wf.scales)
    sc = Weights.from_values(m['theta_e'], m['theta_o'], {**m['theta_sc'], 'pride': 1e308})
    with pytest.raises(WeightsError, match=r'theta_sc\.pride = 1e\+308'):
        plan_scene(scene, sc, core, wf.scales)
    assert dataclasses.is_dataclass(plan_scene(scene, default_weights(), core, wf.scales))
