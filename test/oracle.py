"""Test oracle: a deliberately naive, loop-based reference of the whole game (paper 3-1 .. 3-4).

This is the only second copy of the game's equations (docs/design.md, "One implementation"): plain
Python loops over candidates, bins and time samples, scalar math, no vectorisation, no torch, so
that it shares no code path with comm_planner/core/game.py. It is written from the equations as
docs/core.md states them (the paper's sections 3-1 .. 3-4), independently. Slow by design.

Inputs are numpy arrays / floats; the output is a dict of numpy arrays with the same shapes as
game.GameResult (E ego, O object candidates, M theta_md bins, Q theta_THWF bins).
"""
from __future__ import annotations

import math

import numpy as np

FEATURE_NAMES = ('speed', 'accel_x', 'accel_y', 'jerk', 'thwf_risk', 'thwb_risk',
                 'collision', 'social_impact', 'md')
THWF, THWB, COLL, SOC, MD = 4, 5, 6, 7, 8


def _lse(xs: list[float]) -> float:
    m = max(xs)
    if m == -math.inf:
        return -math.inf
    return m + math.log(sum(math.exp(x - m) for x in xs))


def _log(x: float) -> float:
    return math.log(x) if x > 0 else -math.inf


def _kl(p: list[float], q: list[float]) -> float:
    s = 0.0
    for pi, qi in zip(p, q):
        if pi > 0:
            s += pi * (math.log(pi) - math.log(qi)) if qi > 0 else math.inf
    return max(s, 0.0)


def _eff(theta: np.ndarray) -> list[float]:
    th = [float(v) for v in theta]
    th[COLL] = -10.0
    th[THWF] = min(th[THWF], -0.01)
    th[SOC] = min(th[SOC], -0.01)
    return th


def _ndtr(x: float) -> float:
    return 0.5 * math.erfc(-x / math.sqrt(2.0))


