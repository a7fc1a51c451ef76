"""`comm-planner run` (the README's main job), `echo` and `plot-planes`, as a user runs them."""
from __future__ import annotations

import subprocess
import sys

import pytest
from nodes_support import REPO, Probe, process_alive, smallest_bag, write_weights

pytestmark = pytest.mark.ros


def cli(env: dict, *args: str, timeout_s: float = 600.0) -> subprocess.CompletedProcess:
    from comm_planner.nodes.runner import child_env
    return subprocess.run([sys.executable, '-m', 'comm_planner.cli', *args],
                          env={**child_env(), **env}, capture_output=True, text=True,
                          timeout=timeout_s, cwd=REPO)


def test_run_once_shows_planes_records_and_stops_on_its_own(ros_env, tmp_path):
    from comm_planner.io.bagio import load_record
    from comm_planner.io.planes_plot import read_planes
    bag = smallest_bag()
    n_frames = load_record(bag).counts['messages']
    weights = write_weights(tmp_path / 'w.yaml', bag)
    rec = tmp_path / 'rec'
    proc = cli(ros_env.env, 'run', '--bag', str(bag), '--once', '--as-fast', '--weights',
               str(weights), '--record', str(rec), '--quiet')
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    pi = [ln for ln in lines if ln.startswith('PI ')]
    summary = next(ln for ln in lines if ln.startswith('summary:'))
    assert len(pi) == n_frames, (summary, proc.stderr[-2000:])
    assert sum('P-I pride' in ln and 'P-P prejudice' in ln for ln in pi) == n_frames
    assert f'{n_frames} frames played, {n_frames} decisions ({n_frames} plans)' in summary
    # the end of a finite replay is expected: the planner reports idle, not stale input
    planner_line = next(ln for ln in lines if ln.startswith('  planner: '))
    assert planner_line.startswith('  planner: OK: idle: input ended'), planner_line
    # the recording holds the planes of every frame, readable offline
    rows = read_planes(rec)
    assert len(rows) == n_frames and all(r['valid'] for r in rows)
    png = tmp_path / 'planes.png'
    out = cli(ros_env.env, 'plot-planes', str(rec), '--out', str(png))
    assert out.returncode == 0, out.stderr
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b'\x89PNG'


def test_echo_prints_messages_as_yaml(ros_env):
    import yaml
    from comm_planner_msgs.msg import CommPlanes
    probe = Probe(ros_env.domain_id)
    try:
        pub = probe.publisher('comm_planes', CommPlanes)
        from comm_planner.nodes.runner import child_env
        echo = subprocess.Popen([sys.executable, '-m', 'comm_planner.cli', 'echo', 'comm_planes',
                                 '--count', '2', '--timeout', '120'],
                                env={**child_env(), **ros_env.env}, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=REPO)
        probe.spin_until(lambda: pub.get_subscription_count() > 0, 90.0, 'the echo subscriber')
        msg = CommPlanes(pair_id='S999', valid=True, pride=0.25, inquiry=0.5,
                         pi_tendency=float('nan'))
        for _ in range(2):
            pub.publish(msg)
        out, err = echo.communicate(timeout=120)
    finally:
        probe.close()
    assert echo.returncode == 0, err
    docs = [d for d in yaml.safe_load_all(out) if d]
    assert len(docs) == 2
    assert docs[0]['pair_id'] == 'S999' and docs[0]['pride'] == 0.25
    assert docs[0]['inquiry'] == 0.5 and docs[0]['pi_tendency'] != docs[0]['pi_tendency']
    assert docs[0]['header']['stamp'] == {'sec': 0, 'nanosec': 0}


def test_run_stops_with_the_reason_when_a_node_cannot_start(ros_env, tmp_path):
    """The weights file the planner would refuse at configure is refused before any node
    starts (io/checks.py, nodes/runner.check_before_start), with the reason."""
    bad = tmp_path / 'bad.yaml'
    bad.write_text('format: comm_planner.weights/0\n')
    proc = cli(ros_env.env, 'run', '--bag', str(smallest_bag()), '--weights', str(bad),
               '--quiet', timeout_s=180.0)
    assert proc.returncode == 2
    assert 'older than' in proc.stderr and str(bad) in proc.stderr
    assert 'refused to configure' not in proc.stderr   # no node was started to refuse it
    assert 'Traceback' not in proc.stderr


def _child_pid(parent: int, module: str, timeout_s: float = 120.0) -> int:
    """pid of the process running `python -m <module>` whose parent is `parent` (/proc)."""
    import os
    import time
    from pathlib import Path
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        for d in Path('/proc').iterdir():
            if not d.name.isdigit():
                continue
            try:
                stat = (d / 'stat').read_text()
                cmd = (d / 'cmdline').read_bytes().split(b'\0')
            except OSError:
                continue
            ppid = int(stat.rsplit(')', 1)[1].split()[1])
            if ppid == parent and module.encode() in cmd:
                return int(d.name)
        time.sleep(0.1)
    raise AssertionError(f'no child {module} of {parent} (pid {os.getpid()})')


STOP_S = 90.0   # SIGINT to exit: the runner's stop grace (20 s) and the summary, loaded machine


