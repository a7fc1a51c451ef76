"""The closed loop over DDS equals the offline simulator step by step (core/sim.py).

belief_updater and planner run as processes, the simulator node drives the episode from their
decisions and beliefs; the offline loop runs the same episode in-process. 35 steps (3.5 s), so
that the last steps plan with beliefs observed over a full 3 s window.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from nodes_support import smallest_bag, start_nodes, start_planning_nodes

pytestmark = pytest.mark.ros

DURATION_S = 3.5


@pytest.mark.parametrize('object_model', ['idm'])
def test_ros_episode_equals_offline(ros_env, tmp_path, object_model):
    import torch

    from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
    from comm_planner.core.sim import Episode, SimConfig
    from comm_planner.nodes.runner import ProcessGroup

    torch.set_num_threads(1)
    bag = smallest_bag()
    out = tmp_path / 'episode.json'
    lines: list[str] = []
    group = ProcessGroup(lambda name, line: lines.append(f'[{name}] {line}'))
    try:
        start_planning_nodes(group, tmp_path)   # per_scene beliefs: the offline loop's priors
        start_nodes(group, ['simulator'], {'simulator': {
            'bag': str(bag), 'object_model': object_model, 'duration_s': DURATION_S,
            'belief_mode': 'per_scene', 'out_path': str(out), 'wait_for_subscribers': 2,
            'answer_timeout_s': 60.0, 'wait_timeout_s': 120.0}})
        # offline meanwhile (same process budget as the nodes' warm-up)
        model, _ = load_sim_model(None)
        offline = Episode(load_episode_input(bag), model,
                          SimConfig(object_model=object_model, duration_s=DURATION_S,
                                    belief_mode='per_scene')).run()
        proc = group.children['simulator'].proc
        try:
            proc.wait(timeout=600.0)
        except Exception:  # noqa: BLE001 - report what the nodes said
            raise AssertionError('the simulator did not finish within 600 s:\n'
                                 + '\n'.join(lines[-30:])) from None
        assert proc.returncode == 0, '\n'.join(lines[-30:])
        for name in ('belief_updater', 'planner'):
            assert group.alive(name), f'{name} died: {group.children[name].lines[-5:]}'
    finally:
        group.stop()
    online = json.loads(out.read_text())
    a, b = offline['trace'], online['trace']
    n = int(round(DURATION_S / 0.1)) + 1
    assert len(a['t_s']) == len(b['t_s']) == n, (len(a['t_s']), len(b['t_s']),
                                                 online['stop_reason'])
    assert online['stop_reason'] == offline['stop_reason'] == 'duration'
    assert b['chosen'][:-1] == a['chosen'][:-1]
    for key in ('ego', 'obj', 'post_thwf', 'post_md', 'prior_thwf', 'prejudice'):
        np.testing.assert_allclose(np.asarray(b[key], dtype=float),
                                   np.asarray(a[key], dtype=float), rtol=0, atol=1e-9,
                                   err_msg=key)
    for key in ('pi_tendency', 'pp_tendency', 'chosen_prob'):
        np.testing.assert_allclose(np.asarray(b[key][:-1], dtype=float),
                                   np.asarray(a[key][:-1], dtype=float), rtol=0, atol=1e-9,
                                   err_msg=key)
    # the window beliefs were observed (not only priors) for the last steps
    assert sum(p > 0 for p in a['prejudice']) >= n - 31
    for k in ('progress_m', 'min_thw_s', 'rms_jerk_mps3', 'obj_min_accel_mps2'):
        assert online['metrics'][k] == pytest.approx(offline['metrics'][k], abs=1e-9)
