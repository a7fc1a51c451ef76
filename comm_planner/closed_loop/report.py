"""Closed-loop results: aggregates with confidence intervals, Markdown tables, figures.

Intervals: 95 % percentile cluster bootstrap (2000 resamples, seed 0; comm_planner/bootstrap.py,
the project's one bootstrap, two levels): pairs are resampled with replacement, and within each
drawn pair its episodes; the statistic is the mean over the resampled episodes. Differences
between variants are paired: per (pair, object, seed) the difference of the two variants'
values, bootstrapped the same way. Flagged episodes (ego off
the road, non-finite state) are counted and left out of every mean.
"""
from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from comm_planner.bootstrap import cluster_interval
from comm_planner.io.files import save_figure

# (metric, label, how): 'rate' of a boolean, 'mean' of a number (None = not defined: skipped)
METRICS = (
    ('collision', 'collision rate', 'rate'),
    ('lane_change_completed', 'completion rate', 'rate'),
    ('lane_change_t_s', 'time to complete [s]', 'mean'),
    ('min_thw_s', 'min THW [s]', 'mean'),
    ('min_ttc_s', 'min TTC [s]', 'mean'),
    ('progress_m', 'progress [m]', 'mean'),
    ('rms_jerk_mps3', 'RMS jerk [m/s³]', 'mean'),
    ('max_abs_lat_accel_mps2', 'max |a_y| [m/s²]', 'mean'),
    ('obj_hard_brake', 'object hard braking rate', 'rate'),
    ('obj_min_accel_mps2', 'object min a_x [m/s²]', 'mean'),
)
LEVEL1_METRICS = (
    ('p_true_final', 'P(true bin) at the end', 'mean'),
    ('p_true_mean', 'P(true bin), mean over time', 'mean'),
    ('identified', 'identified rate', 'rate'),
    ('identified_t_s', 'time to identify [s]', 'mean'),
    ('kl_truth_final_nats', 'KL(truth ‖ posterior) at the end [nats]', 'mean'),
    ('info_cumulative_nats', 'cumulative information [nats]', 'mean'),
)
TACTICS_METRICS = (
    ('tactical_agreement', "the human's tactics (lane change, gap, ±3 s)", 'rate'),
    ('safe_agreement', "the human's tactics without a collision", 'rate'),
    ('crossed', 'lane change made (crossing)', 'rate'),
    ('same_gap', "into the human's gap", 'rate'),
    ('abs_cross_dt_s', "|crossing − human's| [s]", 'mean'),
    ('fallback_used', 'episodes with a gate fallback', 'rate'),
    ('gated_share', 'steps the gate changed the choice', 'rate'),
)
WORLD_METRICS = (   # the SUMO world's own measures (closed_loop/sumo_world.py); none in pure
    ('world_collision_ego', 'ego collision reported by SUMO', 'rate'),
    ('ssm_min_ttc_s', 'SSM min TTC [s]', 'mean'),
    ('ssm_max_drac_mps2', 'SSM max DRAC [m/s²]', 'mean'),
    ('ssm_min_pet_s', 'SSM min PET [s]', 'mean'),
)
N_BOOT = 2000


def value(rec: dict[str, Any], metric: str) -> float | None:
    m = rec['metrics']
    if metric in {w for w, _, _ in WORLD_METRICS} and \
            (rec.get('world') or {}).get('name', 'pure') == 'pure':
        return None
    if metric == 'identified':
        return float(m.get('identified_t_s') is not None) if 'true_bin' in m else None
    if metric == 'crossed':
        return None if m.get('human_cross_t_s', None) is None and 'cross_t_s' not in m \
            else float(m.get('cross_t_s') is not None)
    if metric == 'safe_agreement':   # an agreement that ends in a collision is no success
        return None if 'tactical_agreement' not in m else \
            float(bool(m['tactical_agreement']) and not m['collision'])
    if metric == 'abs_cross_dt_s':
        return None if m.get('cross_dt_s') is None else abs(float(m['cross_dt_s']))
    if metric == 'fallback_used':
        return None if 'fallback_steps' not in m else float(m['fallback_steps'] > 0)
    if metric == 'gated_share':
        return None if 'gated_steps' not in m or not m['steps'] else \
            m['gated_steps'] / m['steps']
    v = m.get(metric)
    if v is None:
        return None
    return float(v)


def _groups(recs: Sequence[dict[str, Any]], metric: str) -> list[np.ndarray]:
    by: dict[str, list[float]] = defaultdict(list)
    for r in recs:
        v = value(r, metric)
        if v is not None and not r['flags']:
            by[r['pair_id']].append(v)
    return [np.array(v) for _, v in sorted(by.items())]


