"""Features on real scenes of the shipped sample bags (bags/, NGSIM US-101 lane changes)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from comm_planner.core.features import (I_MD, FeatureConfig, compute_features,
                                        feature_scales)
from features_oracle import oracle_features
from test_features import FIELDS, SMALL

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'


def _pairs():
    if not (BAGS / 'index.yaml').is_file():
        pytest.skip(f'no shipped bags at {BAGS} (bags/index.yaml missing)')
    from comm_planner.io.scenes import iter_pairs
    return list(iter_pairs(BAGS))


@pytest.fixture(scope='module')
def pairs():
    return _pairs()


def _some_scenes(pairs, step: int = 7):
    return [p.scene(i) for p in pairs for i in range(0, p.n_scenes, step)]


def test_real_scenes_give_finite_features_and_sane_human_matches(pairs):
    assert pairs, 'bags/ holds no pair'
    feats = []
    for sc in _some_scenes(pairs):
        sf = compute_features(sc)
        nE, nO = sf.ego.n, sf.obj.n
        assert sf.f_ego.shape == sf.f_obj.shape == (nE, nO, 9) == (35, 33, 9)
        assert sf.thw_obj_lead.shape == (35, 33, 31)
        for name in FIELDS:
            assert np.isfinite(getattr(sf, name)).all(), (sc.pair_id, sc.index, name)
        for name in ('c_cf', 'c_lc', 'c_if'):
            arr = getattr(sf, name)
            assert arr.min() >= 0.0 and arr.max() <= 1.0, name
        assert np.all(sf.f_ego[..., I_MD] >= 0.0)
        # the humans' 3 s end points lie close to some candidate's end point: the lattice spans
        # what the drivers did (worst observed on the shipped bags: about 3 m)
        assert 0 <= sf.human_ego < nE and 0 <= sf.human_obj < nO
        assert sf.human_ego_err_m < 5.0 and sf.human_obj_err_m < 5.0, (sc.pair_id, sc.index)
        feats.append(sf)
    assert np.median([f.human_ego_err_m for f in feats]) < 1.0
    assert np.median([f.human_obj_err_m for f in feats]) < 1.0
    scales = feature_scales(feats)
    assert scales.shape == (9,) and np.all(scales > 0) and np.isfinite(scales).all()


def test_vectorised_features_equal_the_oracle_on_real_scenes(pairs):
    fc = FeatureConfig()
    for p in pairs:
        sc = p.scene(p.n_scenes // 2)
        sf = compute_features(sc, SMALL, fc)
        ref = oracle_features(sc, SMALL, fc)
        for name, expect in ref.items():
            np.testing.assert_allclose(getattr(sf, name), expect, rtol=1e-10, atol=1e-10,
                                       err_msg=f'{p.pair_id} {name}')
