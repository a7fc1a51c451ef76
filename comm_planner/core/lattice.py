"""State-lattice trajectory sampler (paper section 3-methods; Frenet lattice of Huang et al.).

Contract part (fixed): the Trajectories container. The sampler functions are added below it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trajectories:
    """n candidate trajectories sampled at n_t instants t = 0, dt, ..., horizon.

    All arrays (n, n_t) unless noted; SI units, road frame (x longitudinal, y lateral, +right).
    """

    t_s: np.ndarray                 # (n_t,)
    x_m: np.ndarray
    y_m: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    ax_mps2: np.ndarray
    ay_mps2: np.ndarray
    jx_mps3: np.ndarray             # longitudinal jerk
    lateral_target: np.ndarray      # (n,) ego: fraction of the lane change (0 keep .. 1 change);
                                    #       object: lateral offset from its start [m]
    terminal_speed_mps: np.ndarray  # (n,)

    @property
    def n(self) -> int:
        return int(self.x_m.shape[0])

    @property
    def n_t(self) -> int:
        return int(self.t_s.shape[0])
