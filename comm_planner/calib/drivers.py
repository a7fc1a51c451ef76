"""New drivers as the test: K-fold over groups of pairs (`evaluate --split drivers K`).

The per-pair protocol (calib/evaluate.py) fits and tests every model on the same driver. Here
the pairs are grouped so that no driver and no time window is in two groups, the groups are
dealt into K folds, and for each fold every model is calibrated on the pooled train scenes of
the pairs of the other folds (as `calibrate` pools pairs) and evaluated on every scene of the
held-out pairs: FDE3 and H of drivers the model has never seen.

Groups (`driver_groups`): two pairs are in one group when they
  * share site and period (one NGSIM 15-minute file, or one CommonRoad scenario), or
  * share a site and a CommonRoad time group: scenarios whose windows overlap in time
    (`COMMONROAD_TIME_GROUPS`, from the table "period (scenario id) | time group" of the
    shared ngsim-commonroad/README.md; the pair record keeps only the scenario id), or
  * share a site and a role vehicle id (ego, object, leads): NGSIM ids are unique within a
    15-minute file, and CommonRoad scenarios carry NGSIM ids of an unknown file, so the same
    id may be the same driver (conservative: an id reused in another file merges too).
Folds (`assign_folds`): groups by decreasing scene count, each to the fold with the fewest
scenes so far (ties: the lower fold), so the same pairs give the same folds.

Only the pairs of one kind are pooled (each kind has its prior); a kind with fewer groups than K
is left out and listed. Normalisation scales: over the train scenes of the fold (features only);
the held-out scenes are normalised with them, as a fitted model is applied to a new driver.

`shipped_weights_eval` evaluates a weights file (config/default_weights.yaml) as is on every
scene of the pairs it was not fitted on, and says which of them share a group with a fitted pair.
"""
from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import logging
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from comm_planner.calib import evaluate as evaluate
from comm_planner.calib import mirl as mirl_fit
from comm_planner.calib.variants import VARIANTS, default_prior
from comm_planner.core.features import FEATURE_NAMES
from comm_planner.errors import CalibrationError
from comm_planner.interrupts import worker_pool
from comm_planner.io.files import atomic_write_text, json_default
from comm_planner.io.weights import SC_NAMES, apply_game_settings, game_settings
from comm_planner.resources import shown_path

log = logging.getLogger(__name__)

FOLD_FORMAT = 'comm_planner.driver_fold/1'
DRIVERS_RUN_FORMAT = 'comm_planner.driver_run/1'
# CommonRoad US-101 scenario -> time group (scenarios of one group overlap in time); the table
# of shared/ngsim-commonroad/README.md ("period (scenario id) | time group, clock offset").
COMMONROAD_TIME_GROUPS = {
    'USA_US101-2_1_T-1': 'T00', 'USA_US101-3_1_T-1': 'T01', 'USA_US101-6_1_T-1': 'T03',
    'USA_US101-7_1_T-1': 'T03', 'USA_US101-9_1_T-1': 'T03', 'USA_US101-10_1_T-1': 'T05',
    'USA_US101-12_1_T-1': 'T07', 'USA_US101-16_1_T-1': 'T09', 'USA_US101-22_1_T-1': 'T10',
    'USA_US101-27_1_T-1': 'T02', 'USA_US101-28_1_T-1': 'T03',
}
ROLE_IDS = ('ego_id', 'object_id', 'lead_target_id', 'lead_origin_id')


def driver_groups(sources: dict[str, dict[str, Any]]) -> dict[str, str]:
    """pair id -> group label (module doc), from each pair's record `source` mapping.

    The label is the smallest pair id of the group, so it is stable under adding pairs to
    other groups."""
    ids = sorted(sources)
    parent = {p: p for p in ids}

    def find(p: str) -> str:
        while parent[p] != p:
            parent[p] = parent[parent[p]]
            p = parent[p]
        return p

    def union(a: str, b: str) -> None:
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)

    first: dict[tuple[Any, ...], str] = {}
    for p in ids:
        s = sources[p]
        site = s.get('site')
        keys = [('period', site, s.get('period'))]
        tg = COMMONROAD_TIME_GROUPS.get(str(s.get('period')))
        if tg is not None:
            keys.append(('time', site, tg))
        keys += [('vehicle', site, int(s[r])) for r in ROLE_IDS
                 if s.get(r) is not None and int(s[r]) > 0]
        for k in keys:
            if k in first:
                union(first[k], p)
            else:
                first[k] = p
    return {p: find(p) for p in ids}


