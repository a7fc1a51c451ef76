"""`comm-planner compare-readings`: the channel readings through the pre-registered protocol
(docs/results/readings_preregistration.md).

Every reading (config/readings.yaml: a name -> game settings of core/readings.py and sigma_next)
is run through MIRL and C-MIRL on every pair, with the pair's features computed once for all
readings. Per pair and reading it writes OUT/<reading>/pairs/<pair>.json (the result format of
`evaluate`, so `report` reads each reading's folder) with two additions:
  * 'channel': the channel figures (core/channel.py) of every scene at the pair's fitted C-MIRL
    weights;
  * 'golden': the cut-in scene's figures (core.channel.golden_figures) at those weights, for
    the gaps GOLDEN_GAPS_M.
`summarise_readings` then applies the pre-registered checks and criterion
(docs/results/readings_preregistration.md, written before the first run) and writes
OUT/readings.json and OUT/readings.md.
"""
from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import json
import logging
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from comm_planner.calib import evaluate as evaluate
from comm_planner.calib import mirl as mirl
from comm_planner.config import load_yaml
from comm_planner.core import game as game
from comm_planner.core.channel import golden_figures, scene_channel
from comm_planner.core.readings import READINGS
from comm_planner.errors import CalibrationError, CommPlannerError
from comm_planner.interrupts import worker_pool
from comm_planner.io.files import atomic_write_text, json_default
from comm_planner.io.weights import apply_game_settings

log = logging.getLogger(__name__)

READINGS_FORMAT = 'comm_planner.readings/1'
READING_SETTING_KEYS = tuple(READINGS) + ('sigma_next',)
GOLDEN_GAPS_M = (8.0, 10.0, 12.0)

# ---- the pre-registered checks (docs/results/readings_preregistration.md) -----------------
CHECK2_TV_MD_MIN = 0.01       # median over all scenes of TV_md(e*) at least this
CHECK2_PBAR_KEEP_MAX = 0.95   # median over all scenes of max pbar over lane keeping at most this
CHECK3_MI_MIN_NATS = 0.30     # golden: median over pairs of I(toward) at least this, every gap
CHECK3_BRAKE_MPS = 2.0        # golden: the averse object ends >= this below v0 (median over pairs)
CHECK3_HOLD_MPS = 1.0         # golden: the indifferent object ends <= this below v0
TIE_NATS = 0.005              # criterion ties: within this, the reading nearer the legacy wins


def load_readings(path: str | Path) -> dict[str, dict[str, Any]]:
    """{name: game settings} from a readings YAML (format comm_planner.readings/1), validated:
    every setting must be a reading key (core/readings.py) or sigma_next, with a valid value."""
    p = Path(path)
    data = load_yaml(p)
    if not isinstance(data, Mapping) or data.get('format') != READINGS_FORMAT:
        raise CalibrationError(f'{p}: expected a mapping with format: {READINGS_FORMAT} and '
                               'readings: {name: {setting: value}}.')
    rd = data.get('readings')
    if not isinstance(rd, Mapping) or not rd:
        raise CalibrationError(f'{p}: readings must be a non-empty mapping name -> settings.')
    out: dict[str, dict[str, Any]] = {}
    for name, settings in rd.items():
        if not isinstance(settings, Mapping):
            raise CalibrationError(f'{p}: reading {name!r} must be a mapping of settings.')
        bad = sorted(set(settings) - set(READING_SETTING_KEYS))
        if bad:
            raise CalibrationError(f'{p}: reading {name!r}: unknown setting(s) {bad}; known: '
                                   f'{", ".join(READING_SETTING_KEYS)}.')
        try:
            apply_game_settings(game.GameConfig(), dict(settings))
        except CommPlannerError as exc:
            raise CalibrationError(f'{p}: reading {name!r}: {exc}') from None
        out[str(name)] = dict(settings)
    return out


def _reading_settings(base: evaluate.EvalSettings,
                      reading: Mapping[str, Any]) -> evaluate.EvalSettings:
    return dataclasses.replace(base, game={**base.game, **reading})


def channel_figures(prep: mirl.Prepared, w: tuple[Any, Any, Any], cfg: game.GameConfig
                    ) -> list[dict[str, Any]]:
    """scene_channel of every scene of `prep` at weights w (one dict per scene)."""
    wt = mirl.make_weights(*w)
    out: list[dict[str, Any] | None] = [None] * len(prep.scenes)
    with torch.inference_mode():
        batch = mirl.scene_batch(prep.scenes)
        for tens, idx, _, _ in batch.groups:
            res = game.play(tens, wt, cfg)
            for k, i in enumerate(idx.tolist()):
                s = prep.scenes[i]
                m = scene_channel(evaluate.scene_result(res, k), s.features.ego.lateral_target)
                out[i] = {'index': s.index, 'split': s.split, **m.as_dict()}
    return [o for o in out if o is not None]


