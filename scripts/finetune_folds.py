"""Closed-loop fine-tuning measured on new drivers: the driver folds of `evaluate --split drivers`.

    .venv/bin/python scripts/finetune_folds.py BAGS --out DIR [--folds 3] [--model cmirl]
        [--k 3 --rounds 3 --every 3 --rollout-weight 1 --leaders predicted] [--workers 2]
        [--only I ...]

For each fold of the driver split (calib/drivers.py: folds of pairs that share no driver and no
time window; the discretionary pairs, as the open-loop driver split), on the pooled train
scenes of the other folds' pairs:

* DIR/fold<i>/base.yaml: the model calibrated on the logged scenes (`comm-planner calibrate`);
* DIR/fold<i>/ft.yaml: that file fine-tuned in closed loop on the same pairs
  (`comm-planner finetune`, closed_loop/finetune.py);

then, open loop, both files' test cross-entropy and best-of-3 FDE on every scene of the held-out
pairs, paired over the pairs (DIR/folds.json, printed); and DIR/base/<pair>.yaml and
DIR/ft/<pair>.yaml, for every held-out pair, a copy of the weights
of the fold that holds the pair out, so that one `comm-planner simulate` run scores every pair
with weights that never saw its driver:

    comm-planner simulate BAGS --object log --weights 'base=DIR/base/{pair}.yaml' \\
        'ft=DIR/ft/{pair}.yaml' --baselines idm_mobil constant_velocity log_replay \\
        --diff ft:base ft:idm_mobil --out RESULTS

Pairs of a kind with fewer groups than folds (the shared extracts' 3 mandatory pairs) are left
out, as in the open-loop driver split. Files that exist are kept (the script resumes).
"""
from __future__ import annotations

import argparse
import json
import logging
import shutil
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from comm_planner.calib.drivers import plan_folds, shipped_weights_eval  # noqa: E402
from comm_planner.calib.mirl import CalibConfig  # noqa: E402
from comm_planner.calib.pipeline import calibrate  # noqa: E402
from comm_planner.calib.stats import paired  # noqa: E402
from comm_planner.closed_loop.finetune import LEADER_VIEWS, FinetuneConfig, finetune  # noqa: E402
from comm_planner.io.bagio import find_pair_bags  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('bags', type=Path)
    ap.add_argument('--out', type=Path, required=True)
    ap.add_argument('--folds', type=int, default=3)
    ap.add_argument('--model', default='cmirl')
    d = FinetuneConfig()
    ap.add_argument('--k', type=int, default=d.k)
    ap.add_argument('--rounds', type=int, default=d.rounds)
    ap.add_argument('--every', type=int, default=d.every)
    ap.add_argument('--rollout-weight', type=float, default=d.rollout_weight)
    ap.add_argument('--leaders', choices=LEADER_VIEWS, default=d.leaders)
    ap.add_argument('--ego-labels-only', action='store_true')
    ap.add_argument('--label', choices=('absolute', 'relative_x'), default=d.label)
    ap.add_argument('--max-label-error', type=float, default=None)
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--only', type=int, nargs='+', default=None, metavar='I',
                    help='fit and score only these folds (default: every fold); the others '
                         'are still planned, so a fold holds the same pairs either way')
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format='%(asctime)s %(name)s: %(message)s')
    fcfg = FinetuneConfig(k=args.k, rounds=args.rounds, every=args.every,
                          rollout_weight=args.rollout_weight, leaders=args.leaders,
                          label=args.label,
                          object_labels=not args.ego_labels_only,
                          max_label_error_m=args.max_label_error or float('inf'))
    plan = plan_folds(find_pair_bags(args.bags), args.folds)
    args.out.mkdir(parents=True, exist_ok=True)
    summary: dict = {'settings': vars(args) | {'bags': str(args.bags), 'out': str(args.out)},
                     'folds': []}
    for kind, kp in plan['kinds'].items():
        folds = kp['folds']
        for i, fold in enumerate(folds):
            if args.only is not None and i not in args.only:
                continue
            train = sorted(p for j, f in enumerate(folds) if j != i for p in f['test'])
            fdir = args.out / f'{kind}-fold{i}'
            fdir.mkdir(exist_ok=True)
            base, ft = fdir / 'base.yaml', fdir / 'ft.yaml'
            if not base.is_file():
                calibrate(args.bags, base, args.model, CalibConfig(), pairs=train,
                          prior=kp['prior'], command='scripts/finetune_folds.py')
            if not ft.is_file():
                finetune(args.bags, base, ft, fcfg, CalibConfig(), pairs=train,
                         workers=args.workers, command='scripts/finetune_folds.py')
            for label, src in (('base', base), ('ft', ft)):
                (args.out / label).mkdir(exist_ok=True)
                for pid in fold['test']:
                    shutil.copyfile(src, args.out / label / f'{pid}.yaml')
            summary['folds'].append({'kind': kind, 'fold': i, 'test': fold['test'],
                                     'train': train})
    # open loop: the test cross-entropy and best-of-3 FDE of both weights on every scene of
    # each fold's held-out pairs, paired over the pairs (what the fine-tuning costs the model
    # of the human)
    per: dict[str, dict[str, dict]] = {'base': {}, 'ft': {}}
    for f in summary['folds']:
        fdir = args.out / f'{f["kind"]}-fold{f["fold"]}'
        for label in ('base', 'ft'):
            res = fdir / f'open_loop_{label}.json'
            if res.is_file():
                got = json.loads(res.read_text())
            else:
                got = shipped_weights_eval(fdir / f'{label}.yaml',
                                           [b for b in find_pair_bags(args.bags)
                                            if b.name in f['test']], res)
            per[label].update({p: v for p, v in got['pairs'].items() if p in f['test']})
    pairs = sorted(set(per['base']) & set(per['ft']))
    summary['open_loop'] = {'pairs': len(pairs)}
    for m in ('h', 'fde3'):
        x = np.array([per['ft'][p][m] for p in pairs])
        y = np.array([per['base'][p][m] for p in pairs])
        d = paired(x, y)
        summary['open_loop'][m] = {'base': float(y.mean()), 'ft': float(x.mean()),
                                   'diff': d.mean_diff, 'ci': [d.ci_low, d.ci_high],
                                   'ft_higher': d.n_higher, 'ft_lower': d.n_lower}
        print(f'open loop {m}: base {y.mean():.3f}, fine-tuned {x.mean():.3f}, paired '
              f'{d.mean_diff:+.3f} [{d.ci_low:+.3f}, {d.ci_high:+.3f}] over {len(pairs)} '
              f'held-out pairs (fine-tuned higher in {d.n_higher})')
    (args.out / 'folds.json').write_text(json.dumps(summary, indent=1))
    print(f'weights of {sum(len(f["test"]) for f in summary["folds"])} held-out pairs in '
          f'{args.out}/base and {args.out}/ft')
    return 0


if __name__ == '__main__':
    sys.exit(main())
