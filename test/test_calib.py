"""C-MIRL calibration (comm_planner/calib): a small real calibration on the shipped sample bags,
the nesting of C-MIRL over MIRL, determinism, and every bad input the issue lists."""
from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from comm_planner.calib import evaluate as E
from comm_planner.calib import mirl as M
from comm_planner.cli import main
from comm_planner.core import game as G
from comm_planner.errors import CalibrationError
from comm_planner.io.weights import load_weights, save_weights
from comm_planner.resources import shown_path

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'
PAIRS = ('S001', 'S002')


@pytest.fixture(scope='module')
def prepared() -> M.Prepared:
    """10 scenes of S001 (7 train, 3 test as the pair record says), features computed once."""
    torch.set_num_threads(1)
    rec, items = E.load_items(BAGS / 'S001')
    tr = [it for it in items if it[1] == 'train'][:7]
    te = [it for it in items if it[1] == 'test'][:3]
    core = E.core_config(E.EvalSettings())
    return M.prepare(tr + te, core.lattice, core.features)


@pytest.fixture(scope='module')
def cfg() -> G.GameConfig:
    return E.game_cfg(E.EvalSettings(), 'bimodal', {})


def _init() -> tuple[np.ndarray, np.ndarray]:
    w = G.default_weights()
    return w.theta_e.numpy(), w.theta_o.numpy()


def test_prepare_computes_each_scene_once_with_set_scales(prepared: M.Prepared) -> None:
    assert len(prepared.train) == 7 and len(prepared.test) == 3
    from comm_planner.core.features import feature_scales
    np.testing.assert_allclose(prepared.scales,
                               feature_scales([s.features for s in prepared.scenes]))
    s = prepared.scenes[0]
    assert s.tensors_for('') is s.tensors                    # cached, never rebuilt
    assert s.tensors_for('no_md') is s.tensors_for('no_md')
    assert float(s.tensors_for('no_md').f_e[..., -1].abs().max()) == 0.0


def test_cached_utilities_give_plays_choice(prepared: M.Prepared, cfg: G.GameConfig) -> None:
    """C-MIRL's theta_sc stage caches F at theta_sc = [1, 0, 0, 0]; F must not depend on
    theta_sc, so the choice from the cached F equals a full play at any theta_sc."""
    rng = np.random.default_rng(0)
    te, to = _init()
    for s in prepared.scenes[:3]:
        cached = G.play(s.tensors, M.make_weights(te, to, M.SC_MIRL), cfg).F
        tsc = rng.normal(size=4)
        res = G.play(s.tensors, M.make_weights(te, to, tsc), cfg)
        mine = G.ego_log_probs(cached, torch.tensor(tsc))
        torch.testing.assert_close(mine, res.log_p_ego, rtol=0, atol=1e-12)


def test_mirl_raises_likelihood_and_cmirl_nests_it(prepared: M.Prepared,
                                                   cfg: G.GameConfig) -> None:
    ccfg = M.CalibConfig(iterations=8, sc_iterations=60)
    fit = M.fit_mirl(prepared.train, _init(), cfg, ccfg)
    lg = fit.logs[0]
    assert lg.iterations == 8 and len(lg.objective) == 9
    assert fit.train_ll > fit.start_ll + 0.05          # the log-likelihood rises
    assert fit.theta_e[6] == -10.0                     # collision stays fixed
    assert fit.theta_e[4] <= -0.01 and fit.theta_e[7] <= -0.01   # caps hold
    np.testing.assert_array_equal(fit.theta_sc, M.SC_MIRL)
    # the reported train LL is the LL of the returned weights
    le, lo = M.train_loglik(prepared.train, (fit.theta_e, fit.theta_o, fit.theta_sc), cfg)
    assert le + lo == pytest.approx(fit.train_ll, abs=1e-9)
    c = M.fit_cmirl(prepared.train, fit, cfg, ccfg)
    assert c.start_ll == pytest.approx(fit.train_ll, abs=1e-9)   # C-MIRL starts at MIRL
    assert c.train_ll >= fit.train_ll - 1e-12                    # ... and can only be better
    np.testing.assert_array_equal(c.theta_e, fit.theta_e)        # hierarchical: theta_sc only
    le, lo = M.train_loglik(prepared.train, (c.theta_e, c.theta_o, c.theta_sc), cfg)
    assert le + lo == pytest.approx(c.train_ll, abs=1e-9)


