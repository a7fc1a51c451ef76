"""Does the model make the human's tactical decision along the human's own states (open loop)?

    .venv/bin/python scripts/open_loop_tactics.py BAGS --weights 'OWN/cmirl/{pair}.yaml' \
        [--choice hazard|candidate|manoeuvre] [--tol 3.0] [--out FILE.json]

The closed loop (`comm-planner simulate`) asks whether the planner, driving from the first frame
of a pair, changes lanes when the human did. This asks the same of the model where it was
calibrated: every scene of the pair (train and test), planned from the logged states with the
safety gate, the object's and leaders' logged futures in the scene. Per pair:

* t_h, the human's decision: the first scene from which the human's own (matched) ego candidate
  is a lane change in every scene up to the human's crossing; the scene times are counted from
  the closed-loop episode's first frame, as the closed loop's crossing times are;
* t_m, the model's decision: the first scene at which it executes a lane change (the gated
  choice under `--choice`, by default config/core.yaml's, as plan-scene: with 'manoeuvre',
  P(change) over the safe candidates >= 1/2; with 'hazard', each scene is a fresh drive, so the
  game's P(change) >= 1/2);
* agreement: t_m within `--tol` seconds of t_h.

A pair whose scenes begin after the human had decided (t_h at its first scene) is counted apart:
there the model only has to agree that a change under way goes on. The lane change into the
human's gap is not checked here (open loop, the ego is where the human was).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from comm_planner.closed_loop.inputs import load_episode_input  # noqa: E402
from comm_planner.core.names import CHOICE_RULES  # noqa: E402
from comm_planner.core.plan import plan_prepared, prepare_scene  # noqa: E402
from comm_planner.io.bagio import find_pair_bags  # noqa: E402
from comm_planner.io.model import load_core_config, load_model  # noqa: E402
from comm_planner.io.scenes import load_pair  # noqa: E402


def pair_tactics(bag: Path, weights: Path, choice: str, tol_s: float) -> dict:
    """The open-loop decisions of one pair (see the module docstring)."""
    pair = load_pair(bag)
    inp = load_episode_input(bag)
    m = load_model(weights, load_core_config(None))
    t, change, p_change, human = [], [], [], []
    for i in range(pair.n_scenes):
        scene = pair.scene(i)
        prep = prepare_scene(scene, m.core, m.scales)
        plan = plan_prepared(prep, m.weights, m.core.game, safety=m.core.safety, choice=choice)
        lat = plan.lateral_target
        q = plan.gate.probs if plan.gate is not None else plan.probs
        t.append(scene.t0_s - inp.t0_s)
        change.append(bool(lat[plan.chosen] > 0))
        p_change.append(float(q[lat > 0].sum()))
        human.append(bool(lat[prep.features.human_ego] > 0))
    t_s = np.asarray(t)
    human_a = np.asarray(human)
    up_to_cross = t_s <= inp.human_cross_t_s if inp.human_cross_t_s is not None else \
        np.ones_like(human_a)
    keeping = np.flatnonzero(~human_a & up_to_cross)
    first = 0 if len(keeping) == 0 else int(keeping[-1]) + 1
    t_h = float(t_s[min(first, len(t_s) - 1)])
    moves = np.flatnonzero(change)
    t_m = float(t_s[moves[0]]) if len(moves) else None
    return {'pair': pair.pair_id, 'scenes': len(t_s), 't_first_s': float(t_s[0]),
            't_last_s': float(t_s[-1]), 'human_cross_t_s': inp.human_cross_t_s,
            't_human_s': t_h, 't_model_s': t_m,
            'decided_before_window': first == 0,
            'p_change_at_human': float(p_change[min(first, len(t_s) - 1)]),
            'agrees': t_m is not None and abs(t_m - t_h) <= tol_s}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('bags', type=Path, help='a folder of pair bags, or one pair folder')
    ap.add_argument('--weights', required=True,
                    help="weights file; '{pair}' is replaced by each pair's id")
    ap.add_argument('--choice', default=load_core_config(None).planner.choice,
                    choices=CHOICE_RULES, help='the choice rule (default: config/core.yaml)')
    ap.add_argument('--tol', type=float, default=3.0, help='agreement tolerance [s]')
    ap.add_argument('--out', type=Path, default=None, help='JSON of every pair (optional)')
    args = ap.parse_args(argv)
    import torch
    torch.set_num_threads(1)

    rows = []
    for bag in find_pair_bags(args.bags):
        w = Path(args.weights.replace('{pair}', bag.name))
        if not w.is_file():
            print(f'{bag.name}: no weights file {w}; skipped', file=sys.stderr)
            continue
        r = pair_tactics(bag, w, args.choice, args.tol)
        rows.append(r)
        tm = '-' if r['t_model_s'] is None else f"{r['t_model_s']:.1f}"
        print(f"{r['pair']}  human {r['t_human_s']:5.1f} s  model {tm:>5} s  "
              f"P(change) at the human's {r['p_change_at_human']:.2f}  "
              f"{'agrees' if r['agrees'] else 'differs'}"
              f"{'  (decided before the window)' if r['decided_before_window'] else ''}")
    if not rows:
        print('no pair with a weights file', file=sys.stderr)
        return 1
    inside = [r for r in rows if not r['decided_before_window']]
    print(f"agreement: {sum(r['agrees'] for r in rows)} of {len(rows)} pairs; of the "
          f"{len(inside)} whose window begins before the human's decision: "
          f"{sum(r['agrees'] for r in inside)}")
    if args.out is not None:
        args.out.write_text(json.dumps({'choice': args.choice, 'tol_s': args.tol,
                                        'weights': args.weights, 'pairs': rows}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
