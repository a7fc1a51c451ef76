"""The report's statements with their uncertainty: paired intervals for every
comparison, the claims with verdicts, where the ego's choice comes from, and the driver split.

Every comparison is over pairs (calib/stats.py): one value per pair and model (the pair's mean
over its test scenes), differences x - y, a 95 % bootstrap interval of the mean difference (pairs
resampled, seed 0, 10,000 resamples), the pairs lower / equal / higher and the exact sign-test
p. A comparison the paper makes has the paper's direction (the sign of the paper's own
difference); its verdict is "holds", "no evidence" or "does not hold" (stats.verdict).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from comm_planner.calib import stats as stats
from comm_planner.calib.variants import PRIORS, VARIANTS
from comm_planner.io.weights import SC_NAMES
from comm_planner.resources import shown_command, shown_path

KINDS = ('mandatory', 'discretionary')
METRICS = (('fde3', 'FDE3', 'm', 1), ('h', 'H', 'nats', 2))   # key, label, unit, paper column
UTILITY_LABELS = ('functional (θ_SI R_SI)', 'pride', 'inquiry', 'beneficence')


def _ok(pairs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    return [p for p in pairs if not p.get('error')]


def pair_values(pairs: Sequence[dict[str, Any]], kind: str, key_x: Callable[[Any], str],
                key_y: Callable[[Any], str], metric: str, split: str = 'test'
                ) -> tuple[list[str], list[float], list[float]]:
    """(pair ids, x, y): the per-pair means of two model entries on the pairs of `kind` that
    have both (with scenes in `split`)."""
    ids, xs, ys = [], [], []
    for p in sorted(_ok(pairs), key=lambda q: q['pair_id']):
        if p['kind'] != kind:
            continue
        mx, my = p['models'].get(key_x(p)), p['models'].get(key_y(p))
        if mx is None or my is None or not mx[split]['n'] or not my[split]['n']:
            continue
        ids.append(p['pair_id'])
        xs.append(float(mx[split][metric]))
        ys.append(float(my[split][metric]))
    return ids, xs, ys


def paper_direction(px: float | None, py: float | None) -> str:
    """The direction of the paper's own difference x - y ('' if the paper has no number)."""
    if px is None or py is None or px == py:
        return ''
    return 'lower' if px < py else 'higher'


def _fmt_ci(r: stats.Paired, nd: int = 3) -> str:
    return f'{r.mean_diff:+.{nd}f} [{r.ci_low:+.{nd}f}, {r.ci_high:+.{nd}f}]'


def _fmt_p(p: float) -> str:
    return f'{p:.2g}' if p < 0.01 else f'{p:.2f}'


def _verdict_cell(r: stats.Paired) -> str:
    if not r.verdict:
        return '(no paper direction)'
    return {'holds': 'holds', 'no evidence': 'no evidence',
            'does not hold': '**does not hold**'}[r.verdict]


COMPARE_HEAD = ('| comparison | metric | pairs | x | y | x − y [95 % CI] | lower / equal / higher '
                '| sign p | paper x − y | verdict |\n|---|---|---|---|---|---|---|---|---|---|\n')


def _row(label: str, met: str, unit: str, r: stats.Paired, pd: float | None) -> str:
    return (f'| {label} | test {met} [{unit}] | {r.n} | {r.mean_x:.3f} | {r.mean_y:.3f} | '
            f'{_fmt_ci(r)} | {r.n_lower} / {r.n_equal} / {r.n_higher} | {_fmt_p(r.p_sign)} | '
            + ('–' if pd is None else f'{pd:+.3f}') + f' | {_verdict_cell(r)} |')


