"""Train/test separation of calibration: a test scene's human choice cannot change the fitted
weights, through the two entry points (`comm-planner calibrate`, and `evaluate`'s per-pair run).

The human motion of chosen scenes is moved (end point 12 m further and one lane over, so another
lattice candidate matches) where every loader gets its scenes (io.scenes.LoadedPair.scene);
features and normalisation scales do not depend on the human motion, so with the test scenes
moved the weights must be bit for bit the same, and with one train scene moved they must not.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from comm_planner.calib import evaluate as E
from comm_planner.calib import mirl as M
from comm_planner.cli import main
from comm_planner.io import scenes as S
from comm_planner.io.weights import load_weights

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / 'bags' / 'S001'
RECORD = yaml.safe_load((BAG / 'pair.yaml').read_text())
TRAIN = [s['index'] for s in RECORD['scenes'] if s['split'] == 'train']
TEST = [s['index'] for s in RECORD['scenes'] if s['split'] == 'test']
ITER = ['--iterations', '4', '--sc-iterations', '15']


def _move_humans(monkeypatch: pytest.MonkeyPatch, indices: list[int]) -> None:
    original = S.LoadedPair.scene

    def scene(self: S.LoadedPair, i: int):   # noqa: ANN202
        sc = original(self, i)
        if i not in indices:
            return sc
        ramp = np.linspace(0.0, 1.0, len(sc.ego_future))[:, None]
        import dataclasses
        return dataclasses.replace(sc, ego_future=sc.ego_future + ramp * [12.0, -3.7],
                                   obj_future=sc.obj_future + ramp * [-9.0, 0.0])
    monkeypatch.setattr(S.LoadedPair, 'scene', scene)


def _calibrate(tmp_path: Path, name: str) -> tuple[np.ndarray, ...]:
    out = tmp_path / f'{name}.yaml'
    assert main(['calibrate', str(BAG), '--out', str(out), '--model', 'cmirl', *ITER]) == 0
    wf = load_weights(out)
    return wf.theta_e_array, wf.theta_o_array, wf.theta_sc_array


def test_calibrate_ignores_the_test_scenes_humans(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Kills: `calibrate` fitting MIRL or C-MIRL on train + test scenes (or on the test scenes),
    and a split read from anywhere but the pair record."""
    torch.set_num_threads(1)
    base = _calibrate(tmp_path, 'base')
    with monkeypatch.context() as mp:
        _move_humans(mp, TEST)
        moved_test = _calibrate(tmp_path, 'moved_test')
    for a, b in zip(base, moved_test, strict=True):
        np.testing.assert_array_equal(a, b)
    with monkeypatch.context() as mp:   # the control: the same move on train scenes shows
        _move_humans(mp, TRAIN[:6])
        moved_train = _calibrate(tmp_path, 'moved_train')
    assert not np.array_equal(base[0], moved_train[0])


def test_evaluate_fits_only_train_scenes_and_scores_test_scenes(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Kills: evaluate's per-pair run fitting MIRL / C-MIRL on train + test scenes. With the test
    scenes' humans moved, every fitted weight stays the same while the test metrics change (so
    the move did reach the test scenes) and the train metrics stay."""
    torch.set_num_threads(1)
    settings = E.EvalSettings(models=('mirl', 'cmirl'), priors=(),
                              calib=M.CalibConfig(iterations=4, sc_iterations=15))
    base = E.run_pair(BAG, settings)
    with monkeypatch.context() as mp:
        _move_humans(mp, TEST)
        moved = E.run_pair(BAG, settings)
    for key, m in base['models'].items():
        for th in ('theta_e', 'theta_o', 'theta_sc'):
            assert moved['models'][key][th] == m[th], (key, th)
        assert moved['models'][key]['train'] == m['train']
        assert moved['models'][key]['test']['h'] != m['test']['h']
        assert moved['models'][key]['test']['fde3'] != m['test']['fde3']
