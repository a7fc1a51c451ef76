"""The Dask distributed engine of evaluate: the same result files as the process
pool, pair by pair; resume; a worker killed mid-run loses only its pair, which is rerun.

Every cluster here is a LocalCluster bound to 127.0.0.1 (no dashboard): no other address.
"""
from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from comm_planner.calib import evaluate as E
from comm_planner.calib import mirl as M

distributed = pytest.importorskip('distributed')
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
BAGS = [REPO / 'bags' / p for p in ('S001', 'S002', 'S008')]
SETTINGS = E.EvalSettings(models=('mirl', 'cmirl'), priors=(),
                          calib=M.CalibConfig(iterations=4, sc_iterations=30))


def _strip(d: Any) -> Any:
    """A result without what may differ between runs: wall times and paths of the run."""
    if isinstance(d, dict):
        return {k: _strip(v) for k, v in d.items() if k not in ('seconds', 'timing')}
    if isinstance(d, list):
        return [_strip(v) for v in d]
    return d


def _results(out: Path) -> dict[str, Any]:
    return {f.stem: _strip(json.loads(f.read_text())) for f in sorted((out / 'pairs').glob('*'))}


@pytest.fixture(scope='module')
def pool_results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp('pool')
    E.run_many(BAGS, out, SETTINGS, workers=2)
    res = _results(out)
    assert sorted(res) == ['S001', 'S002', 'S008']
    assert all(not r.get('error') for r in res.values())
    return res


def test_local_cluster_gives_the_pools_results_and_resumes(
        tmp_path: Path, pool_results: dict[str, Any], caplog: pytest.LogCaptureFixture) -> None:
    out = tmp_path / 'dask'
    E.run_many(BAGS[:2], out, SETTINGS, local_cluster=2)
    assert _results(out) == {k: pool_results[k] for k in ('S001', 'S002')}
    stamp = (out / 'pairs' / 'S001.json').stat().st_mtime_ns
    caplog.set_level('INFO')
    E.run_many(BAGS, out, SETTINGS, local_cluster=1)          # resume: only S008 is run
    assert 'resuming: 2 of 3' in caplog.text
    assert (out / 'pairs' / 'S001.json').stat().st_mtime_ns == stamp
    assert _results(out) == pool_results


def test_a_killed_worker_loses_only_its_pair(tmp_path: Path,
                                             pool_results: dict[str, Any]) -> None:
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host='127.0.0.1', dashboard_address=None)
    client = distributed.Client(cluster)
    out = tmp_path / 'killed'
    errors: list[BaseException] = []

    def run() -> None:
        try:
            E.run_many(BAGS, out, SETTINGS, scheduler=cluster.scheduler_address)
        except BaseException as exc:     # noqa: BLE001 - reported below
            errors.append(exc)
    th = threading.Thread(target=run)
    try:
        th.start()
        victim = None
        deadline = time.monotonic() + 120
        while victim is None and time.monotonic() < deadline:
            busy = [w for w, keys in client.processing().items() if keys]
            if busy:
                victim = busy[0]
            else:
                time.sleep(0.2)
        assert victim is not None, 'no pair started on the cluster within 120 s'
        pid = client.run(os.getpid, workers=[victim])[victim]
        os.kill(pid, signal.SIGKILL)                       # the worker dies mid-pair
        th.join(timeout=600)
        assert not th.is_alive(), 'the run did not finish after a worker was killed'
        assert not errors, errors
        assert _results(out) == pool_results
    finally:
        client.close()
        cluster.close()


def test_unreachable_scheduler_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(E.CalibrationError, match='no Dask scheduler answers'):
        E.run_many(BAGS[:1], tmp_path, SETTINGS, scheduler='tcp://127.0.0.1:9')


# -- the pooled fit with its scenes on the workers (calib.shards) --------------------------------

