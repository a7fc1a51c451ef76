"""scripts/open_loop_tactics.py: the model's tactical decision along the human's own states,
checked scene by scene against plan-scene's path (io.scenes.plan_bag_scene)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from comm_planner.closed_loop.inputs import load_episode_input
from comm_planner.io.scenes import load_pair, plan_bag_scene
from scripts_support import load_script

REPO = Path(__file__).resolve().parents[1]
WEIGHTS = REPO / 'config' / 'default_weights.yaml'


def test_decision_times_follow_their_definitions(tmp_path, capsys):
    bag = REPO / 'bags' / 'S019'
    out = tmp_path / 'ol.json'
    script = load_script('open_loop_tactics')
    assert script.main([str(bag), '--weights', str(WEIGHTS), '--tol', '3', '--out', str(out)]) == 0
    r = json.loads(out.read_text())['pairs'][0]
    assert 'agreement: ' in capsys.readouterr().out
    pair, inp = load_pair(bag), load_episode_input(bag)
    t, human, model = [], [], []
    for i in range(pair.n_scenes):
        p = plan_bag_scene(bag, i, WEIGHTS).plan
        t.append(pair.scene(i).t0_s - inp.t0_s)
        human.append(p.lateral_target[p.human_ego] > 0)
        model.append(p.lateral_target[p.chosen] > 0)
    t_s, human_a = np.asarray(t), np.asarray(human)
    k = int(np.flatnonzero(np.isclose(t_s, r['t_human_s']))[0])
    # the human changes lanes in every scene from t_h up to the crossing, and kept the lane
    # in the scene before
    assert human_a[k:][t_s[k:] <= inp.human_cross_t_s].all()
    assert r['decided_before_window'] == (k == 0)
    if k > 0:
        assert not human_a[k - 1]
    # the model's first lane change
    first = np.flatnonzero(model)
    assert (r['t_model_s'] is None) == (len(first) == 0)
    if len(first):
        assert r['t_model_s'] == t_s[first[0]]
    assert r['agrees'] == (r['t_model_s'] is not None
                           and abs(r['t_model_s'] - r['t_human_s']) <= 3.0)


def test_a_missing_weights_file_is_skipped_and_named(tmp_path, capsys):
    assert load_script('open_loop_tactics').main([str(REPO / 'bags' / 'S019'), '--weights',
                                                  str(tmp_path / '{pair}.yaml')]) == 1
    err = capsys.readouterr().err
    assert 'S019: no weights file' in err and 'no pair with a weights file' in err
