"""Fused kernels for the game: torch.compile (inductor, CPU) against eager torch.

    .venv/bin/python bench/bench_compile.py [--bags bags] [--scenes-per-pair 4] [--pair S001]

The game and the C-MIRL epoch are a few hundred small torch operations (docs/performance.md,
"Where the time goes"), so their cost is fixed per operation; fusing operations is the lever
left once float32 and threads are set aside. This compiles, on one core:
  * core.game.play (inference mode) over the scenes of the shipped bags, every shape compiled
    before timing; prints the compile time, the median CPU per call of eager and compiled (min
    of 7 calls per scene), their ratio and the largest difference of log P(zeta_E);
  * one batched C-MIRL log-likelihood, forward + backward (calib.mirl.batch_loglik on the train
    scenes of --pair); prints the compile time, the median CPU of 9 epochs each, their ratio
    and the differences of J and of the gradient w.r.t. theta_E.
Both run in this one process, alternately, so that the ratio holds under any load.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from comm_planner.calib import evaluate as E  # noqa: E402
from comm_planner.calib import mirl as M  # noqa: E402
from comm_planner.core import game as G  # noqa: E402
from comm_planner.core.features import compute_features, feature_scales  # noqa: E402
from comm_planner.core.plan import prepare_scene  # noqa: E402
from comm_planner.io.model import load_core_config  # noqa: E402
from comm_planner.io.scenes import load_pair  # noqa: E402


def _cpu(fn, repeat: int) -> float:
    """min over `repeat` calls of the CPU time of fn() [s]."""
    best = float('inf')
    for _ in range(repeat):
        c0 = time.process_time()
        fn()
        best = min(best, time.process_time() - c0)
    return best


def bench_play(bags: Path, per_pair: int) -> None:
    cfg = load_core_config()
    w = G.default_weights()
    preps = []
    for d in sorted(p.parent for p in bags.glob('*/pair.yaml')):
        pair = load_pair(d)
        sc = feature_scales([compute_features(pair.scene(i), cfg.lattice, cfg.features)
                             for i in range(0, pair.n_scenes, 5)])
        for i in np.linspace(0, pair.n_scenes - 1, per_pair).round().astype(int):
            preps.append(prepare_scene(pair.scene(int(i)), cfg, sc))
    compiled = torch.compile(G.play, dynamic=False)
    with torch.inference_mode():
        t0 = time.perf_counter()
        for p in preps:
            compiled(p.tensors, w, cfg.game)
        took = time.perf_counter() - t0
        print(f'play: compile (every shape of {len(preps)} scenes) {took:.1f} s')
        eager_ms, comp_ms = [], []
        for p in preps:
            eager_ms.append(1e3 * _cpu(lambda p=p: G.play(p.tensors, w, cfg.game), 7))
            comp_ms.append(1e3 * _cpu(lambda p=p: compiled(p.tensors, w, cfg.game), 7))
        diff = max(float((G.play(p.tensors, w, cfg.game).log_p_ego
                          - compiled(p.tensors, w, cfg.game).log_p_ego).abs().max())
                   for p in preps)
    e, c = statistics.median(eager_ms), statistics.median(comp_ms)
    print(f'play: eager {e:.3f} ms CPU, compiled {c:.3f} ms CPU (median over scenes): '
          f'compiled is {e / c:.2f}x; max |diff| of log P(zeta_E) {diff:.1e}')


def bench_epoch(bag: Path) -> None:
    _, items = E.load_items(bag)
    settings = E.EvalSettings()
    core = E.core_config(settings)
    train = M.prepare(items, core.lattice, core.features).train
    batch = M.scene_batch(train)
    cfg = E.game_cfg(settings, 'bimodal', {})

    def loss(wt: G.Weights) -> torch.Tensor:
        le, lo = M.batch_loglik(batch, wt, cfg)
        return -(le + lo)

    compiled = torch.compile(loss, dynamic=False)

    def epoch(fn) -> tuple[float, float, torch.Tensor]:
        w = G.default_weights()
        te = (w.theta_e * 0.1).clone().requires_grad_(True)
        to = (w.theta_o * 0.1).clone().requires_grad_(True)
        tsc = torch.tensor((1.0, 0.5, 0.5, 0.1), dtype=torch.float64, requires_grad=True)
        c0 = time.process_time()
        j = fn(G.Weights(te, to, tsc))
        j.backward()
        return time.process_time() - c0, float(j.detach()), te.grad.clone()

    t0 = time.perf_counter()
    epoch(compiled)
    took = time.perf_counter() - t0
    print(f'epoch ({bag.name}, {len(train)} train scenes): compile {took:.1f} s')
    eager, comp = [], []
    for _ in range(9):
        eager.append(epoch(loss)[0])
        comp.append(epoch(compiled)[0])
    a, b = epoch(loss), epoch(compiled)
    e, c = 1e3 * statistics.median(eager), 1e3 * statistics.median(comp)
    print(f'epoch: eager {e:.1f} ms CPU, compiled {c:.1f} ms CPU (medians of 9): compiled is '
          f'{e / c:.2f}x; J differs by {abs(a[1] - b[1]):.1e}, the gradient by up to '
          f'{float((a[2] - b[2]).abs().max()):.1e}')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--bags', type=Path, default=REPO / 'bags')
    ap.add_argument('--scenes-per-pair', type=int, default=4)
    ap.add_argument('--pair', default='S001', help='the bag of the epoch (under --bags)')
    args = ap.parse_args()
    torch.set_num_threads(1)
    bench_play(args.bags, args.scenes_per_pair)
    bench_epoch(args.bags / args.pair)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