def test_a_pooled_fit_with_its_scenes_on_a_local_cluster_equals_the_local_fit() -> None:
    """Kills: a share's sums or gradients lost, counted twice or divided by its own total; the
    scales of one share instead of the whole set; C-MIRL's fixed utilities computed anywhere
    but on the shares; an evaluation that skips a share."""
    import numpy as np
    import torch

    from comm_planner.calib import shards as SH
    from comm_planner.core.game import default_weights
    torch.set_num_threads(1)
    settings = E.EvalSettings(calib=M.CalibConfig())
    ccfg = M.CalibConfig(chunk=8)
    here = SH.local_pooled(BAGS, settings)
    there = SH.dask_pooled(BAGS, settings, '', ccfg.chunk, None, 2)
    try:
        assert isinstance(there.train, M.Shards) and there.n_train == here.n_train
        assert there.n_test == here.n_test and there.split == here.split
        assert np.allclose(there.scales, here.scales, rtol=1e-12, atol=0)
        cfg = E.game_cfg(settings, 'uniform', {})
        w0 = default_weights()
        wd = {'theta_e': w0.theta_e.numpy() * 0.4, 'theta_o': w0.theta_o.numpy() * 0.4,
              'theta_sc': np.array([1.0, 0.3, 0.2, 0.1])}
        local = M.Shards.local(here.train, chunk=ccfg.chunk)
        for a, b in ((local, there.train),
                     (local.fixed(wd, cfg), there.train.fixed(wd, cfg))):
            le_a, lo_a, g_a = a.loglik(wd, cfg)
            le_b, lo_b, g_b = b.loglik(wd, cfg)
            assert abs(le_a - le_b) <= 1e-9 and abs(lo_a - lo_b) <= 1e-9
            for k in M.W_NAMES:
                assert np.allclose(g_a[k], g_b[k], atol=1e-9, rtol=0), k
        init = (w0.theta_e.numpy(), w0.theta_o.numpy())
        fits = []
        for pooled in (here, there):
            m = M.fit_mirl(pooled.train, init, cfg, ccfg)
            c = M.fit_cmirl(pooled.train, m, cfg, ccfg)
            assert m.converged and c.converged
            fits.append((m, c, pooled.evaluate((c.theta_e, c.theta_o, c.theta_sc), cfg, '')))
        (m1, c1, e1), (m2, c2, e2) = fits
        assert abs(m1.train_ll - m2.train_ll) <= 1e-9 and abs(c1.train_ll - c2.train_ll) <= 1e-9
        for a, b in ((c1.theta_e, c2.theta_e), (c1.theta_o, c2.theta_o),
                     (c1.theta_sc, c2.theta_sc)):
            assert np.allclose(a, b, atol=1e-6, rtol=0)
        for sp in ('train', 'test'):
            assert e1[sp]['n'] == e2[sp]['n'] > 0
            for k in ('fde3', 'h'):
                assert abs(e1[sp][k] - e2[sp][k]) <= 1e-6, (sp, k)
    finally:
        there.close()


def test_a_pooled_fit_on_a_cluster_needs_lbfgs(tmp_path: Path) -> None:
    from comm_planner.cli import main
    out = tmp_path / 'w.yaml'
    rc = main(['calibrate', str(REPO / 'bags'), '--pairs', 'S001', '--out', str(out),
               '--local-cluster', '1', '--optimizer', 'adam'])
    assert rc == 2 and not out.exists()


def test_a_worker_lost_during_a_pooled_fit_is_a_clear_error() -> None:
    """A share's tasks are pinned to its worker; when that worker dies, the next evaluation
    says so instead of waiting for it forever."""
    import numpy as np

    from comm_planner.calib import shards as SH
    from comm_planner.core.game import default_weights
    settings = E.EvalSettings(calib=M.CalibConfig())
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host='127.0.0.1', dashboard_address=None)
    client = distributed.Client(cluster)
    pooled = SH.dask_pooled(BAGS[:2], settings, '', None, cluster.scheduler_address, 0)
    try:
        w0 = default_weights()
        wd = {'theta_e': w0.theta_e.numpy(), 'theta_o': w0.theta_o.numpy(),
              'theta_sc': np.array([1.0, 0.0, 0.0, 0.0])}
        cfg = E.game_cfg(settings, 'uniform', {})
        assert isinstance(pooled.train, M.Shards)
        pooled.train.loglik(wd, cfg)
        victim = sorted(client.scheduler_info()['workers'])[0]
        pid = client.run(os.getpid, workers=[victim])[victim]
        os.kill(pid, signal.SIGKILL)
        t = time.monotonic()
        with pytest.raises(E.CalibrationError, match='left the cluster|lost share'):
            pooled.train.loglik(wd, cfg)
        assert time.monotonic() - t < 120
    finally:
        pooled.close()
        client.close()
        cluster.close()
