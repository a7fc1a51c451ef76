"""The batched closed loop (core/batch_sim.py) against the serial one (Episode.run).

The expected values come from `Episode.run`, one episode at a time (the serial path, whose
numbers bench/check_exact.py holds against older revisions); the batch steps the same episodes
together with one game per step for all of them.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
from comm_planner.core.batch_sim import run_batch
from comm_planner.core.game import (Weights, batch_key, observed_posteriors,
                                    observed_posteriors_batch, play, play_batch, stack_tensors)
from comm_planner.core.plan import observed_rows, override_theta_sc, prepare_scene
from comm_planner.core.sim import Episode, PureWorld, SimConfig
from comm_planner.errors import ConfigError, SceneError

BAGS = Path(__file__).resolve().parents[1] / 'bags'
TOL = 1e-9
STEP_ARRAYS = ('ego', 'obj', 'lead_target', 'lead_origin', 'post_md', 'post_thwf', 'prior_md',
               'prior_thwf')
# pride and inquiry of the chosen candidate are compared; their plane coordinates
# (pi_/pp_tendency, _intensity) are not: each is normalised by the range of a utility over the
# candidates, which can be rounding noise itself (S022's first cycle: prejudice over the object
# candidates within [0, 5.8e-16]), so two roundings of one game give different coordinates
STEP_NUMBERS = ('prejudice', 'chosen_prob', 'lateral_target', 'pride', 'inquiry')
STEP_EXACT = ('k', 'chosen', 'game_chosen', 'obj_choice', 'n_pruned', 'fallback',
              'beliefs_observed')


@pytest.fixture(scope='module')
def models() -> dict[str, Any]:
    """Four models of one lattice: the shipped weights; other theta_sc; other theta_E and
    theta_O (every weight of the game differs); the manoeuvre choice rule without the gate."""
    torch.set_num_threads(1)
    base = load_sim_model(None)[0]
    w = base.weights
    other = Weights(w.theta_e * 1.15, w.theta_o * 0.9, w.theta_sc)
    return {
        'shipped': base,
        'inquiry3': dataclasses.replace(base, weights=override_theta_sc(w, inquiry=3.0,
                                                                        pride=0.5)),
        'other_theta': dataclasses.replace(base, weights=other),
        'manoeuvre_nogate': load_sim_model(None, None, {'choice': 'manoeuvre',
                                                        'gate': False})[0],
    }


@pytest.fixture(scope='module')
def inputs() -> dict[str, Any]:
    return {p: load_episode_input(BAGS / p) for p in ('S001', 'S002', 'S008', 'S019', 'S022',
                                                      'S023')}


# (pair, model, SimConfig): mixed pairs, objects, seeds, belief modes and lengths (3.1-6 s:
# episodes leave the batch at different steps, some before, some after their first window)
SPECS = (
    ('S001', 'shipped', dict(object_model='idm', duration_s=6.0)),
    ('S002', 'inquiry3', dict(object_model='log', duration_s=3.1)),
    ('S008', 'shipped', dict(object_model='level1', true_thwf=-2.5, duration_s=5.0, seed=3)),
    ('S019', 'other_theta', dict(object_model='level1', true_thwf=-0.7, duration_s=4.2,
                                 belief_mode='per_scene', seed=1)),
    ('S022', 'manoeuvre_nogate', dict(object_model='idm', duration_s=4.6)),
    ('S023', 'inquiry3', dict(object_model='level1', true_thwf=-3.4, duration_s=3.6, seed=7,
                              level1_choice='mode')),
    ('S001', 'other_theta', dict(object_model='level1', true_thwf=-1.5, duration_s=5.5,
                                 seed=11, forgetting=0.3)),
)


def _episodes(models: dict[str, Any], inputs: dict[str, Any], specs: Any = SPECS
              ) -> list[Episode]:
    return [Episode(inputs[p], models[m], SimConfig(**kw)) for p, m, kw in specs]


def _compare(serial: Episode, batched: Episode, tol: float) -> float:
    """Every step of two runs of one episode: exact fields equal, arrays and numbers within
    tol; returns the largest difference."""
    assert serial.stop_reason == batched.stop_reason
    assert serial.flags == batched.flags
    assert len(serial.steps) == len(batched.steps)
    worst = 0.0
    for a, b in zip(serial.steps, batched.steps):
        for name in STEP_EXACT:
            assert getattr(a, name) == getattr(b, name), (a.k, name)
        for name in STEP_ARRAYS:
            x, y = getattr(a, name), getattr(b, name)
            assert (x is None) == (y is None), (a.k, name)
            if x is not None:
                d = float(np.max(np.abs(np.asarray(x) - np.asarray(y))))
                assert d <= tol, (a.k, name, d)
                worst = max(worst, d)
        for name in STEP_NUMBERS:
            x, y = getattr(a, name), getattr(b, name)
            if math.isnan(x):
                assert math.isnan(y), (a.k, name)
                continue
            assert abs(x - y) <= tol, (a.k, name, x, y)
            worst = max(worst, abs(x - y))
    return worst


def test_batch_gives_the_serial_episodes(models, inputs):
    serial = _episodes(models, inputs)
    for ep in serial:
        ep.run()
    batched = _episodes(models, inputs)
    res = run_batch(batched)
    assert res.errors == [None] * len(SPECS)
    lengths = {len(ep.steps) for ep in serial}
    assert len(lengths) >= 5                      # the episodes end at different steps
    assert any(ep.steps[-1].beliefs_observed for ep in serial)
    assert {ep.cfg.object_model for ep in serial} == {'log', 'idm', 'level1'}
    for s, b, rec in zip(serial, batched, res.records):
        _compare(s, b, TOL)
        assert rec is not None and rec['pair_id'] == s.inp.pair_id
        ms, mb = s.record()['metrics'], rec['metrics']
        for k in ms:
            if k != 'mean_plan_s':
                assert ms[k] == pytest.approx(mb[k], abs=TOL), k


def test_a_batch_of_one_is_the_serial_path_bit_for_bit(models, inputs):
    spec = [SPECS[2]]
    (s,) = _episodes(models, inputs, spec)
    s.run()
    (b,) = _episodes(models, inputs, spec)
    run_batch([b])
    assert _compare(s, b, 0.0) == 0.0


def test_play_batch_is_play_per_scene_with_its_own_weights_and_priors(models, inputs):
    eps = _episodes(models, inputs)[:4]
    rng = np.random.default_rng(0)
    preps, cfgs, weights = [], [], []
    for ep in eps:
        m = ep.model
        p_md = rng.dirichlet(np.ones(len(m.core.game.p0_md)))
        p_thwf = rng.dirichlet(np.ones(len(m.core.game.p0_thwf)))
        cfgs.append(m.core.game.with_priors(p_md, p_thwf))
        preps.append(prepare_scene(ep.scene(), m.core, m.scales))
        weights.append(m.weights)
    with torch.inference_mode():
        res = play_batch(stack_tensors([p.tensors for p in preps]), weights, cfgs)
        for i, (p, w, g) in enumerate(zip(preps, weights, cfgs)):
            one, got = play(p.tensors, w, g), res.at(i)
            for f in dataclasses.fields(one):
                x, y = getattr(one, f.name), getattr(got, f.name)
                assert torch.allclose(x, y, rtol=1e-12, atol=1e-12), f.name
        # the belief update's rows, batched the same way
        rows = [observed_rows(_window(ep), ep.model.core, ep.model.scales, g)
                for ep, g in zip(eps, cfgs)]
        got_b = observed_posteriors_batch(stack_tensors([r.t_row for r in rows]),
                                          torch.stack([r.f_e0 for r in rows]),
                                          [r.human_ego for r in rows],
                                          [r.human_obj for r in rows], weights, cfgs)
        for r, w, g, got_i in zip(rows, weights, cfgs, got_b):
            one_i = observed_posteriors(r.t_row, r.f_e0, r.human_ego, 0, r.human_obj, w, g)
            for x, y in zip(one_i, got_i):
                assert torch.allclose(x, y, rtol=1e-12, atol=1e-12)


def _window(ep: Episode) -> Any:
    """The episode's first observed window (its logged pair's first 3 s as observed motion)."""
    from comm_planner.core.sim import Step
    while len(ep.steps) < ep.n_t:
        s = ep.current
        k = s.k + 1
        ep.steps.append(Step(k=k, t_s=k * ep.dt, ego=s.ego + [s.ego[2] * ep.dt, 0, 0, 0, 0, 0],
                             obj=ep.obj_log[k], lead_target=None if ep.lead_target is None
                             else ep.lead_target[k], lead_origin=None if ep.lead_origin is None
                             else ep.lead_origin[k]))
        ep.k = k
    scene = ep.observed_scene()
    assert scene is not None
    return scene


def test_play_batch_refuses_games_that_differ_in_more_than_their_priors(models, inputs):
    a, b = models['shipped'], models['shipped']
    g2 = dataclasses.replace(b.core.game, use_pride=False)
    assert batch_key(a.core.game) != batch_key(g2)
    assert batch_key(a.core.game) == batch_key(a.core.game.with_priors(
        np.full(6, 1 / 6), np.full(4, 0.25)))
    ep = _episodes(models, inputs)[0]
    p = prepare_scene(ep.scene(), a.core, a.scales)
    t = stack_tensors([p.tensors, p.tensors])
    with pytest.raises(ConfigError, match='but the priors'):
        play_batch(t, [a.weights, a.weights], [a.core.game, g2])
    with pytest.raises(SceneError, match='2 scenes'):
        play_batch(t, [a.weights], [a.core.game])


class _FailingWorld(PureWorld):
    """The pure world until step `at`, then a world that cannot go on (a CommPlannerError)."""

    def __init__(self, at: int) -> None:
        self.at = at

    def step(self, ep: Episode, ego_next: np.ndarray, obj_next: np.ndarray | None) -> Any:
        if ep.k + 1 >= self.at:
            raise SceneError(f'planted failure at step {self.at}')
        return super().step(ep, ego_next, obj_next)


def test_an_episode_that_fails_leaves_the_batch_and_the_others_go_on(models, inputs):
    specs = SPECS[:3]
    serial = _episodes(models, inputs, specs)
    for ep in serial:
        ep.run()
    batched = _episodes(models, inputs, specs)
    batched[1] = Episode(inputs['S002'], models['inquiry3'], SimConfig(**specs[1][2]),
                         world=_FailingWorld(7))
    done: list[tuple[int, bool]] = []
    res = run_batch(batched, on_done=lambda i, rec, err: done.append((i, err is None)))
    assert res.records[1] is None and 'planted failure' in str(res.errors[1])
    assert (1, False) in done and sorted(i for i, _ in done) == [0, 1, 2]
    for i in (0, 2):
        _compare(serial[i], batched[i], TOL)


def test_a_batch_of_sumo_episodes_is_refused(models, inputs):
    class NotPure(PureWorld):
        name = 'sumo'
    eps = [Episode(inputs['S001'], models['shipped'], SimConfig(duration_s=1.0),
                   world=NotPure()) for _ in range(2)]
    with pytest.raises(ConfigError, match='one simulation per process'):
        run_batch(eps)
    # one SUMO episode alone is a batch of one
    assert run_batch(eps[:1]).errors == [None]


def test_simulate_in_batches_writes_the_episodes_of_one_at_a_time(tmp_path):
    """The runner (closed_loop/runner.py): the same jobs with --batch 3 (two workers, batches
    of mixed objects) and --batch 1 give the same episode files, to rounding."""
    import json

    from comm_planner.closed_loop.runner import batches, build_jobs, run_jobs
    jobs = build_jobs([BAGS / 'S001', BAGS / 'S008'], ['idm', 'level1'], [''],
                      true_thwf=['-2.5'], episodes=2, duration_s=3.4)
    assert [len(b) for b in batches(jobs, 3, 2)] == [3, 3, 2]
    assert [len(b) for b in batches(jobs, 8, 2)] == [4, 4]   # every worker gets a batch
    one = run_jobs(jobs, tmp_path / 'one', workers=1, batch=1)
    many = run_jobs(jobs, tmp_path / 'many', workers=2, batch=3)
    assert len(one) == len(many) == len(jobs) == 8
    for j in jobs:
        a = json.loads(j.path(tmp_path / 'one').read_text())
        b = json.loads(j.path(tmp_path / 'many').read_text())
        assert (a['digest'], a['batch_size']) == (j.digest(), 1) and b['batch_size'] in (2, 3)
        assert a['stop_reason'] == b['stop_reason']
        assert a['trace']['chosen'] == b['trace']['chosen']
        for name in ('ego', 'obj', 'post_thwf', 'post_md'):
            x, y = np.array(a['trace'][name], float), np.array(b['trace'][name], float)
            assert np.nanmax(np.abs(x - y)) <= TOL, name
    # resume: nothing left to run, the records come from the files
    assert len(run_jobs(jobs, tmp_path / 'many', workers=2, batch=3)) == 8