def _weights_of(entry: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from comm_planner.core.features import FEATURE_NAMES
    return (np.array([entry['theta_e'][n] for n in FEATURE_NAMES]),
            np.array([entry['theta_o'][n] for n in FEATURE_NAMES]),
            np.array([entry['theta_sc'][n] for n in game.SC_NAMES]))


def pair_readings(bag_dir: str, base_json: dict[str, Any], readings: dict[str, dict[str, Any]],
                  out_root: str) -> list[dict[str, Any]]:
    """One pair through every reading (features once); writes each reading's result file.
    Returns one short record per reading (pair, reading, seconds, error)."""
    torch.set_num_threads(1)
    base = evaluate.EvalSettings.from_json(base_json)
    rec, items = evaluate.load_items(Path(bag_dir), base.split)
    core = evaluate.core_config(base)
    feats = mirl.scene_features(items, core.lattice, core.features)
    done = []
    for name, reading in readings.items():
        settings = _reading_settings(base, reading)
        f = Path(out_root) / name / 'pairs' / f'{rec.pair_id}.json'
        if f.is_file():
            try:
                if json.loads(f.read_text()).get('settings_digest') == settings.digest:
                    done.append({'pair_id': rec.pair_id, 'reading': name, 'skipped': True})
                    continue
            except json.JSONDecodeError:
                pass
        t0 = time.perf_counter()
        try:
            keep: dict[str, Any] = {}
            res = evaluate.run_pair(bag_dir, settings, features=feats, keep=keep)
            prior = res['base_prior']
            entry = res['models'][f'cmirl@{prior}']
            w = _weights_of(entry)
            cfg = evaluate.game_cfg(settings, prior, {})
            prep = keep['prep']
            res['channel'] = channel_figures(prep, w, cfg)
            core_r = dataclasses.replace(core, game=cfg)
            wt = game.Weights.from_values(*w)
            res['golden'] = [golden_figures(wt, core_r, prep.scales, g).as_dict()
                             for g in GOLDEN_GAPS_M]
            res['reading'] = {'name': name, **reading}
        except CommPlannerError as exc:
            res = {'format': evaluate.RESULT_FORMAT, 'bag': bag_dir, 'pair_id': rec.pair_id,
                   'settings_digest': settings.digest, 'error': f'{type(exc).__name__}: {exc}',
                   'reading': {'name': name, **reading}}
        f.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(f, json.dumps(res, indent=1, default=json_default))
        done.append({'pair_id': rec.pair_id, 'reading': name, 'error': res.get('error'),
                     'seconds': time.perf_counter() - t0})
    return done


def run_readings(bags: Sequence[Path], out_root: Path, base: evaluate.EvalSettings,
                 readings: dict[str, dict[str, Any]], workers: int = 2) -> None:
    """pair_readings for every bag (a process pool of `workers`), resumable; then each
    reading's run.json, so that `comm-planner report OUT/<reading>` works."""
    out_root = Path(out_root)
    out_root.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_root / 'readings.yaml.json', json.dumps(
        {'format': READINGS_FORMAT, 'readings': readings}, indent=1))
    for name, reading in readings.items():
        s = _reading_settings(base, reading)
        d = out_root / name
        (d / 'pairs').mkdir(parents=True, exist_ok=True)
        atomic_write_text(d / 'run.json', json.dumps(
            {'format': evaluate.RUN_FORMAT, 'settings': s.to_json(), 'digest': s.digest,
             'bags': [str(b) for b in bags], 'code': evaluate.code_version(), 'reading': name},
            indent=1, default=json_default))
    bj = base.to_json()
    t0 = time.perf_counter()
    n = 0
    args = [(str(b), bj, readings, str(out_root)) for b in bags]
    if workers <= 1:
        torch.set_num_threads(1)
        results = (pair_readings(*a) for a in args)
        for recs in results:
            n += 1
            _progress(recs, n, len(args), t0)
        return
    with worker_pool(workers, evaluate._worker_init) as pool:   # workers end with an interrupt
        futs = [pool.submit(pair_readings, *a) for a in args]
        for fut in cf.as_completed(futs):
            n += 1
            _progress(fut.result(), n, len(args), t0)