def assign_folds(groups: dict[str, str], sizes: dict[str, int], k: int) -> dict[str, int]:
    """pair id -> fold 0..k-1: whole groups, largest first, to the fold with fewest scenes."""
    members: dict[str, list[str]] = {}
    for p, g in groups.items():
        members.setdefault(g, []).append(p)
    if len(members) < k:
        raise CalibrationError(f'--split drivers {k}: only {len(members)} group(s) of pairs '
                               '(no driver or time window shared between groups); choose K <= '
                               f'{len(members)}.')
    order = sorted(members, key=lambda g: (-sum(sizes[p] for p in members[g]), g))
    load = [0] * k
    out: dict[str, int] = {}
    for g in order:
        f = min(range(k), key=lambda i: (load[i], i))
        for p in members[g]:
            out[p] = f
        load[f] += sum(sizes[p] for p in members[g])
    return out


def _items(bag: str, split: str, core: Any, train_only: bool
           ) -> tuple[Any, list[tuple[Any, str]], list[Any]]:
    """(record, items relabelled `split`, features) of one pair (train_only: its train scenes)."""
    rec, items = evaluate.load_items(Path(bag))
    if train_only:
        items = [it for it in items if it[1] == 'train']
    items = [(sc, split) for sc, _ in items]
    return rec, items, mirl_fit.scene_features(items, core.lattice, core.features)


def _per_pair(per: Sequence[dict[str, Any]], pair_of: Sequence[str]) -> dict[str, Any]:
    """Per held-out pair: mean FDE3, H, H_obj over its scenes and their number."""
    out: dict[str, Any] = {}
    for pid in sorted(set(pair_of)):
        rows = [m for m, p in zip(per, pair_of, strict=True) if p == pid]
        out[pid] = {k: float(np.mean([r[k] for r in rows])) for k in ('fde3', 'h', 'h_obj')}
        out[pid]['n'] = len(rows)
    return out


