"""What each pair's drive does before and after a change of weights: the human's tactics, pair by
pair, with a figure.

    .venv/bin/python scripts/tactics_shift.py RESULTS --before base --after ft \\
        [--object log] [--out FIG.png] [--json FILE]

RESULTS is a `comm-planner simulate` folder holding both variants. Each episode gets one
outcome (the first that applies):

* collision: the episode ended in a collision;
* agree: the human's tactical decision (the lane change into the human's gap within 3 s of the
  human's crossing: core.sim.TACTICAL_WINDOW_S);
* other_gap: the ego crossed, into the other gap;
* early / late: crossed into the human's gap more than 3 s before / after the human;
* hover: never crossed, but moved at least a quarter lane towards the target lane;
* never: never crossed and stayed within a quarter lane of its start.

Printed: the outcome of every pair before -> after, the transition counts, and the crossing
times against the human's. The figure: per pair, the ego's lateral progress over time (0 = the
origin lane's centre, 1 = the target lane's) before and after, the human's own (dashed), and the
human's crossing +- 3 s (shaded).
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from comm_planner.closed_loop.inputs import load_episode_input  # noqa: E402
from comm_planner.core.sim import TACTICAL_WINDOW_S  # noqa: E402

OUTCOMES = ('agree', 'early', 'late', 'other_gap', 'hover', 'never', 'collision')


def outcome(rec: dict, progress: np.ndarray) -> str:
    """The episode's outcome (module docstring); progress: the ego's lateral progress (T,)."""
    m = rec['metrics']
    if m['collision']:
        return 'collision'
    if m['tactical_agreement']:
        return 'agree'
    if m['cross_t_s'] is not None:
        if m['cross_gap'] != m['human_gap']:
            return 'other_gap'
        if m['cross_dt_s'] is not None and m['cross_dt_s'] < -TACTICAL_WINDOW_S:
            return 'early'
        return 'late'
    return 'hover' if float(np.nanmax(progress)) >= 0.25 else 'never'


def lateral_progress(rec: dict, road) -> np.ndarray:
    y = np.array([e[1] for e in rec['trace']['ego']], dtype=float)
    return (y - road.origin_center_y_m) / (road.target_center_y_m - road.origin_center_y_m)


def load(results: Path, variant: str, obj: str) -> dict[str, dict]:
    folder = results / 'episodes' / variant / obj
    if not folder.is_dir():
        raise SystemExit(f'{folder}: no episodes of variant {variant!r}, object {obj!r}.')
    return {p.stem.rsplit('-s', 1)[0]: json.loads(p.read_text())
            for p in sorted(folder.glob('*-s0.json'))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('results', type=Path)
    ap.add_argument('--before', required=True)
    ap.add_argument('--after', required=True)
    ap.add_argument('--object', default='log')
    ap.add_argument('--out', type=Path, default=None, help='figure (PNG)')
    ap.add_argument('--json', type=Path, default=None, help='per-pair outcomes (JSON)')
    args = ap.parse_args(argv)
    a, b = load(args.results, args.before, args.object), load(args.results, args.after,
                                                               args.object)
    pairs = sorted(set(a) & set(b))
    if not pairs:
        raise SystemExit('no pair has episodes of both variants.')
    rows = []
    for pid in pairs:
        inp = load_episode_input(a[pid]['job']['bag'])
        road = inp.road
        pa, pb = lateral_progress(a[pid], road), lateral_progress(b[pid], road)
        n = len(pa)
        ok = np.asarray(inp.ego_log_valid[:n], dtype=bool)
        ph = np.where(ok, (np.asarray(inp.ego_log)[:n, 1] - road.origin_center_y_m)
                      / (road.target_center_y_m - road.origin_center_y_m), np.nan)
        rows.append({'pair': pid, 'before': outcome(a[pid], pa), 'after': outcome(b[pid], pb),
                     'human_cross_t_s': a[pid]['metrics']['human_cross_t_s'],
                     'cross_before_s': a[pid]['metrics']['cross_t_s'],
                     'cross_after_s': b[pid]['metrics']['cross_t_s'],
                     'progress_before': pa.tolist(), 'progress_after': pb.tolist(),
                     'progress_human': [None if not np.isfinite(v) else float(v) for v in ph]})
    print(f'| pair | {args.before} | {args.after} | human crossing [s] | crossing before / '
          'after [s] |')
    print('|---|---|---|---|---|')
    for r in rows:
        def t(v):
            return '–' if v is None else f'{v:.1f}'
        print(f'| {r["pair"]} | {r["before"]} | {r["after"]} | {t(r["human_cross_t_s"])} | '
              f'{t(r["cross_before_s"])} / {t(r["cross_after_s"])} |')
    before, after = Counter(r['before'] for r in rows), Counter(r['after'] for r in rows)
    print(f'\n| outcome | {args.before} | {args.after} |\n|---|---|---|')
    for o in OUTCOMES:
        print(f'| {o} | {before[o]} | {after[o]} |')
    trans = Counter((r['before'], r['after']) for r in rows if r['before'] != r['after'])
    print('\ntransitions: ' + ', '.join(f'{x} -> {y}: {n}' for (x, y), n in
                                        sorted(trans.items(), key=lambda kv: -kv[1])))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    if args.out:
        figure(rows, args.before, args.after, args.out)
        print(f'figure: {args.out}')
    return 0


def figure(rows: list[dict], before: str, after: str, out: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    n = len(rows)
    cols = 6
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(2.6 * cols,
                                                                   1.9 * ((n + cols - 1) // cols)),
                             sharex=True, sharey=True, squeeze=False)
    for ax, r in zip(axes.ravel(), rows):
        t = np.arange(len(r['progress_before'])) * 0.1
        ax.plot(t, r['progress_before'], color='tab:gray', lw=1.2, label=before)
        t2 = np.arange(len(r['progress_after'])) * 0.1
        ax.plot(t2, r['progress_after'], color='tab:blue', lw=1.4, label=after)
        th = np.arange(len(r['progress_human'])) * 0.1
        ax.plot(th, [np.nan if v is None else v for v in r['progress_human']],
                color='tab:green', lw=1, ls='--', label='human')
        if r['human_cross_t_s'] is not None:
            h = r['human_cross_t_s']
            ax.axvspan(h - TACTICAL_WINDOW_S, h + TACTICAL_WINDOW_S, color='tab:green',
                       alpha=0.12)
            ax.axvline(h, color='tab:green', lw=1)
        ax.axhline(0.5, color='k', lw=0.5, ls=':')
        ax.set_title(f'{r["pair"]}: {r["before"]} → {r["after"]}', fontsize=8)
        ax.set_ylim(-0.2, 1.2)
    for ax in axes.ravel()[n:]:
        ax.axis('off')
    axes[0, 0].legend(fontsize=7, loc='upper left')
    fig.supxlabel('t [s]; green: the human crossing ± 3 s')
    fig.supylabel('lateral progress (0 origin lane, 1 target lane)')
    fig.tight_layout()
    fig.savefig(out, dpi=90)


if __name__ == '__main__':
    sys.exit(main())
