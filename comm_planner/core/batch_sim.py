"""A batch of closed-loop episodes stepped in lock-step (pure: numpy/torch).

The episodes are core.sim.Episode objects (any pairs, object models, seeds, lengths and weights
files of one lattice, each with its own world); the batch runs each one's loop of
`Episode.run` (beliefs -> plan -> advance, then the beliefs of the last instant) with the games
of every step shared:

1. beliefs: each episode's belief window (`Episode.belief_window`); the observed windows'
   matched rows and level-0 features (core.plan.observed_rows, per episode: numpy) are played
   in one core.game.observed_posteriors_batch per group of games (below), each with its own
   weights and priors; `Episode.take_beliefs` records them (and the recursive carry-over);
2. plan: `Episode.prepare_plan` per episode (the online scene's features and tensors: numpy,
   per episode), one core.game.play_batch per group, then per episode `Episode.finish_plan`:
   the safety gate and the choice rule with the episode's TacticalState;
3. execute: `Episode.advance` per episode with its own game result (the level-1 object's
   response), its world and its object model.

A group is the episodes whose games share every setting but the priors (core.game.batch_key)
and the lattice's shape; a group of one plays through `play` / observed_posteriors, bit for
bit the serial path. An episode that has ended leaves the batch after the belief update of
its last instant, as `Episode.run` ends. The batched games equal the single ones to rounding
(the batched products and reductions may round differently in the last bits): every step's
states, choices and beliefs agree with `Episode.run` within 1e-9 (test/test_batch_sim.py).

The features stay per episode: they are numpy over one scene's lattices, and most of a step's
time (docs/performance.md, "Batched closed loop").

Worlds: the pure world only, in batches of more than one episode. libsumo runs one simulation
per process (closed_loop/sumo_world.py), so SUMO episodes run one at a time (a batch of one).
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch

from comm_planner.core.game import (GameConfig, GameResult, SceneTensors, Weights, batch_key,
                                    observed_posteriors, observed_posteriors_batch, play,
                                    play_batch, stack_tensors)
from comm_planner.core.plan import (ObservedRows, PreparedScene, beliefs_out, observed_beliefs,
                                    observed_rows)
from comm_planner.core.sim import Episode
from comm_planner.errors import CommPlannerError, ConfigError


@dataclass
class BatchResult:
    """What `run_batch` gives per episode, in the order of the input: the record of
    `Episode.run`, or the error that stopped that episode (the others went on)."""

    records: list[dict[str, Any] | None]
    errors: list[CommPlannerError | None] = field(default_factory=list)


def _shape(t: SceneTensors) -> tuple[int, ...]:
    return (*t.neg_thw_lead.shape, t.neg_thw_led is None, t.feature_scales)


def _groups(keys: Sequence[tuple[Any, ...]]) -> list[list[int]]:
    """Indices grouped by key, in order of first appearance."""
    out: dict[tuple[Any, ...], list[int]] = {}
    for i, k in enumerate(keys):
        out.setdefault(k, []).append(i)
    return list(out.values())


def play_many(tensors: Sequence[SceneTensors], weights: Sequence[Weights],
              cfgs: Sequence[GameConfig]) -> tuple[list[GameResult], list[float]]:
    """The games of many scenes, one `play_batch` per group (batch_key, lattice shape), `play`
    for a group of one. Returns each scene's result and its share of the game's wall time [s]."""
    results: list[GameResult | None] = [None] * len(tensors)
    times = [0.0] * len(tensors)
    keys = [(batch_key(g), _shape(t)) for t, g in zip(tensors, cfgs)]
    with torch.inference_mode():
        for idx in _groups(keys):
            t0 = time.perf_counter()
            if len(idx) == 1:
                i = idx[0]
                results[i] = play(tensors[i], weights[i], cfgs[i])
            else:
                res = play_batch(stack_tensors([tensors[i] for i in idx]),
                                 [weights[i] for i in idx], [cfgs[i] for i in idx])
                for j, i in enumerate(idx):
                    results[i] = res.at(j)
            share = (time.perf_counter() - t0) / len(idx)
            for i in idx:
                times[i] = share
    return [r for r in results if r is not None], times


def posteriors_many(rows: Sequence[ObservedRows], weights: Sequence[Weights],
                    cfgs: Sequence[GameConfig]) -> list[dict[str, Any]]:
    """observed_beliefs' outputs of many observed windows (their `observed_rows`): one
    observed_posteriors_batch per group, observed_posteriors for a group of one."""
    outs: list[dict[str, Any] | None] = [None] * len(rows)
    keys = [(batch_key(g), _shape(r.t_row), tuple(r.f_e0.shape)) for r, g in zip(rows, cfgs)]
    with torch.inference_mode():
        for idx in _groups(keys):
            if len(idx) == 1:
                i = idx[0]
                r = rows[i]
                post = [observed_posteriors(r.t_row, r.f_e0, r.human_ego, 0, r.human_obj,
                                            weights[i], cfgs[i])]
            else:
                post = observed_posteriors_batch(
                    stack_tensors([rows[i].t_row for i in idx]),
                    torch.stack([rows[i].f_e0 for i in idx]),
                    [rows[i].human_ego for i in idx], [rows[i].human_obj for i in idx],
                    [weights[i] for i in idx], [cfgs[i] for i in idx])
            for i, (log_md, log_post, kl) in zip(idx, post):
                outs[i] = beliefs_out(rows[i], cfgs[i], log_md, log_post, kl)
    return [o for o in outs if o is not None]


def run_batch(episodes: Sequence[Episode],
              on_done: Callable[[int, dict[str, Any] | None, CommPlannerError | None], None]
              | None = None) -> BatchResult:
    """Run every episode to its end in lock-step (module doc) and return their records.

    An episode whose own step raises a CommPlannerError (a bad scene, its world refusing) is
    closed and reported with its error; the batch goes on without it. on_done(i, record,
    error) is called as each episode ends (the runner writes its file then)."""
    eps = list(episodes)
    if len(eps) > 1 and any(ep.world.name != 'pure' for ep in eps):
        raise ConfigError('a batch of more than one episode runs in the pure world only: '
                          'libsumo holds one simulation per process (run SUMO episodes with '
                          'batch 1).')
    if any(ep.cfg.ego != 'planner' for ep in eps):
        raise ConfigError('a batch runs the planner: a rule-based ego (SimConfig.ego) plays no '
                          'game to batch; run it with Episode.run.')
    if eps and len({ep.model.lattice for ep in eps}) != 1:
        raise ConfigError('the episodes of a batch must share one lattice (their candidate '
                          'indices are batched together).')
    res = BatchResult([None] * len(eps), [None] * len(eps))
    live = list(range(len(eps)))

    def fail(i: int, exc: CommPlannerError) -> None:
        try:
            eps[i].close()
        finally:
            res.errors[i] = exc
            if on_done is not None:
                on_done(i, None, exc)

    def each(idx: list[int], fn: Callable[[int], Any]) -> tuple[list[int], list[Any]]:
        """fn(i) for each episode; those that raise fail and leave the batch."""
        kept, outs = [], []
        for i in idx:
            try:
                outs.append(fn(i))
            except CommPlannerError as exc:
                fail(i, exc)
                continue
            kept.append(i)
        return kept, outs

    try:
        while live:
            # 1. beliefs (of every live episode, including those that ended at the last step)
            live, windows = each(live, lambda i: eps[i].belief_window())
            observed = [(i, w) for i, w in zip(live, windows) if not isinstance(w, dict)]
            window = dict(observed)
            outs: dict[int, dict[str, Any]] = {i: w for i, w in zip(live, windows)
                                               if isinstance(w, dict)}
            def rows_of(i: int, w: dict[int, Any] = window) -> ObservedRows:
                return observed_rows(w[i][0], eps[i].model.core, eps[i].model.scales, w[i][1],
                                     w[i][2])

            batchable, rows = each(
                [i for i, (_, g, _) in observed if g.feature_scales == 'dataset'], rows_of)
            for i, out in zip(batchable, posteriors_many(
                    rows, [eps[i].model.weights for i in batchable],
                    [window[i][1] for i in batchable])):
                outs[i] = out
            for i, (scene, g, lat) in observed:
                if g.feature_scales != 'dataset':   # the whole game per scene (plan.py)
                    m = eps[i].model
                    try:
                        outs[i] = observed_beliefs(scene, m.weights, m.core, m.scales, g, lat)
                    except CommPlannerError as exc:
                        fail(i, exc)
            live = [i for i in live if i in outs]
            def take(i: int, o: dict[int, dict[str, Any]] = outs) -> None:
                eps[i].take_beliefs(o[i])

            live, _ = each(live, take)
            # episodes that ended leave the batch
            for i in [i for i in live if eps[i].done]:
                eps[i].close()
                res.records[i] = eps[i].record()
                if on_done is not None:
                    on_done(i, res.records[i], None)
            live = [i for i in live if not eps[i].done]
            if not live:
                break
            # 2. plan: features per episode, the games batched, gate and choice per episode
            t0 = {i: time.perf_counter() for i in live}
            live, preps = each(live, lambda i: (eps[i].prepare_plan(), time.perf_counter()))
            prep_s = {i: t - t0[i] for i, (_, t) in zip(live, preps)}
            pr: list[tuple[PreparedScene, GameConfig]] = [p for p, _ in preps]
            results, game_s = play_many([p.tensors for p, _ in pr],
                                        [eps[i].model.weights for i in live],
                                        [g for _, g in pr])
            game = dict(zip(live, zip(pr, results, game_s)))

            def finish(i: int, game: dict[int, Any] = game,
                       prep_s: dict[int, float] = prep_s) -> None:
                (prep, g), result, gs = game[i]
                t1 = time.perf_counter()
                p = eps[i].finish_plan(prep, g, result, gs)
                eps[i].current.plan_s = prep_s[i] + gs + time.perf_counter() - t1
                gate = p.gate
                # 3. execute
                eps[i].advance(p.chosen, result, '' if gate is None else gate.fallback,
                               0.0 if gate is None else gate.stop_decel_mps2)

            live, _ = each(live, finish)
    finally:
        for ep in eps:
            ep.close()
    return res


__all__ = ['BatchResult', 'play_many', 'posteriors_many', 'run_batch']
