"""Report of an `evaluate` run: Markdown tables beside the paper's numbers, PNG figures.

Tables (paper 5-5 .. 5-7): the ablation table per kind (Tables md/dis ablation), the prior table
per kind (Tables md/dis prior), theta_sc by kind (mean, variance; paper Fig. theta_sc and 5-5's
numbers), the nesting check (C-MIRL's train log-likelihood >= MIRL's, per pair and variant), and
the budget (iterations, stopping, time). Every number says how many pairs and scenes it rests on:
per pair we average over its scenes, then over the pairs of a kind.
Figures (matplotlib, Agg): fde_per_model.png, theta_sc.png, case.png (the vehicle-195-like case).
"""
from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from comm_planner.calib import report_stats as report_stats
from comm_planner.calib import stats as paired_stats
from comm_planner.calib.evaluate import load_results
from comm_planner.calib.variants import PRIORS, VARIANTS
from comm_planner.io.files import atomic_write_text, json_default, save_figure
from comm_planner.io.weights import SC_NAMES
from comm_planner.resources import code_revision, shown_command, shown_path

KINDS = ('mandatory', 'discretionary')
# The paper's numbers (Tables md/dis ablation and md/dis prior; 24 mandatory and 16
# discretionary US-101 pairs): FDE train, FDE test [m], H [nats].
PAPER_ABLATION: dict[str, dict[str, tuple[float, float, float] | None]] = {
    'mandatory': {
        'mirl': (1.748, 1.715, 2.945), 'mirl_no_md': None, 'cmirl': (1.400, 1.463, 2.570),
        'no_pride': (1.549, 1.589, 2.630), 'no_inquiry': (1.582, 1.574, 2.689),
        'minkl': (1.566, 1.525, 2.678), 'maxkl': (1.506, 1.496, 2.599),
        'no_expression': (1.420, 1.496, 2.573), 'no_listening': (1.521, 1.526, 2.651)},
    'discretionary': {
        'mirl': (1.136, 1.132, 2.549), 'mirl_no_md': (1.137, 1.146, 2.499),
        'cmirl': (1.005, 1.068, 2.359), 'no_pride': (1.024, 1.057, 2.389),
        'no_inquiry': (1.085, 1.123, 2.459), 'minkl': (1.068, 1.076, 2.421),
        'maxkl': (1.006, 1.039, 2.365), 'no_expression': (0.991, 1.042, 2.335),
        'no_listening': (1.020, 1.057, 2.395)},
}
PAPER_PRIOR = {
    'mandatory': {'uniform': (1.400, 1.463, 2.570), 'normal': (1.554, 1.633, 2.682),
                  'bimodal': (1.447, 1.5, 2.621), 'beta': (1.452, 1.505, 2.622)},
    'discretionary': {'uniform': (1.04, 1.041, 2.39), 'normal': (1.13, 1.116, 2.469),
                      'bimodal': (1.005, 1.068, 2.359), 'beta': (1.008, 1.068, 2.358)},
}
# 5-5: theta_pride mean / variance, theta_inquiry mean (variance not given)
PAPER_SC = {'mandatory': {'pride': (-0.141, 0.056), 'inquiry': (-0.006, None)},
            'discretionary': {'pride': (-0.184, 0.031), 'inquiry': (-0.026, None)}}
PAPER_N = {'mandatory': 24, 'discretionary': 16}


def _tab(kind: str) -> str:
    return 'md' if kind == 'mandatory' else 'dis'


