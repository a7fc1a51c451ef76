"""Test oracle: a deliberately naive, loop-based reference of core/features.py.

Plain Python loops over ego candidates, object candidates, next-horizon candidates and time
samples with scalar math, written from the feature definitions (helpers' core spec and the
module docstring of comm_planner/core/features.py), sharing no vectorised code path with it.
Only the lattice sampler is shared (it is tested on its own in test_lattice.py). Slow by design:
use small lattices.
"""
from __future__ import annotations

import math

import numpy as np

from comm_planner.core.features import FeatureConfig
from comm_planner.core.lattice import LatticeConfig, sample_ego, sample_next, sample_object
from comm_planner.core.scene import Scene

NONE = None  # no vehicle in that role


def _thw(x_lead: float, len_lead: float, x_fol: float, v_fol: float,
         fc: FeatureConfig) -> float | None:
    """Headway of the follower behind the leader, None when the leader is not ahead."""
    if not x_lead > x_fol:
        return NONE
    gap = x_lead - len_lead - x_fol
    return max(gap, 0.0) / max(v_fol, fc.speed_floor_mps)


def _min(*vals: float | None) -> float | None:
    present = [v for v in vals if v is not None]
    return min(present) if present else NONE


def _risk(thw: float | None, fc: FeatureConfig) -> float:
    return math.exp(-(fc.thw_cap_s if thw is None else min(thw, fc.thw_cap_s)))


def _capped(thw: float | None, fc: FeatureConfig) -> float:
    return fc.thw_cap_s if thw is None else min(thw, fc.thw_cap_s)


def _sig(z: float) -> float:
    if z == math.inf:
        return 1.0
    return 1.0 / (1.0 + math.exp(-z))


def _sig_thw(thw: float | None, fc: FeatureConfig) -> float:
    return 1.0 if thw is None else _sig((thw - fc.tau0_s) / fc.s_thw_s)


def _overlap(xa, la, ya, wa, xb, lb, yb, wb, fc: FeatureConfig) -> bool:
    return (abs((xa - la / 2) - (xb - lb / 2)) < (la + lb) / 2 + fc.collision_margin_long_m
            and abs(ya - yb) < (wa + wb) / 2 + fc.collision_margin_lat_m)


def _braking(x_front, len_front, v_front, x_behind, v_behind, w, fc: FeatureConfig) -> float:
    if not x_front > x_behind:
        return 0.0
    closing = max(v_behind - v_front, 0.0)
    gap = max(x_front - len_front - x_behind, fc.social_gap_min_m)
    return w * closing ** 2 / (2 * gap)


