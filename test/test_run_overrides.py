"""`comm-planner run`'s node parameters, without ROS: the scene_state readers the replay (or the
simulator) waits for must be all of them. With `--record` the monitor reads scene_state too; a
count of 3 there let the replay start before the planner had matched, and under load the planner
lost a run's first 63 frames (scripts/stress_test.sh, run 3)."""
from __future__ import annotations

import pytest

from comm_planner.cli import build_parser
from comm_planner.cli.nodes import START_TIMEOUT_S, run_overrides


@pytest.mark.parametrize('record', [False, True])
@pytest.mark.parametrize('foxglove', [False, True])
@pytest.mark.parametrize('closed_loop', [False, True])
def test_the_driver_waits_for_every_scene_state_reader(tmp_path, record, foxglove, closed_loop):
    argv = ['run', '--bag', 'bags/S008']
    argv += ['--record', str(tmp_path / 'rec')] if record else []
    argv += ['--foxglove'] if foxglove else []
    argv += ['--closed-loop'] if closed_loop else []
    o = run_overrides(build_parser().parse_args(argv))
    readers = 3 + record + foxglove   # belief_updater, planner, the runner; recorder; bridge
    driver = o['simulator'] if closed_loop else o['perception_replay']
    assert driver['wait_for_subscribers'] == readers
    assert driver['wait_timeout_s'] == START_TIMEOUT_S
    assert ('record_path' in o['comm_monitor']) == record
