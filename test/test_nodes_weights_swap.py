"""Weights swapped live, over real DDS: the planner's weights_path updated during a replay.

The suite (belief_updater, planner, perception_replay as fast as the planner answers) plays the
smallest shipped bag with weights A. After 30 decisions the test asks the planner's real
set_parameters service for a broken weights file (refused, with the reason, and A stays), then
runs `comm-planner set-weights B`. Every decision before the swap equals A's offline plan of its
scene state (core.plan.plan_scene), every decision after equals B's, the switch happens once,
between two decisions, and the cycle it took effect at is the one the planner logged,
published on /diagnostics and `set-weights` printed; with the update served between planning
callbacks (the default) and in a thread of its own (parameter_thread).
"""
from __future__ import annotations

import hashlib
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from nodes_support import REPO, Probe, scene_state_msgs, smallest_bag, start_nodes, write_weights

pytestmark = pytest.mark.ros
TOP_K = 5   # config/planner.params.yaml


def other_weights(a: Path, out: Path) -> Path:
    """Weights B: A with a stronger speed preference and another pride weight."""
    data = yaml.safe_load(a.read_text())
    data['theta_e']['speed'] = 3.0 * float(data['theta_e']['speed']) - 0.5
    data['theta_sc']['pride'] = float(data['theta_sc']['pride']) + 2.0
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def offline(msg: Any, model: Any) -> Any:
    from comm_planner.core.plan import plan_scene
    from comm_planner.nodes import convert
    scene, reason = convert.scene_from_msg(msg, model)
    assert not reason, reason
    return plan_scene(scene, model.weights, model.core, model.scales, top_k=TOP_K)


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:12]


