"""Process runner: starts the four nodes as separate processes, watches them, stops them cleanly.

`launch` is not available from PyPI, so `comm-planner run` does here what
launch/comm_planner.launch.py does on a real ROS install: the same four executables with the
same parameter file(s) and remappings. Children get the parent's full environment (the
ros-wheels bootstrapper needs it, see shared notes) plus PYTHONPATH for this package; each runs
in its own session so that a Ctrl-C reaches the runner first, which then stops the nodes in
order (SIGINT, then SIGTERM, then SIGKILL after grace periods).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from comm_planner.resources import checkout_root

NODES = ('belief_updater', 'planner', 'comm_monitor', 'perception_replay')
PACKAGE_ROOT = checkout_root()   # the folder holding the package (the children's PYTHONPATH)


def node_command(name: str, params_files: list[Path], overrides: dict[str, object],
                 remaps: list[str] | None = None) -> list[str]:
    """argv that runs node `name` as `python -m comm_planner.nodes.<name> --ros-args ...`."""
    cmd = [sys.executable, '-m', f'comm_planner.nodes.{name}', '--ros-args']
    for f in params_files:
        cmd += ['--params-file', str(f)]
    for key, value in overrides.items():
        cmd += ['-p', f'{key}:={ros_value(value)}']
    for r in remaps or []:
        cmd += ['-r', r]
    return cmd


def ros_value(value: object) -> str:
    """A Python value as `-p name:=value` wants it (YAML)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(ros_value(v) for v in value) + ']'
    if isinstance(value, str):
        return value if value else "''"
    return str(value)


def interrupt_on_signals() -> None:
    """Make SIGINT and SIGTERM (and SIGHUP, unless it was inherited ignored, as under `nohup`)
    raise KeyboardInterrupt in the main thread, so that the caller's `finally` stops its node
    processes instead of orphaning them.

    SIGINT needs this too: Python leaves SIGINT ignored when the parent ignored it, and a
    non-interactive shell ignores it in every command started with `&` (a CI script, the
    stress script). Such a `comm-planner run` never stopped on the SIGINT / Ctrl-C it is
    documented to stop on (the respawn test hung for 600 s under scripts/stress_test.sh).
    """
    from comm_planner.interrupts import install_stop_handlers
    install_stop_handlers()   # the one implementation, also behind every comm-planner command


RUNNER_PID_ENV = 'COMM_PLANNER_RUNNER_PID'   # set for the nodes a ProcessGroup starts
PR_SET_PDEATHSIG = 1   # linux/prctl.h


def die_with_runner() -> None:
    """In a node process: if a ProcessGroup started it, ask the kernel for SIGTERM when that
    parent dies, even by SIGKILL (prctl PR_SET_PDEATHSIG; Linux only). A runner killed with
    -9 (or by the OOM killer, or a test's timer) otherwise orphans its nodes, which go on
    answering in the domain: the next run in that domain then gets their decisions.

    Only for a node whose parent is the runner named in $COMM_PLANNER_RUNNER_PID: a node
    started from a shell (`ros2 run ... &`) keeps running when that shell exits. The signal
    follows the parent *thread* that started the child, so a ProcessGroup starts its nodes from
    a thread that lives as long as the group (the main thread everywhere in this package).
    """
    want = os.environ.get(RUNNER_PID_ENV, '')
    if not want.isdigit() or int(want) != os.getppid() or not sys.platform.startswith('linux'):
        return
    import ctypes
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
        return   # not fatal: the node only loses the safety net
    if os.getppid() != int(want):   # the runner died between fork and prctl
        os.kill(os.getpid(), signal.SIGTERM)


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(PACKAGE_ROOT)] + ([env['PYTHONPATH']] if env.get('PYTHONPATH') else []))
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    env.setdefault('RCUTILS_CONSOLE_OUTPUT_FORMAT', '[{severity}] [{name}]: {message}')
    return env


@dataclass
class Child:
    name: str
    cmd: list[str]
    proc: subprocess.Popen | None = None
    started_s: float = 0.0
    restarts: int = 0
    reader: threading.Thread | None = None
    lines: list[str] = field(default_factory=list)   # last lines, for error reports


class ProcessGroup:
    """A set of node processes with line-forwarding of their output."""

    def __init__(self, printer: Callable[[str, str], None] | None = None) -> None:
        self.children: dict[str, Child] = {}
        self.printer = printer or (lambda name, line: print(f'[{name}] {line}', flush=True))
        self._lock = threading.Lock()

    def start(self, name: str, cmd: list[str]) -> Child:
        child = self.children.get(name) or Child(name, cmd)
        child.cmd = cmd
        env = {**child_env(), RUNNER_PID_ENV: str(os.getpid())}
        child.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      text=True, bufsize=1, start_new_session=True)
        child.started_s = time.monotonic()
        child.reader = threading.Thread(target=self._forward, args=(child, child.proc),
                                        daemon=True)
        child.reader.start()
        self.children[name] = child
        return child

    def restart(self, name: str) -> Child:
        """Start `name` again with its last command (launch's respawn); counts the restart."""
        child = self.children[name]
        child.restarts += 1
        return self.start(name, child.cmd)

    def _forward(self, child: Child, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            line = line.rstrip('\n')
            child.lines = (child.lines + [line])[-20:]
            with self._lock:
                self.printer(child.name, line)

    def alive(self, name: str) -> bool:
        c = self.children.get(name)
        return bool(c and c.proc and c.proc.poll() is None)

    def returncode(self, name: str) -> int | None:
        c = self.children.get(name)
        return c.proc.poll() if c and c.proc else None

    def stop(self, names: list[str] | None = None,
             grace_s: float = 20.0) -> dict[str, int | None]:
        """SIGINT each, wait up to grace_s (a node on a loaded machine can take several seconds
        to close its DDS participant), then SIGTERM, then SIGKILL. Returns the exit codes."""
        names = [n for n in (names or list(self.children)) if n in self.children]
        live = [self.children[n] for n in names if self.alive(n)]
        procs = [c.proc for c in live if c.proc is not None]
        for proc in procs:
            proc.send_signal(signal.SIGINT)
        for sig, wait_s in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 2.0), (None, 2.0)):
            t_end = time.monotonic() + wait_s
            while time.monotonic() < t_end and any(p.poll() is None for p in procs):
                time.sleep(0.02)
            left = [p for p in procs if p.poll() is None]
            if not left or sig is None:
                break
            for proc in left:
                proc.send_signal(sig)
        for c in live:
            if c.reader is not None:
                c.reader.join(timeout=1.0)
        return {n: pr.poll() for n in names if (pr := self.children[n].proc) is not None}

