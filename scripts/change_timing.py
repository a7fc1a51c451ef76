"""Does the model know *when* the human changes lanes? P(change) along the human's own states.

    .venv/bin/python scripts/change_timing.py BAGS --weights 'W/{pair}.yaml' [--pairs ...] \\
        [--bins -12 -9 -6 -3 0 3] [--change-min F] [--json FILE]

For every scene of every pair (open loop: the human's logged states, leaders as logged), the
game's P(change) (core.plan.change_probability: the probability of the candidates with a lateral
fraction > 0, ungated) beside the label (the human's matched candidate is a lane change), by the
scene's start time relative to the human's crossing (t0 - t_cross; the crossing as the closed
loop defines it, core.sim.crossing). Printed per bin: scenes, the label's frequency, the mean
P(change), and over all scenes the AUC of P(change) for the label (0.5: it cannot tell change
from keep). Then, per pair, when the hazard choice rule (core.plan.TacticalState, the shipped
rule) would decide along the human's own states, against the human's crossing.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from comm_planner.closed_loop.inputs import load_episode_input  # noqa: E402
from comm_planner.core.game import play  # noqa: E402
from comm_planner.core.plan import TacticalState, change_probability, prepare_scene  # noqa: E402
from comm_planner.io.bagio import find_pair_bags, load_record  # noqa: E402
from comm_planner.io.model import load_core_config, load_model  # noqa: E402
from comm_planner.io.scenes import load_pair  # noqa: E402


def auc(score: np.ndarray, label: np.ndarray) -> float:
    """P(score of a positive > score of a negative), ties 1/2 (the Mann-Whitney statistic)."""
    pos, neg = score[label], score[~label]
    if not len(pos) or not len(neg):
        return float('nan')
    gt = (pos[:, None] > neg[None, :]).mean()
    eq = (pos[:, None] == neg[None, :]).mean()
    return float(gt + 0.5 * eq)


def pair_rows(bag: Path, weights: str, change_min: float = 0.0) -> tuple[list[dict], dict]:
    pair = load_pair(bag)
    inp = load_episode_input(bag)
    m = load_model(weights.replace('{pair}', pair.pair_id), load_core_config(None))
    t_cross = None if inp.human_cross_t_s is None else inp.t0_s + inp.human_cross_t_s
    rows = []
    tac = TacticalState.for_config(m.core)
    decided_t = None
    for i in range(pair.n_scenes):
        scene = pair.scene(i)
        prep = prepare_scene(scene, m.core, m.scales)
        with torch.inference_mode():
            r = play(prep.tensors, m.weights, m.core.game)
        probs = torch.exp(r.log_p_ego).numpy()
        lat = np.asarray(prep.features.ego.lateral_target)
        # a candidate 'changes' when its lateral fraction exceeds change_min (0: any move)
        lat_c = np.where(lat > change_min, lat, 0.0)
        p = change_probability(probs, lat_c)
        tac.update(pair.pair_id, scene.t0_s, probs, lat_c)
        if tac.decided and decided_t is None:
            decided_t = scene.t0_s
        he = prep.features.human_ego
        rows.append({'pair': pair.pair_id, 't_rel_s': None if t_cross is None
                     else scene.t0_s - t_cross, 'p_change': p,
                     'label_change': bool(he is not None and lat_c[he] > 0)})
    first = pair.scene(0).t0_s
    return rows, {'pair': pair.pair_id, 'first_scene_rel_s': None if t_cross is None
                  else first - t_cross,
                  'hazard_decides_rel_s': None if decided_t is None or t_cross is None
                  else decided_t - t_cross}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('bags', type=Path)
    ap.add_argument('--weights', required=True)
    ap.add_argument('--pairs', nargs='+', default=None)
    ap.add_argument('--bins', nargs='+', type=float, default=[-12, -9, -6, -3, 0, 3])
    ap.add_argument('--json', type=Path, default=None)
    ap.add_argument('--change-min', type=float, default=0.0,
                    help='a candidate changes lanes when its lateral fraction is above this '
                         '(default 0: any lateral move, as core.plan.change_probability)')
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    bags = [b for b in find_pair_bags(args.bags)
            if args.pairs is None or load_record(b).pair_id in args.pairs]
    rows, decisions = [], []
    for b in bags:
        r, d = pair_rows(b, args.weights, args.change_min)
        rows += r
        decisions.append(d)
    t = np.array([np.nan if r['t_rel_s'] is None else r['t_rel_s'] for r in rows])
    p = np.array([r['p_change'] for r in rows])
    y = np.array([r['label_change'] for r in rows])
    edges = [-np.inf, *args.bins, np.inf]
    print('| t0 − t_cross [s] | scenes | label: change | mean P(change) |\n|---|---|---|---|')
    for lo, hi in zip(edges[:-1], edges[1:]):
        k = (t >= lo) & (t < hi)
        if k.any():
            print(f'| [{lo:g}, {hi:g}) | {int(k.sum())} | {y[k].mean():.2f} | '
                  f'{p[k].mean():.2f} |')
    print(f'\nAUC of P(change) for the label over {len(rows)} scenes: {auc(p, y):.3f}')
    ok = [d for d in decisions if d['hazard_decides_rel_s'] is not None]
    if ok:
        dt = np.array([d['hazard_decides_rel_s'] for d in ok])
        print(f"hazard rule along the human's states: decides {np.median(dt):+.1f} s from the "
              f"human's crossing (median over {len(ok)} pairs; within 3 s in "
              f'{int((np.abs(dt) <= 3).sum())}); at the first scene in '
              f'{sum(1 for d in ok if d["hazard_decides_rel_s"] == d["first_scene_rel_s"])}')
    if args.json:
        args.json.write_text(json.dumps({'scenes': rows, 'pairs': decisions}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