def oracle_play(feat, scales, theta_e, theta_o, theta_sc, md, thwf, p0_md, p0_thwf, *,
                use_si=True, use_pride=True, use_inquiry=True, use_benef=True,
                expression_affordance=True, listening_affordance=True, inquiry_mode='mi',
                sigma_next=1.0, next_move='gaussian', next_md_weight='belief',
                virtual_mix='headway', missing_leader='cap', thwf_feature='normalised',
                thw_cap_s=10.0) -> dict[str, np.ndarray]:
    """Naive game for one scene. `feat` is a core.features.SceneFeatures (raw features).
    The channel readings as written in docs/core.md steps 2-3 (`scales` are the ones the game
    normalises with: the data set's, or the scene's own under feature_scales 'scene')."""
    f_e = np.asarray(feat.f_ego, float)
    f_e0 = np.asarray(feat.f_ego_l0, float)
    f_o = np.asarray(feat.f_obj, float)
    lead = np.asarray(feat.thw_obj_lead, float)
    vego = np.asarray(feat.thw_obj_ego, float)
    n_e, n_o, _ = f_e.shape
    n_t = lead.shape[2]
    n_m, n_q = len(md), len(thwf)
    k = len(FEATURE_NAMES)
    te, to = _eff(theta_e), _eff(theta_o)
    sc = [float(s) for s in scales]

    def dot_e(vec, theta, skip=None, repl=0.0):
        tot = 0.0
        for i in range(k):
            wgt = repl if i == skip else theta[i]
            tot += wgt * vec[i] / sc[i]
        return tot

    # level-0 and posterior
    log_p_l0 = np.zeros((n_m, n_e))
    for m in range(n_m):
        r = [dot_e(f_e0[e], te, skip=MD, repl=md[m]) for e in range(n_e)]
        z = _lse(r)
        for e in range(n_e):
            log_p_l0[m, e] = r[e] - z
    log_mu = np.zeros((n_e, n_m))
    for e in range(n_e):
        a = [_log(p0_md[m]) + log_p_l0[m, e] for m in range(n_m)]
        z = _lse(a)
        for m in range(n_m):
            log_mu[e, m] = a[m] - z
    mu = np.exp(log_mu)

    # next move, virtual feature, level-1
    p_lc = np.zeros((n_e, n_m, n_o))
    vf = np.zeros((n_e, n_m, n_o))
    log_p_l1 = np.zeros((n_e, n_m, n_q, n_o))
    r_o = np.zeros((n_e, n_m, n_q, n_o))
    for e in range(n_e):
        for m in range(n_m):
            for o in range(n_o):
                w_md = md[m] if next_md_weight == 'belief' else te[MD]
                d = (te[THWF] * feat.next_d_front[e, o] / sc[THWF]
                     + te[THWB] * feat.next_rear[e, o] / sc[THWB]
                     + w_md * feat.next_md[e, o] / sc[MD]) / sigma_next
                p = _ndtr(d) if next_move == 'gaussian' else min(1.0, max(0.0, (1.0 + d) / 2))
                p_lc[e, m, o] = p
                s = 0.0
                for ti in range(n_t):
                    a, b = lead[e, o, ti], vego[e, o, ti]
                    if missing_leader == 'none' and a >= thw_cap_s:
                        s += p * math.exp(-b)
                    elif virtual_mix == 'headway':
                        s += math.exp(-((1.0 - p) * a + p * b))
                    else:
                        s += (1.0 - p) * math.exp(-a) + p * math.exp(-b)
                vf[e, m, o] = s / sc[THWF] if thwf_feature == 'normalised' else s
            for q in range(n_q):
                r = [dot_e(f_o[e, o], to, skip=THWF, repl=0.0) + thwf[q] * vf[e, m, o]
                     for o in range(n_o)]
                z = _lse(r)
                for o in range(n_o):
                    r_o[e, m, q, o] = r[o]
                    log_p_l1[e, m, q, o] = r[o] - z
    p_l1 = np.exp(log_p_l1)

    # object response marginals
    p_obj_md = np.zeros((n_e, n_m, n_o))
    for e in range(n_e):
        for m in range(n_m):
            for o in range(n_o):
                p_obj_md[e, m, o] = sum(p0_thwf[q] * p_l1[e, m, q, o] for q in range(n_q))
    p_obj = np.zeros((n_e, n_o))
    for e in range(n_e):
        for o in range(n_o):
            p_obj[e, o] = sum(mu[e, m] * p_obj_md[e, m, o] for m in range(n_m))

    big_f = np.zeros((n_e, 4))
    functional = np.zeros((n_e, k))
    kl_md = np.zeros(n_e)
    inq_md = np.zeros((n_e, n_m))
    a_ex = np.ones(n_e)
    a_li = np.ones(n_e)
    for e in range(n_e):
        for i in range(k):
            functional[e, i] = sum(p_obj[e, o] * te[i] * f_e[e, o, i] / sc[i]
                                   for o in range(n_o))
        # R_SI, per m, then expected over mu
        r_si = 0.0
        for m in range(n_m):
            per_m = 0.0
            for q in range(n_q):
                for o in range(n_o):
                    per_m += p0_thwf[q] * p_l1[e, m, q, o] * dot_e(f_e[e, o], te)
            r_si += mu[e, m] * per_m
        kl_md[e] = _kl(list(mu[e]), list(p0_md))
        c_cf, c_lc, c_if = feat.c_cf[e], feat.c_lc[e], feat.c_if[e]
        if expression_affordance:
            a_ex[e] = math.exp(sum(p_obj[e, o] * (c_cf[o] + c_lc[o]) for o in range(n_o)))
        if listening_affordance:
            a_li[e] = math.exp(sum(p_obj[e, o] * c_if * (c_cf[o] - c_lc[o])
                                   for o in range(n_o)))
        pride = a_ex[e] * (1.0 - math.exp(-kl_md[e]))
        for m in range(n_m):
            dists = [list(p_l1[e, m, q]) for q in range(n_q)]
            if inquiry_mode == 'mi':
                marg = list(p_obj_md[e, m])
                inq_md[e, m] = sum(p0_thwf[q] * _kl(dists[q], marg) for q in range(n_q))
            elif inquiry_mode == 'minkl':
                inq_md[e, m] = min(_kl(dists[q], dists[q + 1]) for q in range(n_q - 1))
            else:
                inq_md[e, m] = max(_kl(dists[q], dists[r]) for q in range(n_q)
                                   for r in range(n_q) if r != q)
        inquiry = a_li[e] * sum(mu[e, m] * inq_md[e, m] for m in range(n_m))
        benef = 0.0
        for m in range(n_m):
            for q in range(n_q):
                for o in range(n_o):
                    benef += mu[e, m] * p0_thwf[q] * p_l1[e, m, q, o] * r_o[e, m, q, o]
        big_f[e] = [r_si if use_si else 0.0, pride if use_pride else 0.0,
                    inquiry if use_inquiry else 0.0, benef if use_benef else 0.0]
        if not use_inquiry:
            inq_md[e] = 0.0
    util = [sum(theta_sc[j] * big_f[e, j] for j in range(4)) for e in range(n_e)]
    z = _lse(util)
    log_p_ego = np.array([u - z for u in util])
    # the log-marginals in log space (probabilities can underflow on real scenes)
    log_p_obj_md = np.zeros((n_e, n_m, n_o))
    log_p_obj = np.zeros((n_e, n_o))
    for e in range(n_e):
        for o in range(n_o):
            for m in range(n_m):
                log_p_obj_md[e, m, o] = _lse([_log(p0_thwf[q]) + log_p_l1[e, m, q, o]
                                              for q in range(n_q)])
            log_p_obj[e, o] = _lse([log_mu[e, m] + log_p_obj_md[e, m, o] for m in range(n_m)])
    return {'log_p_l0': log_p_l0, 'log_mu_md': log_mu, 'p_lc': p_lc, 'vf': vf,
            'log_p_l1': log_p_l1, 'log_p_obj_given_ego_md': log_p_obj_md,
            'log_p_obj_given_ego': log_p_obj, 'F': big_f, 'log_p_ego': log_p_ego,
            'functional': functional, 'kl_md': kl_md, 'inquiry_md': inq_md,
            'affordance_ex': a_ex, 'affordance_li': a_li}


def oracle_prejudice(out: dict[str, np.ndarray], p0_thwf, e: int, o: int) -> tuple[np.ndarray,
                                                                                  float]:
    """Posterior over theta_THWF after object action o for ego action e, and its KL to P0."""
    mu = np.exp(out['log_mu_md'][e])
    p_l1 = np.exp(out['log_p_l1'][e])
    n_m, n_q, _ = p_l1.shape
    w = [p0_thwf[q] * sum(mu[m] * p_l1[m, q, o] for m in range(n_m)) for q in range(n_q)]
    z = sum(w)
    post = np.array([x / z for x in w])
    return post, _kl(list(post), list(p0_thwf))
