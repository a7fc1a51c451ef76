"""The runner's signal set-up (`runner.interrupt_on_signals`), without ROS.

A non-interactive shell starts every `cmd &` with SIGINT ignored, and Python keeps an inherited
SIG_IGN: a `comm-planner run` started that way (CI scripts, scripts/stress_test.sh) never stopped
on SIGINT. Each case starts a child with the dispositions such a shell (or `nohup`) hands down.
"""
from __future__ import annotations

import signal
import subprocess
import sys

import pytest
from nodes_support import process_alive

CHILD = ('import time\n'
         'from comm_planner.nodes.runner import interrupt_on_signals\n'
         'interrupt_on_signals()\n'
         'try:\n'
         '    print("ready", flush=True)\n'
         '    time.sleep(60)\n'
         'except KeyboardInterrupt as exc:\n'
         '    print(f"interrupted by {exc}", flush=True)\n')


def _child(ignored: tuple[signal.Signals, ...]) -> subprocess.Popen:
    def preexec() -> None:
        # exactly the dispositions of the case, whatever this test run inherited (a suite
        # started under nohup would otherwise hand SIGHUP down ignored to every case)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT):
            signal.signal(sig, signal.SIG_IGN if sig in ignored else signal.SIG_DFL)
    proc = subprocess.Popen([sys.executable, '-c', CHILD], stdout=subprocess.PIPE, text=True,
                            preexec_fn=preexec)
    assert proc.stdout is not None and proc.stdout.readline().strip() == 'ready'
    return proc


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_stop_signal_interrupts_although_the_parent_ignored_sigint(sig):
    proc = _child((signal.SIGINT, signal.SIGQUIT))   # what `cmd &` in a script inherits
    proc.send_signal(sig)
    out, _ = proc.communicate(timeout=30)
    assert out.strip() == f'interrupted by signal {int(sig)}'


def test_sighup_stays_ignored_under_nohup():
    proc = _child((signal.SIGHUP,))
    try:
        proc.send_signal(signal.SIGHUP)
        with pytest.raises(subprocess.TimeoutExpired):
            proc.wait(timeout=1.0)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
        assert out.strip() == f'interrupted by signal {int(signal.SIGINT)}'
    finally:
        if proc.poll() is None:
            proc.kill()


# -- nodes die with the runner that started them (runner.die_with_runner) -------------------------
NODE = ('import os, signal, time\n'
        'from comm_planner.nodes.runner import die_with_runner\n'
        'signal.signal(signal.SIGTERM, lambda *_: os._exit(0))\n'
        'die_with_runner()\n'
        'print(os.getpid(), flush=True)\n'
        'time.sleep(120)\n')
RUNNER = ('import subprocess, sys, time\n'
          'from comm_planner.nodes.runner import ProcessGroup\n'
          'group = ProcessGroup(lambda name, line: print(line, flush=True))\n'
          'if sys.argv[1] == "group":\n'
          '    group.start("node", [sys.executable, "-c", sys.argv[2]])\n'
          'else:   # a plain parent, as a shell running `ros2 run ... &`\n'
          '    subprocess.Popen([sys.executable, "-c", sys.argv[2]])\n'
          'time.sleep(120)\n')


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='prctl(PR_SET_PDEATHSIG)')
@pytest.mark.parametrize('parent', ['group', 'plain'])
def test_a_node_ends_with_the_runner_that_started_it_and_only_then(parent):
    import os
    import time
    runner = subprocess.Popen([sys.executable, '-c', RUNNER, parent, NODE],
                              stdout=subprocess.PIPE, text=True)
    assert runner.stdout is not None
    pid = int(runner.stdout.readline())
    try:
        runner.kill()   # -9: the runner cannot stop its nodes itself
        runner.wait(timeout=30)
        t_end = time.monotonic() + (30.0 if parent == 'group' else 2.0)   # plain: must outlive
        while process_alive(pid) and time.monotonic() < t_end:
            time.sleep(0.05)
        assert process_alive(pid) == (parent == 'plain'), f'node {pid} alive: {process_alive(pid)}'
    finally:
        if process_alive(pid):
            os.kill(pid, 9)
