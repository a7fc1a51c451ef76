"""Numbers unchanged: today's code and git revision REV give the same outputs, bit for bit.

    .venv/bin/python bench/check_exact.py [--rev bec3369] [--every 7] [--closed-loop 10]

Runs the same worker on both trees (REV exported with `git archive REV | tar -x`, as the
benchmarks do, bench/beside.py) over every `--every`-th scene of each shipped pair and compares:
  * compute_features: every array of SceneFeatures and of both lattices;
  * plan_scene (default weights, scales over the scenes): probabilities, utilities, beliefs,
    prejudice per object candidate, planes;
  * observed_beliefs of each scene (its logged futures as the observed window);
  * one C-MIRL batch of S001's train scenes: mean L_E, L_O and the gradients w.r.t. theta_E,
    theta_O, theta_sc (what the optimiser sees: equal values give equal calibrations);
  * two closed-loop episodes of S001 (core.sim.Episode: IDM object with recursive beliefs,
    level-1 object with per-scene beliefs): every step's states, choice, beliefs and planes.
Prints, per quantity, whether it is bitwise equal and the largest absolute difference; exits 1
when anything differs. Not a speed figure: a check that the speed-ups changed no number.
"""
from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import beside  # noqa: E402

REPO = beside.REPO


def worker(bags: Path, every: int, out: Path, closed_loop_s: float) -> None:
    import dataclasses

    import torch

    from comm_planner.calib import evaluate as E
    from comm_planner.calib import mirl as M
    from comm_planner.core import game as G
    from comm_planner.core.features import compute_features, feature_scales
    from comm_planner.core.plan import observed_beliefs, plan_scene
    from comm_planner.io.model import load_core_config
    from comm_planner.io.scenes import iter_pairs
    beside.one_core()
    res: dict[str, list] = {}
    scenes = [p.scene(i) for p in iter_pairs(bags) for i in range(0, p.n_scenes, every)]
    cfg = load_core_config()
    w = G.default_weights()
    scales = feature_scales([compute_features(s) for s in scenes])
    for s in scenes:
        f = compute_features(s, cfg.lattice, cfg.features)
        for fld in dataclasses.fields(f):
            v = getattr(f, fld.name)
            if dataclasses.is_dataclass(v):
                for g in dataclasses.fields(v):
                    x = getattr(v, g.name)
                    if isinstance(x, np.ndarray):
                        res.setdefault(f'features.{fld.name}.{g.name}', []).append(x)
            elif v is not None:
                res.setdefault(f'features.{fld.name}', []).append(np.asarray(v))
        p = plan_scene(s, w, cfg, scales)
        for name in ('probs', 'utilities', 'functional', 'obj_probs', 'obj_prejudice_nats'):
            res.setdefault(f'plan.{name}', []).append(np.asarray(getattr(p, name)))
        res.setdefault('plan.theta_md', []).append(p.theta_md.posterior)
        res.setdefault('plan.planes', []).append(np.asarray(list(p.planes.as_dict().values()),
                                                            dtype=float))
        if s.ego_future is not None and s.obj_future is not None:
            ob = observed_beliefs(s, w, cfg, scales)
            for k in ('post_md', 'post_thwf', 'prejudice', 'human_ego', 'human_obj'):
                res.setdefault(f'observed_beliefs.{k}', []).append(np.asarray(ob[k]))
    rec, items = E.load_items(bags / 'S001')
    settings = E.EvalSettings()
    core = E.core_config(settings)
    prep = M.prepare(items, core.lattice, core.features)
    gcfg = E.game_cfg(settings, 'bimodal', {})
    te = (w.theta_e * 0.1).clone().requires_grad_(True)
    to = (w.theta_o * 0.1).clone().requires_grad_(True)
    tsc = torch.tensor((1.0, 0.5, 0.5, 0.1), dtype=torch.float64, requires_grad=True)
    le, lo = M.batch_loglik(M.scene_batch(prep.train), G.Weights(te, to, tsc), gcfg)
    (-(le + lo)).backward()
    for name, v in (('L_E', le), ('L_O', lo), ('grad theta_e', te.grad),
                    ('grad theta_o', to.grad), ('grad theta_sc', tsc.grad)):
        assert v is not None
        res[f'cmirl batch.{name}'] = [v.detach().numpy().copy()]
    # the closed loop (core.sim.Episode): every step's states, choice, beliefs and planes
    from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
    from comm_planner.core.sim import Episode, SimConfig
    model, _ = load_sim_model(None)
    inp = load_episode_input(bags / 'S001')
    for obj, mode, thwf in (('idm', 'recursive', None), ('level1', 'per_scene', -2.5)):
        ep = Episode(inp, model, SimConfig(object_model=obj, duration_s=closed_loop_s,
                                           belief_mode=mode, true_thwf=thwf))
        ep.run()
        for st in ep.steps:
            for k in EPISODE_FIELDS:
                v = getattr(st, k)
                res.setdefault(f'episode {obj} {mode}.{k}', []).append(
                    np.asarray(np.nan if v is None else v, dtype=float))
    out.write_bytes(pickle.dumps(res))


