"""Calibration in float32 then float64 ('mixed') beside float64 alone: one MIRL fit per bag.

An experiment of issue 22 (docs/performance.md, "Fifth pass"): prints per bag the CPU seconds,
iterations and evaluations of both fits and how far apart their converged weights are. Run
on one core:
    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 taskset -c 1 \
        .venv/bin/python bench/bench_precision.py bags/S001 BAGS/C010 BAGS/S016
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch

from comm_planner.calib import evaluate as E
from comm_planner.calib import mirl as M


def main(bags: list[str]) -> int:
    torch.set_num_threads(1)
    for bag in bags:
        _, items = E.load_items(Path(bag))
        settings = E.EvalSettings()
        core = E.core_config(settings)
        train = M.prepare(items, core.lattice, core.features).train
        cfg = E.game_cfg(settings, 'bimodal', {})
        init = E.init_weights(settings)[:2]
        fits = {}
        for prec in ('float64', 'mixed'):
            cc = M.CalibConfig(precision=prec)
            M.fit_mirl(train, init, cfg, cc)             # warm (batch, caches)
            c0 = time.process_time()
            f = M.fit_mirl(train, init, cfg, cc)
            lg = f.logs[0]
            print(f'{bag} {prec}: {time.process_time() - c0:.2f} s CPU, {lg.stopped}, '
                  f'{lg.iterations} iterations, {lg.evaluations} evaluations, '
                  f'|pg| {lg.grad_norm:.2e}; float32 phase {lg.coarse}')
            fits[prec] = f
        a, b = fits['float64'], fits['mixed']
        print(f'{bag}: max |d theta_E| {np.abs(a.theta_e - b.theta_e).max():.2e}, '
              f'max |d theta_O| {np.abs(a.theta_o - b.theta_o).max():.2e}, '
              f'J(float64) - J(mixed) {a.train_ll - b.train_ll:.2e}')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:] or ['bags/S001']))
