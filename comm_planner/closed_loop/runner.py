"""Closed-loop episodes in a process pool: jobs, JSON per episode, resume, progress.

A job is (pair bag, weights file, object model, true theta_THWF or None, seed). Its result
goes to OUT/episodes/<variant>/<object>/<pair>-s<seed>.json with the job's settings; a later run
with the same OUT skips every job whose file exists with the same settings (resume).

Each worker runs its jobs in batches of up to `batch` episodes in lock-step
(core/batch_sim.py: one game per step for the batch; the same episodes as one by one, to
rounding); SUMO episodes run one at a time (one libsumo simulation per process). A batch's
episodes are written as each ends.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from collections.abc import Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from comm_planner.closed_loop import DEFAULT_BATCH
from comm_planner.errors import CommPlannerError, ConfigError
from comm_planner.interrupts import worker_pool
from comm_planner.io.files import atomic_write_text, json_ready

log = logging.getLogger('comm_planner.simulate')


@dataclass(frozen=True)
class Job:
    bag: str
    pair_id: str
    variant: str            # label of the weights file
    weights: str            # path ('' = shipped default)
    object_model: str
    true_thwf: float | None
    seed: int
    sim: dict[str, Any]     # further SimConfig fields (duration_s, belief_mode, ...)
    core_config: str = ''
    planner: tuple[tuple[str, Any], ...] = ()   # planner settings (inputs.PLANNER_SETTINGS)
    world: str = 'pure'     # 'pure' (core.sim.PureWorld) or 'sumo' (closed_loop.sumo_world)
    world_settings: tuple[tuple[str, Any], ...] = ()   # SumoSettings fields

    @property
    def ego(self) -> str:
        """Who drives the ego: 'planner', or a rule-based driver (simulate --baselines)."""
        return str(dict(self.planner).get('ego', 'planner'))

    @property
    def batchable(self) -> bool:
        """Runs in a batch of the lock-step loop: the planner in the pure world (a rule-based
        ego plays no game, a SUMO episode holds the process's one simulation)."""
        return self.world == 'pure' and self.ego == 'planner'

    @property
    def object_label(self) -> str:
        label = (self.object_model if self.true_thwf is None
                 else f'{self.object_model}_thwf{self.true_thwf:+.2f}')
        return label if self.world == 'pure' else f'{label}@{self.world}'

    def key(self) -> dict[str, Any]:
        """What the episode depends on; its digest names the episode for resuming. The core
        configuration's bytes are in it (the shipped config/core.yaml when none is given), so
        an episode planned under other gate or lattice settings is not taken for this one."""
        from comm_planner.io.model import CORE_YAML
        k = {'bag': self.bag, 'variant': self.variant, 'weights': self.weights,
             'weights_sha': _sha(self.weights), 'object_model': self.object_model,
             'true_thwf': self.true_thwf, 'seed': self.seed, 'sim': self.sim,
             'core_config': self.core_config,
             'core_sha': _sha(self.core_config or str(CORE_YAML)), 'planner': dict(self.planner)}
        if self.world != 'pure':
            k['world'] = {'name': self.world, **dict(self.world_settings)}
        return k

    def make_world(self) -> Any:
        """The episode's world (None: core.sim's pure world)."""
        if self.world == 'pure':
            return None
        from comm_planner.closed_loop.sumo_world import SumoSettings, SumoWorld
        return SumoWorld(SumoSettings(**dict(self.world_settings)))

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.key(), sort_keys=True).encode()).hexdigest()[:16]

    def path(self, out: Path) -> Path:
        return out / 'episodes' / self.variant / self.object_label / \
            f'{self.pair_id}-s{self.seed}.json'


def _sha(path: str) -> str:
    if not path:
        return ''
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]
    except OSError:
        return ''


def run_job(job: Job) -> dict[str, Any]:
    """One episode (in a worker): the record of core.sim.Episode.run plus the job."""
    import torch

    from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
    from comm_planner.core.sim import Episode, SimConfig
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    model, wdesc = load_sim_model(job.weights or None, job.core_config or None,
                                  dict(job.planner))
    cfg = SimConfig(object_model=job.object_model, true_thwf=job.true_thwf, seed=job.seed,
                    ego=job.ego, **job.sim)
    rec = Episode(load_episode_input(job.bag), model, cfg, world=job.make_world()).run()
    rec.update({'job': job.key(), 'digest': job.digest(), 'variant': job.variant,
                'object': job.object_label, 'weights': wdesc,
                'wall_s': time.perf_counter() - t0})
    return json_ready(rec)