def fold_job(kind: str, fold: int, train_bags: Sequence[str], test_bags: Sequence[str],
             prior: str, settings_json: dict[str, Any], out_file: str) -> dict[str, Any]:
    """Calibrate every model of the settings on the pooled train scenes of `train_bags`,
    evaluate it on every scene of `test_bags`; writes out_file atomically."""
    torch.set_num_threads(1)
    t_all, c_all = time.perf_counter(), time.process_time()
    settings = evaluate.EvalSettings.from_json(settings_json)
    core = evaluate.core_config(settings)
    def pooled(bags: Sequence[str], split: str, train_only: bool) -> tuple[list[Any], list[Any]]:
        items: list[Any] = []
        feats: list[Any] = []
        for b in bags:
            _, its, fx = _items(b, split, core, train_only=train_only)
            items += its
            feats += fx
        return items, feats

    tr_items, tr_feats = pooled(train_bags, 'train', True)
    te_items, te_feats = pooled(test_bags, 'test', False)
    fscales = apply_game_settings(core.game, settings.game).feature_scales
    prep_tr = mirl_fit.prepare(tr_items, core.lattice, core.features, features=tr_feats,
                               feature_scales=fscales)
    prep_te = mirl_fit.prepare(te_items, core.lattice, core.features, scales=prep_tr.scales,
                               features=te_feats, feature_scales=fscales)
    train, test = prep_tr.train, prep_te.scenes
    pair_of = [s.pair_id for s in test]
    init = evaluate.init_weights(settings)
    out: dict[str, Any] = {
        'format': FOLD_FORMAT, 'kind': kind, 'fold': fold, 'prior': prior, 'settings_digest':
        evaluate.EvalSettings.from_json(settings_json).digest,
        'train_pairs': sorted(Path(b).name for b in train_bags),
        'test_pairs': sorted(Path(b).name for b in test_bags),
        'n_train': len(train), 'n_test': len(test),
        'dropped': prep_tr.dropped + prep_te.dropped,
        'scales': dict(zip(FEATURE_NAMES, prep_tr.scales.tolist())), 'models': {}}
    cfg = evaluate.game_cfg(settings, prior, {})

    def record(name: str, w: tuple[Any, Any, Any], cfg_v: Any, fv: str, fit: mirl_fit.FitResult,
               extra: dict[str, Any] | None = None) -> None:
        _, per_tr = evaluate.evaluate_model(train, w, cfg_v, fv)
        _, per_te = evaluate.evaluate_model(test, w, cfg_v, fv)
        entry = {'model': name, 'prior': prior, 'feature_variant': fv,
                 'theta_e': dict(zip(FEATURE_NAMES, np.asarray(w[0]).tolist())),
                 'theta_o': dict(zip(FEATURE_NAMES, np.asarray(w[1]).tolist())),
                 'theta_sc': dict(zip(SC_NAMES, np.asarray(w[2]).tolist())),
                 'game': game_settings(cfg_v, prior),
                 'train': evaluate.summarise(per_tr)['train'],
                 'test': evaluate.summarise(per_te)['test'],
                 'pairs': _per_pair(per_te, pair_of), 'scenes': evaluate.compact_scenes(per_te),
                 'test_pair': pair_of, 'train_ll': fit.train_ll, 'start_ll': fit.start_ll,
                 'log': [lg.summary(every=10) for lg in fit.logs], 'converged': fit.converged}
        entry.update(extra or {})
        out['models'][name] = entry
        log.info('fold %d %s: test FDE3 %.3f m, H %.3f nats over %d scenes (%s)', fold, name,
                 entry['test']['fde3'], entry['test']['h'], entry['test']['n'],
                 'converged' if entry['converged'] else 'NOT CONVERGED')

    mirl = mirl_fit.fit_mirl(train, init[:2], cfg, settings.calib)
    for name in settings.models:
        v = VARIANTS[name]
        if name == 'mirl':
            record(name, (mirl.theta_e, mirl.theta_o, mirl.theta_sc), cfg, '', mirl)
        elif v.stage == 'mirl':
            fit = mirl_fit.fit_mirl(train, init[:2], cfg, settings.calib, v.features)
            record(name, (fit.theta_e, fit.theta_o, fit.theta_sc), cfg, v.features, fit)
        else:
            cfg_v = evaluate.game_cfg(settings, prior, v.game)
            fit = mirl_fit.fit_cmirl(train, mirl, cfg_v, settings.calib, v.features)
            record(name, (fit.theta_e, fit.theta_o, fit.theta_sc), cfg_v, v.features, fit,
                   {'mirl_train_ll': mirl.train_ll, 'mirl_converged': mirl.converged,
                    'converged': fit.converged and mirl.converged})
    out['timing'] = {'total_s': time.perf_counter() - t_all, 'cpu_s': time.process_time() - c_all}
    out['not_converged'] = sorted(k for k, m in out['models'].items() if not m['converged'])
    atomic_write_text(out_file, json.dumps(out, indent=1, default=json_default))
    return {'fold': fold, 'seconds': out['timing']['total_s'],
            'not_converged': out['not_converged']}


def plan_folds(bags: Sequence[Path], k: int) -> dict[str, Any]:
    """Groups and folds of the pairs (per kind); kinds with fewer than k groups left out."""
    from comm_planner.io.bagio import load_record
    recs = {Path(b).name: load_record(Path(b)) for b in bags}
    bag_of = {Path(b).name: str(b) for b in bags}
    groups = driver_groups({p: r.source for p, r in recs.items()})
    plan: dict[str, Any] = {'groups': groups, 'kinds': {}, 'left_out': {}}
    for kind in sorted({r.kind for r in recs.values()}):
        pk = {p: groups[p] for p, r in recs.items() if r.kind == kind}
        n_groups = len(set(pk.values()))
        if n_groups < k:
            plan['left_out'][kind] = (f'{len(pk)} pair(s) in {n_groups} group(s), fewer than '
                                      f'K = {k}: ' + ', '.join(sorted(pk)))
            continue
        sizes = {p: len(recs[p].scenes) for p in pk}
        folds = assign_folds(pk, sizes, k)
        plan['kinds'][kind] = {
            'prior': default_prior(kind),
            'folds': [{'test': sorted(p for p, f in folds.items() if f == i),
                       'groups': sorted({pk[p] for p, f in folds.items() if f == i}),
                       'scenes': sum(sizes[p] for p, f in folds.items() if f == i)}
                      for i in range(k)]}
    if not plan['kinds']:
        raise CalibrationError(f'--split drivers {k}: ' + '; '.join(
            f'{kind}: only {why}' for kind, why in plan['left_out'].items())
            + '. Choose a smaller K or add pairs.')
    plan['bags'] = bag_of
    return plan


