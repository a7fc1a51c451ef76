"""Which safety-gate rule removed the game's choice in the episodes whose tactical agreement the
gate cost: replays, for every pair where the ungated variant made the human's decision and the
gated one did not, the gated episode and counts the rules the game's own choice failed at each
step where the gate changed it (docs/results/closed_loop.md).

Usage: python scripts/gate_binding.py RESULTS BAGS WEIGHTS_TEMPLATE
           [--gated own --ungated own_nogate]
  RESULTS: a `comm-planner simulate` folder holding both variants (object log);
  WEIGHTS_TEMPLATE: the gated variant's weights, '{pair}' = the pair id.
"""
from __future__ import annotations

import argparse
import collections
import glob
import json

import numpy as np
import torch

from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
from comm_planner.core.safety import GATE_RULES
from comm_planner.core.sim import Episode, SimConfig


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('results')
    ap.add_argument('bags')
    ap.add_argument('weights')
    ap.add_argument('--gated', default='own')
    ap.add_argument('--ungated', default='own_nogate')
    ap.add_argument('--duration', type=float, default=15.0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    agree = {}
    for f in glob.glob(f'{args.results}/episodes/*/log/*.json'):
        r = json.load(open(f))
        agree[(r['variant'], r['pair_id'])] = r['metrics']['tactical_agreement']
    lost = sorted(p for (v, p), a in agree.items()
                  if v == args.ungated and a and agree.get((args.gated, p)) is False)
    print('pairs where the gate cost the agreement:', ' '.join(lost) or 'none')
    count: collections.Counter[str] = collections.Counter()
    alone: collections.Counter[str] = collections.Counter()
    steps = 0
    for pid in lost:
        model, _ = load_sim_model(args.weights.replace('{pair}', pid))
        ep = Episode(load_episode_input(f'{args.bags}/{pid}'), model,
                     SimConfig(object_model='log', duration_s=args.duration))
        while not ep.done:
            ep.update_beliefs()
            p, result = ep.plan()
            g = p.gate
            if g is not None and p.chosen != p.game_chosen:
                steps += 1
                failed = g.failed[p.game_chosen]
                count.update(r for r, f in zip(GATE_RULES, failed) if f)
                if failed.sum() == 1:
                    alone[GATE_RULES[int(np.argmax(failed))]] += 1
            ep.advance(p.chosen, result, '' if g is None else g.fallback,
                       0.0 if g is None else g.stop_decel_mps2)
    print(f"{steps} steps where the gate changed the choice; the game's choice failed "
          + ', '.join(f'{r} {count[r]} (alone {alone[r]})' for r in GATE_RULES))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
