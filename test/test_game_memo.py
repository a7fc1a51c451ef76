"""What the planning cycle keeps between calls: the effective weights of one Weights object
(core.game, inference mode only) and the per-lattice memo (Trajectories.cached). Kept values
must never outlive a change of what they were computed from."""
from __future__ import annotations

import dataclasses
import pickle

import torch

from comm_planner.core.features import compute_features
from comm_planner.core.game import (_played_weights, default_weights, effective_weights)
from comm_planner.core.lattice import sample_ego
from test_features import SMALL, scenes
from hypothesis import given, settings


def test_effective_weights_are_kept_until_a_weight_changes():
    """Kills: a memo that survives an in-place change or a replaced weight tensor."""
    w = default_weights()
    with torch.inference_mode():
        a = _played_weights(w)
        assert _played_weights(w) is a
    with torch.no_grad():
        w.theta_e[0] += 1.0                                  # in place: version counter
    with torch.inference_mode():
        b = _played_weights(w)
        assert b is not a and torch.equal(b[0], effective_weights(w)[0])
        w.theta_o = w.theta_o.clone() * 2.0                  # a new tensor
        c = _played_weights(w)
        assert c is not b and torch.equal(c[1], effective_weights(w)[1])
    assert '_played' not in pickle.loads(pickle.dumps(w)).__dict__


def test_no_memo_for_gradients_or_outside_inference_mode():
    w = default_weights()
    assert _played_weights(w) is not _played_weights(w)
    g = dataclasses.replace(w, theta_e=w.theta_e.clone().requires_grad_(True))
    with torch.inference_mode():
        assert _played_weights(g) is not _played_weights(g)


@settings(max_examples=5, deadline=None)
@given(sc=scenes())
def test_lattice_memo_is_per_lattice_and_not_pickled(sc):
    ego = sample_ego(sc, SMALL)
    f = compute_features(sc, SMALL, lattices=(ego, compute_features(sc, SMALL).obj))
    assert f.ego is ego and ego.cached(('long_groups', True), lambda: None) is not None
    calls = []
    assert ego.cached('k', lambda: calls.append(1) or 7) == 7
    assert ego.cached('k', lambda: calls.append(1) or 8) == 7 and calls == [1]
    assert sample_ego(sc, SMALL).cached('k', lambda: 9) == 9      # another lattice
    assert '_memo' not in pickle.loads(pickle.dumps(ego)).__dict__