def test_calibration_is_deterministic(prepared: M.Prepared, cfg: G.GameConfig) -> None:
    ccfg = M.CalibConfig(iterations=3)
    a = M.fit_mirl(prepared.train[:3], _init(), cfg, ccfg)
    b = M.fit_mirl(prepared.train[:3], _init(), cfg, ccfg)
    np.testing.assert_array_equal(a.theta_e, b.theta_e)
    np.testing.assert_array_equal(a.theta_o, b.theta_o)
    assert a.logs[0].objective == b.logs[0].objective


def test_nesting_violation_is_reported_as_a_bug() -> None:
    with pytest.raises(CalibrationError, match='fell from .* this is a bug'):
        M.check_nests(-3.0, -3.0, -3.1, 'theta_sc stage')
    with pytest.raises(CalibrationError, match='do not nest'):
        M.check_nests(-3.2, -3.0, -3.0, 'theta_sc stage')
    M.check_nests(-3.0, -3.0, -3.0, 'theta_sc stage')


def test_nan_objective_and_gradient_stop(prepared: M.Prepared, cfg: G.GameConfig) -> None:
    s = prepared.train[0]
    bad = dataclasses.replace(s, tensors=dataclasses.replace(
        s.tensors, f_e0=torch.full_like(s.tensors.f_e0, float('nan'))))
    with pytest.raises(CalibrationError, match='objective is nan'):
        M.fit_mirl([bad] + prepared.train[1:3], _init(), cfg, M.CalibConfig(iterations=2))
    x = torch.zeros(2, dtype=torch.float64, requires_grad=True)

    def closure() -> tuple[torch.Tensor, torch.Tensor]:   # finite value, infinite gradient
        return torch.sqrt(x ** 2 + 0.0).sum() * 0 + torch.sqrt(x).sum(), torch.zeros(())
    with pytest.raises(CalibrationError, match='non-finite gradient'):
        M._adam_loop({'x': x}, closure, {'x': torch.zeros(2, dtype=torch.float64)},
                     M.CalibConfig(), 3, 'mirl', 1)


def test_too_few_train_scenes(prepared: M.Prepared, cfg: G.GameConfig) -> None:
    with pytest.raises(CalibrationError, match='too short for calibration'):
        M.fit_mirl(prepared.train[:2], _init(), cfg, M.CalibConfig(min_train_scenes=3))


def test_held_weights_keep_their_init_value(prepared: M.Prepared, cfg: G.GameConfig) -> None:
    """fit_mirl's `held` (parameter recovery): the held weights stay at their init value (not
    scaled), the others move; a bad name and Adam are refused."""
    te, to = _init()
    held = ('theta_e.md', 'theta_o.accel_x')
    fit = M.fit_mirl(prepared.train[:3], (te, to), cfg, M.CalibConfig(iterations=3), held=held)
    assert fit.theta_e[8] == te[8] and fit.theta_o[1] == to[1]
    assert fit.theta_e[0] != 0.1 * te[0] and fit.theta_o[2] != 0.1 * to[2]
    for bad in ('theta_e.collision', 'theta_sc.si', 'theta_o.nope', 'speed'):
        with pytest.raises(CalibrationError, match='held weight'):
            M.fit_mirl(prepared.train[:3], (te, to), cfg, M.CalibConfig(iterations=1),
                       held=(bad,))
    with pytest.raises(CalibrationError, match='need optimizer lbfgs'):
        M.fit_mirl(prepared.train[:3], (te, to), cfg,
                   M.CalibConfig(iterations=1, optimizer='adam'), held=held)


# ---- the commands, end to end -------------------------------------------------------------------

