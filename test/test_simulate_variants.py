"""simulate's variants: planner settings per --weights label (gate, theta overrides) and each
pair's own weights ('{pair}' in the path); the settings reach the episode's model."""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import pytest

from comm_planner.cli.simulate import jobs_from_args
from comm_planner.closed_loop.inputs import load_sim_model, parse_planner_settings
from comm_planner.errors import CommPlannerError, ConfigError

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'
WEIGHTS = REPO / 'config' / 'default_weights.yaml'


def args(**kw):
    base = dict(bags=[BAGS], objects=['idm'], weights=[f'a={WEIGHTS}'], planner=[],
                true_thwf=None, episodes=1, seed=0, duration=1.0, belief_mode='recursive',
                forgetting=0.1, level1_choice='sample', core_config=None, world='pure',
                traffic='sumo', leaders=None)
    base.update(kw)
    return argparse.Namespace(**base)


def test_planner_settings_parse_and_refuse():
    assert parse_planner_settings('gate=off,theta_inquiry=3') == {'gate': False,
                                                                  'theta_inquiry': 3.0}
    assert parse_planner_settings('') == {}
    assert parse_planner_settings('follower=idm') == {'follower': 'idm'}
    for bad, match in (('gate=maybe', 'expected on or off'), ('theta_pride=x', 'not a number'),
                       ('follower=gipps', 'expected one of idm, acc'),
                       ('speed=3', 'KEY one of gate'), ('theta_inquiry=nan', 'finite')):
        with pytest.raises(ConfigError, match=match):
            parse_planner_settings(bad)


def test_settings_reach_the_model():
    m, desc = load_sim_model(WEIGHTS, None, {'gate': False, 'theta_inquiry': 3.0})
    assert not m.core.safety.enabled and desc['gate'] is False
    assert float(m.weights.theta_sc[2]) == 3.0
    m0, _ = load_sim_model(WEIGHTS)
    assert m0.core.safety.enabled and m0.core.safety.follower_model == 'acc'
    m1, d1 = load_sim_model(WEIGHTS, None, {'follower': 'idm'})
    assert m1.core.safety.follower_model == 'idm' == d1['follower_model']
    assert float(m0.weights.theta_sc[1]) == float(m.weights.theta_sc[1])   # pride kept


def test_jobs_carry_the_planner_settings_and_a_label_must_exist():
    jobs = jobs_from_args(args(weights=[f'a={WEIGHTS}', f'b={WEIGHTS}'],
                               planner=['b:gate=off']))
    by = {j.variant: j for j in jobs}
    assert dict(by['b'].planner) == {'gate': False} and by['a'].planner == ()
    assert by['a'].digest() != by['b'].digest()


def test_the_core_configuration_is_part_of_an_episodes_key(tmp_path):
    """An episode planned under another core configuration (say another gate setting) is not
    resumed as this one: the configuration's bytes are in the key."""
    from comm_planner.io.model import CORE_YAML
    same = tmp_path / 'same.yaml'
    same.write_bytes(CORE_YAML.read_bytes())
    other = tmp_path / 'other.yaml'
    other.write_text(CORE_YAML.read_text().replace('follower_model: acc', 'follower_model: idm'))
    assert other.read_text() != same.read_text()
    base = jobs_from_args(args())[0]
    with_same = jobs_from_args(args(core_config=same))[0]
    with_other = jobs_from_args(args(core_config=other))[0]
    assert base.key()['core_sha'] == with_same.key()['core_sha'] != with_other.key()['core_sha']
    with pytest.raises(ConfigError, match='LABEL one of the --weights labels'):
        jobs_from_args(args(planner=['zz:gate=off']))


def test_each_pairs_own_weights(tmp_path):
    pairs = sorted(p.name for p in BAGS.iterdir() if (p / 'pair.yaml').is_file())
    for pid in pairs[:-1]:
        shutil.copy(WEIGHTS, tmp_path / f'{pid}.yaml')
    template = str(tmp_path / '{pair}.yaml')
    with pytest.raises(CommPlannerError, match=pairs[-1]):     # the missing one is named
        jobs_from_args(args(weights=[f'own={template}']))
    shutil.copy(WEIGHTS, tmp_path / f'{pairs[-1]}.yaml')
    jobs = jobs_from_args(args(weights=[f'own={template}']))
    assert sorted(Path(j.weights).stem for j in jobs) == pairs
    assert all(Path(j.weights).stem == j.pair_id for j in jobs)