def startup_error(lines: list[str], keep: int = 3) -> str:
    """What a node that died during start-up said, for the runner's one-line error: from its
    last `error: ...` line (common.run_node's format, which names the file or parameter) to the
    end, so that a message of several lines (a YAML error) keeps its first line; else its last
    `keep` lines."""
    starts = [i for i, ln in enumerate(lines) if ln.startswith('error: ')]
    tail = lines[starts[-1]:] if starts else lines[-keep:]
    return ' | '.join(ln.strip() for ln in tail if ln.strip())


# -- before any node starts ---------------------------------------------------------------------
def file_parameters(node: str, files: list[Path]) -> dict[str, tuple[object, str]]:
    """name -> (value, file) that ROS 2 parameter files give node `node` (its own section and
    the '/**' wildcard, later files over earlier ones; nested keys joined with '.')."""
    import yaml

    from comm_planner.errors import ConfigError

    def flat(d: dict, prefix: str = '') -> dict[str, object]:
        out: dict[str, object] = {}
        for k, v in d.items():
            out.update(flat(v, f'{prefix}{k}.') if isinstance(v, dict) else {f'{prefix}{k}': v})
        return out

    values: dict[str, tuple[object, str]] = {}
    for f in files:
        try:
            data = yaml.safe_load(Path(f).read_text(encoding='utf-8')) or {}
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise ConfigError(f'{f}: not a readable YAML parameter file ({exc}).') from exc
        if not isinstance(data, dict):
            raise ConfigError(f'{f}: a parameter file maps node names to '
                              f'"ros__parameters: ..."; got {type(data).__name__}.')
        for key in ('/**', node, f'/{node}'):
            section = data.get(key)
            if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict):
                given = flat(section['ros__parameters'])
                values.update({k: (v, str(f)) for k, v in given.items()})
    return values


def check_before_start(nodes: list[str], params_files: Callable[[str], list[Path]],
                       overrides: dict[str, dict[str, object]]) -> None:
    """What each node would refuse at start-up, checked here before any node starts (ConfigError
    naming the node, the parameter, where its value came from, and the reason): every declared
    parameter against its range, choices and checks (the nodes' own PARAMS tables), and the
    weights file the planner and the belief updater would load, with the planner's settings."""
    from comm_planner.errors import CommPlannerError, ConfigError
    from comm_planner.nodes.interfaces import params_of
    for node in nodes:
        specs = {s.name: s for s in params_of(node)}
        given = file_parameters(node, params_files(node))
        given.update({k: (v, 'the command line') for k, v in overrides.get(node, {}).items()})
        values: dict[str, Any] = {n: s.default for n, s in specs.items()}
        values.update({k: v for k, (v, _) in given.items() if k in specs})
        for name, spec in specs.items():
            reason = spec.validate(values[name], values)
            if reason:
                where = given.get(name, (None, 'its default'))[1]
                raise ConfigError(f'node {node}: {reason} (value from {where}); nothing was '
                                  'started.')
        if node in ('planner', 'belief_updater'):
            from comm_planner.nodes.planner_model import load_planner_model
            p = values.get('weights_path') or None
            try:
                load_planner_model(
                    p, safety_gate=bool(values.get('safety_gate', True)),
                    choice=values.get('choice'),
                    theta_pride=values['theta_pride'] if values.get('override_theta_pride')
                    else None,
                    theta_inquiry=values['theta_inquiry'] if values.get('override_theta_inquiry')
                    else None)
            except CommPlannerError as exc:
                raise ConfigError(f'node {node}: weights_path: {exc} Nothing was started.'
                                  ) from exc
        if node == 'simulator':   # the episode settings, as the simulator builds them
            from comm_planner.core.sim import SimConfig
            thwf = str(values['true_thwf']).strip()
            try:
                SimConfig(object_model=str(values['object_model']),
                          true_thwf=float(thwf) if thwf else None,
                          seed=int(values['seed']),
                          duration_s=float(values['duration_s']),
                          belief_mode=str(values['belief_mode']),
                          forgetting=float(values['forgetting']),
                          level1_choice=str(values['level1_choice']))
            except (CommPlannerError, ValueError) as exc:
                raise ConfigError(f'node simulator: {exc} Nothing was started.') from exc