def run_batch_jobs(jobs: Sequence[Job], out: Path | None = None
                   ) -> list[tuple[dict[str, Any] | None, str]]:
    """Jobs of the pure world as one batch (core.batch_sim.run_batch), in a worker: per job its
    record (as run_job's) or the error that stopped it; each record is written to its file
    under `out` as its episode ends."""
    import torch

    from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
    from comm_planner.core.batch_sim import run_batch
    from comm_planner.core.sim import Episode, SimConfig
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    models: dict[tuple[Any, ...], tuple[Any, dict[str, Any]]] = {}
    inputs: dict[str, Any] = {}
    results: list[tuple[dict[str, Any] | None, str]] = [(None, '')] * len(jobs)
    eps, idx = [], []
    for i, job in enumerate(jobs):
        try:
            key = (job.weights, job.core_config, job.planner)
            if key not in models:
                models[key] = load_sim_model(job.weights or None, job.core_config or None,
                                             dict(job.planner))
            if job.bag not in inputs:
                inputs[job.bag] = load_episode_input(job.bag)
            cfg = SimConfig(object_model=job.object_model, true_thwf=job.true_thwf,
                            seed=job.seed, **job.sim)
            eps.append(Episode(inputs[job.bag], models[key][0], cfg, world=job.make_world()))
            idx.append(i)
        except CommPlannerError as exc:
            results[i] = (None, str(exc))

    def done(k: int, rec: dict[str, Any] | None, err: CommPlannerError | None) -> None:
        job = jobs[idx[k]]
        if rec is None:
            results[idx[k]] = (None, str(err))
            return
        rec.update({'job': job.key(), 'digest': job.digest(), 'variant': job.variant,
                    'object': job.object_label,
                    'weights': models[(job.weights, job.core_config, job.planner)][1],
                    'wall_s': (time.perf_counter() - t0) / len(jobs),
                    'batch_size': len(jobs)})
        rec = json_ready(rec)
        if out is not None:
            path = job.path(out)
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(path, json.dumps(rec, allow_nan=False))
        results[idx[k]] = (rec, '')

    run_batch(eps, on_done=done)
    return results


def _worker(job: Job, out: str) -> tuple[str, dict[str, Any] | None, str]:
    try:
        rec = run_job(job)
    except CommPlannerError as exc:
        return job.digest(), None, str(exc)
    path = job.path(Path(out))
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(rec, allow_nan=False))
    return job.digest(), rec, ''


def _batch_worker(jobs: Sequence[Job], out: str) -> list[tuple[str, dict[str, Any] | None, str]]:
    if len(jobs) == 1 and not jobs[0].batchable:
        return [_worker(jobs[0], out)]
    return [(j.digest(), rec, err)
            for j, (rec, err) in zip(jobs, run_batch_jobs(jobs, Path(out)))]


