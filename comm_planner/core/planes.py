"""Pride-Inquiry (P-I) and Pride-Prejudice (P-P) plane coordinates (paper 3-4 "planes", 5-4).

Symbols (code -> paper):
    pride      R_pride(zeta_E*) of the chosen ego action (eq:sc pride) [-]
    inquiry    R_inquiry(zeta_E*) of the chosen ego action (eq:sc inqui) [nats]
    prejudice  R_preju = KL(P(theta_THWF | zeta_O, zeta_E*) || P0) (eq:preju, eq:obj_clar) [nats]
    *_min/max  bounds: pride and inquiry over all ego candidates, prejudice over all object
               candidates zeta_O (for the chosen zeta_E*)
    a_n        (a - a_min) / (a_max - a_min), the value normalised by its bounds, in [0, 1];
               0 when the bounds coincide (the quantity does not vary, so it carries no signal)
    tendency   (a_n - b_n) / sqrt(2): P-I: + expression, - elicitation; P-P: + directive,
               - compliance
    intensity  (a_n + b_n) / sqrt(2): P-I: engaged vs inattentive; P-P: alignment / engagement

Pure numpy; the fields mirror comm_planner_msgs/msg/CommPlanes.msg.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from comm_planner.errors import SceneError

SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True)
class Planes:
    """P-I and P-P plane values of one plan (CommPlanes.msg fields)."""

    pride: float
    inquiry: float
    prejudice: float
    pride_min: float
    pride_max: float
    inquiry_min: float
    inquiry_max: float
    prejudice_min: float
    prejudice_max: float
    pi_tendency: float
    pi_intensity: float
    pp_tendency: float
    pp_intensity: float

    def as_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in self.__dataclass_fields__}


def normalise(value: float, lo: float, hi: float) -> float:
    """(value - lo) / (hi - lo), clipped to [0, 1]; 0 when hi == lo (see module docstring)."""
    if not hi > lo:
        return 0.0
    return float(min(1.0, max(0.0, (value - lo) / (hi - lo))))


def diagonals(a_n: float, b_n: float) -> tuple[float, float]:
    """(tendency, intensity) = ((a_n - b_n) / sqrt 2, (a_n + b_n) / sqrt 2)."""
    return (a_n - b_n) / SQRT2, (a_n + b_n) / SQRT2


def _checked_finite(values: np.ndarray, what: str) -> np.ndarray:
    """`values` as a flat float64 array; SceneError naming `what` when it is empty or holds a
    value that is not finite."""
    a = np.asarray(values, dtype=np.float64).ravel()
    if a.size == 0:
        raise SceneError(f'planes: {what} is empty (no candidates).')
    if not np.isfinite(a).all():
        raise SceneError(f'planes: {what} holds NaN/inf.')
    return a


def compute_planes(pride: np.ndarray, inquiry: np.ndarray, chosen: int,
                   prejudice_over_obj: np.ndarray, prejudice: float) -> Planes:
    """Plane coordinates of ego action `chosen`.

    pride, inquiry: (E,) utilities of every ego candidate (bounds over ego candidates);
    prejudice_over_obj: (O,) prejudice for the chosen ego action after each object candidate
    (bounds over object candidates); prejudice: the value of the plan (observed object motion,
    or its expectation).
    """
    pr = _checked_finite(pride, 'pride')
    iq = _checked_finite(inquiry, 'inquiry')
    pj = _checked_finite(prejudice_over_obj, 'prejudice_over_obj')
    if pr.shape != iq.shape:
        raise SceneError(f'planes: pride {pr.shape} and inquiry {iq.shape} differ in length.')
    if not 0 <= chosen < pr.size:
        raise SceneError(f'planes: chosen index {chosen} outside the {pr.size} candidates.')
    if not math.isfinite(prejudice):
        raise SceneError('planes: prejudice is NaN/inf.')
    p, i = float(pr[chosen]), float(iq[chosen])
    lo_p, hi_p = float(pr.min()), float(pr.max())
    lo_i, hi_i = float(iq.min()), float(iq.max())
    lo_j, hi_j = float(pj.min()), float(pj.max())
    p_n = normalise(p, lo_p, hi_p)
    pi_t, pi_i = diagonals(p_n, normalise(i, lo_i, hi_i))
    pp_t, pp_i = diagonals(p_n, normalise(prejudice, lo_j, hi_j))
    return Planes(pride=p, inquiry=i, prejudice=float(prejudice), pride_min=lo_p,
                  pride_max=hi_p, inquiry_min=lo_i, inquiry_max=hi_i, prejudice_min=lo_j,
                  prejudice_max=hi_j, pi_tendency=pi_t, pi_intensity=pi_i, pp_tendency=pp_t,
                  pp_intensity=pp_i)
