"""Write each pair's calibrated weights of evaluate folders as weights files.

    .venv/bin/python scripts/pair_weights.py RESULTS [RESULTS ...] --out OWN \
        [--models mirl cmirl no_inquiry no_pride] [--prior bimodal]

`comm-planner evaluate` fits every model on each pair's train scenes and keeps the fitted weights
in RESULTS/pairs/<pair>.json; this writes them as OWN/<model>/<pair>.yaml, the files the
personalised planner reads (`comm-planner simulate BAGS --weights 'own=OWN/cmirl/{pair}.yaml'`).
A pair found in several folders is taken from the first. A fit that did not converge is not
written (it is listed, and the exit status is 1), so every file rests on a converged fit.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from comm_planner.calib.evaluate import load_results, weights_file_from  # noqa: E402
from comm_planner.config import to_mapping  # noqa: E402
from comm_planner.io.model import load_core_config  # noqa: E402
from comm_planner.io.weights import save_weights  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('results', nargs='+', type=Path, help='evaluate output folder(s)')
    ap.add_argument('--out', required=True, type=Path, help='folder for OUT/<model>/<pair>.yaml')
    ap.add_argument('--models', nargs='+', default=['mirl', 'cmirl', 'no_inquiry', 'no_pride'])
    ap.add_argument('--prior', default=None,
                    help="the prior of the fits to take (default: each pair's base prior)")
    args = ap.parse_args(argv)

    seen: set[str] = set()
    written, refused, missing = 0, [], []
    for folder in args.results:
        run, pairs = load_results(folder)
        # the lattice and features the fits were made on, recorded as calibrate records them
        core = load_core_config(run['settings'].get('core_config') or None)
        sections = {'lattice': to_mapping(core.lattice), 'features': to_mapping(core.features)}
        for res in pairs:
            pid = res['pair_id']
            if pid in seen:
                continue
            seen.add(pid)
            prior = args.prior or res['base_prior']
            for m in args.models:
                entry = res['models'].get(f'{m}@{prior}')
                if entry is None:
                    missing.append(f'{pid} {m}@{prior}')
                    continue
                if not (entry.get('converged') and entry.get('mirl_converged', True)):
                    refused.append(f'{pid} {m}@{prior}')
                    continue
                (args.out / m).mkdir(parents=True, exist_ok=True)
                source = {'pairs': [pid], 'source': f'{folder.name}/pairs/{pid}.json'}
                wf = weights_file_from(
                    entry, res['scales'], source,
                    f'{m} fitted on the {res["n_train"]} train scenes of {pid} alone '
                    f'(comm-planner evaluate, prior {prior}); every stage converged')
                save_weights(dataclasses.replace(wf, **sections), args.out / m / f'{pid}.yaml')
                written += 1
    print(f'{written} weights file(s) of {len(seen)} pair(s) written under {args.out}')
    for what, items in (('not in the results', missing), ('NOT converged, not written', refused)):
        if items:
            print(f'{what}: {", ".join(items)}')
    return 1 if refused else 0


if __name__ == '__main__':
    raise SystemExit(main())
