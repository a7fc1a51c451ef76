"""Weights file -> planner: every weight reaches the planner in its own slot.

The expected slot of each value is written here from the file format (docs/calibration.md:
theta_e / theta_o map the nine feature names, theta_sc the four utilities), not taken from the
code's name tuples, and every value is distinct, so a swap of any two slots, of theta_E with
theta_O, or of a weight with a scale shows.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from comm_planner.nodes import planner_model

REPO = Path(__file__).resolve().parents[1]
# the feature order of the paper's reward vector (3-1-L_0), as the weights format documents it
FEATURES = ['speed', 'accel_x', 'accel_y', 'jerk', 'thwf_risk', 'thwb_risk', 'collision',
            'social_impact', 'md']
UTILITIES = ['si', 'pride', 'inquiry', 'benef']
# distinct values; the capped entries (thwf_risk, social_impact <= -0.01) already below the cap,
# collision at its fixed -10 (3-1-L_0)
THETA_E = dict(zip(FEATURES, [1.11, -0.12, -0.13, -0.14, -0.15, 0.16, -10.0, -0.18, 0.19]))
THETA_O = dict(zip(FEATURES, [2.21, -0.22, -0.23, -0.24, -0.25, 0.26, -10.0, -0.28, 0.29]))
THETA_SC = dict(zip(UTILITIES, [1.31, 0.32, 0.33, 0.34]))
SCALES = dict(zip(FEATURES, [41.0, 42.0, 43.0, 44.0, 45.0, 46.0, 47.0, 48.0, 49.0]))


@pytest.fixture()
def weights_file(tmp_path: Path) -> Path:
    data = yaml.safe_load((REPO / 'config' / 'default_weights.yaml').read_text())
    # written in a shuffled key order: the reader must go by name, not by position
    data['theta_e'] = {k: THETA_E[k] for k in reversed(FEATURES)}
    data['theta_o'] = {k: THETA_O[k] for k in FEATURES[3:] + FEATURES[:3]}
    data['theta_sc'] = {k: THETA_SC[k] for k in reversed(UTILITIES)}
    data['scales'] = {k: SCALES[k] for k in sorted(FEATURES)}
    data['game'] = {**data['game'], 'prior': 'normal'}
    p = tmp_path / 'slots.yaml'
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def test_every_weight_reaches_the_planner_in_its_slot(weights_file: Path) -> None:
    """Kills: theta_E and theta_O swapped in io.weights.to_core (or in the planner's loader),
    any two features' weights swapped, values taken by file position instead of by name,
    scales swapped with weights, the game settings of the file not applied."""
    model = planner_model.load_planner_model(weights_file)          # what the planner node loads
    w = model.weights
    np.testing.assert_array_equal(w.theta_e.numpy(), [THETA_E[k] for k in FEATURES])
    np.testing.assert_array_equal(w.theta_o.numpy(), [THETA_O[k] for k in FEATURES])
    np.testing.assert_array_equal(w.theta_sc.numpy(), [THETA_SC[k] for k in UTILITIES])
    np.testing.assert_array_equal(model.scales, [SCALES[k] for k in FEATURES])
    np.testing.assert_array_equal(model.theta_sc, [THETA_SC[k] for k in UTILITIES])
    assert model.game.prior_md.name == model.game.prior_thwf.name == 'normal'


def test_the_game_weights_ego_and_object_features_with_their_own_theta(
        weights_file: Path) -> None:
    """Kills: the game (or the loader) weighting the ego's features with theta_O. On a real
    scene, the ego's functional reward per feature is theta_E[k] E_o[f_E,k / scale_k] (the
    expectation over the object's response): divided by the file's theta_E[k] it must lie
    between min_o and max_o of the normalised feature (numpy, from the file's values by name);
    divided by theta_O[k] it does not."""
    from comm_planner.core.features import compute_features
    from comm_planner.core.game import play, to_tensors
    from comm_planner.io.scenes import load_pair
    model = planner_model.load_planner_model(weights_file)
    feats = compute_features(load_pair(REPO / 'bags' / 'S001').scene(3), model.lattice,
                             model.features)
    with torch.inference_mode():
        r = play(to_tensors(feats, model.scales), model.weights, model.game)
    scales = np.array([SCALES[k] for k in FEATURES])
    func = r.functional.numpy()                                   # (E, 9)
    te = np.array([THETA_E[k] for k in FEATURES])
    nz = np.abs(te) > 0
    per_feature = func[:, nz] / te[nz]                            # E_o[f / scale] >= 0 parts
    f_e = np.asarray(feats.f_ego) / scales                        # (E, O, 9)
    assert per_feature.shape[1] == nz.sum()
    # the expectation over the object's response lies between the min and max over o
    lo, hi = f_e.min(axis=1)[:, nz], f_e.max(axis=1)[:, nz]
    assert ((per_feature >= lo - 1e-9) & (per_feature <= hi + 1e-9)).all()
    # a swap of theta_E and theta_O moves these ratios outside [min_o, max_o] somewhere
    to = np.array([THETA_O[k] for k in FEATURES])
    swapped = func[:, nz] / to[nz]
    assert not ((swapped >= lo - 1e-9) & (swapped <= hi + 1e-9)).all()


def test_the_files_game_lattice_and_feature_settings_reach_the_planner(tmp_path: Path) -> None:
    """Kills (mutation survivors of to_core / apply_game_settings): the file's inquiry_mode,
    sigma_next or switches not applied (or applied only when absent), a per-belief prior
    (prior_thwf) ignored in favour of 'prior', the file's lattice / feature settings or the given
    base configuration dropped."""
    import dataclasses

    from comm_planner.io.model import load_core_config
    from comm_planner.io.weights import load_weights, to_core
    data = yaml.safe_load((REPO / 'config' / 'default_weights.yaml').read_text())
    data['game'] = {'prior': 'normal', 'prior_thwf': 'beta', 'use_pride': False,
                    'inquiry_mode': 'maxkl', 'sigma_next': 0.7}
    data['lattice'] = {'ego_speed_offsets_mps': [-2.0, 0.0, 2.0]}
    data['features'] = {'thw_cap_s': 8.0}
    p = tmp_path / 'settings.yaml'
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    model = planner_model.load_planner_model(p)
    g = model.game
    assert (g.prior_md.name, g.prior_thwf.name) == ('normal', 'beta')
    assert (g.use_pride, g.use_inquiry, g.inquiry_mode, g.sigma_next) == (False, True, 'maxkl',
                                                                         0.7)
    assert list(model.lattice.ego_speed_offsets_mps) == [-2.0, 0.0, 2.0]
    assert model.lattice.horizon_s == 3.0                 # the rest from config/core.yaml
    assert model.features.thw_cap_s == 8.0
    # a given base configuration is the base: what the file does not set comes from it
    base = load_core_config()
    base = dataclasses.replace(base, features=dataclasses.replace(base.features, d0_m=3.5),
                               lattice=dataclasses.replace(base.lattice, horizon_s=2.0))
    _, core, _ = to_core(load_weights(p), base)
    assert (core.features.d0_m, core.features.thw_cap_s) == (3.5, 8.0)
    assert core.lattice.horizon_s == 2.0


def test_bad_game_settings_are_named(tmp_path: Path) -> None:
    """Kills: the unknown-key and prior-name checks of apply_game_settings removed or their
    messages emptied."""
    from comm_planner.io.model import load_core_config
    from comm_planner.errors import WeightsError
    from comm_planner.io.weights import apply_game_settings
    game = load_core_config().game
    with pytest.raises(WeightsError, match=r'^game settings: unknown key\(s\) bogus, zeta; '
                                           r'known: prior, '):
        apply_game_settings(game, {'zeta': 1, 'bogus': 2, 'prior': 'uniform'})
    with pytest.raises(WeightsError, match=r"^game settings: prior_thwf 'nope' is not one of "
                                           r'uniform, normal, bimodal, beta\.'):
        apply_game_settings(game, {'prior': 'uniform', 'prior_thwf': 'nope'})


def test_bad_lattice_or_feature_keys_name_the_weights_file_section(tmp_path: Path) -> None:
    """Kills (mutation survivors of to_core): an unknown lattice / features key of a weights file
    reported without saying it is the weights file's section."""
    from comm_planner.errors import CommPlannerError
    from comm_planner.io.weights import load_weights, to_core
    for section in ('lattice', 'features'):
        data = yaml.safe_load((REPO / 'config' / 'default_weights.yaml').read_text())
        data[section] = {'bogus_key': 1.0}
        p = tmp_path / f'{section}.yaml'
        p.write_text(yaml.safe_dump(data, sort_keys=False))
        with pytest.raises(CommPlannerError,
                           match=rf'weights file \(cmirl\): {section}.*bogus_key'):
            to_core(load_weights(p))