EPISODE_FIELDS = ('ego', 'obj', 'chosen', 'chosen_prob', 'lateral_target', 'post_thwf',
                  'post_md', 'prior_thwf', 'prior_md', 'prejudice', 'pride', 'inquiry',
                  'pi_tendency', 'pi_intensity', 'pp_tendency', 'pp_intensity', 'obj_choice',
                  'n_pruned', 'game_chosen')


def _max_abs(x: np.ndarray, y: np.ndarray) -> float:
    d = np.abs(x.astype(float) - y.astype(float))
    return float(np.max(d[~np.isnan(d)], initial=0.0))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rev', default='bec3369')
    ap.add_argument('--bags', type=Path, default=REPO / 'bags')
    ap.add_argument('--every', type=int, default=7, help='every N-th scene of each pair')
    ap.add_argument('--closed-loop', type=float, default=10.0, metavar='S',
                    help='length of the two closed-loop episodes of S001 compared [s]')
    ap.add_argument('--worker', type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker is not None:
        beside.tree_root()
        worker(args.bags, args.every, args.worker, args.closed_loop)
        return 0
    with tempfile.TemporaryDirectory(prefix='exact-old-') as tmp:
        old_tree = Path(tmp) / 'tree'
        old_tree.mkdir()
        sha = beside.export(args.rev, old_tree)
        got = {}
        for which, tree in (('new', REPO), ('old', old_tree)):
            out = Path(tmp) / f'{which}.pkl'
            env = {**os.environ, beside.TREE_ENV: str(tree), 'PYTHONPATH': str(tree),
                   'OMP_NUM_THREADS': '1', 'MKL_NUM_THREADS': '1'}
            subprocess.run([sys.executable, __file__, '--worker', str(out), '--bags',
                            str(args.bags.resolve()), '--every', str(args.every),
                            '--closed-loop', str(args.closed_loop)], env=env,
                           cwd=REPO, check=True)
            got[which] = pickle.loads(out.read_bytes())
    print(f"today's tree against {args.rev} = {sha[:12]}, every {args.every}-th scene of "
          f'{args.bags}')
    bad = 0
    for k in got['old']:
        if k not in got['new']:
            print(f"  {k:40s} missing in today's outputs")
            bad += 1
            continue
        a, b = got['new'][k], got['old'][k]
        # NaN (a step not planned: the last instant) counts as equal to NaN in the same place
        same = len(a) == len(b) and all(
            x.shape == y.shape and np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b))
        diff = max((_max_abs(x, y) for x, y in zip(a, b) if x.shape == y.shape), default=0.0)
        bad += not same
        print(f'  {k:40s} {len(a):4d} x  bitwise {"equal" if same else "DIFFERENT"}   '
              f'max |diff| {diff:.3g}')
    print('all equal' if not bad else f'{bad} quantities differ')
    return 1 if bad else 0


if __name__ == '__main__':
    raise SystemExit(main())