def aggregate(recs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """{(variant, object): {metric: {mean, lo, hi, n}}} as nested dicts."""
    cells: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in recs:
        cells[(r['variant'], r['object'])].append(r)
    out: dict[str, Any] = {}
    for (var, obj), rs in sorted(cells.items()):
        d: dict[str, Any] = {'episodes': len(rs), 'flagged': sum(bool(r['flags']) for r in rs),
                             'pairs': len({r['pair_id'] for r in rs})}
        for metric, _, _ in METRICS + TACTICS_METRICS + LEVEL1_METRICS + WORLD_METRICS:
            g = _groups(rs, metric)
            n = int(sum(len(x) for x in g))
            if n:
                mean, lo, hi = cluster_interval(g, N_BOOT)
                d[metric] = {'mean': mean, 'lo': lo, 'hi': hi, 'n': n}
        out.setdefault(var, {})[obj] = d
    return out


def paired_diff(recs: Sequence[dict[str, Any]], a: str, b: str, metric: str
                ) -> dict[str, Any] | None:
    """Mean of value(a) - value(b) over matched (pair, object, seed) episodes, with CI."""
    idx: dict[tuple[str, str, int], dict[str, float]] = defaultdict(dict)
    for r in recs:
        v = value(r, metric)
        if v is None or r['flags']:
            continue
        idx[(r['pair_id'], r['object'], r['job']['seed'])][r['variant']] = v
    by: dict[str, list[float]] = defaultdict(list)
    for (pair, _, _), d in idx.items():
        if a in d and b in d:
            by[pair].append(d[a] - d[b])
    g = [np.array(v) for _, v in sorted(by.items())]
    n = int(sum(len(x) for x in g))
    if not n:
        return None
    mean, lo, hi = cluster_interval(g, N_BOOT)
    return {'mean': mean, 'lo': lo, 'hi': hi, 'n': n}


def _fmt(d: dict[str, Any] | None, how: str) -> str:
    if not d:
        return '–'
    scale = 100.0 if how == 'rate' else 1.0
    unit = ' %' if how == 'rate' else ''
    m = d['mean'] * scale
    if math.isnan(d['lo']):
        return f'{m:.2f}{unit} (n={d["n"]})'
    return f'{m:.2f} [{d["lo"] * scale:.2f}, {d["hi"] * scale:.2f}]{unit}'


def markdown(agg: dict[str, Any], recs: Sequence[dict[str, Any]], title: str,
             diffs: Sequence[tuple[str, str]] = ()) -> str:
    """Tables: one row per (variant, object), one column per metric; level-1 table; diffs."""
    lines = [f'# {title}', '']
    objs = sorted({o for v in agg.values() for o in v})
    variants = list(agg)
    lines += ['Means over episodes with 95 % cluster-bootstrap intervals over pairs and '
              'episodes (core of comm_planner/closed_loop/report.py); rates in %. '
              f'{len(recs)} episodes, {len({r["pair_id"] for r in recs})} pairs.', '']
    for group, metrics in (('Driving', METRICS),
                           ("Tactics: the human's decision, and the safety gate", TACTICS_METRICS),
                           ('Identification of θ_THWF (level1)', LEVEL1_METRICS),
                           ('SUMO world: its collision check and SSM (TTC, DRAC, PET of the '
                            "ego's conflicts)", WORLD_METRICS)):
        rows = [(var, o) for o in objs for var in variants if o in agg[var]
                and any(m in agg[var][o] for m, _, _ in metrics)]
        if not rows:
            continue
        lines += [f'## {group}', '', '| variant | object | episodes (flagged) | ' +
                  ' | '.join(lab for _, lab, _ in metrics) + ' |',
                  '|' + '---|' * (3 + len(metrics))]
        for var, o in rows:
            d = agg[var][o]
            lines.append(f'| {var} | {o} | {d["episodes"]} ({d["flagged"]}) | ' + ' | '.join(
                _fmt(d.get(m), how) for m, _, how in metrics) + ' |')
        lines.append('')
    if diffs:
        lines += ['## Paired differences (same pair, object and seed)', '',
                  '| difference | object | ' + ' | '.join(
                      lab for _, lab, _ in METRICS + TACTICS_METRICS + LEVEL1_METRICS) + ' |',
                  '|' + '---|' * (2 + len(METRICS) + len(TACTICS_METRICS)
                                  + len(LEVEL1_METRICS))]
        for a, b in diffs:
            for o in objs:
                sub = [r for r in recs if r['object'] == o]
                cells = [_fmt(paired_diff(sub, a, b, m), how)
                         for m, _, how in METRICS + TACTICS_METRICS + LEVEL1_METRICS]
                if any(c != '–' for c in cells):
                    lines.append(f'| {a} − {b} | {o} | ' + ' | '.join(cells) + ' |')
        lines.append('')
    hits = [r for r in recs if r['metrics'].get('collision')
            or r['metrics'].get('world_collision_ego')]
    if hits:
        lines += ['## Every collision, with its cause', '']
        lines += [f'- {r["variant"]} {r["object"]} {r["pair_id"]} seed {r["job"]["seed"]}: '
                  f'{r["stop_reason"]}; '
                  f'{r["metrics"].get("collision_cause") or "cause not recorded"}'
                  for r in hits]
        lines.append('')
    flagged = [r for r in recs if r['flags']]
    if flagged:
        lines += ['## Flagged episodes (left out of the means)', '']
        lines += [f'- {r["variant"]} {r["object"]} {r["pair_id"]} seed {r["job"]["seed"]}: '
                  f'{r["stop_reason"]}' for r in flagged]
        lines.append('')
    return '\n'.join(lines)


# outcome of one episode for the outcome matrix: (code, label, colour), most severe first
OUTCOMES = (
    (0, 'collision', '#d62728'),
    (1, "the human's tactics (lane change, gap, ±3 s)", '#2ca02c'),
    (2, 'lane change, other gap or time', '#ffbf00'),
    (3, 'no lane change', '#c7c7c7'),
    (4, 'no human crossing to compare / flagged', '#ffffff'),
)
FOREST = (   # (metric, label, how) of the summary figure, one panel each
    ('collision', 'collision rate [%]', 'rate'),
    ('tactical_agreement', "the human's tactics [%]", 'rate'),
    ('crossed', 'lane change made [%]', 'rate'),
    ('min_thw_s', 'min THW [s]', 'mean'),
)


def outcome(rec: dict[str, Any]) -> int:
    """Code of OUTCOMES for one episode."""
    m = rec['metrics']
    if rec['flags']:
        return 4
    if m.get('collision'):
        return 0
    if m.get('tactical_agreement'):
        return 1
    if m.get('cross_t_s') is not None:
        return 2
    return 3 if m.get('human_cross_t_s') is not None else 4


def _plt() -> Any:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def summary_figure(agg: dict[str, Any], path: Path) -> Path:
    """Rates and means with their intervals: one panel per metric (FOREST), one row per
    (variant, object)."""
    plt = _plt()
    rows = [(v, o) for v in agg for o in agg[v]]
    fig, axes = plt.subplots(1, len(FOREST), figsize=(3.6 * len(FOREST), 0.9 + 0.32 * len(rows)),
                             sharey=True, squeeze=False)
    y = np.arange(len(rows))[::-1]
    for ax, (metric, label, how) in zip(axes[0], FOREST):
        scale = 100.0 if how == 'rate' else 1.0
        for yi, (v, o) in zip(y, rows):
            d = agg[v][o].get(metric)
            if not d:
                continue
            m, lo, hi = (d['mean'] * scale, d['lo'] * scale, d['hi'] * scale)
            ax.plot([lo, hi], [yi, yi], '-', color='0.4', lw=1.5)
            ax.plot([m], [yi], 'o', color='C3' if 'nogate' in v else 'C0', ms=5)
        ax.set(xlabel=label)
        ax.grid(axis='x', alpha=0.3)
    axes[0][0].set_yticks(y, [f'{v} / {o}' for v, o in rows], fontsize=8)
    fig.suptitle('means with 95 % cluster-bootstrap intervals over pairs (red: gate off)',
                 fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)
    return path


def outcome_figure(recs: Sequence[dict[str, Any]], path: Path) -> Path:
    """Every episode's outcome: one column per (variant, object), one row per pair (the lowest
    seed), coloured by OUTCOMES."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch
    plt = _plt()
    cols = sorted({(r['variant'], r['object']) for r in recs},
                  key=lambda c: (c[1], c[0].endswith('_nogate'), c[0]))
    pairs = sorted({r['pair_id'] for r in recs})
    grid = np.full((len(pairs), len(cols)), 4)
    s0: dict[str, int] = {}
    for r in recs:
        s0[r['pair_id']] = min(s0.get(r['pair_id'], r['job']['seed']), r['job']['seed'])
    for r in recs:
        if r['job']['seed'] == s0[r['pair_id']]:
            grid[pairs.index(r['pair_id']), cols.index((r['variant'], r['object']))] = outcome(r)
    cmap = ListedColormap([c for _, _, c in OUTCOMES])
    fig, ax = plt.subplots(figsize=(5.8 + 0.55 * len(cols), 1.8 + 0.17 * len(pairs)))
    ax.imshow(grid, cmap=cmap, vmin=-0.5, vmax=len(OUTCOMES) - 0.5, aspect='auto',
              interpolation='nearest')
    ax.set_xticks(range(len(cols)), [f'{v}\n{o}' for v, o in cols], rotation=90, fontsize=7)
    ax.set_yticks(range(len(pairs)), pairs, fontsize=6)
    ax.set_xticks(np.arange(len(cols) + 1) - 0.5, minor=True)
    ax.set_yticks(np.arange(len(pairs) + 1) - 0.5, minor=True)
    ax.grid(which='minor', color='w', lw=0.6)
    ax.tick_params(which='minor', length=0)
    ax.legend(handles=[Patch(facecolor=c, edgecolor='0.5', label=lab) for _, lab, c in OUTCOMES],
              loc='upper left', bbox_to_anchor=(1.02, 1.0), fontsize=7, frameon=False)
    ax.set_title('outcome of every episode', fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)
    return path


def figures(recs: Sequence[dict[str, Any]], out_dir: Path, max_pairs: int = 3) -> list[Path]:
    """Per pair (first `max_pairs`): one panel per variant with the ego's path (solid) and the
    object's (dotted) for each object model, the lowest seed; titled with the outcome."""
    plt = _plt()
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    variants = sorted({r['variant'] for r in recs}, key=lambda v: (v.endswith('_nogate'), v))
    objects = sorted({r['object'] for r in recs})
    for pair in sorted({r['pair_id'] for r in recs})[:max_pairs]:
        rs = [r for r in recs if r['pair_id'] == pair]
        s0 = min(r['job']['seed'] for r in rs)
        ncol = min(4, len(variants))
        nrow = -(-len(variants) // ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 2.6 * nrow), squeeze=False,
                                 sharex=True, sharey=True)
        for ax, var in zip(axes.flat, variants):
            words = []
            for r in rs:
                if r['variant'] != var or r['job']['seed'] != s0:
                    continue
                c = f'C{objects.index(r["object"]) % 10}'
                e, o = np.array(r['trace']['ego']), np.array(r['trace']['obj'])
                ax.plot(e[:, 0], e[:, 1], '-', color=c, label=f'ego ({r["object"]} object)')
                ax.plot(o[:, 0], o[:, 1], ':', color=c)
                words.append(f'{r["object"]}: {OUTCOMES[outcome(r)][1].split(" (")[0]}')
            ax.set_title(f'{var}\n' + '; '.join(words), fontsize=7)
            ax.legend(fontsize=6)
        for ax in axes.flat[len(variants):]:
            ax.set_visible(False)
        axes[0][0].invert_yaxis()
        for ax in axes[-1]:
            ax.set_xlabel('x [m]')
        for ax in axes[:, 0]:
            ax.set_ylabel('y [m] (+right)')
        fig.suptitle(f'{pair}: ego (solid) and object (dotted), one panel per variant',
                     fontsize=9)
        fig.tight_layout()
        png = out_dir / f'closed_loop_{pair}.png'
        save_figure(fig, png, dpi=90)
        plt.close(fig)
        written.append(png)
    return written


def write_report(recs: Sequence[dict[str, Any]], out: Path, title: str,
                 diffs: Sequence[tuple[str, str]] = (), max_fig_pairs: int = 3
                 ) -> dict[str, Any]:
    from comm_planner.io.files import atomic_write_text
    agg = aggregate(recs)
    atomic_write_text(out / 'summary.json', json.dumps(agg, indent=1, allow_nan=True))
    md = markdown(agg, recs, title, diffs)
    (out / 'figures').mkdir(parents=True, exist_ok=True)
    figs = [summary_figure(agg, out / 'figures' / 'summary.png'),
            outcome_figure(recs, out / 'figures' / 'outcomes.png')]
    figs += figures(recs, out / 'figures', max_fig_pairs) if max_fig_pairs > 0 else []
    md += '\n## Figures\n\n' + '\n'.join(
        f'![{p.stem}](figures/{p.name})' for p in figs) + '\n'
    atomic_write_text(out / 'README.md', md)
    return agg