def oracle_features(scene: Scene, lc: LatticeConfig, fc: FeatureConfig) -> dict[str, np.ndarray]:
    ego, obj = sample_ego(scene, lc), sample_object(scene, lc)
    nxt = sample_next(ego, scene, lc)
    nE, nO, n_t, nN = ego.n, obj.n, lc.n_t, lc.n_next
    road = scene.road
    y0, yc = road.origin_center_y_m, road.target_center_y_m
    LE, WE = scene.ego.length_m, scene.ego.width_m
    LO, WO = scene.obj.length_m, scene.obj.width_m
    l_c = road.origin_lane_end_x_m if math.isfinite(road.origin_lane_end_x_m) \
        else scene.ego.x_m + fc.l_ref_m
    lt, lo = scene.lead_target, scene.lead_origin
    taus = [k * lc.dt_s for k in range(n_t)]

    def w_of(y: float) -> float:
        return min(max((y - y0) / (yc - y0), 0.0), 1.0)

    def urg(x: float) -> float:
        return min(max(1.0 - (l_c - x) / fc.l_ref_m, 0.0), 1.0)

    def ego_vs(e: int, ox: list, oy: list, ov: list) -> tuple[list[float], dict]:
        """Nine ego features against one object trajectory (lists over t)."""
        kin = [sum(ego.vx_mps[e]), sum(abs(a) for a in ego.ax_mps2[e]),
               sum(abs(a) for a in ego.ay_mps2[e]), sum(abs(j) for j in ego.jx_mps3[e])]
        rf = rb = coll = soc = 0.0
        front_t = rear_t = None
        for t in range(n_t):
            xe, ye, ve = ego.x_m[e, t], ego.y_m[e, t], ego.vx_mps[e, t]
            w = w_of(ye)
            f_o = b_o = None
            if lo is not None:
                f_o = _thw(lo[t, 0], lo[t, 3], xe, ve, fc)
                b_o = _thw(xe, LE, lo[t, 0], lo[t, 2], fc)
            f_t = _thw(ox[t], LO, xe, ve, fc)
            b_t = _thw(xe, LE, ox[t], ov[t], fc)
            if lt is not None:
                f_t = _min(f_t, _thw(lt[t, 0], lt[t, 3], xe, ve, fc))
                b_t = _min(b_t, _thw(xe, LE, lt[t, 0], lt[t, 2], fc))
            rf += (1 - w) * _risk(f_o, fc) + w * _risk(f_t, fc)
            rb += (1 - w) * _risk(b_o, fc) + w * _risk(b_t, fc)
            hit = _overlap(xe, LE, ye, WE, ox[t], LO, oy[t], WO, fc)
            for lead in (lt, lo):
                if lead is not None:
                    hit = hit or _overlap(xe, LE, ye, WE, lead[t, 0], lead[t, 3], lead[t, 1],
                                          fc.leader_width_m, fc)
            coll += hit
            soc += _braking(xe, LE, ve, ox[t], ov[t], w, fc)
            front_t, rear_t = f_t, b_t
        c_cf = _sig_thw(rear_t, fc) * _sig_thw(front_t, fc)
        w_T = w_of(ego.y_m[e, -1])
        x_T = ego.x_m[e, -1]
        c_lc = w_T * _sig((x_T - LE - ox[-1] - fc.d0_m) / fc.s_d_m)
        md = math.exp(c_cf) * w_T * urg(x_T)
        return kin + [rf, rb, coll, soc, md], {'c_cf': c_cf, 'c_lc': c_lc}

    out = {k: np.zeros((nE, nO, 9)) for k in ('f_ego', 'f_obj')}
    out['f_ego_l0'] = np.zeros((nE, 9))
    for k in ('thw_obj_lead', 'thw_obj_ego'):
        out[k] = np.zeros((nE, nO, n_t))
    for k in ('next_d_front', 'next_rear', 'next_md', 'c_cf', 'c_lc'):
        out[k] = np.zeros((nE, nO))
    out['c_if'] = np.zeros(nE)
    o0 = scene.obj
    cv_x = [o0.x_m + o0.vx_mps * tt for tt in taus]
    lk = [k for k in range(nN) if lc.next_lateral_fractions[k // len(lc.next_speed_offsets_mps)]
          == 0.0]
    lcn = [k for k in range(nN)
           if lc.next_lateral_fractions[k // len(lc.next_speed_offsets_mps)] == 1.0]
    for e in range(nE):
        out['f_ego_l0'][e] = ego_vs(e, cv_x, [o0.y_m] * n_t, [o0.vx_mps] * n_t)[0]
        v_e = ego.terminal_speed_mps[e]
        v_lk = v_e if lo is None else min(v_e, lo[-1, 2])
        v_lc = fc.v_desired_mps if lt is None else min(fc.v_desired_mps, lt[-1, 2])
        out['c_if'][e] = 1.0 if v_lk >= v_lc else v_lk / v_lc
        # LK next: front risk to FV1 continued at constant speed
        risk_lk = 0.0
        for k in lk:
            r = e * nN + k
            for t in range(n_t):
                xe, ve = nxt.x_m[r, t], nxt.vx_mps[r, t]
                f = None if lo is None else _thw(lo[-1, 0] + lo[-1, 2] * taus[t], lo[-1, 3],
                                                 xe, ve, fc)
                risk_lk += _risk(f, fc)
        risk_lk /= len(lk)
        for o in range(nO):
            ox, oy, ov = list(obj.x_m[o]), list(obj.y_m[o]), list(obj.vx_mps[o])
            f_e, cond = ego_vs(e, ox, oy, ov)
            out['f_ego'][e, o] = f_e
            out['c_cf'][e, o], out['c_lc'][e, o] = cond['c_cf'], cond['c_lc']
            # object features
            rf = rb = coll = soc = 0.0
            for t in range(n_t):
                xe, ye, ve = ego.x_m[e, t], ego.y_m[e, t], ego.vx_mps[e, t]
                w = w_of(ye)
                virt = _thw(xe, LE, ox[t], ov[t], fc)
                lead = virt if w > fc.obj_lead_switch + 1e-9 else None
                if lt is not None:
                    lead = _min(lead, _thw(lt[t, 0], lt[t, 3], ox[t], ov[t], fc))
                rear = _thw(ox[t], LO, xe, ve, fc) if w > fc.obj_lead_switch + 1e-9 else None
                out['thw_obj_lead'][e, o, t] = _capped(lead, fc)
                out['thw_obj_ego'][e, o, t] = _capped(virt, fc)
                rf += _risk(lead, fc)
                rb += _risk(rear, fc)
                hit = _overlap(ox[t], LO, oy[t], WO, xe, LE, ye, WE, fc)
                if lt is not None:
                    hit = hit or _overlap(ox[t], LO, oy[t], WO, lt[t, 0], lt[t, 3], lt[t, 1],
                                          fc.leader_width_m, fc)
                coll += hit
                soc += _braking(ox[t], LO, ov[t], xe, ve, w, fc)
            kin = [sum(ov), sum(abs(a) for a in obj.ax_mps2[o]),
                   sum(abs(a) for a in obj.ay_mps2[o]), sum(abs(j) for j in obj.jx_mps3[o])]
            out['f_obj'][e, o] = kin + [rf, rb, coll, soc, 0.0]
            # LC next: object continued at constant speed from its candidate's end
            risk_lc = rear_sum = md_sum = 0.0
            for k in lcn:
                r = e * nN + k
                front = back = None
                for t in range(n_t):
                    xe, ve = nxt.x_m[r, t], nxt.vx_mps[r, t]
                    xo = ox[-1] + ov[-1] * taus[t]
                    front = _thw(xo, LO, xe, ve, fc)
                    back = _thw(xe, LE, xo, ov[-1], fc)
                    if lt is not None:
                        xl = lt[-1, 0] + lt[-1, 2] * taus[t]
                        front = _min(front, _thw(xl, lt[-1, 3], xe, ve, fc))
                        back = _min(back, _thw(xe, LE, xl, lt[-1, 2], fc))
                    risk_lc += _risk(front, fc)
                    rear_sum += _risk(back, fc)
                c_cf = _sig_thw(back, fc) * _sig_thw(front, fc)
                md_sum += math.exp(c_cf) * w_of(nxt.y_m[r, -1]) * urg(nxt.x_m[r, -1])
            out['next_d_front'][e, o] = risk_lc / len(lcn) - risk_lk
            out['next_rear'][e, o] = rear_sum / len(lcn)
            out['next_md'][e, o] = md_sum / len(lcn)
    return out
