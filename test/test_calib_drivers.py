"""The driver split (calib/drivers.py): groups that share no driver and no time window,
whole groups dealt into folds, pooled calibration on the other folds, the shipped weights on the
pairs they were not fitted on."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from comm_planner.calib import drivers as D
from comm_planner.calib import evaluate as E
from comm_planner.calib import mirl as M
from comm_planner.cli import main
from comm_planner.errors import CalibrationError

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'


def src(site: str, period: str, ego: int, obj: int, lt: int = -1, lo: int = -1) -> dict:
    return {'site': site, 'period': period, 'ego_id': ego, 'object_id': obj,
            'lead_target_id': lt, 'lead_origin_id': lo}


def test_groups_golden() -> None:
    """Worked by hand: A, B share a period; C shares B's object id (another period of the same
    site: maybe the same driver); D and E are CommonRoad scenarios of one time group (T03);
    F is alone; G has C's ids at another site (no link); H shares only a lead vehicle with F.
    Kills: ids linked across sites, the time-group link missing, -1 / 0 ids linked."""
    sources = {
        'A': src('us-101', '0750am-0805am', 1, 2),
        'B': src('us-101', '0750am-0805am', 3, 4),
        'C': src('us-101', 'USA_US101-3_1_T-1', 5, 4),
        'D': src('us-101', 'USA_US101-6_1_T-1', 10, 11),
        'E': src('us-101', 'USA_US101-28_1_T-1', 20, 21),
        'F': src('us-101', '0805am-0820am', 30, 31, lt=-1, lo=0),
        'G': src('i-80', '0400pm-0415pm', 5, 4),
        'H': src('us-101', '0820am-0835am', 40, 41, lt=31),
        'I': src('us-101', '0820am-0835am-x', 50, 51, lt=-1, lo=0),
    }
    g = D.driver_groups(sources)
    assert g == {'A': 'A', 'B': 'A', 'C': 'A', 'D': 'D', 'E': 'D', 'F': 'F', 'G': 'G',
                 'H': 'F', 'I': 'I'}


def test_groups_of_the_shipped_bags() -> None:
    """bags/: S001, S002, S008, S019 are all in NGSIM's 0750-0805 file; S022, S023 in others."""
    plan = D.plan_folds(sorted(p for p in BAGS.iterdir() if (p / 'pair.yaml').is_file()), 3)
    assert plan['groups'] == {'S001': 'S001', 'S002': 'S001', 'S008': 'S001', 'S019': 'S001',
                              'S022': 'S022', 'S023': 'S023'}
    folds = plan['kinds']['discretionary']['folds']
    assert [f['test'] for f in folds] == [['S001', 'S002', 'S008', 'S019'], ['S022'],
                                          ['S023']]
    with pytest.raises(CalibrationError, match='only 6 pair.s. in 3 group'):
        D.plan_folds(sorted(p for p in BAGS.iterdir() if (p / 'pair.yaml').is_file()), 4)


def test_assign_folds_golden() -> None:
    """Groups of 5, 4, 3, 3, 1 scenes into 2 folds, largest first to the lighter fold:
    5 -> 0; 4 -> 1; 3 -> 1 (4 < 5); 3 -> 0 (5 < 7); 1 -> 1 (7 < 8)."""
    groups = {'a': 'a', 'b': 'b', 'c': 'c', 'd': 'd', 'e': 'e'}
    sizes = {'a': 5, 'b': 4, 'c': 3, 'd': 3, 'e': 1}
    assert D.assign_folds(groups, sizes, 2) == {'a': 0, 'b': 1, 'c': 1, 'd': 0, 'e': 1}
    # ties go to the lower fold: 2, 2 -> 0, 1; then 1 -> 0
    assert D.assign_folds({'x': 'x', 'y': 'y', 'z': 'z'}, {'x': 2, 'y': 2, 'z': 1}, 2) == {
        'x': 0, 'y': 1, 'z': 0}


@given(st.dictionaries(st.text('abcdefgh', min_size=1, max_size=3),
                       st.tuples(st.integers(0, 5), st.integers(1, 60)), min_size=3,
                       max_size=25), st.integers(2, 3))