def comparisons(pairs: Sequence[dict[str, Any]], kind: str, paper_ablation: dict[str, Any],
                paper_prior: dict[str, Any]) -> list[dict[str, Any]]:
    """Every comparison of the tables of one kind: each model against MIRL, each ablation
    against C-MIRL, each prior against the kind's prior (C-MIRL); test FDE3 and H."""
    out: list[dict[str, Any]] = []
    pa, pp = paper_ablation[kind], paper_prior[kind]

    def add(section: str, label: str, kx: Callable[[Any], str], ky: Callable[[Any], str],
            px: Any, py: Any) -> None:
        for met, mlabel, unit, col in METRICS:
            ids, x, y = pair_values(pairs, kind, kx, ky, met)
            if not ids:
                continue
            pxv = px[col] if px else None
            pyv = py[col] if py else None
            d = paper_direction(pxv, pyv)
            out.append({'section': section, 'label': label, 'metric': mlabel, 'unit': unit,
                        'pairs': ids,
                        'paper_diff': None if (not d or pxv is None or pyv is None)
                        else pxv - pyv,
                        'result': stats.paired(x, y, d)})

    def base(name: str) -> Callable[[Any], str]:
        return lambda p: f'{name}@{p["base_prior"]}'

    for name, v in VARIANTS.items():
        if name != 'mirl':
            add('models', f'{v.label} − MIRL', base(name), base('mirl'), pa.get(name),
                pa.get('mirl'))
    for name, v in VARIANTS.items():
        if VARIANTS[name].stage == 'cmirl' and name != 'cmirl':
            add('ablations', f'{v.label} − C-MIRL', base(name), base('cmirl'), pa.get(name),
                pa.get('cmirl'))
    default = 'uniform' if kind == 'mandatory' else 'bimodal'
    def at(prior: str) -> Callable[[Any], str]:
        return lambda p: f'cmirl@{prior}'

    for prior in PRIORS:
        if prior != default:
            add('priors', f'C-MIRL {prior} − C-MIRL {default}', at(prior), at(default),
                pp.get(prior), pp.get(default))
    return out


def comparisons_md(rows: Sequence[dict[str, Any]]) -> str:
    if not rows:
        return ''
    return COMPARE_HEAD + '\n'.join(_row(r['label'], r['metric'], r['unit'], r['result'],
                                         r['paper_diff']) for r in rows) + '\n'


def theta_sc_values(pairs: Sequence[dict[str, Any]], kind: str, name: str) -> list[float]:
    return [float(p['models'][f'cmirl@{p["base_prior"]}']['theta_sc'][name])
            for p in sorted(_ok(pairs), key=lambda q: q['pair_id'])
            if p['kind'] == kind and f'cmirl@{p["base_prior"]}' in p['models']]


def claims(pairs: Sequence[dict[str, Any]], paper_ablation: dict[str, Any],
           paper_sc: dict[str, Any], drivers: dict[str, Any] | None = None
           ) -> list[dict[str, Any]]:
    """The paper's claims about communication (abstract, 5-5, 5-7) with intervals and verdicts.
    drivers: the driver split's per-pair held-out values (`driver_pairs`), for the claims
    tested on new drivers."""
    out: list[dict[str, Any]] = []

    def base(name: str) -> Callable[[Any], str]:
        return lambda p: f'{name}@{p["base_prior"]}'

    for kind in KINDS:
        pa = paper_ablation[kind]
        for claim, x, y, direction in (
                ('C-MIRL beats MIRL', 'cmirl', 'mirl', 'lower'),
                ('inquiry matters: without it the model is worse', 'no_inquiry', 'cmirl',
                 'higher'),
                ('without inquiry is worse than without pride', 'no_inquiry', 'no_pride',
                 'higher'),
                ('the listening affordance matters: without it the model is worse',
                 'no_listening', 'cmirl', 'higher')):
            for met, mlabel, unit, col in METRICS:
                ids, xs, ys = pair_values(pairs, kind, base(x), base(y), met)
                if len(ids) < 2:
                    continue
                px, py = pa.get(x), pa.get(y)
                out.append({'claim': f'{claim} (test {mlabel})', 'kind': kind, 'unit': unit,
                            'test': 'per pair', 'result': stats.paired(xs, ys, direction),
                            'paper': (f'{px[col]:.3f} vs {py[col]:.3f}' if px and py else '–'),
                            'paper_holds': (None if not (px and py) else
                                            paper_direction(px[col], py[col]) == direction)})
        pride, inq = theta_sc_values(pairs, kind, 'pride'), theta_sc_values(pairs, kind, 'inquiry')
        if len(pride) >= 2:
            out.append({'claim': 'θ_inquiry varies more across drivers than θ_pride (sd over '
                                 'pairs)', 'kind': kind, 'test': 'spread',
                        'result': stats.spread_ratio(inq, pride),
                        'paper': f'θ_pride var {paper_sc[kind]["pride"][1]:.3f}; θ_inquiry '
                                 'var not given', 'paper_holds': None})
            out.append({'claim': 'θ_pride is negative (mean over pairs)', 'kind': kind,
                        'unit': '', 'test': 'sign', 'result': stats.mean_sign(pride, 'lower'),
                        'paper': f'{paper_sc[kind]["pride"][0]:+.3f}', 'paper_holds': True})
    if drivers:
        for kind, d in drivers.items():
            for claim, x, y, direction in (
                    ('on new drivers (driver split), C-MIRL beats MIRL', 'cmirl', 'mirl',
                     'lower'),
                    ('on new drivers, without inquiry is worse than without pride',
                     'no_inquiry', 'no_pride', 'higher'),
                    ('on new drivers, inquiry matters', 'no_inquiry', 'cmirl', 'higher')):
                for met, mlabel, unit, _ in METRICS:
                    if x not in d or y not in d:
                        continue
                    ids = sorted(set(d[x]) & set(d[y]))
                    if len(ids) < 2:
                        continue
                    out.append({'claim': f'{claim} (held-out {mlabel})', 'kind': kind,
                                'unit': unit, 'test': 'driver split',
                                'result': stats.paired([d[x][i][met] for i in ids],
                                                   [d[y][i][met] for i in ids], direction),
                                'paper': '"strong generalization" (not tested there)',
                                'paper_holds': None})
    return out


