"""Weight-independent functional features of ego/object candidate pairs (paper 3-1-L_0, 3-2, 3-4).

Contract part (fixed): FEATURE_NAMES and the SceneFeatures container (docs/design.md). Everything
here is computed once per scene with numpy and cached; only core/game.py depends on weights.
Features are raw sums over the horizon; normalisation scales are applied by the game.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from comm_planner.core.lattice import Trajectories

FEATURE_NAMES = ('speed', 'accel_x', 'accel_y', 'jerk', 'thwf_risk', 'thwb_risk',
                 'collision', 'social_impact', 'md')
N_FEATURES = len(FEATURE_NAMES)
I_THWF = FEATURE_NAMES.index('thwf_risk')
I_THWB = FEATURE_NAMES.index('thwb_risk')
I_COLLISION = FEATURE_NAMES.index('collision')
I_SOCIAL = FEATURE_NAMES.index('social_impact')
I_MD = FEATURE_NAMES.index('md')


@dataclass(frozen=True)
class SceneFeatures:
    """All weight-independent quantities of one scene. nE ego, nO object candidates, n_t steps.

    Time headways are capped at FeatureConfig.thw_cap_s (never inf), so that the game's
    virtual-feature mixing is finite.
    """

    ego: Trajectories               # nE ego candidates
    obj: Trajectories               # nO object candidates
    f_ego: np.ndarray               # (nE, nO, 9) ego features against each object candidate
    f_ego_l0: np.ndarray            # (nE, 9) ego features against the constant-speed object
    f_obj: np.ndarray               # (nE, nO, 9) object features; thwf_risk slot = real leader
    thw_obj_lead: np.ndarray        # (nE, nO, n_t) object time headway to its real leader [s]
    thw_obj_ego: np.ndarray         # (nE, nO, n_t) object virtual time headway to the ego [s]
    next_d_front: np.ndarray        # (nE, nO) next-horizon f_riskf(LC) - f_riskf'(LK), sec 3-2
    next_rear: np.ndarray           # (nE, nO) next-horizon rear risk if the ego changes lane
    next_md: np.ndarray             # (nE, nO) next-horizon md feature
    c_cf: np.ndarray                # (nE, nO) car-following safety condition in [0, 1]
    c_lc: np.ndarray                # (nE, nO) lane-change safety condition in [0, 1]
    c_if: np.ndarray                # (nE,) incentive condition min(1, v_LK / v_LC)
    human_ego: int | None = None    # matched ego candidate of the human (offline)
    human_obj: int | None = None    # matched object candidate of the human (offline)
