"""Old code beside new in one process tree: the mechanics the benchmarks share.

A speed claim is a ratio of two codes measured in the same run (docs/performance.md). A
benchmark script calls `compare(script, rev, args, repeats)`:

1. the code of git revision REV is exported with `git archive REV | tar -x -C DIR` into a
   temporary folder;
2. the script itself (today's file, so both codes are measured by the same measuring code) is
   run in a subprocess `repeats` times per tree, alternating today's tree and REV's (new, old,
   new, old, ...), each time with `--worker`: the worker imports `comm_planner` from the tree
   named by the environment variable COMM_PLANNER_BENCH_TREE (`tree_root`), measures, and prints
   one line `BENCH_JSON {...}` of figures (seconds, or any number; lower is better unless the
   name ends in `_x`, a rate);
3. per tree and figure the median over the repeats is taken; the table prints old, new, their
   ratio old / new (for rates new / old: the speed-up either way) and the load average before and
   after every run.

One core per worker: the subprocesses get OMP_NUM_THREADS = MKL_NUM_THREADS = 1 and the worker
calls torch.set_num_threads(1) (`one_core`). The measuring code may only use the public API
that both trees have (the names the task keeps).
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TREE_ENV = 'COMM_PLANNER_BENCH_TREE'
MARK = 'BENCH_JSON '


def tree_root() -> Path:
    """The tree whose comm_planner the worker imports (today's checkout unless the driver set
    COMM_PLANNER_BENCH_TREE); put first on sys.path, so that it shadows any installed copy."""
    root = Path(os.environ.get(TREE_ENV, str(REPO))).resolve()
    sys.path.insert(0, str(root))
    return root


def one_core() -> None:
    """torch on one intra-op thread (the subprocess already has OMP / MKL at 1)."""
    import torch
    torch.set_num_threads(1)


def emit(figures: dict[str, float], **info: object) -> None:
    """The worker's result line (figures, plus where comm_planner came from)."""
    import comm_planner
    print(MARK + json.dumps({'figures': figures, 'module': comm_planner.__file__, **info}),
          flush=True)


def export(rev: str, dest: Path) -> str:
    """`git archive REV | tar -x -C dest`; returns the full commit id."""
    sha = subprocess.run(['git', 'rev-parse', '--verify', f'{rev}^{{commit}}'], cwd=REPO,
                         check=True, capture_output=True, text=True).stdout.strip()
    arch = subprocess.run(['git', 'archive', sha], cwd=REPO, check=True,
                          capture_output=True).stdout
    subprocess.run(['tar', '-x', '-C', str(dest)], input=arch, check=True)
    return sha


def _run(script: Path, tree: Path, args: Sequence[str]) -> dict:
    env = {**os.environ, TREE_ENV: str(tree), 'PYTHONPATH': str(tree),
           'OMP_NUM_THREADS': '1', 'MKL_NUM_THREADS': '1'}
    out = subprocess.run([sys.executable, str(script), '--worker', *args], env=env, cwd=REPO,
                         capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(f'{script.name} --worker on {tree} failed:\n{out.stderr[-3000:]}')
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith(MARK)]
    if not lines:
        raise SystemExit(f'{script.name} --worker printed no {MARK.strip()} line:\n'
                         f'{out.stdout[-2000:]}')
    res = json.loads(lines[-1][len(MARK):])
    if not Path(res['module']).resolve().is_relative_to(tree.resolve()):
        raise SystemExit(f'the worker imported {res["module"]}, not the code of {tree}')
    return res


def compare(script: str | Path, rev: str, args: Sequence[str] = (), repeats: int = 3) -> dict:
    """Run `script --worker ARGS` on REV's tree and today's, interleaved, `repeats` times each;
    print the table and return {'old': {fig: median}, 'new': {...}, 'ratio': {...}}."""
    script = Path(script).resolve()
    runs: dict[str, list[dict]] = {'new': [], 'old': []}
    loads: list[float] = []
    with tempfile.TemporaryDirectory(prefix='bench-old-') as tmp:
        sha = export(rev, Path(tmp))
        print(f'old: {rev} = {sha[:12]} (git archive into {tmp}); new: the working tree '
              f'{REPO}; {repeats} interleaved runs each, one core per run')
        for r in range(repeats):
            for which, tree in (('new', REPO), ('old', Path(tmp))):
                loads.append(os.getloadavg()[0])
                runs[which].append(_run(script, tree, args))
                print(f'  run {r + 1} {which}: ' + ', '.join(
                    f'{k} {_fmt(k, v)}' for k, v in runs[which][-1]['figures'].items()),
                    flush=True)
        loads.append(os.getloadavg()[0])
    med = {w: {k: statistics.median(x['figures'][k] for x in rs) for k in rs[0]['figures']}
           for w, rs in runs.items()}
    ratio = {k: (med['new'][k] / med['old'][k] if k.endswith('_x') else
                 med['old'][k] / med['new'][k]) if med['new'][k] and med['old'][k] else
             float('nan') for k in med['new'] if k in med['old']}
    print(f'\nmedians over {repeats} runs (load average (1 min) during the runs: '
          f'{min(loads):.1f} .. {max(loads):.1f}, on {os.cpu_count()} CPUs)')
    print(f'  {"figure":34s} {"old " + rev[:10]:>16s} {"new":>12s} {"speed-up":>9s}')
    for k in med['new']:
        if k in med['old']:
            print(f'  {k:34s} {_fmt(k, med["old"][k]):>16s} {_fmt(k, med["new"][k]):>12s} '
                  f'{ratio[k]:8.2f}x')
    return {'old': med['old'], 'new': med['new'], 'ratio': ratio, 'loads': loads, 'sha': sha}


def _fmt(name: str, v: float) -> str:
    if name.endswith('_x'):
        return f'{v:.1f}x'
    if name.endswith('_s'):
        return f'{1e3 * v:.2f} ms'
    return f'{v:.4g}'