def test_folds_keep_groups_whole(pairs: dict, k: int) -> None:
    groups = {p: f'g{g}' for p, (g, _) in pairs.items()}
    sizes = {p: n for p, (_, n) in pairs.items()}
    if len(set(groups.values())) < k:
        with pytest.raises(CalibrationError):
            D.assign_folds(groups, sizes, k)
        return
    folds = D.assign_folds(groups, sizes, k)
    assert set(folds) == set(pairs)
    for p in pairs:
        for q in pairs:
            if groups[p] == groups[q]:
                assert folds[p] == folds[q]
    assert set(folds.values()) == set(range(k))      # no empty fold
    assert D.assign_folds(groups, sizes, k) == folds


@pytest.mark.slow
def test_driver_folds_on_the_shipped_bags(tmp_path: Path) -> None:
    """K = 3 on bags/: each fold's held-out pairs are none of its train pairs, the scales come
    from the train scenes only, every held-out scene is scored, and a rerun resumes."""
    out = tmp_path / 'drv'
    settings = E.EvalSettings(models=('mirl', 'cmirl'), priors=(),
                              calib=M.CalibConfig(iterations=3, sc_iterations=20))
    bags = sorted(p for p in BAGS.iterdir() if (p / 'pair.yaml').is_file())
    D.run_driver_folds(bags, out, settings, 3, workers=1)
    run, folds, shipped = D.load_driver_run(out)
    assert shipped is None and len(folds) == 3 and run['k'] == 3
    seen = []
    for f in folds:
        assert not set(f['train_pairs']) & set(f['test_pairs'])
        seen += f['test_pairs']
        n_te = sum(len(yaml.safe_load((BAGS / p / 'pair.yaml').read_text())['scenes'])
                   for p in f['test_pairs'])
        for m in f['models'].values():
            assert m['test']['n'] == n_te == len(m['scenes']['fde3'])
            assert set(m['pairs']) == set(f['test_pairs'])
            assert m['converged'] is False           # capped at 3 iterations: flagged
        # the scales are those of the train scenes alone
        tr = []
        core = E.core_config(settings)
        for p in f['train_pairs']:
            _, its = E.load_items(BAGS / p)
            tr += [(sc, 'train') for sc, s in its if s == 'train']
        scales = M.prepare(tr, core.lattice, core.features,
                           feature_scales=core.game.feature_scales).scales
        assert [f['scales'][k] for k in f['scales']] == pytest.approx(scales.tolist())
    assert sorted(seen) == [p.name for p in bags]
    mtimes = [p.stat().st_mtime_ns for p in sorted((out / 'folds').glob('*.json'))]
    D.run_driver_folds(bags, out, settings, 3, workers=1)
    assert [p.stat().st_mtime_ns for p in sorted((out / 'folds').glob('*.json'))] == mtimes


@pytest.mark.slow
def test_shipped_weights_on_pairs_not_fitted_on(tmp_path: Path) -> None:
    """A weights file fitted (by its provenance) on S001 and S022 is evaluated on the other four
    pairs; S002, S008, S019 share S001's 15-minute file, S023 shares nothing."""
    data = yaml.safe_load((REPO / 'config' / 'default_weights.yaml').read_text())
    data['provenance']['pairs'] = ['S001', 'S022']
    wf = tmp_path / 'w.yaml'
    wf.write_text(yaml.safe_dump(data))
    bags = sorted(p for p in BAGS.iterdir() if (p / 'pair.yaml').is_file())
    res = D.shipped_weights_eval(wf, bags, tmp_path / 'shipped.json')
    assert sorted(res['pairs']) == ['S002', 'S008', 'S019', 'S023']
    assert {p: r['shares_group_with_fitted'] for p, r in res['pairs'].items()} == {
        'S002': True, 'S008': True, 'S019': True, 'S023': False}
    assert all(r['n'] == 50 and r['fde3'] > 0 for r in res['pairs'].values())
    assert json.loads((tmp_path / 'shipped.json').read_text())['fitted_pairs'] == ['S001',
                                                                                  'S022']


def test_split_argument_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for bad in (['drivers'], ['drivers', '1'], ['drivers', 'x'], ['folds', '3']):
        assert main(['evaluate', str(BAGS), '--out', str(tmp_path / 'o'), '--split', *bad]) == 2
        assert 'drivers K' in capsys.readouterr().err
    assert main(['evaluate', str(BAGS), '--out', str(tmp_path / 'o'), '--split', 'drivers',
                 '9']) == 2
    assert 'in 3 group(s), fewer than K = 9' in capsys.readouterr().err