@pytest.fixture(scope='module')
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('calib') / 'w.yaml'
    rc = main(['calibrate', str(BAGS), '--pairs', *PAIRS, '--out', str(out), '--model', 'cmirl',
               '--iterations', '6', '--sc-iterations', '80'])
    assert rc == 0
    return out


@pytest.mark.slow
def test_calibrate_two_pairs_writes_a_loadable_weights_file(calibrated: Path) -> None:
    wf = load_weights(calibrated, models=('cmirl',))
    stages = {s['stage']: s for s in wf.log['stages']}
    assert stages['mirl']['ll_best'] > stages['mirl']['ll_start']      # likelihood rises
    assert stages['mirl']['iterations'] == 6
    assert wf.log['train_ll'] >= wf.log['mirl_train_ll']               # C-MIRL >= MIRL
    assert stages['cmirl_sc']['ll_start'] == pytest.approx(wf.log['mirl_train_ll'], abs=1e-9)
    assert wf.provenance['pairs'] == list(PAIRS)
    for pid in PAIRS:
        rec = yaml.safe_load((BAGS / pid / 'pair.yaml').read_text())
        assert wf.provenance['split'][pid]['train'] == \
            [s['index'] for s in rec['scenes'] if s['split'] == 'train']
    assert wf.provenance['scenes']['train'] == 70
    assert wf.game['prior'] == 'bimodal'          # discretionary pairs: the paper's prior
    assert all(v > 0 for v in wf.scales.values())
    # the planner side reads it back into the core's types
    from comm_planner.io.weights import to_core
    w, core, scales = to_core(wf)
    assert core.game.prior_md.name == 'bimodal'
    torch.testing.assert_close(w.theta_sc, torch.tensor(wf.theta_sc_array))


def test_bad_bag_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / 'empty'
    empty.mkdir()
    assert main(['calibrate', str(empty), '--out', str(tmp_path / 'w.yaml')]) == 2
    assert 'empty' in capsys.readouterr().err
    assert main(['calibrate', str(tmp_path / 'nope'), '--out', str(tmp_path / 'w.yaml')]) == 2
    assert 'no such folder' in capsys.readouterr().err
    # a bag whose record holds no scenes
    noscenes = tmp_path / 'bags' / 'S001'
    shutil.copytree(BAGS / 'S001', noscenes)
    rec = yaml.safe_load((noscenes / 'pair.yaml').read_text())
    (noscenes / 'pair.yaml').write_text(yaml.safe_dump({**rec, 'scenes': []}, sort_keys=False))
    assert main(['calibrate', str(noscenes), '--out', str(tmp_path / 'w.yaml')]) == 2
    assert 'no scenes' in capsys.readouterr().err
    # a pair too short to calibrate: 2 scenes (1 train)
    (noscenes / 'pair.yaml').write_text(yaml.safe_dump({**rec, 'scenes': rec['scenes'][:2]},
                                                       sort_keys=False))
    assert main(['calibrate', str(noscenes), '--out', str(tmp_path / 'w.yaml'),
                 '--iterations', '1']) == 2
    assert 'too short' in capsys.readouterr().err
    assert not (tmp_path / 'w.yaml').exists()       # a failed run leaves no weights file