@pytest.mark.parametrize('parameter_thread', [False, True])
def test_weights_swapped_during_a_replay(ros_env, tmp_path, parameter_thread):
    from comm_planner_msgs.msg import Decision
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    from comm_planner.nodes import planner_model
    from comm_planner.nodes.common import RECORD_QOS, stamp_ns
    from comm_planner.nodes.runner import ProcessGroup, child_env

    bag = smallest_bag()
    frames = scene_state_msgs(bag)
    a = write_weights(tmp_path / 'a.yaml', bag)
    b = other_weights(a, tmp_path / 'b.yaml')
    broken = tmp_path / 'broken.yaml'
    data = yaml.safe_load(a.read_text())
    data['theta_sc'].pop('pride')
    broken.write_text(yaml.safe_dump(data))
    model_a, model_b = planner_model.load_planner_model(a), planner_model.load_planner_model(b)

    probe = Probe(ros_env.domain_id)
    decisions = probe.collect('decision', Decision)
    diags: list[dict[str, str]] = []
    probe.subs['/diagnostics'] = probe.node.create_subscription(
        DiagnosticArray, '/diagnostics', lambda m: diags.extend(
            {'message': s.message, **{kv.key: kv.value for kv in s.values}}
            for s in m.status if s.name == '/planner: status'), RECORD_QOS)
    setp = probe.node.create_client(SetParameters, '/planner/set_parameters')
    lines: list[str] = []
    group = ProcessGroup(lambda name, line: lines.append(f'[{name}] {line}'))
    common = {'use_sim_time': True, 'weights_path': str(a), 'max_input_age_s': 30.0}
    try:
        start_nodes(group, ['belief_updater', 'planner'], {
            'belief_updater': common,
            'planner': {**common, 'beliefs_wait_s': 5.0, 'use_belief_priors': False,
                        'parameter_thread': parameter_thread}})
        probe.wait_matched({'decision': 1, '/diagnostics': 2}, 180.0)
        probe.spin_until(setp.service_is_ready, 120.0, 'the planner set_parameters service')
        start_nodes(group, ['perception_replay'], {'perception_replay': {
            'bag': str(bag), 'as_fast_as_planner': True, 'wait_for_subscribers': 2,
            'wait_timeout_s': 300.0}})
        probe.wait_count(decisions, 30, 'the first decisions',
                         lambda: group.alive('perception_replay'))
        # hold the replay while the new file is set: the command's start-up (seconds) must not
        # race the end of a short as-fast replay; the planner's cycle timer swaps it in while
        # the replay waits, and every decision after the resume is planned with B
        replay = probe.node.create_client(SetParameters, '/perception_replay/set_parameters')
        probe.spin_until(replay.service_is_ready, 60.0, 'the replay set_parameters service')

        def set_paused(on: bool) -> None:
            v = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=on)
            f = replay.call_async(SetParameters.Request(
                parameters=[Parameter(name='paused', value=v)]))
            probe.spin_until(f.done, 60.0, f'the replay paused={on}')
            assert f.result().results[0].successful, f.result().results[0].reason

        set_paused(True)
        # the replay holds at its next frame; decisions already published may still sit in the
        # probe's reader queue (spin_until stops as soon as the answer is in), so the hold is
        # read as two quiet seconds with no new decision, not as the count at the answer
        seen = [len(decisions), time.monotonic()]

        def quiet() -> bool:
            if len(decisions) != seen[0]:
                seen[:] = [len(decisions), time.monotonic()]
            return time.monotonic() - seen[1] > 2.0
        probe.spin_until(quiet, 60.0, 'the replay to hold (decisions kept coming)')
        n_held = len(decisions)
        assert n_held < len(frames) - 1, (n_held, len(frames))

        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(broken))
        fut = setp.call_async(SetParameters.Request(
            parameters=[Parameter(name='weights_path', value=value)]))
        probe.spin_until(fut.done, 60.0, 'the answer to the broken weights file')
        refused = fut.result().results[0]
        n_refused = len(decisions)

        cli = subprocess.Popen(
            [sys.executable, '-m', 'comm_planner.cli', 'set-weights', str(b), '--timeout',
             '120'], env={**child_env(), **ros_env.env}, cwd=REPO, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
        probe.spin_until(lambda: cli.poll() is not None, 150.0, 'comm-planner set-weights')
        out, err = cli.communicate()
        set_paused(False)
        probe.wait_count(decisions, len(frames), 'decisions',
                         lambda: group.alive('perception_replay'))
        probe.spin_until(lambda: not group.alive('perception_replay'), 60.0, 'the replay end')
        t_end = time.monotonic() + 3.0
        probe.spin_until(lambda: time.monotonic() > t_end, 5.0, 'the last diagnostics')
        assert group.alive('planner'), group.children['planner'].lines[-5:]
    finally:
        codes = group.stop()
        probe.close()
    assert all(c == 0 for c in codes.values()), (codes, lines[-30:])

    # the broken file was refused with the reason, and A stayed
    assert not refused.successful
    assert str(broken) in refused.reason and 'pride' in refused.reason, refused.reason
    assert cli.returncode == 0, (out, err)

    ids = [d.weights_id for d in decisions]
    assert set(ids) == {model_a.weights_id, model_b.weights_id} and \
        model_a.weights_id == digest(a) != digest(b) == model_b.weights_id
    k = ids.index(model_b.weights_id)   # the first decision planned with B
    assert ids == [model_a.weights_id] * k + [model_b.weights_id] * (len(ids) - k)
    assert n_refused <= k < len(frames) - 1, (n_refused, k, len(frames))
    cycle = k + 1
    assert f'from cycle {cycle}' in out and digest(b) in out, out
    swapped = [line for line in lines if 'weights swapped' in line]
    assert len(swapped) == 1 and str(b) in swapped[0] and digest(b) in swapped[0] \
        and f'from cycle {cycle}' in swapped[0], swapped
    assert any(str(broken) in line and 'refused' in line for line in lines)
    assert any('pride' in d['weights_refused'] for d in diags)
    last = diags[-1]
    assert (last['weights_digest'], last['weights_path'], last['weights_swaps'],
            last['weights_since_cycle'], last['weights_refused']) == \
        (digest(b), str(b), '1', str(cycle), '')

    # every decision equals the offline plan of the weights it was planned with
    assert [stamp_ns(d.header.stamp) for d in decisions] == [t for t, _ in frames]
    differ = 0
    for i, ((_, msg), d) in enumerate(zip(frames, decisions)):
        assert d.valid, (i, d.status)
        pa, pb = offline(msg, model_a), offline(msg, model_b)
        want = pa if i < k else pb
        differ += pa.chosen != pb.chosen or not np.allclose(pa.top_probs, pb.top_probs,
                                                            atol=1e-6)
        assert d.chosen_index == want.chosen, i
        assert list(d.top_indices) == [int(j) for j in want.top_indices], i
        np.testing.assert_allclose(d.top_probabilities, want.top_probs, rtol=0, atol=1e-9)
        assert d.chosen_probability == pytest.approx(float(want.probs[want.chosen]), abs=1e-9)
    assert differ >= len(frames) // 2, f'A and B plan alike on {len(frames) - differ} frames'


def test_the_swaps_trial_plan_refuses_weights_whose_game_is_not_finite():
    """WeightsSwap.prepare plans one synthetic scene with the new model; a model whose game
    is not finite (weights built past the file's bounds) is refused with the reason naming the
    weight, and nothing is pending.

    Kills: the trial plan letting NaN probabilities through (`set-weights` accepted a file of
    theta_e.speed = 1e308 and the planner then published p=nan)."""
    import dataclasses

    from comm_planner.core.game import Weights
    from comm_planner.nodes.planner_model import load_planner_model
    from comm_planner.nodes.weights_swap import WeightsSwap
    current = load_planner_model(None)
    m = current.weights.to_mappings()
    huge = dataclasses.replace(current, weights=Weights.from_values(
        {**m['theta_e'], 'speed': 1e308}, m['theta_o'], m['theta_sc']))
    swap = WeightsSwap()
    reason = swap.prepare('huge.yaml', current, lambda path: huge)
    assert reason is not None and 'theta_e.speed = 1e+308' in reason, reason
    assert 'not finite' in reason and swap.take() is None
    assert swap.prepare('same.yaml', current, lambda path: current) is None   # a good one
    assert swap.take() is current
