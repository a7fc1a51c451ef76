"""A pooled calibration's scenes in shares: in this process, or held by the workers of a Dask
cluster so that the pooled loss and its gradient are data-parallel (docs/calibration.md,
"A pooled fit on a cluster").

On a cluster every pair bag is one share: a worker reads the bag and computes its scenes'
features (calib.evaluate's per-pair features job), reports the sums the normalisation scales
need (core.features.feature_scale_sums) and keeps the features; with the scales of the whole
set, it builds the pair's calibration scenes and tensors and keeps them (mirl.Shard). The
client holds only small records: every evaluation of J sends the weights to each share and adds
the shares' sums and gradients in the bags' order (mirl.Shards), C-MIRL's fixed utilities are
computed and kept on the workers, and the evaluation after the fit gathers per-scene metrics.
A worker's memory is its shares' scenes; the client's, the weights and the records.
"""
from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from comm_planner.calib import mirl
from comm_planner.core.features import feature_scale_sums, scales_from_sums
from comm_planner.errors import CalibrationError

log = logging.getLogger(__name__)


@dataclass
class Pooled:
    """The scenes of a pooled fit, wherever they are held.

    train: what mirl.fit_mirl / fit_cmirl take (the train scenes, or Shards of them on a
    cluster); evaluate(w, cfg, feature_variant) -> the summary by split of calib.evaluate.
    summarise over every scene; close() releases a cluster's shares.
    """

    train: Sequence[mirl.CalibScene] | mirl.Shards
    n_train: int
    n_test: int
    scales: np.ndarray
    split: dict[str, Any]               # pair -> {'kind', 'train': [index], 'test': [index]}
    kinds: set[str]
    dropped: list[str]
    feature_ms: float                   # mean feature time per scene [ms]
    evaluate: Callable[[tuple[Any, Any, Any], Any, str], dict[str, Any]]
    close: Callable[[], None] = field(default=lambda: None)


def _split_record(rec: Any, items: Sequence[tuple[Any, str]]) -> dict[str, Any]:
    return {'kind': rec.kind, 'train': [s.index for s, sp in items if sp == 'train'],
            'test': [s.index for s, sp in items if sp == 'test']}


def local_pooled(bags: Sequence[Path], settings: Any, workers: int = 1) -> Pooled:
    """Every bag's scenes in this process (features on a process pool with workers > 1)."""
    from comm_planner.calib import evaluate as evaluation
    core = evaluation.core_config(settings)
    items: list[Any] = []
    feats: list[Any] = []
    split: dict[str, Any] = {}
    kinds: set[str] = set()
    for rec, its, fx in evaluation.bag_features(bags, settings, workers):
        items += its
        feats += fx
        kinds.add(rec.kind)
        split[rec.pair_id] = _split_record(rec, its)
    prep = mirl.prepare(items, core.lattice, core.features, features=feats,
                        feature_scales=core.game.feature_scales)

    def evaluate(w: tuple[Any, Any, Any], cfg: Any, feature_variant: str) -> dict[str, Any]:
        return evaluation.evaluate_model(prep.scenes, w, cfg, feature_variant)[0]
    return Pooled(prep.train, len(prep.train), len(prep.test), prep.scales, split, kinds,
                  prep.dropped, 1e3 * float(np.mean(prep.feature_s_per_scene)), evaluate)


# ---- the shares on a cluster's workers --------------------------------------------------------

def _bag_features(bag: str, settings_json: dict[str, Any]) -> dict[str, Any]:
    """Worker: a bag's items and features (kept on the worker), its split record and the sums
    of its usable scenes' feature magnitudes."""
    from comm_planner.calib.evaluate import pair_features
    rec, items, fx = pair_features(bag, settings_json)
    usable, f_times, dropped = mirl.usable_features(items, fx)
    total, count = feature_scale_sums([u[2] for u in usable])
    return {'rec': rec, 'split': _split_record(rec, items), 'items': items, 'features': fx,
            'n_usable': len(usable), 'total': total, 'count': count, 'f_times': f_times,
            'dropped': dropped}