def _run_and_kill_planner(env: dict, tmp_path, respawn: bool) -> tuple[int, list[str], str]:
    """`comm-planner run` at 0.5x on the smallest bag; kill -9 the planner after 15 plane lines.
    With respawn, the bag loops and the run is interrupted (SIGINT) once 10 more plane lines
    came after the kill (however long the restart takes on a loaded machine). The runner starts
    with SIGINT ignored, as a script's `comm-planner run ... &` does: kills a runner that keeps
    the inherited SIG_IGN and never stops (the hang that scripts/stress_test.sh found).
    Returns (exit status, stdout lines, stderr)."""
    import os
    import signal
    import threading
    from comm_planner.nodes.runner import child_env
    bag = smallest_bag()
    weights = write_weights(tmp_path / 'w.yaml', bag)
    extra = ['--respawn', '--loop'] if respawn else ['--once']
    proc = subprocess.Popen([sys.executable, '-m', 'comm_planner.cli', 'run', '--bag', str(bag),
                             '--rate', '0.5', '--weights', str(weights), *extra],
                            env={**child_env(), **env}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    out: list[str] = []
    err: list[str] = []
    threading.Thread(target=lambda: err.extend(proc.stderr), daemon=True).start()
    timer = threading.Timer(600.0, proc.kill)   # a hung run fails the test, never the suite
    timer.start()
    stop_timer = threading.Timer(STOP_S, proc.kill)   # from the SIGINT on
    try:
        assert proc.stdout is not None
        n_pi, killed_at = 0, None
        for line in proc.stdout:
            out.append(line.rstrip('\n'))
            n_pi += line.startswith('PI ')
            if n_pi == 15 and killed_at is None:
                os.kill(_child_pid(proc.pid, 'comm_planner.nodes.planner'), signal.SIGKILL)
                killed_at = n_pi
            elif respawn and killed_at is not None and n_pi >= killed_at + 10:
                proc.send_signal(signal.SIGINT)
                stop_timer.start()
                killed_at = 10**9
        proc.wait(timeout=600)
    finally:
        timer.cancel()
        stop_timer.cancel()
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, out, ''.join(err)


def test_run_shows_a_killed_node_as_dead_and_exits_1(ros_env, tmp_path):
    """Kills: a summary that shows a dead node's last published status ('OK: planning')."""
    rc, out, err = _run_and_kill_planner(ros_env.env, tmp_path, respawn=False)
    assert rc == 1, (out[-10:], err[-2000:])
    assert 'planner exited with status -9' in err
    planner_line = next(ln for ln in out if ln.startswith('  planner: '))
    assert planner_line.startswith('  planner: DEAD (exit status -9'), planner_line


def test_run_respawns_a_killed_planner_and_planning_resumes(ros_env, tmp_path):
    """--respawn: the planner is restarted, the restart is logged and counted, and valid plans
    come again after it (10 plane lines after the kill, counted as plans in the summary)."""
    rc, out, err = _run_and_kill_planner(ros_env.env, tmp_path, respawn=True)
    assert rc != -9, (f'run killed: it did not stop within {STOP_S:g} s of SIGINT, or 10 plane '
                      f'lines did not come within 600 s; last lines {out[-3:]}')
    assert rc == 130, (out[-10:], err[-2000:])   # a looping run ends by the SIGINT: 130
    assert 'planner exited with status -9; respawned (restart 1)' in err
    planner_line = next(ln for ln in out if ln.startswith('  planner: '))
    assert '[restarted 1x]' in planner_line and 'DEAD' not in planner_line, planner_line
    summary = next(ln for ln in out if ln.startswith('summary:'))
    plans = int(summary.split('decisions (')[1].split(' plans')[0])
    assert plans >= 25, summary   # the restarted planner planned again


@pytest.mark.parametrize('sig', ['SIGTERM', 'SIGKILL'])
def test_run_stopped_or_killed_leaves_no_node_behind(ros_env, tmp_path, sig):
    """Kills: a runner that dies on SIGTERM (e.g. `timeout`) and orphans its node processes,
    which then keep answering in the domain; and nodes that outlive a runner killed with -9
    (a stress run's next test in that domain got their decisions)."""
    import signal
    import time
    from comm_planner.nodes.runner import child_env
    bag = smallest_bag()
    weights = write_weights(tmp_path / 'w.yaml', bag)
    proc = subprocess.Popen([sys.executable, '-m', 'comm_planner.cli', 'run', '--bag', str(bag),
                             '--loop', '--weights', str(weights), '--quiet'],
                            env={**child_env(), **ros_env.env}, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, cwd=REPO)
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith('PI '):
                break
        pids = [_child_pid(proc.pid, f'comm_planner.nodes.{n}')
                for n in ('belief_updater', 'planner', 'comm_monitor', 'perception_replay')]
        proc.send_signal(getattr(signal, sig))
        out = proc.stdout.read()
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert ('summary:' in out) == (sig == 'SIGTERM')
    t_end = time.monotonic() + 30.0
    alive = pids
    while alive and time.monotonic() < t_end:
        alive = [p for p in pids if process_alive(p)]
        time.sleep(0.2)
    assert not alive, f'node processes left running after {sig}: {alive}'