def run_driver_folds(bags: Sequence[Path], out_dir: Path, settings: evaluate.EvalSettings, k: int,
                     workers: int = 1, provenance: dict[str, Any] | None = None) -> Path:
    """Every fold of every kind into out_dir/folds/<kind>-<i>.json (resumable: a fold file with
    the same settings digest is not redone); out_dir/run.json holds the plan."""
    if k < 2:
        raise CalibrationError(f'--split drivers K needs K >= 2, got {k}.')
    out_dir = Path(out_dir)
    (out_dir / 'folds').mkdir(parents=True, exist_ok=True)
    plan = plan_folds(bags, k)
    digest = hashlib.sha256(json.dumps({'settings': settings.to_json(), 'k': k,
                                        'plan': plan['kinds']}, sort_keys=True,
                                       default=json_default).encode()).hexdigest()[:16]
    run_file = out_dir / 'run.json'
    if run_file.is_file():
        old = json.loads(run_file.read_text())
        if old.get('digest') != digest:
            raise CalibrationError(f'{out_dir} holds a driver split made with other settings or '
                                   'pairs; give another --out folder, or delete it.')
    run = {'format': DRIVERS_RUN_FORMAT, 'split': 'drivers', 'k': k, 'digest': digest,
           'settings': settings.to_json(), 'plan': plan, 'code': evaluate.code_version(),
           **(provenance or {})}
    atomic_write_text(run_file, json.dumps(run, indent=1, default=json_default))
    sj = settings.to_json()
    todo = []
    for kind, kp in plan['kinds'].items():
        for i, f in enumerate(kp['folds']):
            out_file = out_dir / 'folds' / f'{kind}-{i}.json'
            if out_file.is_file() and json.loads(out_file.read_text()).get(
                    'settings_digest') == settings.digest:
                continue
            test = [plan['bags'][p] for p in f['test']]
            train = [plan['bags'][p] for j, g in enumerate(kp['folds']) if j != i
                     for p in g['test']]
            todo.append((kind, i, train, test, kp['prior'], sj, str(out_file)))
    for kind, why in plan['left_out'].items():
        log.warning('driver split: %s pairs left out (%s)', kind, why)
    log.info('driver split: %d fold(s) to fit (%d worker(s))', len(todo), workers)
    t0 = time.perf_counter()
    if workers <= 1 or len(todo) <= 1:
        done = (fold_job(*t) for t in todo)
        for n, r in enumerate(done, 1):
            _progress(r, n, len(todo), t0)
    else:
        with worker_pool(workers) as pool:   # workers end with an interrupt
            futs = [pool.submit(fold_job, *t) for t in todo]
            for n, fut in enumerate(cf.as_completed(futs), 1):
                _progress(fut.result(), n, len(todo), t0)
    return out_dir


def _progress(r: dict[str, Any], n: int, total: int, t0: float) -> None:
    msg = (f'[{n}/{total}] fold {r["fold"]}: {r["seconds"]:.0f} s; elapsed '
           f'{time.perf_counter() - t0:.0f} s')
    if r['not_converged']:
        log.warning('%s; NOT CONVERGED: %s', msg, ', '.join(r['not_converged']))
    else:
        log.info(msg)