def _records(bf: dict[str, Any]) -> dict[str, Any]:
    """Worker: what the client needs of _bag_features (not the scenes and features)."""
    return {k: v for k, v in bf.items() if k not in ('items', 'features')}


def _bag_share(bf: dict[str, Any], scales: np.ndarray, settings_json: dict[str, Any],
               feature_variant: str, chunk: int | None) -> mirl.Shard:
    """Worker: the bag's calibration scenes with the scales of the whole set, as a share."""
    from comm_planner.calib import evaluate as evaluation
    if not bf['n_usable']:
        return mirl.Shard([], feature_variant, chunk)
    core = evaluation.core_config(evaluation.EvalSettings.from_json(settings_json))
    prep = mirl.prepare(bf['items'], core.lattice, core.features, scales=scales,
                        features=bf['features'], feature_scales=core.game.feature_scales)
    return mirl.Shard(prep.train, feature_variant, chunk, scenes=prep.scenes)


def _share_info(share: mirl.Shard) -> tuple[int, float, int]:
    return share.n, share.total, sum(1 for s in share.scenes if s.split == 'test')


def _call(share: Any, method: str, args: tuple[Any, ...]) -> Any:
    """Worker: share.method(*args), single-threaded torch (a worker is one core)."""
    import torch
    torch.set_num_threads(1)
    return getattr(share, method)(*args)


def _evaluate_share(share: mirl.Shard, w: tuple[Any, Any, Any], cfg: Any,
                    feature_variant: str) -> list[dict[str, Any]]:
    """Worker: the per-scene metrics of the share's scenes (calib.evaluate.evaluate_model)."""
    from comm_planner.calib import evaluate as evaluation
    if not share.scenes:
        return []
    return evaluation.evaluate_model(share.scenes, w, cfg, feature_variant)[1]


def _holders(client: Any, futs: Sequence[Any]) -> list[str]:
    """The worker holding each future's data (the first, where Dask keeps copies)."""
    who = client.who_has(list(futs))
    out = []
    for f in futs:
        holders = who.get(f.key) or ()
        if not holders:
            raise CalibrationError(f'the cluster lost share {f.key} (its worker died); rerun '
                                   'the calibration.')
        out.append(sorted(holders)[0])
    return out


def _settled(client: Any, futs: list[Any], where: Sequence[str], poll_s: float = 5.0
             ) -> list[Any]:
    """futs once all are done; CalibrationError when a worker that holds a share has left the
    cluster (its tasks are pinned there and would wait for it forever)."""
    from distributed import wait
    while True:
        try:
            wait(futs, timeout=poll_s)
            return futs
        except TimeoutError:
            alive = set(client.scheduler_info()['workers'])
            gone = sorted(set(where) - alive)
            if gone:
                raise CalibrationError(f'worker(s) {", ".join(gone)} left the cluster with '
                                       "their pairs' scenes; rerun the calibration.") from None


def dask_shards(client: Any, shares: Sequence[Any], n: int, total: float) -> mirl.Shards:
    """mirl.Shards of shares held on a cluster (futures): each call runs on the worker that
    holds its share (pinned: a share never travels) and only its small result comes back;
    derived shares (C-MIRL's fixed utilities) stay on the same workers."""
    futs = list(shares)
    where = _holders(client, futs)

    def submit(method: str, args: tuple[Any, ...]) -> list[Any]:
        return [client.submit(_call, f, method, args, pure=False, workers=[w],
                              allow_other_workers=False) for f, w in zip(futs, where, strict=True)]

    def call(method: str, args: tuple[Any, ...]) -> list[Any]:
        return list(client.gather(_settled(client, submit(method, args), where)))

    def derive(method: str, args: tuple[Any, ...]) -> mirl.Shards:
        new = _settled(client, submit(method, args), where)
        for f in new:
            if f.status == 'error':
                f.result()                  # raises the share's error here
        return dask_shards(client, new, n, total)
    return mirl.Shards(call, n, total, derive)


