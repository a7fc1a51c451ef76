"""The Intelligent Driver Model (Treiber, Hennecke & Helbing 2000, Phys. Rev. E 62, 1805), and
the ACC model built on it (Kesting, Treiber & Helbing 2010, Phil. Trans. R. Soc. A 368, 4585).

a = a_max [1 - (v / v0)^delta - (s* / s)^2],  s* = s0 + max(0, v T + v dv / (2 sqrt(a_max b))),
dv = v - v_lead, s = the bumper-to-bumper gap. Used by the closed loop's `idm` object
(core.sim) and by the safety gate's MOBIL criterion (core.safety: the deceleration a lane
change imposes on the new follower). One implementation, vectorised over any broadcast shape.

The IDM over-reacts to a cut-in: a leader that appears at a gap s well below the desired s*
makes (s*/s)^2 large, and the IDM brakes hard even when the leader is as fast as the follower
and the situation needs no braking at all. The ACC model of Kesting et al. (2010)
bounds that with the constant-acceleration heuristic (CAH), the acceleration that just avoids a
collision if the leader keeps its acceleration a_l (a~_l = min(a_l, a_max)):

    a_CAH = v^2 a~_l / (v_l^2 - 2 s a~_l)               if v_l (v - v_l) <= -2 s a~_l
          = a~_l - (v - v_l)^2 Theta(v - v_l) / (2 s)   otherwise,
    a_ACC = a_IDM                                        if a_IDM >= a_CAH
          = (1 - c) a_IDM + c [a_CAH + b tanh((a_IDM - a_CAH) / b)]   otherwise,

c = 0.99 (the "coolness"). Here a_IDM is the IDM clipped at -b_max as above, and a_ACC is
clipped the same way.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

GAP_FLOOR_M = 0.1   # the gap s is floored here so that s*/s stays finite [m]
ACC_COOLNESS = 0.99  # c, the "coolness" of the ACC model (Kesting et al. 2010)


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

    def acc_accel_array(self, v: Any, gap_m: Any, v_lead: Any, a_lead: Any) -> Any:
        """ACC-model acceleration [m/s^2] behind a leader accelerating at a_lead (module
        docstring), elementwise over broadcast arrays."""
        a_idm = self.accel_array(v, gap_m, v_lead)
        s = np.maximum(gap_m, GAP_FLOOR_M)
        a_l = np.minimum(a_lead, self.a_max_mps2)
        dv = v - v_lead
        first = v_lead * dv <= -2.0 * s * a_l
        denom = v_lead * v_lead - 2.0 * s * a_l
        # first case: denom >= v v_lead >= 0 there; 0 only at v = 0, where the numerator is 0
        safe_denom = np.where(first & (denom > 0.0), denom, 1.0)
        cah_first = np.where(denom > 0.0, v * v * a_l / safe_denom, 0.0)
        cah_other = a_l - np.where(dv > 0.0, dv * dv, 0.0) / (2.0 * s)
        a_cah = np.where(first, cah_first, cah_other)
        b = self.b_comf_mps2
        blend = ((1.0 - ACC_COOLNESS) * a_idm
                 + ACC_COOLNESS * (a_cah + b * np.tanh((a_idm - a_cah) / b)))
        return np.maximum(np.where(a_idm >= a_cah, a_idm, blend), -self.b_max_mps2)
