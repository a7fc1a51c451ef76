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
