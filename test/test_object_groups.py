"""The object candidates grouped by longitudinal row (core.features.ObjectGroups) and the
virtual front computed once per group (core.game, SceneTensors.obj_groups).

The shortcut is exact only if every array the virtual front reads is bitwise equal within a
group, and the game then gives bit for bit the numbers of the full computation.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings

from comm_planner.core.features import compute_features, feature_scales
from comm_planner.core.game import GameConfig, GameResult, default_weights, play, to_tensors
from comm_planner.io.scenes import load_pair
from test_features import SMALL, scenes

REPO = Path(__file__).resolve().parents[1]
GROUPED = ('thw_obj_lead', 'thw_obj_ego', 'next_d_front', 'next_rear', 'next_md')


def _assert_grouped(f) -> None:
    g = f.obj_groups
    assert g is not None and g.holds(f)
    rep = g.first[g.inverse]
    assert (g.inverse[g.first] == np.arange(len(g.first))).all()
    # the groups are those of the object's longitudinal rows
    for o, r in enumerate(rep):
        assert np.array_equal(f.obj.x_m[o], f.obj.x_m[r])
        assert np.array_equal(f.obj.vx_mps[o], f.obj.vx_mps[r])
    for name in GROUPED:
        a = getattr(f, name)
        assert np.array_equal(a[:, rep], a), name


def _equal_results(a: GameResult, b: GameResult) -> None:
    for fld in dataclasses.fields(a):
        assert torch.equal(getattr(a, fld.name), getattr(b, fld.name)), fld.name


@settings(max_examples=15, deadline=None)
@given(sc=scenes())
def test_grouped_arrays_are_equal_within_each_group(sc):
    """Kills: a grouped feature computed per candidate from the lateral motion (w_t of the
    object) or spread with the wrong index."""
    _assert_grouped(compute_features(sc, SMALL))


def _bag_features(n: int = 4) -> list:
    pair = load_pair(REPO / 'bags' / 'S001')
    return [compute_features(pair.scene(i)) for i in np.linspace(0, pair.n_scenes - 1, n,
                                                                 dtype=int)]


def test_the_game_with_groups_is_bitwise_the_game_without():
    """Kills: the virtual front of a group's first candidate copied to the wrong members, or
    computed from another candidate's headways."""
    feats = _bag_features()
    scales = feature_scales(feats)
    w = default_weights()
    for f in feats:
        _assert_grouped(f)
        grouped = to_tensors(f, scales)
        assert grouped.obj_groups is not None
        assert len(grouped.obj_groups[0]) < grouped.n_obj
        full = to_tensors(dataclasses.replace(f, obj_groups=None), scales)
        assert full.obj_groups is None
        for cfg in (GameConfig(), GameConfig(inquiry_mode='maxkl', use_benef=True)):
            with torch.inference_mode():
                _equal_results(play(grouped, w, cfg), play(full, w, cfg))


def test_changed_features_are_played_without_the_groups():
    """A features object changed after compute_features (dataclasses.replace) may no longer
    be grouped: the groups are dropped, and the game equals the full computation."""
    f = _bag_features(1)[0]
    lead = np.asarray(f.thw_obj_lead).copy()
    lead[:, 0] = np.minimum(lead[:, 0] + 0.5, 10.0)     # breaks the equality of a group
    changed = dataclasses.replace(f, thw_obj_lead=lead)
    assert not changed.obj_groups.holds(changed)
    t = to_tensors(changed, np.ones(9))
    assert t.obj_groups is None
    with torch.inference_mode():
        _equal_results(play(t, default_weights(), GameConfig()),
                       play(to_tensors(dataclasses.replace(changed, obj_groups=None),
                                       np.ones(9)), default_weights(), GameConfig()))


@pytest.mark.parametrize('reading', [{'virtual_mix': 'risk'}, {'missing_leader': 'none'}])
def test_other_readings_and_gradients_take_the_full_path(reading):
    """Readings other than the default, and a game with gradients, ignore the groups: their
    values equal those of the grouped inference game where the reading is the same."""
    f = _bag_features(1)[0]
    scales = feature_scales([f])
    w = default_weights()
    t = to_tensors(f, scales)
    cfg = GameConfig(**reading)
    with torch.inference_mode():
        ref = play(to_tensors(dataclasses.replace(f, obj_groups=None), scales), w, cfg)
        _equal_results(play(t, w, cfg), ref)
    wg = type(w)(*(x.clone().requires_grad_(True) for x in (w.theta_e, w.theta_o, w.theta_sc)))
    r = play(t, wg, GameConfig())
    with torch.inference_mode():
        r0 = play(t, w, GameConfig())
    assert torch.equal(r.vf.detach(), r0.vf)
    (r.log_p_ego[0] + r.log_p_obj_given_ego[0, 0]).backward()
    assert wg.theta_e.grad is not None and torch.isfinite(wg.theta_e.grad).all()


def test_groups_survive_pickling_and_copies():
    """Calibration's process pools pickle features: the groups still hold (pickle keeps the
    identity of the arrays within one object), and the game still uses them."""
    import copy
    import pickle
    f = _bag_features(1)[0]
    for g in (pickle.loads(pickle.dumps(f)), copy.deepcopy(f)):
        assert g.obj_groups is not None and g.obj_groups.holds(g)
        assert to_tensors(g, np.ones(9)).obj_groups is not None
