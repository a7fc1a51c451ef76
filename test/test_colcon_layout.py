"""`colcon build` of both packages gives the layout `ros2 run` and `source install/setup.bash` use.

The workspace is laid out in a temporary folder the way a user's would be (src/comm_planner,
src/comm_planner_msgs) and built with the colcon of the venv (colcon-common-extensions from
PyPI). comm_planner_msgs is an ament_cmake package: on this pip-only machine the build needs the
venv as CMake prefix and msg_defs/cmake/pip_only_fix.cmake (see scripts/build_msgs.sh); a real
ROS 2 install needs neither.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
EXECUTABLES = ('perception_replay', 'belief_updater', 'planner', 'comm_monitor', 'comm-planner',
               'foxglove_bridge', 'simulator')
NODE_EXECUTABLES = EXECUTABLES[:4] + ('simulator',)
START_TIMEOUT_S = 180.0   # first start after the build compiles bytecode; CI machines are busy
PACKAGE_ITEMS = ('package.xml', 'setup.py', 'setup.cfg', 'resource', 'comm_planner', 'config',
                 'launch')
pytestmark = pytest.mark.slow


def _copy(src: Path, dst: Path) -> None:
    if src.is_dir():
        shutil.copytree(src, dst, ignore=shutil.ignore_patterns('__pycache__', '*.egg-info'))
    elif src.exists():
        shutil.copy2(src, dst)


@pytest.fixture(scope='module')
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ws = tmp_path_factory.mktemp('colcon_ws')
    (ws / 'src' / 'comm_planner').mkdir(parents=True)
    for item in PACKAGE_ITEMS:
        _copy(REPO / item, ws / 'src' / 'comm_planner' / item)
    _copy(REPO / 'msg_defs', ws / 'src' / 'comm_planner_msgs')
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV), CMAKE_PREFIX_PATH=str(VENV),
               PATH=f'{VENV / "bin"}{os.pathsep}{os.environ["PATH"]}', MAKEFLAGS='-j2')
    cmd = [str(VENV / 'bin' / 'colcon'), '--log-base', str(ws / 'log'), 'build',
           '--base-paths', 'src', '--build-base', 'build', '--install-base', 'install',
           '--event-handlers', 'console_direct-', 'console_cohesion+',
           '--cmake-args', f'-DPython3_EXECUTABLE={sys.executable}', '-DBUILD_TESTING=OFF',
           f'-DCMAKE_PROJECT_INCLUDE={REPO / "msg_defs" / "cmake" / "pip_only_fix.cmake"}']
    proc = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, \
        f'colcon build failed:\n{proc.stdout[-6000:]}{proc.stderr[-3000:]}'
    return ws


def _sourced(ws: Path, command: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """Run `command` in bash after `source install/setup.bash`, as a ROS user would."""
    return subprocess.run(['bash', '-c', f'source install/setup.bash && {command}'], cwd=ws,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize('exe', EXECUTABLES)
def test_executables_land_in_lib_comm_planner(workspace: Path, exe: str) -> None:
    path = workspace / 'install' / 'comm_planner' / 'lib' / 'comm_planner' / exe
    assert path.is_file(), f'{path} missing: ros2 run comm_planner {exe} would not find it'
    assert os.access(path, os.X_OK), f'{path} is not executable'
    shebang = path.read_text().splitlines()[0]
    assert shebang.startswith('#!') and 'python' in shebang, shebang
    assert Path(shebang[2:].split()[0]).exists(), f'{exe}: interpreter {shebang} does not exist'


def test_package_is_registered_in_the_ament_index(workspace: Path) -> None:
    share = workspace / 'install' / 'comm_planner' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'comm_planner').is_file()
    assert (share / 'comm_planner' / 'package.xml').read_text() == \
        (REPO / 'package.xml').read_text()
    for yaml in (REPO / 'config').glob('*.yaml'):
        assert (share / 'comm_planner' / 'config' / yaml.name).is_file(), yaml.name
    for launch in (REPO / 'launch').glob('*.launch.py'):
        assert (share / 'comm_planner' / 'launch' / launch.name).is_file(), launch.name
    assert (workspace / 'install' / 'setup.bash').is_file()


def test_messages_install_and_import_from_the_workspace(workspace: Path) -> None:
    msgs = workspace / 'install' / 'comm_planner_msgs'
    for msg in (REPO / 'msg_defs' / 'msg').glob('*.msg'):
        assert (msgs / 'share' / 'comm_planner_msgs' / 'msg' / msg.name).is_file(), msg.name
    proc = _sourced(workspace, f'{sys.executable} -c "import comm_planner_msgs.msg as m; '
                    'm.SceneState.__class__.__import_type_support__(); print(m.__file__)"')
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().startswith(str(msgs)), (
        f'after sourcing, comm_planner_msgs came from {proc.stdout.strip()}, not {msgs}')


def test_sourced_environment_finds_the_package(workspace: Path) -> None:
    proc = _sourced(workspace, f'{sys.executable} -c "from ament_index_python.packages import '
                    "get_package_prefix as g; print(g('comm_planner')); "
                    "print(g('comm_planner_msgs'))\"")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [str(workspace / 'install' / 'comm_planner'),
                                   str(workspace / 'install' / 'comm_planner_msgs')]


@pytest.mark.ros
@pytest.mark.parametrize('exe', NODE_EXECUTABLES)
def test_node_executable_accepts_ros_args(workspace: Path, exe: str, ros_env: Any) -> None:
    """The installed executable starts a node that honours `--ros-args -r __node:=`.

    The node either comes up under the remapped name (seen in the ROS graph), or, where it needs
    input this test does not give (a bag, weights), stops with a clear message that already uses
    the remapped name; a traceback or no sign of life within START_TIMEOUT_S fails.
    """
    import rclpy

    name = f'colcon_layout_{exe}'
    path = workspace / 'install' / 'comm_planner' / 'lib' / 'comm_planner' / exe
    child = subprocess.Popen(
        ['bash', '-c', f'source install/setup.bash && exec {path} --ros-args '
         f'-r __node:={name} --log-level info'],
        cwd=workspace, env=ros_env.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_env.domain_id)
    node = rclpy.create_node('colcon_layout_probe', context=context)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while name not in node.get_node_names() and time.monotonic() < deadline:
            if child.poll() is not None:
                break
            time.sleep(0.1)   # polling the graph for discovery, not waiting for data
        seen = name in node.get_node_names()
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        interrupted = child.poll() is None
        if interrupted:
            child.send_signal(signal.SIGINT)
        try:
            out, _ = child.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            child.kill()
            out, _ = child.communicate()
    if seen:   # up under the remapped name; what it printed after our SIGINT does not matter
        return
    assert not interrupted, (
        f'{exe} did not come up as node {name!r} within {START_TIMEOUT_S} s:\n{out}')
    assert 'Traceback' not in out, out
    assert name in out, f'{exe} neither appeared as node {name!r} nor named it ' \
                        f'(exit {child.returncode}):\n{out}'