def _ok(pairs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    return [p for p in pairs if not p.get('error')]


def aggregate(pairs: Sequence[dict[str, Any]], kind: str, key_of: Any) -> dict[str, Any] | None:
    """Mean over the pairs of `kind` of the per-pair means of one model; with counts.

    key_of(pair) -> the model key in that pair's result (e.g. 'cmirl@bimodal') or None.
    """
    rows = []
    for p in _ok(pairs):
        if p['kind'] != kind:
            continue
        k = key_of(p)
        if k is None or k not in p['models']:
            continue
        rows.append(p['models'][k])
    if not rows:
        return None
    out: dict[str, Any] = {'pairs': len(rows)}
    for sp in ('train', 'test'):
        vals = [r[sp] for r in rows if r[sp]['n']]
        out[f'scenes_{sp}'] = int(sum(v['n'] for v in vals))
        out[f'pairs_{sp}'] = len(vals)
        for m in ('fde3', 'h', 'h_obj'):
            out[f'{m}_{sp}'] = float(np.mean([v[m] for v in vals])) if vals else math.nan
    return out


def _f(x: float | None, nd: int = 3) -> str:
    return '–' if x is None or (isinstance(x, float) and math.isnan(x)) else f'{x:.{nd}f}'


def ablation_table(pairs: Sequence[dict[str, Any]], kind: str) -> str:
    head = ('| Model | FDE tr (ours) | FDE te (ours) | H te (ours) | H tr (ours) | '
            'FDE tr (paper) | FDE te (paper) | H (paper) | pairs | scenes tr / te |\n'
            '|---|---|---|---|---|---|---|---|---|---|\n')
    lines = []
    for name, v in VARIANTS.items():
        a = aggregate(pairs, kind, lambda p, n=name: f'{n}@{p["base_prior"]}')
        if a is None:
            continue
        pp = PAPER_ABLATION[kind].get(name)
        lines.append(f'| {v.label} | {_f(a["fde3_train"])} | {_f(a["fde3_test"])} | '
                     f'{_f(a["h_test"])} | {_f(a["h_train"])} | '
                     + (' | '.join(_f(x) for x in pp) if pp else '– | – | –')
                     + f' | {a["pairs"]} | {a["scenes_train"]} / {a["scenes_test"]} |')
    return head + '\n'.join(lines) + '\n' if lines else ''


def prior_table(pairs: Sequence[dict[str, Any]], kind: str) -> str:
    head = ('| Prior (C-MIRL) | FDE tr (ours) | FDE te (ours) | H te (ours) | FDE tr (paper) | '
            'FDE te (paper) | H (paper) | pairs | scenes tr / te |\n'
            '|---|---|---|---|---|---|---|---|---|\n')
    lines = []
    for prior in PRIORS:
        a = aggregate(pairs, kind, lambda p, q=prior: f'cmirl@{q}')
        if a is None:
            continue
        pp = PAPER_PRIOR[kind][prior]
        lines.append(f'| {prior} | {_f(a["fde3_train"])} | {_f(a["fde3_test"])} | '
                     f'{_f(a["h_test"])} | ' + ' | '.join(_f(x) for x in pp)
                     + f' | {a["pairs"]} | {a["scenes_train"]} / {a["scenes_test"]} |')
    return head + '\n'.join(lines) + '\n' if lines else ''


def theta_sc_by_kind(pairs: Sequence[dict[str, Any]]) -> dict[str, dict[str, list[float]]]:
    out: dict[str, dict[str, list[float]]] = {k: {n: [] for n in SC_NAMES} for k in KINDS}
    for p in _ok(pairs):
        m = p['models'].get(f'cmirl@{p["base_prior"]}')
        if m is None:
            continue
        for n in SC_NAMES:
            out[p['kind']][n].append(float(m['theta_sc'][n]))
    return out


def theta_sc_table(pairs: Sequence[dict[str, Any]]) -> str:
    sc = theta_sc_by_kind(pairs)
    lines = ['| kind | pairs | ' + ' | '.join(f'θ_{n} mean (var)' for n in SC_NAMES)
             + ' | paper θ_pride mean (var) | paper θ_inquiry mean |',
             '|---|---|' + '---|' * len(SC_NAMES) + '---|---|']
    for k in KINDS:
        n = len(sc[k]['si'])
        if not n:
            continue
        cells = [f'{np.mean(sc[k][x]):.3f} ({np.var(sc[k][x]):.3f})' for x in SC_NAMES]
        pp = PAPER_SC[k]
        lines.append(f'| {k} | {n} | ' + ' | '.join(cells)
                     + f' | {pp["pride"][0]:.3f} ({pp["pride"][1]:.3f}) | '
                     f'{pp["inquiry"][0]:.3f} |')
    return '\n'.join(lines) + '\n'


def nesting_table(pairs: Sequence[dict[str, Any]]) -> tuple[str, int]:
    """Per C-MIRL variant: pairs where train LL >= MIRL's, and the smallest gain. (table, bad)"""
    lines = ['| C-MIRL variant @ prior | pairs | LL >= MIRL | min gain | mean gain |',
             '|---|---|---|---|---|']
    stats: dict[str, list[float]] = {}
    for p in _ok(pairs):
        for key, m in p['models'].items():
            if 'mirl_train_ll' in m:
                stats.setdefault(key.split('@')[0] + ('' if key.endswith(p['base_prior'])
                                                      else '@' + key.split('@')[1]),
                                 []).append(m['train_ll'] - m['mirl_train_ll'])
    bad = 0
    for key in sorted(stats):
        g = np.asarray(stats[key])
        n_ok = int((g >= -1e-9).sum())
        bad += len(g) - n_ok
        lines.append(f'| {key} | {len(g)} | {n_ok} | {g.min():.2e} | {g.mean():.4f} |')
    return '\n'.join(lines) + '\n', bad


STAGES = (('mirl', 'MIRL (θ_E, θ_O)'), ('cmirl_sc', 'C-MIRL θ_sc stage'),
          ('cmirl_joint', 'C-MIRL joint stage'))


def _stage_logs(pairs: Sequence[dict[str, Any]]) -> list[tuple[str, str, dict[str, Any]]]:
    """(pair id, model key, stage log) of every fitted stage of every pair."""
    return [(p['pair_id'], key, lg) for p in _ok(pairs) for key, m in p['models'].items()
            for lg in m.get('log', [])]


def not_converged(pairs: Sequence[dict[str, Any]]) -> list[tuple[str, str, dict[str, Any]]]:
    """Stages that did not meet their optimality test (older results: Adam at its cap)."""
    return [(p, k, lg) for p, k, lg in _stage_logs(pairs)
            if not lg.get('converged', lg.get('stopped') == 'tolerance')]


def convergence_text(run: dict[str, Any], pairs: Sequence[dict[str, Any]]) -> str:
    """How every fit stopped: the optimality test, per stage counts and ranges, the compute."""
    c = run['settings']['calib']
    ok = _ok(pairs)
    logs = _stage_logs(pairs)
    opt = c.get('optimizer', 'adam')
    if opt == 'lbfgs':
        txt = [f'Every stage is fitted by L-BFGS-B (quasi-Newton, bounds exact: collision '
               f'weight fixed at −10, THWF and social-impact weights ≤ −0.01) until the '
               f'optimality test holds: projected-gradient ∞-norm of the objective ≤ '
               f'{c["gtol"]:g} **and** relative change of the objective in the last iteration '
               f'≤ {c["rel_tol"]:g}. The iteration caps ({c["iterations"]} MIRL, '
               f'{c["sc_iterations"]} θ_sc) are safety nets; a fit that stops any other way is '
               'flagged below and listed in convergence.md. L2 '
               f'{c["l2"]}; MIRL starts at {c.get("init_scale", 0.1)} × the default weights.',
               '', '| stage | fits | converged | iterations median (max) | evaluations median '
               '(max) | max final ‖grad‖∞ | max rel. change | seconds median (max) |',
               '|---|---|---|---|---|---|---|---|']
    else:
        txt = [f'Adam (lr {c["lr"]}), at most {c["iterations"]} MIRL iterations, stop when '
               f'|ΔJ|/|J| < {c["rel_tol"]} for {c["patience"]} iterations.', '',
               '| stage | fits | converged | iterations median (max) | evaluations median '
               '(max) | max final ‖grad‖∞ | max rel. change | seconds median (max) |',
               '|---|---|---|---|---|---|---|---|']
    for st, label in STAGES:
        g = [lg for _, _, lg in logs if lg['stage'] == st]
        if not g:
            continue
        conv = sum(bool(lg.get('converged', lg.get('stopped') == 'tolerance')) for lg in g)
        it = np.array([lg['iterations'] for lg in g])
        ev = np.array([lg.get('evaluations', lg['iterations']) for lg in g])
        gn = [lg.get('grad_norm', math.nan) for lg in g]
        rc = [lg.get('rel_change', math.nan) for lg in g]
        sec = np.array([lg['seconds'] for lg in g])
        txt.append(f'| {label} | {len(g)} | **{conv}** | {np.median(it):.0f} ({it.max()}) | '
                   f'{np.median(ev):.0f} ({ev.max()}) | {np.nanmax(gn):.1e} | '
                   f'{np.nanmax(rc):.1e} | {np.median(sec):.2f} ({sec.max():.1f}) |')
    bad = not_converged(pairs)
    txt += ['', f'Fits that did not converge: **{len(bad)}**'
            + (' — ' + '; '.join(f'{p} {k} {lg["stage"]} ({lg["stopped"]})'
                                 for p, k, lg in bad[:20]) if bad else '') + '.', '']
    refit = run['settings']['refit_mirl_per_prior']
    txt.append(f'- MIRL refitted under every prior: {refit}'
               + ('.' if refit else " (False: the other priors start C-MIRL from the MIRL "
                  "weights fitted under the kind's default prior)."))
    total = sum(p['timing']['total_s'] for p in ok)
    feat = [p['timing']['features_s_per_scene'] for p in ok]
    ep = [p['timing']['mirl_epoch_s'] for p in ok if p['timing'].get('mirl_epoch_s')]
    cpu = [p['timing']['cpu_s'] for p in ok if p['timing'].get('cpu_s') is not None]
    if ok and ep:
        txt.append(f'- Compute: {total / 60:.1f} worker-minutes (wall time summed over '
                   f'{len(ok)} pairs)'
                   + (f', {sum(cpu) / 60:.1f} CPU-minutes over {len(cpu)} pairs' if cpu else '')
                   + f'; features {1e3 * np.mean(feat):.1f} ms per scene; MIRL evaluation '
                   f'(train scenes batched, forward + backward) median '
                   f'{1e3 * np.median(ep):.0f} ms (wall, at the load of the run).')
    return '\n'.join(txt) + '\n'


def convergence_table(pairs: Sequence[dict[str, Any]]) -> str:
    """Every pair and fitted stage: iterations, evaluations, time, final gradient, converged."""
    lines = ['# Convergence of every fit', '',
             'One row per pair, model and stage (`comm-planner report`). ‖grad‖∞ = ∞-norm of '
             'the projected gradient of the objective at the result; rel. = relative change '
             'of the objective in the last iteration.', '',
             '| pair | model @ prior | stage | iterations | evaluations | seconds | ‖grad‖∞ | '
             'rel. | converged | stopped |', '|---|---|---|---|---|---|---|---|---|---|']
    for p, k, lg in sorted(_stage_logs(pairs), key=lambda x: (x[0], x[1])):
        conv = bool(lg.get('converged', lg.get('stopped') == 'tolerance'))
        lines.append(f'| {p} | {k} | {lg["stage"]} | {lg["iterations"]} | '
                     f'{lg.get("evaluations", "–")} | {lg["seconds"]:.2f} | '
                     f'{lg.get("grad_norm", math.nan):.1e} | {lg.get("rel_change", math.nan):.1e}'
                     f' | {"yes" if conv else "**NO**"} | {lg["stopped"]} |')
    return '\n'.join(lines) + '\n'


def blocked_table(blocked: Sequence[dict[str, Any]], random_: Sequence[dict[str, Any]]) -> str:
    """MIRL and C-MIRL under the blocked split beside the random split, on the pairs
    both runs could use (short pairs have no train scene left under the blocked split)."""
    both = {p['pair_id'] for p in _ok(blocked)} & {p['pair_id'] for p in _ok(random_)}
    blocked = [p for p in blocked if p['pair_id'] in both]
    random_ = [p for p in random_ if p['pair_id'] in both]
    lines = ['| kind | model | split | FDE tr | FDE te | H te | pairs | scenes tr / te |',
             '|---|---|---|---|---|---|---|---|']
    for kind in KINDS:
        for name in ('mirl', 'cmirl'):
            for split, pairs in (('random', random_), ('blocked', blocked)):
                a = aggregate(pairs, kind, lambda p, n=name: f'{n}@{p["base_prior"]}')
                if a is None:
                    continue
                lines.append(f'| {kind} | {VARIANTS[name].label} | {split} | '
                             f'{_f(a["fde3_train"])} | {_f(a["fde3_test"])} | '
                             f'{_f(a["h_test"])} | {a["pairs"]} | {a["scenes_train"]} / '
                             f'{a["scenes_test"]} |')
    return '\n'.join(lines) + '\n'


def improvement(pairs: Sequence[dict[str, Any]], kind: str) -> str:
    m = aggregate(pairs, kind, lambda p: f'mirl@{p["base_prior"]}')
    c = aggregate(pairs, kind, lambda p: f'cmirl@{p["base_prior"]}')
    if not m or not c:
        return ''
    tr = 100 * (m['fde3_train'] - c['fde3_train']) / m['fde3_train']
    te = 100 * (m['fde3_test'] - c['fde3_test']) / m['fde3_test'] if m['fde3_test'] else math.nan
    return (f'C-MIRL vs MIRL ({kind}, {c["pairs"]} pairs): FDE train {tr:+.1f} %, test '
            f'{te:+.1f} % (positive = C-MIRL better; {PAPER_GAIN[kind]}).\n')


def _paper_gain(kind: str) -> str:
    m, c = PAPER_ABLATION[kind]['mirl'], PAPER_ABLATION[kind]['cmirl']
    assert m is not None and c is not None
    tr, te = (100 * (m[i] - c[i]) / m[i] for i in (0, 1))
    return (f'paper, {kind}: MIRL {m[0]:.3f} / {m[1]:.3f} m, C-MIRL {c[0]:.3f} / {c[1]:.3f} m '
            f'(train / test), {tr:+.1f} % / {te:+.1f} %')


PAPER_GAIN = {k: _paper_gain(k) for k in KINDS}


# ---- figures ----------------------------------------------------------------------------------

def _plt() -> Any:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def fig_fde(pairs: Sequence[dict[str, Any]], path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    names = list(VARIANTS)
    for ax, kind in zip(axes, KINDS):
        aggs = [aggregate(pairs, kind, lambda p, n=n: f'{n}@{p["base_prior"]}') for n in names]
        x = np.arange(len(names))
        tr = [a['fde3_train'] if a else np.nan for a in aggs]
        te = [a['fde3_test'] if a else np.nan for a in aggs]
        ax.bar(x - 0.2, tr, 0.4, label='train (ours)')
        ax.bar(x + 0.2, te, 0.4, label='test (ours)')
        pp = [PAPER_ABLATION[kind].get(n) for n in names]
        ax.plot(x - 0.2, [p[0] if p else np.nan for p in pp], 'k_', ms=14, mew=2,
                label='paper train')
        ax.plot(x + 0.2, [p[1] if p else np.nan for p in pp], 'r_', ms=14, mew=2,
                label='paper test')
        n_p = next((a['pairs'] for a in aggs if a), 0)
        ax.set_title(f'{kind} ({n_p} pairs)')
        ax.set_xticks(x, [VARIANTS[n].label.replace(' Affordance', ' aff.') for n in names],
                      rotation=40, ha='right', fontsize=8)
        ax.set_ylabel('best-of-3 FDE [m]')
        ax.grid(axis='y', alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def fig_theta_sc(pairs: Sequence[dict[str, Any]], path: Path) -> None:
    plt = _plt()
    sc = theta_sc_by_kind(pairs)
    fig, ax = plt.subplots(figsize=(8, 4.2))
    pos = np.arange(len(SC_NAMES))
    for j, (kind, col) in enumerate(zip(KINDS, ('tab:red', 'tab:blue'))):
        data = [sc[kind][n] for n in SC_NAMES]
        if not data[0]:
            continue
        bp = ax.boxplot(data, positions=pos + (j - 0.5) * 0.35, widths=0.3, patch_artist=True,
                        showfliers=False)
        for b in bp['boxes']:
            b.set_facecolor(col)
            b.set_alpha(0.35)
        for i, d in enumerate(data):
            ax.plot(np.full(len(d), pos[i] + (j - 0.5) * 0.35), d, '.', color=col, alpha=0.7,
                    label=f'{kind} ({len(d)} pairs)' if i == 0 else None)
    ax.set_xticks(pos, [f'θ_{n}' for n in SC_NAMES])
    ax.axhline(0, color='k', lw=0.5)
    ax.set_ylabel('calibrated weight')
    ax.set_title('C-MIRL θ_sc per pair, by kind')
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def pick_case(pairs: Sequence[dict[str, Any]], case: str | None) -> dict[str, Any] | None:
    ok = [p for p in _ok(pairs) if 'case' in p]
    if case is not None:
        for p in ok:
            if p['pair_id'] == case:
                return p
        return None
    if not ok:
        return None
    return max(ok, key=lambda p: p['case']['detail']['fde_gain_m'])


def fig_case(p: dict[str, Any], path: Path) -> None:
    plt = _plt()
    c = p['case']
    rows = c['scenes']
    t = np.array([r['t0_s'] for r in rows])
    t = t - t.min()
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    ax = axes[0, 0]
    for key, lab, st in (('human', 'human (t0+3 s)', 'k-'), ('mirl', 'MIRL', 'b--'),
                         ('cmirl', 'C-MIRL', 'r-.')):
        ax.plot(t, [r[f'{key}_y'] for r in rows], st, label=f'y {lab}')
    ax.set_xlabel('scene start t0 [s]')
    ax.set_ylabel('lateral position at t0 + 3 s [m]')
    ax.legend(fontsize=8)
    ax.set_title(f'{p["pair_id"]} ({p["kind"]}): top-1 candidates vs human')
    ax = axes[0, 1]
    for key, lab, st in (('human', 'human', 'k-'), ('mirl', 'MIRL', 'b--'),
                         ('cmirl', 'C-MIRL', 'r-.')):
        ax.plot(t, [r[f'{key}_v'] for r in rows], st, label=f'v {lab}')
    ax2 = ax.twinx()
    ax2.plot(t, [r['fde3_mirl'] for r in rows], 'b:', alpha=0.6, label='FDE3 MIRL')
    ax2.plot(t, [r['fde3_cmirl'] for r in rows], 'r:', alpha=0.6, label='FDE3 C-MIRL')
    ax2.set_ylabel('best-of-3 FDE [m]')
    ax.set_xlabel('scene start t0 [s]')
    ax.set_ylabel('speed at t0 + 3 s [m/s]')
    ax.legend(fontsize=8, loc='upper left')
    ax2.legend(fontsize=8, loc='upper right')
    d = c['detail']
    # marginal over the object's lateral offsets: one point per terminal speed
    v_all = np.round(np.asarray(d['obj_end_v']), 6)
    v = np.unique(v_all)
    for ax, key in ((axes[1, 0], 'cmirl'), (axes[1, 1], 'mirl')):
        m = d[key]
        pq = np.asarray(m['p_obj_by_thwf'])
        for q, th in enumerate(d['thwf_bins']):
            ax.plot(v, [pq[q][v_all == x].sum() for x in v], 'o-', ms=3,
                    label=f'θ_THWF = {th:.1f}')
        ax.set_xlabel('object terminal speed [m/s] (summed over lateral offsets)')
        ax.set_ylabel('P_L1(v_O | ζ_E*, θ_md*, θ_THWF)')
        ax.set_title(f'{"C-MIRL" if key == "cmirl" else "MIRL"} action {m["label"]} at scene '
                     f't0 = {d["t0_s"] - rows[0]["t0_s"]:.1f} s (θ_md* = '
                     f'{m["theta_md_perceived"]:.2f})', fontsize=9)
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def case_tables(p: dict[str, Any]) -> str:
    d = p['case']['detail']
    from comm_planner.core.features import FEATURE_NAMES
    head = '| algo | traj | ' + ' | '.join(f'R_{n}' for n in FEATURE_NAMES) + ' |\n' \
        + '|---|---|' + '---|' * len(FEATURE_NAMES) + '\n'
    rows = [f'| {k.upper().replace("CMIRL", "C-MIRL")} | {d[k]["label"]} | '
            + ' | '.join(f'{d[k]["functional"][n]:.3f}' for n in FEATURE_NAMES) + ' |'
            for k in ('cmirl', 'mirl')]
    head2 = '| algo | traj | ' + ' | '.join(f'θ_{n} R_{n}' for n in SC_NAMES) + ' |\n' \
        + '|---|---|' + '---|' * len(SC_NAMES) + '\n'
    rows2 = [f'| {k.upper().replace("CMIRL", "C-MIRL")} | {d[k]["label"]} | '
             + ' | '.join(f'{d[k]["social"][n]:.3f}' for n in SC_NAMES) + ' |'
             for k in ('cmirl', 'mirl')]
    return (head + '\n'.join(rows) + '\n\n' + head2 + '\n'.join(rows2) + '\n')


# ---- the report -------------------------------------------------------------------------------

def merged_results(results_dir: str | Path, extra: Sequence[str | Path] = ()
                   ) -> tuple[dict[str, Any], list[dict[str, Any]], list[str]]:
    """The run and pairs of an evaluate folder with the models of `extra` folders added to the
    same pairs (entries already present are kept; pairs the main folder lacks come whole), and
    one sentence per extra folder saying what it added."""
    run, pairs = load_results(Path(results_dir))
    sources: list[str] = []
    for ex in extra:
        erun, more = load_results(Path(ex))
        by_id = {p['pair_id']: p for p in more if not p.get('error')}
        have = {p['pair_id'] for p in pairs}
        added = [q for q in more if q['pair_id'] not in have]
        for p in pairs:
            q = by_id.get(p['pair_id'])
            if q is not None and not p.get('error'):
                for k, m in q['models'].items():
                    p['models'].setdefault(k, m)
        pairs += added
        models = ', '.join(erun.get('settings', {}).get('models', []))
        sources.append(f'`{shown_path(ex)}` (made by '
                       f'`{shown_command(erun.get("command", "comm-planner evaluate"))}`; '
                       f'models {models}) adds its models to the pairs both folders have'
                       + (f' and {len(added)} pair(s) of its own: '
                          + ', '.join(q['pair_id'] for q in added) if added else '') + '.')
    pairs.sort(key=lambda q: q['pair_id'])
    return run, pairs, sources


def header_md(command: str, results_dir: str | Path, run: dict[str, Any],
              pairs: Sequence[dict[str, Any]], sources: Sequence[str]) -> list[str]:
    """The report's title, what it was made from, the pairs and the definitions."""
    ok, failed = _ok(pairs), [p for p in pairs if p.get('error')]
    kinds_n = {k: sum(p['kind'] == k for p in ok) for k in KINDS}
    md = ["# Calibration results: our numbers beside the paper's", '',
          f'Generated by `{shown_command(command) or "comm-planner report"}` from '
          f'`{shown_path(results_dir)}` (made by '
          f'`{shown_command(run.get("command", "comm-planner evaluate"))}`).', '',
          f'Pairs evaluated: **{len(ok)}** ({kinds_n["mandatory"]} mandatory, '
          f'{kinds_n["discretionary"]} discretionary); failed: {len(failed)}. The paper: '
          f'{PAPER_N["mandatory"]} mandatory and {PAPER_N["discretionary"]} discretionary '
          'US-101 pairs, 35 train / 15 test scenes each.', '',
          'Per pair we average over its scenes, then over the pairs of a kind. FDE = best-of-3 '
          "final displacement error at t0 + 3 s [m]; H = mean −log P of the human's matched "
          'ego candidate [nats] (35 candidates: uniform = 3.555). The paper reports one H per '
          'model; we give test and train.', '']
    if sources:
        md += ['Further evaluate folders: ' + ' '.join(sources) + ' A table row rests on the '
               'pairs that have its model (the pairs column); the fits of a model that two '
               'folders both hold are the same (same settings, deterministic).', '']
    n_bags = len(run.get('bags', []))
    if n_bags > len(pairs):
        md += [f'**Partial run: {len(pairs)} of the {n_bags} pairs of this run have results**; '
               'the tables rest on those alone. Rerun the same `evaluate` command (it resumes) '
               'and then this report to complete them.', '']
    return md


def models_md(pairs: Sequence[dict[str, Any]]) -> list[str]:
    """The ablation and prior tables of each kind (paper Tables md/dis ablation and prior)."""
    md: list[str] = []
    for kind in KINDS:
        t = ablation_table(pairs, kind)
        if t:
            prior_note = 'uniform' if kind == 'mandatory' else 'bimodal'
            md += [f'## Models, {kind} lane changes (paper Table {_tab(kind)} ablation)', '',
                   f"Prior: {prior_note} (the paper's choice for {kind}).", '', t,
                   improvement(pairs, kind), '']
    for kind in KINDS:
        t = prior_table(pairs, kind)
        if t:
            md += [f'## Priors, {kind} lane changes (paper Table {_tab(kind)} prior)', '', t, '']
    return md


def blocked_md(blocked: str | Path, pairs: Sequence[dict[str, Any]]) -> list[str]:
    """The blocked split of the evaluate folder `blocked` beside the random split."""
    brun, bpairs = load_results(Path(blocked))
    nb = not_converged(bpairs)
    return ['## Blocked split beside the random split', '',
            "The paper's random 35/15 split (default) tests scenes whose 3-s windows overlap "
            'train windows (starts a few frames apart). The blocked split (`evaluate --split '
            'blocked`) keeps the last 30 % of the scenes as test and trains only on scenes '
            'whose windows end before the first test scene starts (the scenes between are '
            f'left out). Made by `{shown_command(brun.get("command", ""))}`; fits not '
            f'converged there: {len(nb)}; pairs it could not use (no train scene left): '
            f'{", ".join(p["pair_id"] for p in bpairs if p.get("error")) or "none"}. Both '
            'splits on the pairs both runs have:', '', blocked_table(bpairs, pairs), '']


def claims_section(pairs: Sequence[dict[str, Any]], dfolds: Sequence[dict[str, Any]]
                   ) -> tuple[list[str], dict[str, Any]]:
    """The paper's claims with their intervals and every comparison of the tables (Markdown),
    and the same as summary.json's `uncertainty` ({} when no claim can be made)."""
    claim_rows = report_stats.claims(pairs, PAPER_ABLATION, PAPER_SC,
                                     report_stats.driver_pairs(dfolds) or None)
    if not claim_rows:
        return [], {}
    vc = report_stats.verdict_counts(claim_rows)
    md = ["## The paper's claims about communication, with their uncertainty", '',
          'Per claim a paired difference over pairs (one value per pair: its mean over its '
          "test scenes, under the kind's prior), its 95 % bootstrap interval (pairs "
          f'resampled, seed {paired_stats.SEED}, {paired_stats.N_BOOT} resamples), the pairs '
          'where x is lower / '
          'equal / higher, and the exact sign-test p. **holds**: the interval excludes 0 '
          "in the claim's direction; **no evidence**: it contains 0; **does not hold**: "
          'it excludes 0 the other way. The spread claim bootstraps both standard '
          'deviations and their ratio (against 1); the sign claim the mean (against 0).',
          '', report_stats.claims_md(claim_rows), '',
          f'Verdicts: {len(vc["holds"])} hold, {len(vc["no evidence"])} have no evidence '
          f'either way, {len(vc["does not hold"])} do not hold.', '']
    for v, label in (('holds', 'Hold'), ('no evidence', 'No evidence either way'),
                     ('does not hold', 'Do not hold (the interval excludes 0 the other '
                                       'way)')):
        if vc[v]:
            md += [f'- **{label}:** ' + '; '.join(vc[v]) + '.']
    md += ['']
    md += ['### Every comparison of the tables, with its interval', '',
           "x − y over the pairs of the kind (test scenes); the verdict is against the "
           "paper's own direction (the sign of its difference; none where the paper has no "
           f'number). A comparison over fewer than {paired_stats.MIN_PAIRS} pairs (the 3 '
           'mandatory '
           'pairs) gets "no evidence" whatever its interval: the bootstrap of 3 values has 10 '
           'distinct resamples and the sign test cannot go below 0.25.', '']
    all_cmp: dict[str, Any] = {}
    for kind in KINDS:
        rows = report_stats.comparisons(pairs, kind, PAPER_ABLATION, PAPER_PRIOR)
        all_cmp[kind] = rows
        if rows:
            md += [f'**{kind}**', '', report_stats.comparisons_md(rows), '']
    return md, {
        'claims': [{**{k: v for k, v in c.items() if k != 'result'},
                    'result': c['result'].as_dict()} for c in claim_rows],
        'comparisons': {k: [{**{a: b for a, b in r.items() if a != 'result'},
                             'result': r['result'].as_dict()} for r in rows]
                        for k, rows in all_cmp.items()}}


def choice_section(pairs: Sequence[dict[str, Any]], out: Path
                   ) -> tuple[list[str], dict[str, Any] | None]:
    """Where the choice comes from (Markdown, out/choice.png) and its summary (None: no
    model to show)."""
    ch = report_stats.choice_by_model(pairs)
    if not ch:
        return [], None
    report_stats.fig_choice(ch, out / 'choice.png')
    cmp_ = report_stats.choice_share_comparison(ch)
    md = ['## Where the choice comes from', '',
          "Over all scenes (train and test) of all pairs, at each model's fitted weights "
          "(the kind's prior): the ego's log-odds over its candidates are the sum of the "
          'weighted utilities θ_j R_j (eq:probs-e), so the variance of the log-odds over '
          'the candidates is the sum of the covariances of each θ_j R_j with the log-odds; '
          'the share of utility j is its covariance over the variance, summed over scenes '
          "(P-weighted: candidates weighted by the model's own P(ζ_E | x0), i.e. among the "
          'candidates the model actually weighs; equal: all 35 alike, dominated by '
          'hopeless candidates). A negative share works against the choice. I(e) = '
          "information of the object's response about its θ_THWF if the ego takes "
          'candidate e (core.channel.candidate_information, before the listening '
          'affordance) [nats].', '', report_stats.choice_md(ch), '']
    if cmp_ is not None:
        md += [f'C-MIRL, per pair, |share of inquiry| − |share of pride| (P-weighted): '
               f'{cmp_.mean_diff:+.4f} [{cmp_.ci_low:+.4f}, {cmp_.ci_high:+.4f}] over '
               f'{cmp_.n} pairs, inquiry lower in {cmp_.n_lower}, higher in '
               f'{cmp_.n_higher} (sign p {cmp_.p_sign:.2g}): the claim "inquiry matters '
               f'more than pride" in the choice itself: **{cmp_.verdict}**.', '']
    md += ['![choice](choice.png)', '']
    return md, {n: {k: v for k, v in c.items() if k != 'per_pair'} for n, c in ch.items()}


def weights_and_case_md(pairs: Sequence[dict[str, Any]], out: Path,
                        case: str | None) -> list[str]:
    """θ_sc by kind, the nesting check, the FDE figure and the case (their figures into out)."""
    md = ['## Calibrated θ_sc by kind (paper 5-5, Fig. θ_sc)', '', theta_sc_table(pairs), '',
          '![theta_sc](theta_sc.png)', '']
    nest, bad = nesting_table(pairs)
    md += ['## Sanity: C-MIRL nests MIRL', '',
           "Started at θ_sc = [1, 0, 0, 0] with MIRL's θ_E, θ_O, C-MIRL's train log-likelihood "
           '(mean per scene, ego + object) can only be equal or better. Gain = C-MIRL − MIRL.',
           '', nest, f'Pairs × variants with a worse value: **{bad}**.', '',
           '## FDE per model', '', '![fde](fde_per_model.png)', '']
    fig_fde(pairs, out / 'fde_per_model.png')
    fig_theta_sc(pairs, out / 'theta_sc.png')
    p = pick_case(pairs, case)
    if p is None:
        return md
    fig_case(p, out / 'case.png')
    d = p['case']['detail']
    return md + [
        f'## Case: pair {p["pair_id"]} ({p["kind"]}), like the paper\'s vehicle 195', '',
        f'Scene at t0 = {d["t0_s"] - p["case"]["scenes"][0]["t0_s"]:.1f} s after the '
        f'first scene ({d["split"]}), where C-MIRL\'s best-of-3 FDE '
        f'is {d["fde_gain_m"]:.2f} m lower than MIRL\'s; v0 = {d["v0_mps"]:.2f} m/s. '
        "Top: top-1 candidates of each scene vs the human. Bottom: the object's response "
        "distribution per θ_THWF bin given each model's chosen ego action, at the "
        'perceived θ_md.', '', '![case](case.png)', '',
        'Weighted functional rewards and social-compatibility rewards of the chosen '
        'actions (paper Tables 3 and 4):', '', case_tables(p), '']


def provenance(results_dir: str | Path, extra: Sequence[str | Path],
               drivers: str | Path | None, blocked: str | Path | None) -> dict[str, Any]:
    """What summary.json was made from: the evaluate folders (as shown paths) and the code
    revision of the report (README's results section cites both)."""
    runs = [results_dir, *extra, *(f for f in (drivers, blocked) if f is not None)]
    return {'runs': [shown_path(r) for r in runs], 'code_revision': code_revision()}


def write_report(results_dir: str | Path, out_dir: str | Path, case: str | None = None,
                 command: str = '', notes: str | Path | None = None,
                 extra: Sequence[str | Path] = (), blocked: str | Path | None = None,
                 timings: str | Path | None = None, drivers: str | Path | None = None) -> Path:
    """Write out_dir/README.md (tables) and the PNG figures; returns the Markdown path.

    notes: a Markdown file whose text is placed after the summary (hand-written discussion).
    extra: further evaluate folders (e.g. diagnostic variants run with --mirl-from) whose model
    entries are added to the same pairs (entries already present are kept).
    blocked: an evaluate folder made with --split blocked (its MIRL / C-MIRL beside ours).
    timings: a Markdown file with measured timings (bench output), placed after convergence.
    drivers: an evaluate folder made with --split drivers K (new drivers as the test).
    Also writes out_dir/convergence.md (every pair and stage, how it stopped) and
    out_dir/summary.json (the aggregates, the intervals, the provenance).
    """
    run, pairs, sources = merged_results(results_dir, extra)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = header_md(command, results_dir, run, pairs, sources)
    md += ['## How every fit stopped', '', convergence_text(run, pairs),
           'Per pair and stage: [convergence.md](convergence.md).', '']
    if timings is not None:
        md += [_read_md(timings, '--timings'), '']
    if notes is not None:
        md += [_read_md(notes, '--notes'), '']
    md += models_md(pairs)
    if blocked is not None:
        md += blocked_md(blocked, pairs)
    drun: dict[str, Any] = {}
    dfolds: list[dict[str, Any]] = []
    dshipped = None
    if drivers is not None:
        from comm_planner.calib.drivers import load_driver_run
        drun, dfolds, dshipped = load_driver_run(Path(drivers))
    claims_text, stats_summary = claims_section(pairs, dfolds)
    choice_text, choice = choice_section(pairs, out)
    if choice is not None:
        stats_summary['choice'] = choice
    md += claims_text + choice_text
    if drivers is not None:
        md += ['## New drivers as the test (driver split)', '',
               'The per-pair protocol fits and tests each model on the same driver. Here every '
               'model is calibrated on the pooled train scenes of the pairs of the other folds '
               'and tested on every scene of pairs whose drivers and time window it has never '
               'seen.', '', report_stats.driver_table(drun, dfolds, pairs, dshipped), '']
    md += weights_and_case_md(pairs, out, case)
    failed = [p for p in pairs if p.get('error')]
    if failed:
        md += ['## Pairs left out', ''] + [f'- {f["pair_id"]}: {f["error"]}' for f in failed]
        md += ['']
    md += ['## Per pair', '', per_pair_table(pairs), '']
    path = out / 'README.md'
    atomic_write_text(path, '\n'.join(md))
    atomic_write_text(out / 'convergence.md', convergence_table(pairs))
    atomic_write_text(out / 'summary.json', json.dumps(
        {'provenance': provenance(results_dir, extra, drivers, blocked), **summary(pairs),
         'uncertainty': stats_summary}, indent=1, default=json_default))
    return path


def _read_md(path: str | Path, what: str) -> str:
    p = Path(path)
    if not p.is_file():
        from comm_planner.errors import CalibrationError
        raise CalibrationError(f'{p}: no such Markdown file for {what}.')
    return p.read_text(encoding='utf-8')


def per_pair_table(pairs: Sequence[dict[str, Any]]) -> str:
    lines = ['| pair | kind | prior | scenes tr/te | MIRL FDE tr / te | C-MIRL FDE tr / te | '
             'MIRL H te | C-MIRL H te | θ_sc (si, pride, inquiry, benef) |',
             '|---|---|---|---|---|---|---|---|---|']
    for p in sorted(_ok(pairs), key=lambda p: p['pair_id']):
        bp = p['base_prior']
        m, c = p['models'].get(f'mirl@{bp}'), p['models'].get(f'cmirl@{bp}')
        if not m or not c:
            continue
        lines.append(f'| {p["pair_id"]} | {p["kind"]} | {bp} | {p["n_train"]}/{p["n_test"]} | '
                     f'{_f(m["train"]["fde3"])} / {_f(m["test"]["fde3"])} | '
                     f'{_f(c["train"]["fde3"])} / {_f(c["test"]["fde3"])} | '
                     f'{_f(m["test"]["h"])} | {_f(c["test"]["h"])} | '
                     + ', '.join(f'{c["theta_sc"][n]:.3f}' for n in SC_NAMES) + ' |')
    return '\n'.join(lines) + '\n'


def summary(pairs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Machine-readable aggregates (for docs and tests)."""
    out: dict[str, Any] = {}
    for kind in KINDS:
        out[kind] = {}
        for name in VARIANTS:
            a = aggregate(pairs, kind, lambda p, n=name: f'{n}@{p["base_prior"]}')
            if a:
                out[kind][name] = a
        for prior in PRIORS:
            a = aggregate(pairs, kind, lambda p, q=prior: f'cmirl@{q}')
            if a:
                out[kind][f'cmirl@{prior}'] = a
    return out
