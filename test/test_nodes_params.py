"""Node parameters: refusal to start on bad weights or parameters, live updates validated.

The planner runs as its own process; updates go through its real set_parameters service.
"""
from __future__ import annotations

import subprocess
import sys

import pytest
import yaml
from nodes_support import REPO, Probe, smallest_bag, write_weights

pytestmark = pytest.mark.ros


def run_planner(env: dict, *params: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    from comm_planner.nodes.runner import child_env
    cmd = [sys.executable, '-m', 'comm_planner.nodes.planner', '--ros-args']
    for p in params:
        cmd += ['-p', p]
    return subprocess.run(cmd, env={**child_env(), **env}, capture_output=True, text=True,
                          timeout=timeout_s, cwd=REPO)


def test_planner_refuses_to_start_without_a_weights_file(ros_env, tmp_path):
    missing = tmp_path / 'nope.yaml'
    proc = run_planner(ros_env.env, f'weights_path:={missing}')
    assert proc.returncode == 2
    out = proc.stdout + proc.stderr
    assert f'{missing}: no such weights file' in out
    assert 'Traceback' not in out


def test_planner_refuses_to_start_on_an_invalid_weights_file(ros_env, tmp_path):
    good = write_weights(tmp_path / 'good.yaml', smallest_bag())
    data = yaml.safe_load(good.read_text())
    data['theta_sc'].pop('pride')
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump(data))
    proc = run_planner(ros_env.env, f'weights_path:={bad}')
    assert proc.returncode == 2
    out = proc.stdout + proc.stderr
    assert str(bad) in out and 'theta_sc' in out and 'pride' in out
    assert 'Traceback' not in out
    other = tmp_path / 'other.yaml'
    other.write_text('format: something/9\n')
    proc = run_planner(ros_env.env, f'weights_path:={other}')
    assert proc.returncode == 2 and 'format' in proc.stdout + proc.stderr


def test_planner_refuses_an_invalid_parameter_at_start_up(ros_env, tmp_path):
    weights = write_weights(tmp_path / 'w.yaml', smallest_bag())
    proc = run_planner(ros_env.env, f'weights_path:={weights}', 'max_input_age_s:=-1.0')
    assert proc.returncode == 2
    assert 'max_input_age_s' in proc.stdout + proc.stderr
    proc = run_planner(ros_env.env, f'weights_path:={weights}', 'stamp_check:=sometimes')
    assert proc.returncode == 2
    assert 'stamp_check' in proc.stdout + proc.stderr and 'clock' in proc.stdout + proc.stderr
    proc = run_planner(ros_env.env, f'weights_path:={weights}', 'choice:=best')
    assert proc.returncode == 2
    assert 'choice' in proc.stdout + proc.stderr and 'manoeuvre' in proc.stdout + proc.stderr


def test_invalid_parameter_updates_are_rejected_with_the_reason(ros_env, tmp_path):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    from comm_planner.nodes.runner import ProcessGroup, node_command
    weights = write_weights(tmp_path / 'w.yaml', smallest_bag())
    group = ProcessGroup(lambda name, line: None)
    probe = Probe(ros_env.domain_id)
    try:
        group.start('planner', node_command('planner', [], {'weights_path': str(weights)}))
        setp = probe.node.create_client(SetParameters, '/planner/set_parameters')
        getp = probe.node.create_client(GetParameters, '/planner/get_parameters')
        probe.spin_until(lambda: setp.service_is_ready() and getp.service_is_ready(), 90.0,
                         'the planner parameter services')

        def call(client, request):
            fut = client.call_async(request)
            probe.spin_until(fut.done, 30.0, 'a parameter service answer')
            return fut.result()

        def set_one(name: str, value: ParameterValue):
            req = SetParameters.Request(parameters=[Parameter(name=name, value=value)])
            return call(setp, req).results[0]

        dbl = ParameterType.PARAMETER_DOUBLE
        r = set_one('max_input_age_s', ParameterValue(type=dbl, double_value=-1.0))
        assert not r.successful and 'max_input_age_s' in r.reason
        r = set_one('stamp_check', ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                  string_value='sometimes'))
        assert not r.successful and 'not one of clock, receipt' in r.reason
        r = set_one('rate_hz', ParameterValue(type=dbl, double_value=5.0))
        assert not r.successful and 'read-only' in r.reason.lower()
        r = set_one('max_input_age_s', ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                      string_value='soon'))
        assert not r.successful and r.reason
        r = set_one('top_k', ParameterValue(type=ParameterType.PARAMETER_INTEGER,
                                            integer_value=0))
        assert not r.successful and 'top_k' in r.reason
        # a valid update is applied
        r = set_one('max_input_age_s', ParameterValue(type=dbl, double_value=0.5))
        assert r.successful, r.reason
        got = call(getp, GetParameters.Request(names=['max_input_age_s', 'stamp_check',
                                                      'rate_hz']))
        assert [v.double_value for v in got.values[:1]] == [0.5]
        assert got.values[1].string_value == 'clock' and got.values[2].double_value == 10.0
        assert group.alive('planner')
    finally:
        codes = group.stop()
        probe.close()
    assert codes['planner'] == 0
