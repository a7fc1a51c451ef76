"""Closed-loop fine-tuning (closed_loop/finetune.py) and what it rests on in calib.mirl: weighted
scenes, the chunked gradient, CAT-K rollouts, the command and its bad input."""
from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from comm_planner.calib import evaluate as evaluation
from comm_planner.calib import mirl
from comm_planner.closed_loop.finetune import (FinetuneConfig, catk_choice, catk_rollout,
                                               finetune)
from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
from comm_planner.errors import CalibrationError, ConfigError
from comm_planner.io.model import load_model
from comm_planner.io.scenes import load_pair
from comm_planner.io.weights import load_weights

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'
SHIPPED = REPO / 'config' / 'default_weights.yaml'


@pytest.fixture(scope='module')
def model():
    return load_sim_model(SHIPPED)[0]


@pytest.fixture(scope='module')
def train(model):
    _, items = evaluation.load_items(BAGS / 'S001')
    items = [it for it in items if it[1] == 'train'][:12]
    return mirl.prepare(items, model.core.lattice, model.core.features,
                        scales=model.scales).train


# -- CAT-K -------------------------------------------------------------------------------------

def test_catk_choice_golden():
    end = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [30.0, 0.0]])
    order = np.array([3, 1, 0, 2])                  # most probable first
    assert catk_choice(order, end, np.array([19.0, 0.0]), 1) == 3      # K = 1: the policy's
    assert catk_choice(order, end, np.array([19.0, 0.0]), 2) == 1      # nearest of {3, 1}
    assert catk_choice(order, end, np.array([19.0, 0.0]), 4) == 2      # nearest of all
    assert catk_choice(order, end, None, 4) == 3     # no label ahead: the policy's choice


def _log_distance(ro, bag: Path) -> float:
    """Mean distance of the rollout's ego to the human's logged position at the same time."""
    pair, inp = load_pair(bag), load_episode_input(bag)
    k0 = int(np.searchsorted(pair.frames, inp.frame0))
    ego = pair.roles['ego'].values
    n = len(ro.ego_xy)
    return float(np.mean(np.hypot(ro.ego_xy[:, 0] - ego['x_m'][k0:k0 + n],
                                  ro.ego_xy[:, 1] - ego['y_m'][k0:k0 + n])))


def test_catk_rollout_stays_nearer_the_log_with_more_candidates_and_labels_like_the_logs(model):
    """K = all safe candidates keeps the ego nearer the human than K = 1 (on-policy), and every
    rollout scene's label is the candidate nearest the human's logged position at the scene's
    absolute time + T (computed here from the bag, not from the scene's future)."""
    bag = BAGS / 'S001'
    on = catk_rollout(str(bag), str(SHIPPED), FinetuneConfig(k=1, every=5, duration_s=8.0))
    near = catk_rollout(str(bag), str(SHIPPED),
                        FinetuneConfig(k=model.lattice.n_ego, every=5, duration_s=8.0))
    assert on.off_policy_steps == 0 and near.off_policy_steps > 0
    # the planner's own choice (DAgger's states) whatever K: never overridden
    own = catk_rollout(str(bag), str(SHIPPED), FinetuneConfig(k=model.lattice.n_ego, every=5,
                                                              duration_s=8.0, rollout='policy'))
    assert own.off_policy_steps == 0 and len(own.scenes) == len(near.scenes)
    assert _log_distance(near, bag) < _log_distance(on, bag)
    pair = load_pair(bag)
    ego = pair.roles['ego'].values
    prep = mirl.prepare([(s, 'train') for s in near.scenes], model.core.lattice,
                        model.core.features, scales=model.scales)
    assert len(prep.scenes) == len(near.scenes) > 5
    t_pair = pair.t_ns * 1e-9
    for s in prep.scenes:
        j = int(np.argmin(np.abs(t_pair - s.t0_s))) + model.lattice.n_t - 1
        d = np.hypot(s.ego_end_xy[:, 0] - ego['x_m'][j], s.ego_end_xy[:, 1] - ego['y_m'][j])
        assert s.human_ego == int(np.argmin(d))


# -- weighted scenes and the chunked gradient ----------------------------------------------------

def test_a_scene_of_weight_two_counts_as_the_scene_twice(train, model):
    cfg = mirl.mirl_game_config(model.core.game)
    w = mirl.make_weights(*[np.asarray(x) * 0.5 for x in
                            (model.weights.theta_e, model.weights.theta_o)], mirl.SC_MIRL)
    twice = train + [dataclasses.replace(train[0])]
    heavy = [dataclasses.replace(train[0], weight=2.0)] + train[1:]
    with torch.no_grad():
        a = mirl.batch_loglik(mirl.scene_batch(twice), w, cfg)
        b = mirl.batch_loglik(mirl.scene_batch(heavy), w, cfg)
    assert float(a[0]) == pytest.approx(float(b[0]), abs=1e-12)
    assert float(a[1]) == pytest.approx(float(b[1]), abs=1e-12)


