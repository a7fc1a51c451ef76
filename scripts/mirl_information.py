"""Which MIRL weights the shipped scenes identify: the information of MIRL's log-likelihood at
known weights (docs/calibration.md, "Parameter recovery"; test/test_calib_recovery_mirl.py).

    nice -n 19 .venv/bin/python scripts/mirl_information.py [--seeds 1 2] [--thwb-e -0.25]

On all scenes of bags/S* at the truth 0.5 x the default functional weights (collision -10):
  * the Fisher information of the 16 free weights, -Hessian (autograd) of the expected
    log-likelihood sum_s sum_(e,o) P*(e, o) log P(e, o), with its eigen-decomposition;
  * the observed information, -Hessian of the log-likelihood of one draw per scene, per seed;
  * the second difference of the expected log-likelihood along theta_E thwb_risk (step 0.025).
One torch thread. About a minute of CPU.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from comm_planner.calib import evaluate as E
from comm_planner.calib import mirl as M
from comm_planner.core import game as G
from comm_planner.core.features import FEATURE_NAMES, I_COLLISION, I_THWB

REPO = Path(__file__).resolve().parents[1]
FREE = [i for i in range(len(FEATURE_NAMES)) if i != I_COLLISION]
NAMES = [f'{a}.{FEATURE_NAMES[i]}' for a in ('E', 'O') for i in FREE]


def _show(info: np.ndarray, what: str) -> None:
    w, v = np.linalg.eigh(0.5 * (info + info.T))
    print(what)
    for k in range(len(w)):
        top = np.argsort(-np.abs(v[:, k]))[:3]
        print(f'  {w[k]:10.4g}  ' + ', '.join(f'{NAMES[j]}:{v[j, k]:+.2f}' for j in top))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seeds', type=int, nargs='*', default=[1, 2])
    ap.add_argument('--thwb-e', type=float, default=None, help='truth of theta_E thwb_risk')
    args = ap.parse_args()
    torch.set_num_threads(1)
    items = []
    for bag in sorted((REPO / 'bags').glob('S*')):
        items += E.load_items(bag)[1]
    core = E.core_config(E.EvalSettings())
    scenes = M.prepare(items, core.lattice, core.features).scenes
    cfg = M.mirl_game_config(E.game_cfg(E.EvalSettings(), 'uniform', {}))
    d = G.default_weights()
    te, to = 0.5 * d.theta_e.numpy(), 0.5 * d.theta_o.numpy()
    te[I_COLLISION] = to[I_COLLISION] = G.COLLISION_WEIGHT
    if args.thwb_e is not None:
        te[I_THWB] = args.thwb_e
    print(f'{len(scenes)} scenes; truth theta_E {te.tolist()}, theta_O {to.tolist()}')
    x0 = torch.tensor(np.concatenate([te[FREE], to[FREE]]))
    idx = torch.tensor(FREE)

    def weights(x: torch.Tensor) -> G.Weights:
        return G.Weights(theta_e=torch.tensor(te).index_put((idx,), x[:len(FREE)]),
                         theta_o=torch.tensor(to).index_put((idx,), x[len(FREE):]),
                         theta_sc=torch.tensor(M.SC_MIRL))

    tens = G.stack_tensors([s.tensors for s in scenes])

    def log_joint(x: torch.Tensor) -> torch.Tensor:
        r = G.play(tens, weights(x), cfg)
        return r.log_p_ego.unsqueeze(-1) + r.log_p_obj_given_ego        # (S, E, O)

    with torch.no_grad():
        p = log_joint(x0).exp()
    info = -torch.autograd.functional.hessian(lambda x: (p * log_joint(x)).sum(), x0).numpy()
    _show(info, f'Fisher information (expected), {len(scenes)} scenes')
    print('  diagonal: ' + ', '.join(f'{n} {v:.3g}' for n, v in zip(NAMES, np.diag(info))))
    flat = p.reshape(len(scenes), -1).numpy()
    rows = torch.arange(len(scenes))
    for seed in args.seeds:
        rng = np.random.default_rng(seed)
        k = torch.tensor([rng.choice(flat.shape[1], p=q / q.sum()) for q in flat])
        he, ho = k // p.shape[-1], k % p.shape[-1]
        obs = -torch.autograd.functional.hessian(
            lambda x, he=he, ho=ho: log_joint(x)[rows, he, ho].sum(), x0).numpy()
        _show(obs, f'observed information at the truth, one draw per scene, seed {seed}')
    j = FREE.index(I_THWB)
    h, grid = 0.025, np.arange(-16, 17)
    ell = []
    with torch.no_grad():
        for g in grid:
            x = x0.clone()
            x[j] += g * h
            ell.append(float((p * log_joint(x)).sum()))
    d2 = np.diff(ell, 2) / h ** 2
    print('second difference of the expected log-likelihood along theta_E thwb_risk:')
    for g, c in zip(grid[1:-1], d2):
        print(f'  {te[I_THWB] + g * h:+.3f}  {c:9.1f}')


if __name__ == '__main__':
    main()