def claims_md(rows: Sequence[dict[str, Any]]) -> str:
    lines = ['| claim | kind | pairs | ours: x − y (or the figure) [95 % CI] | lower / equal / '
             'higher | sign p | verdict (ours) | paper | holds in the paper |',
             '|---|---|---|---|---|---|---|---|---|']
    for c in rows:
        r = c['result']
        ph = '–' if c['paper_holds'] is None else ('yes' if c['paper_holds'] else 'no')
        if isinstance(r, stats.SpreadRatio):
            fig = (f'sd θ_inquiry {r.sd_x:.3f} [{r.sd_x_ci[0]:.3f}, {r.sd_x_ci[1]:.3f}], '
                   f'sd θ_pride {r.sd_y:.3f} [{r.sd_y_ci[0]:.3f}, {r.sd_y_ci[1]:.3f}], ratio '
                   f'{r.ratio:.2f} [{r.ratio_ci[0]:.2f}, {r.ratio_ci[1]:.2f}]')
            lines.append(f'| {c["claim"]} | {c["kind"]} | {r.n} | {fig} | – | – | '
                         f'{_verdict_word(r.verdict)} | {c["paper"]} | {ph} |')
            continue
        fig = (f'mean {r.mean_x:+.3f} [{r.ci_low:+.3f}, {r.ci_high:+.3f}]'
               if c['test'] == 'sign' else f'{r.mean_x:.3f} vs {r.mean_y:.3f}: {_fmt_ci(r)}'
               + (f' {c["unit"]}' if c.get('unit') else ''))
        lines.append(f'| {c["claim"]} | {c["kind"]} | {r.n} | {fig} | {r.n_lower} / '
                     f'{r.n_equal} / {r.n_higher} | {_fmt_p(r.p_sign)} | '
                     f'{_verdict_word(r.verdict)} | {c["paper"]} | {ph} |')
    return '\n'.join(lines) + '\n'


def _verdict_word(v: str) -> str:
    return {'holds': 'holds', 'no evidence': 'no evidence',
            'does not hold': '**does not hold**'}.get(v, v)


