"""Shared fixtures and markers of the comm_planner test suite.

Markers (pytest runs with --strict-markers, pytest.ini):
    shared_data  needs the shared data folder (NGSIM files, the paper); skipped when it is absent.
                 Found at $COMM_PLANNER_SHARED, else <repo>/../shared.
    ros          starts rclpy / DDS participants; use the `ros_env` fixture.
    slow         takes more than ~10 s (colcon builds, ...); still part of the suite and of CI.

ROS isolation: `ros_env` keeps DDS on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and gives
each test its own ROS_DOMAIN_ID, cycling through BASE .. BASE + SPAN - 1 where BASE is the
ROS_DOMAIN_ID the run was started with (scripts/test.sh: 80 unless set, .ci/run: 70) and SPAN is
$COMM_PLANNER_DOMAIN_SPAN (default 5). Under pytest-xdist (`-n N`, scripts/test.sh) worker k
cycles through its own BASE + k * SPAN .. BASE + (k + 1) * SPAN - 1, and the worker's own
processes default to the first of them, so the run takes BASE .. BASE + N * SPAN - 1 and no two
workers share a domain. Concurrent runs whose ranges do not overlap never share a domain;
consecutive tests never share one either, so a straggling process of one test cannot feed the next.
"""
from __future__ import annotations

import itertools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
# Fast-DDS (Linux) accepts domain ids 0..232; ids above 101 need an unusual port range.
MAX_DOMAIN_ID = 101


def _run_domains() -> tuple[int, int]:
    """(BASE, SPAN): the ROS_DOMAIN_ID the run was started with, $COMM_PLANNER_DOMAIN_SPAN."""
    raw_base = os.environ.get('ROS_DOMAIN_ID', '0') or '0'
    raw_span = os.environ.get('COMM_PLANNER_DOMAIN_SPAN', '5')
    try:
        base, span = int(raw_base), int(raw_span)
    except ValueError:
        raise pytest.UsageError(
            f'ROS_DOMAIN_ID={raw_base!r} / COMM_PLANNER_DOMAIN_SPAN={raw_span!r}: both must be '
            'integers') from None
    return base, span


def check_domains(base: int, span: int, workers: int) -> None:
    """Refuse a run whose domains BASE .. BASE + WORKERS * SPAN - 1 leave 0..MAX_DOMAIN_ID."""
    last = base + workers * span - 1
    if span < 1 or base < 0 or last > MAX_DOMAIN_ID:
        raise pytest.UsageError(
            f'ROS domains {base}..{last} (ROS_DOMAIN_ID={base}, COMM_PLANNER_DOMAIN_SPAN={span}, '
            f'{workers} worker(s)) must lie within 0..{MAX_DOMAIN_ID}; lower ROS_DOMAIN_ID or the '
            'number of workers (-n)')


def _worker() -> tuple[int, int]:
    """(index, count) of this pytest-xdist worker; (0, 1) in a run without workers."""
    name = os.environ.get('PYTEST_XDIST_WORKER', '')   # 'gw0', 'gw1', ... in a worker
    if not name:
        return 0, 1
    return int(name.removeprefix('gw')), int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))


_RUN_BASE, _SPAN = _run_domains()
_WORKER, _WORKERS = _worker()
check_domains(_RUN_BASE, _SPAN, _WORKERS)
_BASE = _RUN_BASE + _WORKER * _SPAN   # this process's first domain
_NEXT_DOMAIN = itertools.cycle(range(_BASE, _BASE + _SPAN))
if _WORKERS > 1:
    # a child started outside `ros_env` takes the worker's first domain, never another worker's
    os.environ['ROS_DOMAIN_ID'] = str(_BASE)


# Property tests draw the same examples on every run and machine (derandomize): CI must not
# fail on one run in N because a random draw met a floating-point boundary. For a random search
# (new examples each run) use HYPOTHESIS_PROFILE=explore.
try:
    from hypothesis import settings as _hyp_settings
    _hyp_settings.register_profile('ci', derandomize=True, database=None, print_blob=True)
    _hyp_settings.register_profile('explore', derandomize=False, print_blob=True)
    _hyp_settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'ci'))
except ImportError:   # hypothesis is in requirements.lock; without it the property tests fail
    pass


def shared_dir() -> Path | None:
    """The shared data folder, or None when this machine has none."""
    candidates = [os.environ.get('COMM_PLANNER_SHARED'), REPO.parent / 'shared']
    for c in candidates:
        if c and Path(c).is_dir() and any(Path(c).iterdir()):
            return Path(c)
    return None


def pytest_configure(config: pytest.Config) -> None:
    workers = getattr(config.option, 'numprocesses', None)   # pytest-xdist's -n, resolved
    if isinstance(workers, int) and workers > 1 and not os.environ.get('PYTEST_XDIST_WORKER'):
        check_domains(_RUN_BASE, _SPAN, workers)   # in the controller, before any worker starts
    config.addinivalue_line(
        'markers', 'shared_data: needs the shared data folder; skipped when it is absent')
    config.addinivalue_line('markers', 'ros: starts rclpy/DDS participants (use ros_env)')
    config.addinivalue_line('markers', 'slow: takes more than ~10 s (colcon builds, ...)')


def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker('shared_data') and shared_dir() is None:
        pytest.skip('needs the shared data folder (set COMM_PLANNER_SHARED, or place it at '
                    f'{REPO.parent / "shared"}); not present on this machine')


@pytest.fixture(name='shared_dir')
def shared_dir_fixture() -> Path:
    """Path of the shared data folder; skips the test when there is none."""
    path = shared_dir()
    if path is None:
        pytest.skip('the shared data folder is not present on this machine')
    return path


@dataclass(frozen=True)
class RosEnv:
    """The DDS settings of one test: pass `env` to subprocesses, `domain_id` to rclpy.init."""
    domain_id: int
    env: dict[str, str]


@pytest.fixture
def ros_env(monkeypatch: pytest.MonkeyPatch) -> RosEnv:
    """Loopback-only discovery and a domain of this test's own, in os.environ and for children.

    In-process rclpy must be initialised after this fixture (it reads the environment):
    `rclpy.init(context=ctx, domain_id=ros_env.domain_id)`.
    """
    domain = next(_NEXT_DOMAIN)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    monkeypatch.delenv('ROS_STATIC_PEERS', raising=False)
    monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
    return RosEnv(domain_id=domain, env=dict(os.environ))


# -- closed-loop fixtures shared by test_sim*.py and test_sumo_world.py ----------------------
@pytest.fixture(scope='module')
def model() -> Any:
    """The closed loop's model of the shipped weights (closed_loop.inputs.load_sim_model)."""
    import torch

    from comm_planner.closed_loop.inputs import load_sim_model
    torch.set_num_threads(1)
    return load_sim_model(None)[0]


@pytest.fixture(scope='module')
def inp() -> Any:
    """The episode input of the shipped pair S001 (closed_loop.inputs.load_episode_input)."""
    from comm_planner.closed_loop.inputs import load_episode_input
    return load_episode_input(Path(__file__).resolve().parents[1] / 'bags' / 'S001')