@pytest.mark.slow
def test_weights_of_another_model_or_format(calibrated: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    args = ['evaluate', str(BAGS), '--pairs', 'S001', '--out', str(tmp_path / 'r'),
            '--fixed', '--models', 'mirl', '--weights']
    assert main(args + [str(calibrated)]) == 2
    assert "model 'cmirl'" in capsys.readouterr().err
    old = tmp_path / 'old.yaml'
    data = yaml.safe_load(calibrated.read_text())
    old.write_text(yaml.safe_dump({**data, 'format': 'comm_planner.weights/0'}))
    assert main(args + [str(old)]) == 2
    assert 'older than' in capsys.readouterr().err


@pytest.mark.slow
def test_evaluate_resumes_and_report(tmp_path: Path, calibrated: Path) -> None:
    out = tmp_path / 'res'
    settings = E.EvalSettings(models=('mirl', 'cmirl', 'no_pride'), priors=('bimodal',),
                              calib=M.CalibConfig(iterations=3, sc_iterations=40))
    files = E.run_many([BAGS / 'S001'], out, settings, workers=1)
    r = json.loads(files[0].read_text())
    assert set(r['models']) == {'mirl@bimodal', 'cmirl@bimodal', 'no_pride@bimodal'}
    for key in ('cmirl@bimodal', 'no_pride@bimodal'):
        assert r['models'][key]['nests'] and \
            r['models'][key]['train_ll'] >= r['models'][key]['mirl_train_ll']
    m = r['models']['mirl@bimodal']
    assert m['train']['n'] == 35 and m['test']['n'] == 15
    assert 0 < m['test']['fde3'] <= m['test']['fde1'] + 1e-12   # best of 3 <= top 1
    mtime = files[0].stat().st_mtime_ns
    E.run_many([BAGS / 'S001'], out, settings, workers=1)      # resume: nothing redone
    assert files[0].stat().st_mtime_ns == mtime
    other = dataclasses.replace(settings, priors=('uniform',))
    with pytest.raises(CalibrationError, match='other settings'):
        E.run_many([BAGS / 'S001'], out, other, workers=1)
    # extra variants on the same MIRL (--mirl-from): C-MIRL is reproduced bit for bit
    diag = tmp_path / 'diag'
    d_settings = dataclasses.replace(settings, models=('mirl', 'cmirl', 'mirl_si'), priors=(),
                                     mirl_from=str(out))
    d = json.loads(E.run_many([BAGS / 'S001'], diag, d_settings, workers=1)[0].read_text())
    assert d['models']['cmirl@bimodal']['theta_sc'] == r['models']['cmirl@bimodal']['theta_sc']
    assert d['models']['mirl_si@bimodal']['theta_sc']['pride'] == 0.0
    assert main(['report', str(out), '--out', str(tmp_path / 'rep'), '--extra', str(diag)]) == 0
    text = (tmp_path / 'rep' / 'README.md').read_text()
    assert '| C-MIRL |' in text and '1.005' in text          # ours beside the paper's
    assert 'MIRL + fitted θ_SI' in text
    assert 'with a worse value: **0**' in text
    # MIRL was capped at 3 iterations: every fit on it is flagged, never silently used
    assert 'mirl@bimodal' in r['not_converged'] and 'cmirl@bimodal' in r['not_converged']
    assert r['models']['mirl@bimodal']['log'][0]['stopped'] == 'max_iterations'
    assert 'Fits that did not converge: **' in text and 'Fits that did not converge: **0**' \
        not in text
    conv = (tmp_path / 'rep' / 'convergence.md').read_text()
    assert '| S001 | mirl@bimodal | mirl | 3 |' in conv and '**NO** | max_iterations' in conv
    # where the choice comes from is reported for one pair too (no paired claim: they need 2)
    assert '## Where the choice comes from' in text and '![choice](choice.png)' in text
    assert '| C-MIRL | 50 |' in text
    summary = json.loads((tmp_path / 'rep' / 'summary.json').read_text())
    assert 'uncertainty' in summary
    # the provenance README's results section cites: the run and the code revision
    assert summary['provenance']['runs'] == [shown_path(out), shown_path(diag)]
    assert summary['provenance']['code_revision']
    # the capped MIRL fit is counted as not converged in what README reports
    from comm_planner.calib.readme_results import fits_converged
    done, fits = fits_converged(conv)
    assert fits == conv.count('\n| S001 |') and done < fits
    for png in ('fde_per_model.png', 'theta_sc.png', 'case.png', 'choice.png'):
        assert (tmp_path / 'rep' / png).read_bytes()[:4] == b'\x89PNG'
    # a per-pair model can be written as a weights file
    wf = E.weights_file_from(r['models']['cmirl@bimodal'], r['scales'], {'pairs': ['S001']},
                             'test')
    save_weights(wf, tmp_path / 'pair.yaml')
    assert load_weights(tmp_path / 'pair.yaml').model == 'cmirl'
