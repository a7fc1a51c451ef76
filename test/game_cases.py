"""Hand-made / random SceneFeatures for the game tests (until and besides real scenes)."""
from __future__ import annotations

import numpy as np

from comm_planner.core.features import N_FEATURES, SceneFeatures
from comm_planner.core.lattice import Trajectories


def dummy_trajectories(n: int, n_t: int) -> Trajectories:
    """n stationary trajectories (the game never reads them)."""
    z = np.zeros((n, n_t))
    return Trajectories(t_s=np.linspace(0.0, 0.1 * (n_t - 1), n_t), x_m=z, y_m=z, vx_mps=z,
                        vy_mps=z, ax_mps2=z, ay_mps2=z, jx_mps3=z,
                        lateral_target=np.zeros(n), terminal_speed_mps=np.zeros(n))


def random_features(rng: np.random.Generator, n_e: int, n_o: int, n_t: int,
                    spread: float = 2.0) -> SceneFeatures:
    """Random raw features of plausible signs and magnitudes (O(spread))."""
    def u(*shape, lo=0.0, hi=1.0):
        return rng.uniform(lo, hi, size=shape)

    return SceneFeatures(
        ego=dummy_trajectories(n_e, n_t), obj=dummy_trajectories(n_o, n_t),
        f_ego=u(n_e, n_o, N_FEATURES, hi=spread),
        f_ego_l0=u(n_e, N_FEATURES, hi=spread),
        f_obj=u(n_e, n_o, N_FEATURES, hi=spread),
        thw_obj_lead=u(n_e, n_o, n_t, hi=4.0),
        thw_obj_ego=u(n_e, n_o, n_t, hi=4.0),
        next_d_front=u(n_e, n_o, lo=-1.0, hi=1.0),
        next_rear=u(n_e, n_o),
        next_md=u(n_e, n_o),
        c_cf=u(n_e, n_o), c_lc=u(n_e, n_o), c_if=u(n_e))


def random_weights_arrays(rng: np.random.Generator, spread: float = 1.5):
    """(theta_e, theta_o, theta_sc) as numpy arrays."""
    return (rng.normal(0.0, spread, 9), rng.normal(0.0, spread, 9), rng.normal(0.0, spread, 4))
