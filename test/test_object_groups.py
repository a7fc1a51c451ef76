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
from comm_planner.core.game import (GameConfig, GameResult, default_weights, play, stack_tensors,
                                    to_tensors)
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
def test_other_readings_take_the_full_path(reading):
    """Readings other than the default ignore the groups: their values equal those of the
    game without groups."""
    f = _bag_features(1)[0]
    scales = feature_scales([f])
    w = default_weights()
    t = to_tensors(f, scales)
    cfg = GameConfig(**reading)
    with torch.inference_mode():
        ref = play(to_tensors(dataclasses.replace(f, obj_groups=None), scales), w, cfg)
        _equal_results(play(t, w, cfg), ref)


def _grads(t, w, cfg) -> tuple[GameResult, list[torch.Tensor]]:
    wg = type(w)(*(x.clone().requires_grad_(True) for x in (w.theta_e, w.theta_o, w.theta_sc)))
    r = play(t, wg, cfg)
    (r.log_p_ego[3] + r.log_p_obj_given_ego[3].logsumexp(-1)).backward()
    return r, [wg.theta_e.grad, wg.theta_o.grad, wg.theta_sc.grad]


def test_gradients_through_the_groups_are_those_of_every_candidate():
    """With a gradient the virtual front is computed once per group too, and autograd sums the
    members' gradients into the group's first candidate: the values are bitwise those of the
    inference game, the gradients those of the game without groups (to rounding).
    Kills: the members' gradients dropped (only the first candidate's counted)."""
    f = _bag_features(1)[0]
    scales = feature_scales([f])
    w = default_weights()
    grouped = to_tensors(f, scales)
    full = to_tensors(dataclasses.replace(f, obj_groups=None), scales)
    cfg = GameConfig(use_benef=True)
    r, g = _grads(grouped, w, cfg)
    _, g_full = _grads(full, w, cfg)
    with torch.inference_mode():
        r0 = play(grouped, w, cfg)
    assert torch.equal(r.vf.detach(), r0.vf)
    for a, b in zip(g, g_full, strict=True):
        assert b.abs().max() > 0
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-14)


def test_a_batch_keeps_the_groups_common_to_its_scenes():
    """stack_tensors keeps the groups that hold in every scene (the common refinement), so a
    calibration batch computes the virtual front per group as well; a scene without groups
    drops them for the batch."""
    feats = _bag_features(4)
    scales = feature_scales(feats)
    tens = [to_tensors(f, scales) for f in feats]
    batch = stack_tensors(tens)
    assert batch.obj_groups is not None
    first, inverse = batch.obj_groups
    for t in tens:
        f0, inv0 = t.obj_groups
        # same group in the batch -> same group in this scene
        assert torch.equal(inv0[first[inverse]], inv0)
    plain = to_tensors(dataclasses.replace(feats[0], obj_groups=None), scales)
    assert stack_tensors([plain] + tens[1:]).obj_groups is None
    w = default_weights()
    with torch.inference_mode():
        a = play(batch, w, GameConfig())
        b = play(stack_tensors([to_tensors(dataclasses.replace(f, obj_groups=None), scales)
                                for f in feats]), w, GameConfig())
    _equal_results(a, b)


def test_groups_survive_pickling_and_copies():
    """Calibration's process pools pickle features: the groups still hold (pickle keeps the
    identity of the arrays within one object), and the game still uses them."""
    import copy
    import pickle
    f = _bag_features(1)[0]
    for g in (pickle.loads(pickle.dumps(f)), copy.deepcopy(f)):
        assert g.obj_groups is not None and g.obj_groups.holds(g)
        assert to_tensors(g, np.ones(9)).obj_groups is not None