def shipped_weights_eval(weights_path: Path, bags: Sequence[Path], out_file: Path
                         ) -> dict[str, Any]:
    """A weights file evaluated as is on every scene of each pair of `bags` it was not fitted
    on (its provenance pairs); per pair its FDE3 / H and whether it shares a driver group with
    a fitted pair (`driver_groups`: then the test is not of new drivers)."""
    from comm_planner.calib.variants import variant
    from comm_planner.io.bagio import load_record
    from comm_planner.io.weights import file_game_settings, load_weights
    torch.set_num_threads(1)
    wf = load_weights(weights_path)
    fitted = set(wf.provenance.get('pairs', []))
    if not fitted:
        raise CalibrationError(f'{weights_path}: its provenance names no pairs, so the pairs it '
                               'was not fitted on are unknown.')
    fitted_bags = {Path(b).name: Path(b) for b in wf.provenance.get('bags', [])}
    recs = {Path(b).name: load_record(Path(b)) for b in bags}
    srcs = {p: r.source for p, r in recs.items()}
    for p in fitted:       # the fitted pairs' sources, for the groups (from BAGS or provenance)
        if p not in srcs:
            fb = fitted_bags.get(p)
            if fb is None or not fb.is_dir():
                raise CalibrationError(f'{weights_path}: fitted pair {p} is neither in the bags '
                                       'given nor at its provenance path; give BAGS with it.')
            srcs[p] = load_record(fb).source
    groups = driver_groups(srcs)
    fitted_groups = {groups[p] for p in fitted}
    settings = evaluate.EvalSettings()
    core = evaluate.core_config(settings)
    game = {k: x for k, x in file_game_settings(wf).items() if k not in ('prior_md',
                                                                             'prior_thwf')}
    v = variant(wf.model) if wf.model in VARIANTS else None
    fv = v.features if v is not None else ''
    w = (wf.theta_e_array, wf.theta_o_array, wf.theta_sc_array)
    out: dict[str, Any] = {'format': 'comm_planner.shipped_eval/1',
                           'weights': shown_path(weights_path), 'model': wf.model,
                           'fitted_pairs': sorted(fitted), 'pairs': {}}
    for p in sorted(recs):
        if p in fitted:
            continue
        _, items = evaluate.load_items(Path(next(b for b in bags if Path(b).name == p)))
        items = [(sc, 'test') for sc, _ in items]
        prep = mirl_fit.prepare(items, core.lattice, core.features, scales=wf.scales_array,
                         feature_scales=apply_game_settings(core.game, game).feature_scales)
        cfg = apply_game_settings(core.game, game)
        summ, per = evaluate.evaluate_model(prep.scenes, w, cfg, fv)
        out['pairs'][p] = {'kind': recs[p].kind, 'group': groups[p],
                           'shares_group_with_fitted': groups[p] in fitted_groups,
                           **summ['test'], 'scenes': evaluate.compact_scenes(per)}
        log.info('shipped weights on %s: FDE3 %.3f m, H %.3f nats (%d scenes)%s', p,
                 summ['test']['fde3'], summ['test']['h'], summ['test']['n'],
                 '' if groups[p] not in fitted_groups else ' [shares a group with a fitted pair]')
    atomic_write_text(out_file, json.dumps(out, indent=1, default=json_default))
    return out


def load_driver_run(folder: Path) -> tuple[dict[str, Any], list[dict[str, Any]],
                                           dict[str, Any] | None]:
    """(run.json, [fold results], shipped-weights result or None) of a driver-split folder."""
    folder = Path(folder)
    rf = folder / 'run.json'
    if not rf.is_file():
        raise CalibrationError(f'{folder}: no run.json; make it with `comm-planner evaluate BAGS '
                               '--split drivers K --out DIR`.')
    run = json.loads(rf.read_text())
    if run.get('format') != DRIVERS_RUN_FORMAT:
        raise CalibrationError(f'{folder}: not a driver-split folder (run.json format '
                               f'{run.get("format")!r}); make one with --split drivers K.')
    folds = [json.loads(f.read_text()) for f in sorted((folder / 'folds').glob('*.json'))]
    sf = folder / 'shipped.json'
    return run, folds, (json.loads(sf.read_text()) if sf.is_file() else None)


__all__ = ['driver_groups', 'assign_folds', 'plan_folds', 'run_driver_folds', 'fold_job',
           'shipped_weights_eval', 'load_driver_run', 'COMMONROAD_TIME_GROUPS']
