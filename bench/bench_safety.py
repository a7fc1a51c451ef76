"""Benchmark of the safety gate (core/safety.py; target <= 1 ms per planning cycle).

Over the scenes of the shipped bags (online scenes: leaders and `others` at constant speed, as
the planner sees them), with the shipped weights and one torch thread, prints:
  * the gate alone (core.safety.gate on the cycle's features and game result): median / p95 /
    max [ms];
  * the whole planning cycle with the gate on and off (prepare_scene + play + summarise),
    interleaved scene by scene in this process: medians [ms] and the gate's share;
  * how often the gate changed the game's choice and how often it fell back.

Usage: .venv/bin/python bench/bench_safety.py [--bags DIR] [--scenes-per-pair N] [--repeat R]
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from comm_planner.core.game import play  # noqa: E402
from comm_planner.core.plan import prepare_scene, summarise  # noqa: E402
from comm_planner.core.safety import gate  # noqa: E402
from comm_planner.io.bagio import find_pair_bags  # noqa: E402
from comm_planner.io.scenes import load_pair, scene_from_snapshot  # noqa: E402
from comm_planner.nodes.planner_model import load_planner_model  # noqa: E402


def online_scenes(bags: Path, per_pair: int) -> list:
    """Online scenes (constant-speed leaders, as the planner node builds them) of the bags."""
    out = []
    for bag in find_pair_bags(bags):
        pair = load_pair(bag)
        for i in np.linspace(0, pair.n_scenes - 1, per_pair).astype(int):
            s = pair.scene(int(i))
            lt = None if s.lead_target is None else tuple(float(v) for v in s.lead_target[0])
            lo = None if s.lead_origin is None else tuple(float(v) for v in s.lead_origin[0])
            out.append(scene_from_snapshot(s.pair_id, s.index, s.t0_s, s.kind, s.ego, s.obj,
                                           s.road, lt, lo))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--bags', type=Path, default=REPO / 'bags')
    ap.add_argument('--scenes-per-pair', type=int, default=10)
    ap.add_argument('--repeat', type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = load_planner_model(None)
    on = model.core.safety
    off = dataclasses.replace(on, enabled=False)
    scenes = online_scenes(args.bags, args.scenes_per_pair)
    t_gate, t_on, t_off = [], [], []
    changed = fallbacks = 0
    for sc in scenes:
        prep = prepare_scene(sc, model.core, model.scales)
        with torch.inference_mode():
            res = play(prep.tensors, model.weights, model.game)
            p_ego = torch.exp(res.log_p_ego).numpy()
            p_obj = torch.exp(res.log_p_obj_given_ego).numpy()
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            g = gate(sc, prep.features.ego, prep.features.obj, p_ego, p_obj, on)
            t_gate.append(time.perf_counter() - t0)
        changed += int(g.chosen != int(np.argmax(p_ego)))
        fallbacks += int(g.fallback_used)
        for cfg, acc in ((on, t_on), (off, t_off)):   # interleaved: same load for both
            t0 = time.perf_counter()
            pr = prepare_scene(sc, model.core, model.scales)
            with torch.inference_mode():
                r = play(pr.tensors, model.weights, model.game)
                summarise(pr, r, model.weights, model.game, None, 5, 0.0, cfg)
            acc.append(time.perf_counter() - t0)
    ms = np.array(t_gate) * 1e3
    print(f'{len(scenes)} online scenes of {args.bags}, {args.repeat} repeats, 1 torch thread')
    print(f'gate alone: median {np.median(ms):.3f} ms, p95 {np.percentile(ms, 95):.3f} ms, '
          f'max {ms.max():.3f} ms (target <= 1 ms)')
    m_on, m_off = statistics.median(t_on) * 1e3, statistics.median(t_off) * 1e3
    print(f'planning cycle: gate on {m_on:.2f} ms, gate off {m_off:.2f} ms (median), '
          f'gate share {(m_on - m_off) / m_on:.1%}')
    print(f"the gate changed the game's choice in {changed} of {len(scenes)} scenes, "
          f'fell back in {fallbacks}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