def test_the_chunked_fit_equals_the_one_batch_fit(train, model):
    """J and its gradient summed over chunks of 5 scenes, and over two shares of the scenes in
    chunks of their own, equal the one-batch autograd values (1e-9), and the fits from both end
    at the same weights (1e-6) with the same convergence record."""
    cfg = model.core.game
    cfg_m = mirl.mirl_game_config(cfg)
    w = mirl.make_weights(np.asarray(model.weights.theta_e) * 0.3,
                          np.asarray(model.weights.theta_o) * 0.3, mirl.SC_MIRL,
                          requires_grad=True)
    one = mirl.scene_batch(train)
    parts = mirl.scene_batch(train, chunk=5)
    assert len(parts.groups) == 3 and len(one.groups) == 1
    le, lo = mirl.batch_loglik(one, w, cfg_m)
    g1 = torch.autograd.grad(le + lo, [w.theta_e, w.theta_o])
    wd = {k: getattr(w, k).detach().numpy() for k in mirl.W_NAMES}
    chunked = mirl.Shards.local(train, chunk=5)
    two = mirl.Shards.of([mirl.Shard(train[:7], chunk=5), mirl.Shard(train[7:], chunk=3)])
    assert two.n == chunked.n == len(train)
    for shards in (chunked, two):
        le_c, lo_c, g_c = shards.loglik(wd, cfg_m)
        assert le_c + lo_c == pytest.approx(float((le + lo).detach()), abs=1e-9)
        for a, name in zip(g1, ('theta_e', 'theta_o')):
            assert np.allclose(a.numpy(), g_c[name], atol=1e-9, rtol=0)
    init = (model.weights.theta_e.numpy(), model.weights.theta_o.numpy())
    f1 = mirl.fit_mirl(train, init, cfg, mirl.CalibConfig())
    f2 = mirl.fit_mirl(train, init, cfg, mirl.CalibConfig(chunk=5))
    assert f1.converged and f2.converged
    assert np.allclose(f1.theta_e, f2.theta_e, atol=1e-6)
    assert np.allclose(f1.theta_o, f2.theta_o, atol=1e-6)
    assert f1.train_ll == pytest.approx(f2.train_ll, abs=1e-9)


# -- the fine-tuning and its command -------------------------------------------------------------

def test_finetune_writes_a_weights_file_that_loads_and_says_how_it_was_made(tmp_path):
    out = tmp_path / 'ft.yaml'
    cfg = FinetuneConfig(k=3, rounds=1, every=10, duration_s=6.0)
    r = finetune(BAGS, SHIPPED, out, cfg, mirl.CalibConfig(), pairs=['S001', 'S002'],
                 workers=1, keep_rounds=False)
    assert len(r.rounds) == 1 and r.rounds[0]['rollout_scenes'] > 0
    assert r.rounds[0]['fit']['converged']
    wf = load_weights(out)
    ft = wf.provenance['finetune']
    assert (ft['k'], ft['rounds'], ft['every'], ft['pairs']) == (3, 1, 10, ['S001', 'S002'])
    assert ft['rollout_scenes'] == [r.rounds[0]['rollout_scenes']]
    assert wf.scales == load_weights(SHIPPED).scales          # the start's scales kept
    assert not np.allclose(wf.theta_e_array, load_weights(SHIPPED).theta_e_array)
    load_model(out)                                           # loads where weights load
    assert not (tmp_path / 'ft.rounds').exists()
    # fed in again: refused before any work, the output untouched
    before = out.read_bytes()
    with pytest.raises(CalibrationError, match='already fine-tuned'):
        finetune(BAGS, out, tmp_path / 'again.yaml', cfg, mirl.CalibConfig(), pairs=['S001'])
    assert out.read_bytes() == before and not (tmp_path / 'again.yaml').exists()


@pytest.mark.parametrize('args, message', [
    (['--k', '0'], '--k must be in [1, '),
    (['--rounds', '0'], '--rounds must be in [1, '),
    (['--every', '-2'], '--every must be in [1, '),
    (['--rollout-weight', 'nan'], '--rollout-weight'),
    (['--k', '5000'], 'ego candidates; K must be'),
])
def test_finetune_command_refuses_bad_settings_before_any_work(tmp_path, args, message):
    out = tmp_path / 'w.yaml'
    p = subprocess.run([sys.executable, '-m', 'comm_planner.cli', 'finetune', str(BAGS),
                        '--pairs', 'S001', '--weights', str(SHIPPED), '--out', str(out), *args],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stderr
    assert message in p.stderr and 'Traceback' not in p.stderr
    assert list(tmp_path.iterdir()) == []


def test_finetune_config_is_checked():
    with pytest.raises(ConfigError, match='leaders'):
        FinetuneConfig(leaders='future')
    with pytest.raises(ConfigError, match='duration_s'):
        FinetuneConfig(duration_s=float('inf'))
    with pytest.raises(ConfigError, match='rollout must be'):
        FinetuneConfig(rollout='catk2')
    with pytest.raises(ConfigError, match='label must be'):
        FinetuneConfig(label='relative')


def test_finetune_refuses_a_pair_whose_object_leaves_before_one_labelled_step(tmp_path):
    """A real pair bag (converted from the fixture CSV) whose object track ends 0.8 s after
    the first frame: no rollout step has the human's position T ahead with the object present;
    the command says which bag and writes nothing."""
    from comm_planner.io import bagio, extract
    inp = REPO / 'test' / 'fixtures' / 'ngsim_official' / 'combined_us101_i80.csv'
    conv = extract.convert_inputs([inp], 'us-101', 0)
    pd = conv.pairs[0]
    obj = pd.roles['object']
    obj.valid[8:] = False
    for v in obj.values.values():
        v[8:] = np.nan
    bags = tmp_path / 'bags'
    bagio.check_out_dir(bags)
    rec = bagio.write_pair_bag(pd, bags, 0)
    bagio.write_index(bags, [rec], conv.rejects.as_dict(), conv.rows_read, [str(inp)], 0)
    out = tmp_path / 'out'
    out.mkdir()
    p = subprocess.run([sys.executable, '-m', 'comm_planner.cli', 'finetune', str(bags),
                        '--weights', str(SHIPPED), '--out', str(out / 'w.yaml')],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stderr
    assert rec.pair_id in p.stderr and 'object' in p.stderr and 'Traceback' not in p.stderr
    assert list(out.iterdir()) == []
