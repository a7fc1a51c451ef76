"""The further vehicles (`others`) in the pure closed-loop world (core/sim.py): their replay, the
planner's scene, the footprint check, the episode input from bag messages, and the simulator
node's scene_state (what the planner node rebuilds from it)."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from comm_planner.closed_loop.inputs import others_arrays
from comm_planner.core.sim import Episode, SimConfig, replay_others

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / 'bags' / 'S001'


def _others(inp, rows):
    """rows: per vehicle (valid frames, x0, y, vx); n = 8 logged frames."""
    n = 8
    o = np.zeros((n, len(rows), 8))
    ok = np.zeros((n, len(rows)), dtype=bool)
    for j, (frames, x0, y, vx) in enumerate(rows):
        for k in frames:
            o[k, j, :6] = (x0 + vx * 0.1 * k, y, vx, 0.5, 0.2, 0.1)
            ok[k, j] = True
        o[:, j, 6:] = (4.5, 1.8)
    return dataclasses.replace(inp, others_ids=np.arange(11, 11 + len(rows)), others=o,
                               others_valid=ok)


def test_replay_others_golden(inp):
    # A: logged 0-2 and 5-7 (the log ends with it); B: logged 2-4 only; C: never logged
    src = _others(inp, [([0, 1, 2, 5, 6, 7], 100.0, 5.0, 10.0), ([2, 3, 4], 50.0, 9.0, 20.0),
                        ([], 0.0, 0.0, 0.0)])
    x, present = replay_others(src, 12, 0.1)
    assert present[:, 0].all()                         # A: to the end of the episode
    assert present[:, 1].tolist() == [False, False, True, True, True] + [False] * 7
    assert not present[:, 2].any()
    # A's gap (frames 3, 4): constant speed from frame 2, vy = ax = ay = 0; beyond the log too
    np.testing.assert_allclose(x[3, 0, :6], [100.0 + 10.0 * 0.3, 5.0, 10.0, 0, 0, 0])
    np.testing.assert_allclose(x[11, 0, :6], [100.0 + 10.0 * 0.7 + 10.0 * 0.4, 5.0, 10.0, 0, 0,
                                              0])
    np.testing.assert_allclose(x[6, 0, :6], [100.0 + 10.0 * 0.6, 5.0, 10.0, 0.5, 0.2, 0.1])
    np.testing.assert_allclose(x[:, 0, 6:], np.tile([4.5, 1.8], (12, 1)))


def test_others_in_the_planners_scene_and_the_footprint_check(inp, model):
    r = inp.road
    # one vehicle in the ego's path, stopped 12 m ahead; one far ahead in the target lane
    src = _others(inp, [(range(8), inp.ego.x_m + 12.0, inp.ego.y_m, 0.0),
                        (range(8), inp.ego.x_m + 150.0, r.target_center_y_m, 12.0)])
    ep = Episode(src, model, SimConfig(object_model='log', duration_s=3.0))
    s0 = ep.current
    assert s0.others_ids == ('other_11', 'other_12')
    sc = ep.scene()
    assert sc.others.shape == (2, model.lattice.n_t, 5)
    t = np.arange(model.lattice.n_t) * 0.1
    np.testing.assert_allclose(sc.others[1, :, 0], inp.ego.x_m + 150.0 + 12.0 * t)
    np.testing.assert_allclose(sc.others[0, :, 3:], np.tile([4.5, 1.8], (model.lattice.n_t, 1)))
    # drive straight on (the candidate that moves least sideways): it runs into other_11
    from comm_planner.core.lattice import sample_ego
    c = sample_ego(sc, model.lattice)
    y, v = np.asarray(c.y_m), np.asarray(c.vx_mps)
    keep = min(range(y.shape[0]), key=lambda i: (round(abs(y[i, -1] - y[i, 0]), 1),
                                                 -v[i, -1]))
    while not ep.done:
        ep.advance(keep)
    rec = ep.record()
    assert rec['metrics']['collision'] and rec['metrics']['collision_with'] == ['other_11']
    assert rec['stop_reason'].startswith('collision with other_11')
    assert rec['world'] == {'name': 'pure'} and rec['metrics']['world_collisions'] == []


def _vehicle(vid, x, valid=True):
    return SimpleNamespace(id=vid, valid=valid, x_m=x, y_m=5.0, vx_mps=10.0, vy_mps=0.0,
                           ax_mps2=0.0, ay_mps2=0.0, length_m=4.0, width_m=1.8)


def test_others_arrays_one_track_per_id():
    msgs = [(0, SimpleNamespace(others=[_vehicle(7, 1.0), _vehicle(3, 2.0)])),
            (1, SimpleNamespace(others=[_vehicle(3, 3.0)])),
            (2, SimpleNamespace(others=[_vehicle(7, 5.0), _vehicle(9, 6.0, valid=False)])),
            (3, SimpleNamespace(others=[_vehicle(7, float('nan'))]))]
    ids, x, ok = others_arrays(msgs, 1)
    assert ids.tolist() == [3, 7]                        # 9 never valid; from frame 1 on
    assert ok.tolist() == [[True, False], [False, True], [False, False]]   # NaN: not valid
    assert x[0, 0, 0] == 3.0 and x[1, 1, 0] == 5.0 and x[1, 1, 6] == 4.0
    assert others_arrays(msgs[:0], 0) is None


def test_simulator_node_publishes_the_others_the_planner_plans_with(inp, model):
    pytest.importorskip('comm_planner_msgs')
    from comm_planner.nodes import convert
    from comm_planner.nodes import planner_model
    from comm_planner.nodes.simulator import state_msg
    src = _others(inp, [(range(8), inp.ego.x_m + 40.0, inp.road.target_center_y_m, 9.0)])
    ep = Episode(src, model, SimConfig(object_model='log', duration_s=0.5))
    msg = state_msg(ep, ep.inp.t0_ns, model.core.features.leader_width_m)
    assert [v.id for v in msg.others] == [11]
    got, reason = convert.scene_from_msg(msg, planner_model.load_planner_model(None))
    assert reason == ''
    np.testing.assert_allclose(got.others, ep.scene().others, rtol=0, atol=1e-12)
