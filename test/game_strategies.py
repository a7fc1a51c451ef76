"""Hypothesis strategies for the game tests: small random scenes, configs and weights."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hypothesis import strategies as st

from comm_planner.core.features import SceneFeatures
from comm_planner.core.game import GameConfig, Weights
from comm_planner.core.priors import BinsConfig, PriorConfig
from game_cases import random_features, random_weights_arrays


@dataclass
class Case:
    feat: SceneFeatures
    scales: np.ndarray
    weights: Weights
    cfg: GameConfig
    seed: int


@st.composite
def game_cfgs(draw, switches: bool = True, modes: bool = True) -> GameConfig:
    n_m = draw(st.integers(1, 5))
    n_q = draw(st.integers(1, 4))
    prior_md = draw(st.sampled_from(['uniform', 'normal', 'bimodal', 'beta']))
    prior_q = draw(st.sampled_from(['uniform', 'normal', 'bimodal', 'beta']))
    kw = {}
    if switches:
        for name in ('use_si', 'use_pride', 'use_inquiry', 'use_benef',
                     'expression_affordance', 'listening_affordance'):
            kw[name] = draw(st.booleans())
    if modes and n_q >= 2:
        kw['inquiry_mode'] = draw(st.sampled_from(['mi', 'minkl', 'maxkl']))
    kw['sigma_next'] = draw(st.sampled_from([0.5, 1.0, 3.0]))
    return GameConfig(md_bins=BinsConfig(0.0, 9.0, n_m), thwf_bins=BinsConfig(-4.0, 0.0, n_q),
                      prior_md=PriorConfig(prior_md), prior_thwf=PriorConfig(prior_q), **kw)


@st.composite
def cases(draw, switches: bool = True, modes: bool = True, max_e: int = 5,
          max_o: int = 5) -> Case:
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n_e = draw(st.integers(1, max_e))
    n_o = draw(st.integers(1, max_o))
    n_t = draw(st.integers(1, 4))
    feat = random_features(rng, n_e, n_o, n_t)
    scales = rng.uniform(0.5, 2.0, 9)
    te, to, ts = random_weights_arrays(rng)
    cfg = draw(game_cfgs(switches=switches, modes=modes))
    return Case(feat, scales, Weights(te, to, ts), cfg, seed)
