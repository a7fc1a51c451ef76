"""The Intelligent Driver Model (Treiber, Hennecke & Helbing 2000, Phys. Rev. E 62, 1805).

a = a_max [1 - (v / v0)^delta - (s* / s)^2],  s* = s0 + max(0, v T + v dv / (2 sqrt(a_max b))),
dv = v - v_lead, s = the bumper-to-bumper gap. Used by the closed loop's `idm` object
(core.sim) and by the safety gate's MOBIL criterion (core.safety: the deceleration a lane
change imposes on the new follower). One implementation, vectorised over any broadcast shape.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

GAP_FLOOR_M = 0.1   # the gap s is floored here so that s*/s stays finite [m]


@dataclass(frozen=True)
class IdmParams:
    """IDM parameters. Defaults: Treiber, Hennecke, Helbing (2000), Table I (highway)."""

    v0_mps: float = 120.0 / 3.6     # desired speed [m/s]
    t_headway_s: float = 1.6        # safe time headway T [s]
    s0_m: float = 2.0               # minimum gap [m]
    a_max_mps2: float = 0.73        # maximum acceleration a [m/s^2]
    b_comf_mps2: float = 1.67       # comfortable deceleration b [m/s^2]
    delta: float = 4.0              # acceleration exponent [-]
    b_max_mps2: float = 9.0         # physical braking limit (clip) [m/s^2]

    def accel(self, v: float, gap_m: float | None, v_lead: float | None) -> float:
        """IDM acceleration [m/s^2] of a follower at speed v (free road when gap_m is None)."""
        if gap_m is None or v_lead is None:
            free = 1.0 - (max(v, 0.0) / self.v0_mps) ** self.delta
            return max(self.a_max_mps2 * free, -self.b_max_mps2)
        return float(self.accel_array(np.float64(v), np.float64(gap_m), np.float64(v_lead)))

    def accel_array(self, v: Any, gap_m: Any, v_lead: Any) -> Any:
        """IDM acceleration [m/s^2] behind a leader, elementwise over broadcast arrays (or
        numpy scalars)."""
        free = 1.0 - (np.maximum(v, 0.0) / self.v0_mps) ** self.delta
        s_star = self.s0_m + np.maximum(0.0, v * self.t_headway_s + v * (v - v_lead)
                                        / (2.0 * math.sqrt(self.a_max_mps2 * self.b_comf_mps2)))
        gap = np.maximum(gap_m, GAP_FLOOR_M)
        return np.maximum(self.a_max_mps2 * (free - (s_star / gap) ** 2), -self.b_max_mps2)