def _progress(recs: list[dict[str, Any]], k: int, n: int, t0: float) -> None:
    errs = [r for r in recs if r.get('error')]
    pid = recs[0]['pair_id'] if recs else '?'
    log.info('[%d/%d] %s: %d reading(s)%s, %.0f s elapsed', k, n, pid, len(recs),
             f', {len(errs)} error(s): {errs[0]["error"]}' if errs else '',
             time.perf_counter() - t0)


# ---- summary, checks and the pre-registered choice ------------------------------------------

def _load(d: Path) -> list[dict[str, Any]]:
    out = []
    for f in sorted((d / 'pairs').glob('*.json')):
        r = json.loads(f.read_text())
        if 'error' not in r:
            out.append(r)
    return out


def summarise_reading(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The figures of one reading over its pairs (the pre-registered statistics)."""
    if not results:
        return {'n_pairs': 0}
    prior = {r['pair_id']: r['base_prior'] for r in results}

    def model(r: dict[str, Any], m: str) -> dict[str, Any]:
        return r['models'][f'{m}@{prior[r["pair_id"]]}']

    def mean_of(m: str, split: str, k: str, kind: str | None = None) -> float:
        v = [model(r, m)[split][k] for r in results if kind in (None, r['kind'])
             and model(r, m)[split][k] is not None]
        return float(np.mean(v)) if v else float('nan')

    ch = [s for r in results for s in r['channel']]
    med = {k: float(np.nanmedian([s[k] for s in ch])) for k in (
        'tv_md_chosen', 'tv_md_median', 'mi_chosen_nats', 'mi_best_nats', 'tv_thwf_max',
        'p_lc_interior', 'pbar_keep_max', 'spread_si', 'spread_pride', 'spread_inquiry',
        'vf_range_chosen')}
    gold = {}
    for gi, gap in enumerate(GOLDEN_GAPS_M):
        rows = [r['golden'][gi] for r in results]
        gold[f'{gap:g}'] = {k: float(np.median([g[k] for g in rows])) for k in (
            'mi_toward_nats', 'mi_back_nats', 'inquiry_toward', 'inquiry_back', 'v_averse_mps',
            'v_indifferent_mps', 'v0_mps', 'tv_md_toward', 'pbar_keep_max', 'h_thwf_nats')}
    th_sc = np.array([[model(r, 'cmirl')['theta_sc'][n] for n in game.SC_NAMES] for r in results])
    out = {
        'n_pairs': len(results),
        'converged': int(sum(bool(model(r, 'cmirl').get('converged')) for r in results)),
        'mirl_converged': int(sum(bool(model(r, 'mirl').get('converged')) for r in results)),
        'h_test_cmirl': mean_of('cmirl', 'test', 'h'),
        'h_test_mirl': mean_of('mirl', 'test', 'h'),
        'fde3_test_cmirl': mean_of('cmirl', 'test', 'fde3'),
        'fde3_test_mirl': mean_of('mirl', 'test', 'fde3'),
        'h_obj_test_cmirl': mean_of('cmirl', 'test', 'h_obj'),
        'theta_sc_median': dict(zip(game.SC_NAMES, np.median(th_sc, 0).tolist())),
        'theta_sc_std': dict(zip(game.SC_NAMES, np.std(th_sc, 0).tolist())),
        'channel': med, 'golden': gold,
    }
    for kind in ('mandatory', 'discretionary'):
        out[f'h_test_cmirl_{kind}'] = mean_of('cmirl', 'test', 'h', kind)
        out[f'fde3_test_cmirl_{kind}'] = mean_of('cmirl', 'test', 'fde3', kind)
    c2 = {'tv_md': med['tv_md_chosen'] >= CHECK2_TV_MD_MIN,
          'pbar_keep': med['pbar_keep_max'] <= CHECK2_PBAR_KEEP_MAX,
          'golden_tv_md': gold['10']['tv_md_toward'] >= CHECK2_TV_MD_MIN,
          'golden_pbar_keep': gold['10']['pbar_keep_max'] <= CHECK2_PBAR_KEEP_MAX}
    c3 = {'mi': all(g['mi_toward_nats'] >= CHECK3_MI_MIN_NATS for g in gold.values()),
          'brakes': all(g['v0_mps'] - g['v_averse_mps'] >= CHECK3_BRAKE_MPS
                        for g in gold.values()),
          'holds': all(g['v0_mps'] - g['v_indifferent_mps'] <= CHECK3_HOLD_MPS
                       for g in gold.values()),
          'toward_more_than_back': all(g['mi_toward_nats'] > g['mi_back_nats']
                                       for g in gold.values())}
    out['check2'] = {**c2, 'pass': all(c2.values())}
    out['check3'] = {**c3, 'pass': all(c3.values())}
    return out


def departures(reading: Mapping[str, Any]) -> int:
    """How many settings of a reading differ from the legacy reading."""
    from comm_planner.core.readings import LEGACY_READING
    return sum(1 for k, v in reading.items() if LEGACY_READING.get(k) != v)


def choose(summary: dict[str, dict[str, Any]], readings: dict[str, dict[str, Any]]
           ) -> str | None:
    """The pre-registered choice: among the readings passing checks 2 and 3, the lowest mean
    test H of C-MIRL; within TIE_NATS of it, the one with the fewest departures from the
    legacy reading. None when no reading passes."""
    ok = [n for n, s in summary.items() if s.get('n_pairs') and s['check2']['pass']
          and s['check3']['pass']]
    if not ok:
        return None
    best = min(summary[n]['h_test_cmirl'] for n in ok)
    near = [n for n in ok if summary[n]['h_test_cmirl'] <= best + TIE_NATS]
    return min(near, key=lambda n: (departures(readings[n]), summary[n]['h_test_cmirl']))


def summarise_readings(out_root: Path) -> dict[str, Any]:
    """Summaries of every reading under out_root, the checks and the choice; writes
    readings.json and readings.md there."""
    out_root = Path(out_root)
    spec = json.loads((out_root / 'readings.yaml.json').read_text())['readings']
    summ = {n: summarise_reading(_load(out_root / n)) for n in spec}
    chosen = choose(summ, spec)
    doc = {'readings': spec, 'summary': summ, 'chosen': chosen}
    atomic_write_text(out_root / 'readings.json', json.dumps(doc, indent=1))
    atomic_write_text(out_root / 'readings.md', readings_markdown(doc))
    return doc


def _f(x: Any, d: int = 3) -> str:
    return '–' if x is None or (isinstance(x, float) and not np.isfinite(x)) else f'{x:.{d}f}'


def readings_markdown(doc: dict[str, Any]) -> str:
    spec, summ, chosen = doc['readings'], doc['summary'], doc['chosen']
    lines = ['| reading | settings | pairs | C-MIRL conv. | H test C-MIRL | H test MIRL | '
             'FDE3 test C-MIRL [m] | check 2 | check 3 |',
             '|---|---|---|---|---|---|---|---|---|']
    for n, s in summ.items():
        if not s.get('n_pairs'):
            lines.append(f'| {n} | | 0 | | | | | | |')
            continue
        sets = ', '.join(f'{k}={v}' for k, v in spec[n].items()) or 'legacy'
        c2 = 'pass' if s['check2']['pass'] else 'fail: ' + ', '.join(
            k for k, v in s['check2'].items() if k != 'pass' and not v)
        c3 = 'pass' if s['check3']['pass'] else 'fail: ' + ', '.join(
            k for k, v in s['check3'].items() if k != 'pass' and not v)
        mark = ' **(chosen)**' if n == chosen else ''
        lines.append(f'| {n}{mark} | {sets} | {s["n_pairs"]} | {s["converged"]} | '
                     f'{_f(s["h_test_cmirl"])} | {_f(s["h_test_mirl"])} | '
                     f'{_f(s["fde3_test_cmirl"])} | {c2} | {c3} |')
    lines += ['', "Channel figures (medians over all scenes of all pairs, at each pair's "
              "C-MIRL weights; golden = the cut-in scene at 10 m, median over the pairs' "
              'weights):', '',
              '| reading | TV_md(e*) | max pbar keep | p_LC interior | I(e*) [nats] | '
              'max_e I [nats] | spread R_inq | spread R_SI | golden I toward / back [nats] | '
              'golden v averse / indifferent [m/s] | golden TV_md |',
              '|---|---|---|---|---|---|---|---|---|---|---|']
    for n, s in summ.items():
        if not s.get('n_pairs'):
            continue
        c, g = s['channel'], s['golden']['10']
        lines.append(f'| {n} | {_f(c["tv_md_chosen"])} | {_f(c["pbar_keep_max"])} | '
                     f'{_f(c["p_lc_interior"])} | {_f(c["mi_chosen_nats"])} | '
                     f'{_f(c["mi_best_nats"])} | {_f(c["spread_inquiry"])} | '
                     f'{_f(c["spread_si"], 2)} | {_f(g["mi_toward_nats"])} / '
                     f'{_f(g["mi_back_nats"])} | {_f(g["v_averse_mps"], 2)} / '
                     f'{_f(g["v_indifferent_mps"], 2)} | {_f(g["tv_md_toward"])} |')
    lines += ['', f'Chosen by the pre-registered criterion: **{chosen or "none passes"}**.']
    return '\n'.join(lines) + '\n'