def verdict_counts(rows: Sequence[dict[str, Any]]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {v: [] for v in stats.VERDICTS}
    for c in rows:
        out[c['result'].verdict].append(f'{c["claim"]} ({c["kind"]})')
    return out


# ---- where the choice comes from -------------------------------------------------------------

def choice_by_model(pairs: Sequence[dict[str, Any]], kind: str | None = None
                    ) -> dict[str, dict[str, Any]]:
    """Per model (under the kind's prior), over all scenes (train and test) of all pairs (of
    `kind`): the shares of the variance of the ego's log-odds over candidates carried by each
    utility, equal-weighted and P-weighted (sums of Cov over sums of Var: each scene weighs by
    its spread), the median per-scene share, the mean sd of each weighted utility, and the
    information of the chosen candidate beside the best available (mean, median); per pair the
    inquiry and pride shares (for a paired comparison)."""
    out: dict[str, dict[str, Any]] = {}
    for name in VARIANTS:
        var, cov, pvar, pcov, sd, mic, mib = [], [], [], [], [], [], []
        per_pair: dict[str, tuple[float, float, float, float]] = {}
        for p in _ok(pairs):
            if kind is not None and p['kind'] != kind:
                continue
            m = p['models'].get(f'{name}@{p["base_prior"]}')
            if m is None or 'scenes' not in m:
                continue
            sc = m['scenes']
            var += sc['var']
            cov += sc['cov']
            pvar += sc['pvar']
            pcov += sc['pcov']
            sd += sc['sd']
            mic += sc['mi_chosen']
            mib += sc['mi_best']
            c, pc = np.asarray(sc['pcov']).sum(0), np.asarray(sc['pcov'])
            tot = float(np.sum(sc['pvar']))
            if tot > 0:
                per_pair[p['pair_id']] = (float(pc[:, 2].sum() / tot), float(pc[:, 1].sum() / tot),
                                          float(c[2] / tot), float(c[1] / tot))
        if not var:
            continue
        v, c = np.asarray(var), np.asarray(cov)
        pv, pc = np.asarray(pvar), np.asarray(pcov)
        with np.errstate(divide='ignore', invalid='ignore'):
            med = np.nanmedian(np.where(v[:, None] > 0, c / v[:, None], np.nan), axis=0)
            pmed = np.nanmedian(np.where(pv[:, None] > 0, pc / pv[:, None], np.nan), axis=0)
        out[name] = {'scenes': len(v), 'share': (c.sum(0) / v.sum()).tolist(),
                     'pshare': (pc.sum(0) / pv.sum()).tolist(), 'share_median': med.tolist(),
                     'pshare_median': pmed.tolist(), 'sd_mean': np.asarray(sd).mean(0).tolist(),
                     'mi_chosen_mean': float(np.mean(mic)), 'mi_chosen_median':
                     float(np.median(mic)), 'mi_best_mean': float(np.mean(mib)),
                     'mi_best_median': float(np.median(mib)),
                     'chosen_is_best_info': float(np.mean(np.isclose(mic, mib, rtol=1e-4,
                                                                     atol=1e-9))),
                     'per_pair': per_pair}
    return out


def _sh(x: float) -> str:
    if x == 0:
        return '0'
    return f'{x:.3f}' if abs(x) >= 0.001 else f'{x:.1e}'


def choice_md(ch: dict[str, dict[str, Any]]) -> str:
    lines = ['| model | scenes | ' + ' | '.join(f'share {u} (P-weighted; equal)'
                                                for u in UTILITY_LABELS)
             + ' | sd of θ_j R_j over candidates (si, pride, inquiry, benef) | I(chosen) '
             'mean / median [nats] | max_e I(e) mean / median | chosen = most informative |',
             '|---|---|' + '---|' * len(UTILITY_LABELS) + '---|---|---|---|']
    for name, c in ch.items():
        lines.append(f'| {VARIANTS[name].label} | {c["scenes"]} | '
                     + ' | '.join(f'{_sh(a)}; {_sh(b)}' for a, b in zip(c['pshare'], c['share'],
                                                                        strict=True))
                     + ' | ' + ', '.join(_sh(x) for x in c['sd_mean'])
                     + f' | {c["mi_chosen_mean"]:.3f} / {c["mi_chosen_median"]:.3f} | '
                     f'{c["mi_best_mean"]:.3f} / {c["mi_best_median"]:.3f} | '
                     f'{100 * c["chosen_is_best_info"]:.0f} % |')
    return '\n'.join(lines) + '\n'


def choice_share_comparison(ch: dict[str, dict[str, Any]]) -> stats.Paired | None:
    """C-MIRL: |share| of inquiry against |share| of pride in the P-weighted log-odds variance,
    paired over pairs (the claim 'inquiry matters more than pride' asks for 'higher'; the
    magnitude, as a share of either sign moves the choice)."""
    c = ch.get('cmirl')
    if not c or len(c['per_pair']) < 2:
        return None
    ids = sorted(c['per_pair'])
    return stats.paired([abs(c['per_pair'][i][0]) for i in ids],
                    [abs(c['per_pair'][i][1]) for i in ids], 'higher')


def fig_choice(ch: dict[str, dict[str, Any]], path: Path) -> None:
    """One panel per model: the share of each utility in the spread of the log-odds (log scale
    of |share|, hollow = negative), P-weighted and equal-weighted; and a panel of the chosen
    candidate's information beside the best available."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    names = [n for n in ch if n != 'mirl'] or list(ch)
    ncol = 4
    nrow = math.ceil((len(names) + 1) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.0 * ncol, 3.4 * nrow), squeeze=False)
    x = np.arange(len(SC_NAMES))
    for ax, name in zip(axes.flat, names, strict=False):
        c = ch[name]
        for off, key, col, lab in ((-0.2, 'pshare', 'tab:blue', 'P-weighted'),
                                   (0.2, 'share', 'tab:orange', 'equal weights')):
            s = np.asarray(c[key])
            h = np.where(np.abs(s) > 0, np.abs(s), np.nan)
            ax.bar(x + off, h, 0.38, color=[col if v >= 0 else 'none' for v in s],
                   edgecolor=col, label=lab)
        ax.set_yscale('log')
        ax.set_ylim(1e-6, 2)
        ax.set_xticks(x, ['functional', 'pride', 'inquiry', 'benef.'], fontsize=8)
        ax.set_title(f'{VARIANTS[name].label} ({c["scenes"]} scenes)', fontsize=9)
        ax.grid(axis='y', alpha=0.3)
        ax.set_ylabel('|share of Var(log-odds)|', fontsize=8)
    axes.flat[0].legend(fontsize=7, title='hollow = negative share', title_fontsize=7)
    ax = axes.flat[len(names)]
    ticks = [VARIANTS[n].label.replace(' Affordance', ' aff.') for n in ch]
    xi = np.arange(len(ch))
    ax.bar(xi - 0.2, [ch[n]['mi_chosen_mean'] for n in ch], 0.38, label='chosen candidate')
    ax.bar(xi + 0.2, [ch[n]['mi_best_mean'] for n in ch], 0.38, label='most informative')
    ax.set_xticks(xi, ticks, rotation=50, ha='right', fontsize=7)
    ax.set_ylabel('I(ζ_O; θ_THWF | e) mean [nats]', fontsize=8)
    ax.set_title('information about the other driver', fontsize=9)
    ax.legend(fontsize=7)
    for a in list(axes.flat)[len(names) + 1:]:
        a.axis('off')
    fig.tight_layout()
    from comm_planner.io.files import save_figure
    save_figure(fig, path, dpi=100)
    plt.close(fig)


# ---- the driver split ------------------------------------------------------------------------

def driver_pairs(folds: Sequence[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """kind -> model -> pair id -> held-out {fde3, h, n} (each pair is held out once)."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for f in folds:
        kind = f.get('kind') or 'discretionary'
        for name, m in f['models'].items():
            out.setdefault(kind, {}).setdefault(name, {}).update(m['pairs'])
    return out


def driver_table(run: dict[str, Any], folds: Sequence[dict[str, Any]],
                 pairs: Sequence[dict[str, Any]], shipped: dict[str, Any] | None) -> str:
    """Held-out FDE3 / H per model (driver split) beside the per-pair protocol on the same
    pairs, the comparisons over the held-out pairs, the shipped weights, and every fit."""
    dp = driver_pairs(folds)
    by_id = {p['pair_id']: p for p in _ok(pairs)}
    md: list[str] = []
    k = run.get('k')
    plan = run.get('plan', {})
    groups = plan.get('groups', {})
    members = {g: sorted(p for p, x in groups.items() if x == g) for g in set(groups.values())}
    md.append('Made by '
              f'`{shown_command(run.get("command", "comm-planner evaluate --split drivers"))}`. '
              f'{k} folds; groups of pairs that share no driver and no time window '
              '(calib/drivers.py): '
              + '; '.join(f'{g}: {", ".join(members[g])}' for g in sorted(members)) + '.')
    for kind, why in plan.get('left_out', {}).items():
        md.append(f'Left out: {kind} ({why}).')
    n_plan = sum(len(kp['folds']) for kp in plan.get('kinds', {}).values())
    if len(folds) < n_plan:
        md += ['', f'**Partial run: {len(folds)} of the {n_plan} folds have results**; the '
               'tables below rest on those alone (rerun the same evaluate command: it resumes).']
    md.append('')
    for kind, kp in plan.get('kinds', {}).items():
        md.append(f'Folds ({kind}, prior {kp["prior"]}): ' + '; '.join(
            f'fold {i}: {len(f["test"])} pairs, {f["scenes"]} scenes (groups '
            f'{", ".join(f["groups"])})' for i, f in enumerate(kp['folds'])) + '.')
    md += ['', '| kind | model | held-out pairs | held-out scenes | new drivers: FDE3 / H '
           '(all scenes of the held-out pairs) | per-pair protocol on the same pairs: test '
           'FDE3 / H | per-pair protocol: train FDE3 / H |', '|---|---|---|---|---|---|---|']
    for kind, models in dp.items():
        for name, pp in models.items():
            ids = sorted(pp)
            nd_f = np.mean([pp[i]['fde3'] for i in ids])
            nd_h = np.mean([pp[i]['h'] for i in ids])
            n_sc = sum(pp[i]['n'] for i in ids)
            own = [by_id[i]['models'].get(f'{name}@{by_id[i]["base_prior"]}') for i in ids
                   if i in by_id]
            own = [o for o in own if o is not None]
            cell = (f'{np.mean([o["test"]["fde3"] for o in own]):.3f} / '
                    f'{np.mean([o["test"]["h"] for o in own]):.3f} ({len(own)} pairs)'
                    if own else '–')
            cell_tr = (f'{np.mean([o["train"]["fde3"] for o in own]):.3f} / '
                       f'{np.mean([o["train"]["h"] for o in own]):.3f}' if own else '–')
            md.append(f'| {kind} | {VARIANTS[name].label} | {len(ids)} | {n_sc} | '
                      f'{nd_f:.3f} / {nd_h:.3f} | {cell} | {cell_tr} |')
    md += ['', 'Paired over the held-out pairs (new drivers); the last rows compare a model on '
           'new drivers with the same model fitted to the driver itself (per-pair protocol, '
           'its test scenes):', '', COMPARE_HEAD.rstrip('\n')]
    for kind, models in dp.items():
        for x, y in (('cmirl', 'mirl'), ('no_pride', 'cmirl'), ('no_inquiry', 'cmirl'),
                     ('no_listening', 'cmirl'), ('no_inquiry', 'no_pride')):
            if x not in models or y not in models:
                continue
            ids = sorted(set(models[x]) & set(models[y]))
            for met, mlabel, unit, _ in METRICS:
                r = stats.paired([models[x][i][met] for i in ids],
                                 [models[y][i][met] for i in ids])
                md.append(_row(f'{kind}: {VARIANTS[x].label} − {VARIANTS[y].label} (new drivers)',
                               mlabel, unit, r, None))
        for name in ('mirl', 'cmirl'):
            if name not in models:
                continue
            ids = [i for i in sorted(models[name]) if i in by_id
                   and f'{name}@{by_id[i]["base_prior"]}' in by_id[i]['models']]
            for met, mlabel, unit, _ in METRICS:
                if len(ids) < 2:
                    continue
                r = stats.paired([models[name][i][met] for i in ids],
                             [by_id[i]['models'][f'{name}@{by_id[i]["base_prior"]}']['test'][met]
                              for i in ids])
                md.append(_row(f'{kind}: {VARIANTS[name].label}, new drivers − own driver',
                               mlabel, unit, r, None))
    md.append('')
    if shipped:
        md += shipped_md(shipped, by_id, dp)
    else:
        md += ['The shipped weights have not been evaluated in this folder (no shipped.json).',
               '']
    md += ['', '**How every fold fit stopped** (L-BFGS-B to the optimality test of the per-pair '
           'protocol):', '', '| fold | test pairs | train scenes | model | stage | iterations | '
           'evaluations | ‖grad‖∞ | rel. change | stopped | converged |',
           '|---|---|---|---|---|---|---|---|---|---|---|']
    n_bad = 0
    for f in folds:
        for name, m in f['models'].items():
            for lg in m.get('log', []):
                conv = bool(lg.get('converged'))
                n_bad += not conv
                md.append(f'| {f.get("kind", "")} {f["fold"]} | {len(f["test_pairs"])} | '
                          f'{f["n_train"]} | {VARIANTS[name].label} | {lg["stage"]} | '
                          f'{lg["iterations"]} | {lg.get("evaluations", "–")} | '
                          f'{lg.get("grad_norm", math.nan):.1e} | '
                          f'{lg.get("rel_change", math.nan):.1e} | {lg["stopped"]} | '
                          f'{"yes" if conv else "**NO**"} |')
    md += ['', f'Fold fits that did not converge: **{n_bad}**.', '']
    return '\n'.join(md) + '\n'


def shipped_md(shipped: dict[str, Any], by_id: dict[str, Any],
               dp: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    """The shipped weights on the pairs they were not fitted on, beside C-MIRL of the driver
    split and C-MIRL fitted per pair (test scenes), on the same pairs."""
    rows = shipped['pairs']
    shipped = {**shipped, 'weights': shown_path(shipped['weights'])}
    if not rows:
        return [f'The shipped weights (`{shipped["weights"]}`) were fitted on every pair given '
                f'({", ".join(shipped["fitted_pairs"])}): no pair is left to test them on.', '']
    md = [f'**The shipped weights** (`{shipped["weights"]}`, {shipped["model"]}, fitted on '
          f'{", ".join(shipped["fitted_pairs"])}) as they are, on every scene of the pairs they '
          'were not fitted on:', '',
          '| pairs | kind | n pairs | scenes | shipped FDE3 / H | C-MIRL, driver split (same '
          'pairs) | C-MIRL per pair, test (same pairs) |', '|---|---|---|---|---|---|---|']
    for label, sel in (('all not fitted on', lambda r: True),
                       ('no driver / time window shared with a fitted pair',
                        lambda r: not r['shares_group_with_fitted'])):
        for kind in KINDS:
            ids = sorted(i for i, r in rows.items() if r['kind'] == kind and sel(r))
            if not ids:
                continue
            f = np.mean([rows[i]['fde3'] for i in ids])
            h = np.mean([rows[i]['h'] for i in ids])
            nsc = sum(rows[i]['n'] for i in ids)
            dc = dp.get(kind, {}).get('cmirl', {})
            di = [i for i in ids if i in dc]
            dcell = (f'{np.mean([dc[i]["fde3"] for i in di]):.3f} / '
                     f'{np.mean([dc[i]["h"] for i in di]):.3f} ({len(di)} pairs)' if di else '–')
            own = [by_id[i]['models'].get(f'cmirl@{by_id[i]["base_prior"]}') for i in ids
                   if i in by_id]
            own = [o for o in own if o]
            ocell = (f'{np.mean([o["test"]["fde3"] for o in own]):.3f} / '
                     f'{np.mean([o["test"]["h"] for o in own]):.3f} ({len(own)} pairs)'
                     if own else '–')
            md.append(f'| {label} | {kind} | {len(ids)} | {nsc} | {f:.3f} / {h:.3f} | {dcell} | '
                      f'{ocell} |')
    return md + ['']


__all__ = ['comparisons', 'comparisons_md', 'claims', 'claims_md', 'choice_by_model',
           'choice_md', 'fig_choice', 'driver_table', 'driver_pairs', 'verdict_counts',
           'choice_share_comparison']
