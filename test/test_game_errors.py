"""Bad input to the game raises errors that say what is wrong."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from comm_planner.config import from_mapping
from comm_planner.core.game import GameConfig, Weights, default_weights, play, prejudice, \
    to_tensors
from comm_planner.errors import ConfigError, SceneError, WeightsError
from game_cases import random_features


@pytest.fixture
def feat():
    return random_features(np.random.default_rng(1), 3, 2, 4)


def test_nan_features_are_rejected(feat):
    bad = feat.thw_obj_ego.copy()
    bad[1, 0, 2] = np.nan
    with pytest.raises(SceneError,
                       match=r'thw_obj_ego holds NaN/inf \(first at index \[1, 0, 2\]'):
        to_tensors(dataclasses.replace(feat, thw_obj_ego=bad), np.ones(9))


def test_empty_lattices_are_rejected(feat):
    empty = dataclasses.replace(feat, f_ego=np.zeros((0, 2, 9)))
    with pytest.raises(SceneError, match='empty lattice: 0 ego and 2 object'):
        to_tensors(empty, np.ones(9))
    empty = dataclasses.replace(feat, f_ego=np.zeros((3, 0, 9)))
    with pytest.raises(SceneError, match='empty lattice: 3 ego and 0 object'):
        to_tensors(empty, np.ones(9))


def test_shape_mismatch_is_rejected(feat):
    with pytest.raises(SceneError, match=r'c_if has shape \(2,\), expected \(3,\)'):
        to_tensors(dataclasses.replace(feat, c_if=np.zeros(2)), np.ones(9))


def test_bad_scales_are_rejected(feat):
    with pytest.raises(ConfigError, match='finite and positive'):
        to_tensors(feat, np.r_[np.ones(8), 0.0])
    with pytest.raises(ConfigError, match='expected 9 values'):
        to_tensors(feat, np.ones(8))
    with pytest.raises(ConfigError, match='missing'):
        to_tensors(feat, {'speed': 1.0})


def test_bins_not_matching_the_prior():
    with pytest.raises(ConfigError, match='game.prior_thwf: custom prior has 3 probabilities but '
                                          'there are 4 bins'):
        from_mapping(GameConfig, {'prior_thwf': {'name': 'custom', 'probs': [0.2, 0.3, 0.5]}},
                     'core.yaml:game')


def test_game_config_errors():
    with pytest.raises(ConfigError, match='unknown key'):
        from_mapping(GameConfig, {'use_prid': True}, 'core.yaml:game')
    with pytest.raises(ConfigError, match='inquiry_mode must be one of'):
        GameConfig(inquiry_mode='kl')
    with pytest.raises(ConfigError, match='needs thwf_bins.n >= 2'):
        from_mapping(GameConfig, {'inquiry_mode': 'minkl', 'thwf_bins': {'lo': -4, 'hi': 0,
                                                                          'n': 1}})
    with pytest.raises(ConfigError, match='true or false'):
        GameConfig(use_pride='yes')
    with pytest.raises(ConfigError, match='sigma_next'):
        GameConfig(sigma_next=0.0)
    with pytest.raises(ConfigError, match='positive integer'):
        from_mapping(GameConfig, {'md_bins': {'lo': 0, 'hi': 9, 'n': -6}})


def test_weights_errors():
    with pytest.raises(WeightsError, match='theta_sc: expected 4 values'):
        Weights(np.zeros(9), np.zeros(9), np.zeros(3))
    with pytest.raises(WeightsError, match='theta_e: weights must be finite'):
        Weights(np.r_[np.zeros(8), np.nan], np.zeros(9), np.zeros(4))
    with pytest.raises(WeightsError, match=r"unknown names \['pridee'\]"):
        Weights(np.zeros(9), np.zeros(9), {'si': 1, 'pridee': 0, 'inquiry': 0, 'benef': 0})
    w = default_weights()
    assert Weights(**w.to_mappings()).theta_e.tolist() == w.theta_e.tolist()


def test_prejudice_index_errors(feat):
    r = play(to_tensors(feat, np.ones(9)), default_weights(), GameConfig())
    with pytest.raises(SceneError, match='ego_index 3 outside the 3 ego candidates'):
        prejudice(r, 3)
    with pytest.raises(SceneError, match='obj_index 5 outside the 2 object candidates'):
        prejudice(r, 0, 5)