def deal(bags: Sequence[Path], workers: Sequence[str]) -> list[str]:
    """A worker for each bag, balancing the workers' numbers of scenes (pair.yaml's count;
    largest bag first, each to the least loaded worker): a worker's memory is its scenes."""
    from comm_planner.io.bagio import load_record
    sizes = [int(load_record(Path(b)).counts.get('scenes', 1)) for b in bags]
    load = dict.fromkeys(workers, 0)
    out = [''] * len(bags)
    for i in sorted(range(len(bags)), key=lambda i: (-sizes[i], i)):
        w = min(workers, key=lambda w: (load[w], w))
        out[i] = w
        load[w] += sizes[i]
    return out


def dask_pooled(bags: Sequence[Path], settings: Any, feature_variant: str, chunk: int | None,
                scheduler: str | None, local_cluster: int) -> Pooled:
    """Every bag a share on the Dask cluster at `scheduler` (or a LocalCluster of
    `local_cluster` workers); the client keeps only records (module docstring)."""
    from comm_planner.calib import evaluate as evaluation
    client, cluster = evaluation.dask_client(scheduler, local_cluster)
    try:
        sj = settings.to_json()
        # each bag pinned to a worker (a share is computed and kept where its features are;
        # Dask's own placement piles the first tasks onto one worker)
        workers = sorted(client.scheduler_info()['workers'])
        if not workers:
            raise CalibrationError('the Dask cluster has no workers; start some (dask worker '
                                   'ADDRESS) or use --local-cluster N.')
        feats = [client.submit(_bag_features, str(b), sj, pure=False, workers=[w],
                               allow_other_workers=False)
                 for b, w in zip(bags, deal(bags, workers), strict=True)]
        small = client.gather([client.submit(_records, f, pure=False) for f in feats])
        if not any(s['n_usable'] for s in small):
            raise CalibrationError('no usable scenes: every scene lacks logged human motion '
                                   'or a lattice match (' + '; '.join(
                                       d for s in small for d in s['dropped'][:3]) + ').')
        total = np.sum([s['total'] for s in small], axis=0)
        scales = scales_from_sums(total, int(sum(s['count'] for s in small)))
        from distributed import wait
        wait(feats)
        shares = [client.submit(_bag_share, f, scales, sj, feature_variant, chunk, pure=False,
                                workers=[w], allow_other_workers=False)
                  for f, w in zip(feats, _holders(client, feats), strict=True)]
        info = client.gather([client.submit(_share_info, s, pure=False) for s in shares])
        del feats              # the features now live only in the shares' scenes
    except BaseException:
        client.close()
        if cluster is not None:
            cluster.close()
        raise
    split: dict[str, Any] = {}
    kinds: set[str] = set()
    dropped: list[str] = []
    f_times: list[float] = []
    for s in small:
        kinds.add(s['rec'].kind)
        split[s['rec'].pair_id] = s['split']
        dropped += s['dropped']
        f_times += s['f_times']
    n_train = int(sum(i[0] for i in info))
    shards = dask_shards(client, shares, n_train, float(sum(i[1] for i in info)))

    def evaluate(w: tuple[Any, Any, Any], cfg: Any, fv: str) -> dict[str, Any]:
        per = client.gather([client.submit(_evaluate_share, s, w, cfg, fv, pure=False,
                                           workers=[h], allow_other_workers=False)
                             for s, h in zip(shares, _holders(client, shares), strict=True)])
        return evaluation.summarise([m for p in per for m in p])

    def close() -> None:
        client.close()
        if cluster is not None:
            cluster.close()
    log.info('pooled fit on the cluster: %d pair(s) as shares, %d train scenes', len(bags),
             n_train)
    return Pooled(shards, n_train, int(sum(i[2] for i in info)), scales, split, kinds, dropped,
                  1e3 * float(np.mean(f_times)) if f_times else float('nan'), evaluate, close)