def batches(jobs: Sequence[Job], batch: int, workers: int) -> list[list[Job]]:
    """The jobs in batches of at most `batch` (fewer when there are too few jobs to give every
    worker one), in order; SUMO jobs and rule-based egos alone (one libsumo simulation per
    process; a rule-based ego plays no game to batch)."""
    pure = [j for j in jobs if j.batchable]
    size = max(1, min(batch, -(-len(pure) // max(workers, 1))))
    out = [pure[k:k + size] for k in range(0, len(pure), size)]
    return out + [[j] for j in jobs if not j.batchable]


def load_done(job: Job, out: Path) -> dict[str, Any] | None:
    p = job.path(out)
    if not p.is_file():
        return None
    try:
        rec = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return rec if rec.get('digest') == job.digest() else None


def run_jobs(jobs: Sequence[Job], out: Path, workers: int = 2, batch: int = DEFAULT_BATCH
             ) -> list[dict[str, Any]]:
    """Run the jobs not done yet (resume), `workers` processes, each running its jobs in
    batches of up to `batch` episodes (module doc); returns every record."""
    if workers < 1:
        raise ConfigError(f'--workers must be >= 1, got {workers}.')
    if batch < 1:
        raise ConfigError(f'--batch must be >= 1, got {batch}.')
    done, todo = [], []
    for j in jobs:
        rec = load_done(j, out)
        (done.append(rec) if rec is not None else todo.append(j))
    if done:
        log.info('resume: %d of %d episodes already in %s', len(done), len(jobs), out)
    failures: list[str] = []
    t0 = time.perf_counter()
    if todo:
        os.environ.setdefault('OMP_NUM_THREADS', '1')
        # fork, as before (the workers share the parent's imports); they end with an interrupt
        groups = batches(todo, batch, workers)
        n = 0
        with worker_pool(min(workers, len(groups)), context='fork') as pool:
            futs = [pool.submit(_batch_worker, g, str(out)) for g in groups]
            for j, (_, rec, err) in ((j, r) for f in as_completed(futs)
                                     for j, r in zip(groups[futs.index(f)], f.result())):
                n += 1
                el = time.perf_counter() - t0
                eta = el / n * (len(todo) - n)
                if rec is None:
                    failures.append(f'{j.pair_id} {j.variant} {j.object_label}: {err}')
                    log.warning('[%d/%d] %s %s %s seed %d FAILED: %s', n, len(todo), j.variant,
                                j.object_label, j.pair_id, j.seed, err)
                    continue
                done.append(rec)
                m = rec['metrics']
                log.info('[%d/%d] %s %s %s seed %d: %s, lane change %s, %.1f s wall '
                         '(elapsed %.0f s, eta %.0f s)', n, len(todo), j.variant,
                         j.object_label, j.pair_id, j.seed, rec['stop_reason'],
                         'yes' if m['lane_change_completed'] else 'no', rec['wall_s'], el, eta)
    if failures:
        atomic_write_text(out / 'failures.txt', '\n'.join(failures) + '\n')
        log.warning('%d episode(s) failed; see %s', len(failures), out / 'failures.txt')
    return done


def _pair_path(path: str, pair_id: str) -> str:
    """A weights path with '{pair}' replaced by the pair id (each pair's own weights)."""
    return path.replace('{pair}', pair_id)


def _weights(specs: list[str]) -> list[tuple[str, str]]:
    out = []
    for s in specs:
        label, _, path = s.rpartition('=') if '=' in s else ('', '', s)
        if path and '{pair}' not in path and not Path(path).is_file():
            raise ConfigError(f'--weights: {path}: no such file.')
        out.append((label or (Path(path).stem if path else 'default'), path))
    labels = [label for label, _ in out]
    if len(set(labels)) != len(labels):
        raise ConfigError(f'--weights: labels must differ, got {labels}; use LABEL=PATH.')
    return out


def build_jobs(bags: Sequence[Path | str], objects: Sequence[str], weights: Sequence[str], *,
               planner_specs: Sequence[str] = (), true_thwf: Sequence[str] | None = None,
               episodes: int = 1, seed: int = 0, duration_s: float = 15.0,
               belief_mode: str = 'recursive', forgetting: float = 0.1,
               level1_choice: str = 'sample', core_config: Path | str | None = None,
               world: str = 'pure', traffic: str = 'sumo', leaders: str | None = None,
               baselines: Sequence[str] = ()) -> list[Job]:
    """Every (pair, weights file, object setting, seed) of `comm-planner simulate` as a Job,
    checked before any work: object models, worlds, weights files (LABEL=PATH, '{pair}'),
    planner settings (LABEL:K=V[,K=V]), true theta_THWF values and each pair's lattice.
    baselines: rule-based ego drivers (core.ego_drivers), each a variant labelled by its name
    (the shipped weights only for the model's constants; the driver plays no game)."""
    from comm_planner.closed_loop.inputs import load_sim_model, parse_planner_settings
    from comm_planner.core.sim import OBJECT_MODELS
    from comm_planner.io.bagio import find_pair_bags, load_record
    bad = [o for o in objects if o not in OBJECT_MODELS]
    if bad:
        raise ConfigError(f'unknown object model(s) {", ".join(bad)}; known models: '
                          f'{", ".join(OBJECT_MODELS)}.')
    if 'sumo' in objects and world != 'sumo':
        raise ConfigError("--object sumo is SUMO's own driver: it needs --world sumo.")
    settings: tuple[tuple[str, Any], ...] = ()
    if world == 'sumo':
        from comm_planner.closed_loop.sumo_world import check_available
        check_available()   # libsumo and netconvert, before any work
        leaders = leaders or ('nearest' if traffic == 'sumo' else 'log')
        settings = (('traffic', traffic), ('leaders', leaders))
    if episodes < 1:
        raise ConfigError(f'--episodes must be >= 1, got {episodes}.')
    pair_bags: list[Path] = []
    for b in bags:
        found = find_pair_bags(Path(b))
        if not found:
            raise ConfigError(f'{b}: no pair bags found (a pair bag holds pair.yaml).')
        pair_bags += found
    labelled = _weights(list(weights))
    from comm_planner.core.names import EGO_DRIVERS
    for b in baselines:
        if b not in EGO_DRIVERS or b == 'planner':
            raise ConfigError(f'--baselines {b!r}: expected rule-based drivers among '
                              f'{", ".join(d for d in EGO_DRIVERS if d != "planner")}.')
        if b == 'sumo' and world != 'sumo':
            raise ConfigError("--baselines sumo is SUMO's own driver as the ego: it needs "
                              '--world sumo.')
        if b in dict(labelled):
            raise ConfigError(f'--baselines {b}: the label is taken by a --weights file.')
    if baselines and 'level1' in objects:
        raise ConfigError("--baselines: the level1 object answers the planner's expressed "
                          'plan, which a rule-based ego has none of; use the log, idm or sumo '
                          'object for the baselines (a separate run).')
    labelled += [(b, '') for b in baselines]
    planner_base = {b: {'ego': b} for b in baselines}
    planner: dict[str, dict[str, Any]] = dict(planner_base)
    for spec in planner_specs:
        label, colon, planner_spec = spec.partition(':')
        if not colon or label not in dict(labelled):
            raise ConfigError(f'--planner {spec!r}: expected LABEL:K=V[,K=V] with LABEL one of '
                              f'the --weights labels ({", ".join(dict(labelled))}).')
        planner[label] = parse_planner_settings(planner_spec)
    pair_ids = [load_record(b).pair_id for b in pair_bags]
    models = {}
    for label, path in labelled:   # lattice mismatch or invalid file: fail before any work
        for p in sorted({_pair_path(path, pid) for pid in pair_ids}):
            models[label] = load_sim_model(p or None, core_config, planner.get(label))[0]
    sim = {'duration_s': duration_s, 'belief_mode': belief_mode,
           'forgetting': forgetting, 'level1_choice': level1_choice}
    jobs = []
    for obj in objects:
        thwfs: list[float | None]
        if obj == 'level1':
            if not true_thwf:
                raise ConfigError("--object level1 needs --true-thwf V [V ...] or 'bins'.")
            if true_thwf == ['bins']:
                thwfs = [float(v) for v in next(iter(models.values())).core.game.thwf_centers]
            else:
                try:
                    thwfs = [float(v) for v in true_thwf]
                except ValueError as exc:
                    raise ConfigError(f'--true-thwf: {exc}') from None
        else:
            thwfs = [None]
        for bag, pid in zip(pair_bags, pair_ids):
            for label, path in labelled:
                for v in thwfs:
                    for s in range(seed, seed + episodes):
                        jobs.append(Job(str(bag), pid, label, _pair_path(path, pid), obj, v, s,
                                        sim,
                                        str(core_config or ''),
                                        tuple(sorted(planner.get(label, {}).items())),
                                        world=world, world_settings=settings))
    return jobs


def simulate(jobs: Sequence[Job], out: Path, workers: int, title: str,
             diff_specs: Sequence[str], figures: int, batch: int = DEFAULT_BATCH
             ) -> list[dict[str, Any]]:
    """Run `jobs` into `out` (resuming) and write the report (closed_loop/report.py): README.md
    with the paired differences of `diff_specs` (A:B variant labels), summary.json, figures."""
    from comm_planner.closed_loop.report import write_report
    diffs = []
    for d in diff_specs:   # checked before any episode runs
        a, _, b = d.partition(':')
        if not a or not b:
            raise ConfigError(f'--diff {d!r}: expected A:B (two variant labels).')
        diffs.append((a, b))
    log.info('%d episodes (%d workers) -> %s, in batches of up to %d', len(jobs), workers, out,
             batch)
    recs = run_jobs(list(jobs), out, workers, batch)
    if not recs:   # an empty run never replaces an earlier report
        raise ConfigError(f'no episode finished (see {out / "failures.txt"}); no report '
                          'written.')
    write_report(recs, out, title, diffs, figures)
    return recs
