"""Diagnostics of the communicative channels of one scene (paper 3-2, 3-4, Fig. 195).

Pure numpy/torch, no ROS. From one played game (core.game.play) it measures whether the two
channels of the model are alive:
  * persuasion (expression): does the object's response depend on its belief about the ego?
    TV_md(e) = TV(P(zeta_O | e, theta_md = lowest bin), P(zeta_O | e, theta_md = highest bin)),
    P(o | e, m) = sum_q P0(q) P_L1(o | e, m, q); and the next-move prediction p(zeta'_LC):
    its range, the share of its (e, m, o) entries strictly inside (0.01, 0.99), and
    pbar(e) = sum_m mu(m | e) sum_o P(o | e, m) p_LC(e, m, o), the object's expected belief that
    the ego changes lanes next after seeing candidate e;
  * listening (inquiry): I(e) = E_{theta_md ~ mu(. | e)} I(zeta_O; theta_THWF | e, theta_md)
    (eq:sc info-inqui, before the listening affordance) [nats], of at most H(P0(theta_THWF));
    TV_thwf(e) = sum_m mu(m | e) TV(P_L1(. | e, m, q_lowest), P_L1(. | e, m, q_highest)); the
    range of the virtual front feature vf over the object's candidates.
Per scene it also gives the spread (max - min over ego candidates) of each utility
R_SI, R_pride, R_inquiry, R_benef (theta_sc . F is what the ego's choice compares).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from comm_planner.core.game import SC_NAMES, GameResult, Weights, inquiry_md
from comm_planner.core.scene import Road, Scene, VehicleState, snapshot_scene

P_INTERIOR = (0.01, 0.99)


def _tv(log_p: torch.Tensor, log_q: torch.Tensor) -> torch.Tensor:
    """Total-variation distance over the last axis of two log-distributions."""
    return 0.5 * (torch.exp(log_p) - torch.exp(log_q)).abs().sum(-1)


@dataclass(frozen=True)
class ChannelMetrics:
    """The channel figures of one scene (see the module doc); e* = the chosen candidate
    (most probable under P(zeta_E | x0)), e_inq = the candidate with the largest I(e)."""

    chosen: int
    best_inquiry: int
    spread_si: float
    spread_pride: float
    spread_inquiry: float
    spread_benef: float
    mi_chosen_nats: float          # I(e*)
    mi_best_nats: float            # I(e_inq) = max_e I(e)
    h_thwf_nats: float             # H(P0(theta_THWF)): the most I(e) can be
    tv_thwf_chosen: float          # TV_thwf(e*)
    tv_thwf_max: float             # max_e TV_thwf(e)
    tv_md_chosen: float            # TV_md(e*)
    tv_md_median: float            # median_e TV_md(e)
    vf_range_chosen: float         # mean_m (max_o vf - min_o vf) at e* (vf as the game uses it)
    p_lc_min: float
    p_lc_max: float
    p_lc_interior: float           # share of (e, m, o) with p_LC inside P_INTERIOR
    pbar_min: float                # min_e pbar(e)
    pbar_max: float                # max_e pbar(e)
    pbar_chosen: float
    pbar_keep_max: float           # max pbar(e) over the lane-keeping candidates (nan: unknown)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def candidate_information(result: GameResult) -> torch.Tensor:
    """(E,) I(e) = sum_m mu(m | e) I(zeta_O; theta_THWF | e, m) [nats] (eq:sc info-inqui),
    always the mutual information (whatever the game's inquiry_mode)."""
    i_md = inquiry_md(result.log_p_l1, result.log_p_obj_given_ego_md,
                      torch.exp(result.log_p0_thwf), 'mi')                  # (E, M), the game's
    return (i_md * torch.exp(result.log_mu_md)).sum(-1)


def response_by_thwf(result: GameResult, ego_index: int) -> np.ndarray:
    """(Q, O) P(zeta_O | e, theta_THWF = q) = sum_m mu(m | e) P_L1(o | e, m, q): the object's
    response distribution per headway-preference bin (the curves of the paper's Fig. 195)."""
    mu = torch.exp(result.log_mu_md[ego_index])                            # (M,)
    p = torch.exp(result.log_p_l1[ego_index])                               # (M, Q, O)
    return (mu[:, None, None] * p).sum(0).numpy()


def scene_channel(result: GameResult, ego_lateral: Any = None,
                  chosen: int | None = None) -> ChannelMetrics:
    """The channel figures of one scene (one unbatched GameResult). ego_lateral: (E,) the ego
    candidates' lateral targets (lattice fractions, 0 = lane keeping), for pbar_keep_max.
    chosen: e*, the executed candidate (the planner's, after the safety gate); None = the
    game's most probable candidate (the human model's choice)."""
    with torch.no_grad():
        f = result.F
        spreads = (f.max(0).values - f.min(0).values).tolist()
        if chosen is None:
            chosen = int(torch.argmax(result.log_p_ego))
        mi = candidate_information(result)
        best = int(torch.argmax(mi))
        mu = torch.exp(result.log_mu_md)                                     # (E, M)
        lp = result.log_p_l1
        tv_q = (_tv(lp[:, :, 0, :], lp[:, :, -1, :]) * mu).sum(-1)            # (E,)
        lpm = result.log_p_obj_given_ego_md                                  # (E, M, O)
        tv_m = _tv(lpm[:, 0, :], lpm[:, -1, :])                               # (E,)
        vf = result.vf                                                       # (E, M, O)
        vf_rng = (vf.max(-1).values - vf.min(-1).values).mean(-1)            # (E,)
        p = result.p_lc
        lo, hi = P_INTERIOR
        pbar = (mu * (torch.exp(lpm) * p).sum(-1)).sum(-1)                   # (E,)
        p0 = torch.exp(result.log_p0_thwf)
        h = float(-(p0 * torch.log(p0)).sum())
        return ChannelMetrics(
            chosen=chosen, best_inquiry=best,
            **{f'spread_{n}': float(v) for n, v in zip(SC_NAMES, spreads, strict=True)},
            mi_chosen_nats=float(mi[chosen]), mi_best_nats=float(mi[best]), h_thwf_nats=h,
            tv_thwf_chosen=float(tv_q[chosen]), tv_thwf_max=float(tv_q.max()),
            tv_md_chosen=float(tv_m[chosen]), tv_md_median=float(tv_m.median()),
            vf_range_chosen=float(vf_rng[chosen]),
            p_lc_min=float(p.min()), p_lc_max=float(p.max()),
            p_lc_interior=float(((p > lo) & (p < hi)).double().mean()),
            pbar_min=float(pbar.min()), pbar_max=float(pbar.max()),
            pbar_chosen=float(pbar[chosen]), pbar_keep_max=_keep_max(pbar, ego_lateral))


def _keep_max(pbar: torch.Tensor, ego_lateral: Any) -> float:
    if ego_lateral is None:
        return float('nan')
    keep = np.asarray(ego_lateral, dtype=float) == 0.0
    return float(pbar.numpy()[keep].max()) if keep.any() else float('nan')


# --------------------------------------------------------------------------------------------
# the golden channel scene (docs/results/readings_preregistration.md, check 3): a cut-in whose
# best response must depend on the object's headway preference

GOLDEN_SPEED_MPS = 15.0
GOLDEN_LEADER_AHEAD_M = 40.0


def cut_in_scene(gap_m: float = 10.0, speed_mps: float = GOLDEN_SPEED_MPS,
                 leader_ahead_m: float = GOLDEN_LEADER_AHEAD_M) -> Scene:
    """The ego (origin lane, centre y 1.8 m) has its front bumper `gap_m` ahead of the object's
    (target lane, centre y 5.4 m, to the right) at equal speed; the object's leader (FV2) is
    `leader_ahead_m` ahead of the object, the ego's (FV1) 40 m ahead of the ego, all at the same
    speed. Default vehicles 4.8 m x 1.9 m: at 10 m the ego's tail is 5.2 m (0.35 s) ahead of the
    object. A headway-averse object should brake, an indifferent one hold its speed."""
    ego = VehicleState(x_m=gap_m, y_m=1.8, vx_mps=speed_mps)
    obj = VehicleState(x_m=0.0, y_m=5.4, vx_mps=speed_mps)
    road = Road(origin_center_y_m=1.8, target_center_y_m=5.4)
    return snapshot_scene('GOLDEN', 0, 0.0, 'discretionary', ego, obj, road,
                          (leader_ahead_m, 5.4, speed_mps, 4.8),
                          (gap_m + 40.0, 1.8, speed_mps, 4.8))


@dataclass(frozen=True)
class GoldenFigures:
    """The channel figures of the cut-in scene for one set of weights (see cut_in_scene).

    toward = the lane-change candidate (lateral fraction 1) at the current speed; back = the
    lane-keeping candidate (fraction 0) at the lowest terminal speed (staying back)."""

    gap_m: float
    mi_toward_nats: float          # I(toward), of at most h_thwf_nats
    mi_back_nats: float            # I(back)
    h_thwf_nats: float
    inquiry_toward: float          # R_inquiry (affordance included) of toward
    inquiry_back: float
    v_averse_mps: float            # E[v_T of the object | toward, theta_THWF = lowest bin]
    v_indifferent_mps: float       # E[v_T of the object | toward, theta_THWF = highest bin]
    v0_mps: float
    tv_md_toward: float            # TV_md(toward): the belief about the ego moves the object
    pbar_keep_max: float           # max pbar over the lane-keeping candidates

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def golden_figures(weights: Weights, core_cfg: Any, scales: Any,
                   gap_m: float = 10.0) -> GoldenFigures:
    """Play the cut-in scene under `core_cfg` (a core.plan.CoreConfig: its lattice, features and
    game, i.e. its reading) with `weights` and normalisation `scales` (the weights' own)."""
    from comm_planner.core.features import compute_features
    from comm_planner.core.game import play, to_tensors
    scene = cut_in_scene(gap_m)
    f = compute_features(scene, core_cfg.lattice, core_cfg.features)
    g = core_cfg.game
    lat = np.asarray(f.ego.lateral_target, dtype=float)
    v_e = np.asarray(f.ego.terminal_speed_mps, dtype=float)
    v0 = scene.ego.vx_mps
    toward = int(np.flatnonzero((lat == 1.0) & np.isclose(v_e, v0))[0])
    keep = np.flatnonzero(lat == 0.0)
    back = int(keep[np.argmin(v_e[keep])])
    with torch.inference_mode():
        r = play(to_tensors(f, scales, g.feature_scales, core_cfg.features.thw_cap_s),
                 weights, g)
        mi = candidate_information(r).numpy()
        m = scene_channel(r, lat)
        lpm = r.log_p_obj_given_ego_md[toward]
        tv_md = float(_tv(lpm[0], lpm[-1]))
        inq = (r.affordance_li * (torch.exp(r.log_mu_md) * r.inquiry_md).sum(-1)).numpy()
    resp = response_by_thwf(r, toward)                                      # (Q, O)
    v_o = resp @ np.asarray(f.obj.terminal_speed_mps, dtype=float)
    return GoldenFigures(
        gap_m=float(gap_m), mi_toward_nats=float(mi[toward]), mi_back_nats=float(mi[back]),
        h_thwf_nats=m.h_thwf_nats, inquiry_toward=float(inq[toward]),
        inquiry_back=float(inq[back]), v_averse_mps=float(v_o[0]),
        v_indifferent_mps=float(v_o[-1]), v0_mps=float(v0), tv_md_toward=tv_md,
        pbar_keep_max=m.pbar_keep_max)
