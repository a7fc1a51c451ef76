"""The node suite as processes on one machine (`comm-planner run`, docs/nodes.md): start,
lifecycle, discovery, respawn, drain and the end-of-run summary.
"""
from __future__ import annotations

import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Callable
from typing import Any

from comm_planner.errors import CommPlannerError, ConfigError
from comm_planner.nodes.lifecycle import MANAGED_NODES
from comm_planner.resources import config_path

START_TIMEOUT_S = 180.0   # node start-up (imports, warm-up) + discovery; minutes on a busy machine
DRAIN_QUIET_S = 5.0   # end of bag: give up on the frames in flight after this long without one
MAX_RESPAWNS = 5   # per node and run: a node that keeps dying (bad config) is left dead
# the suite's internal edges, node -> the topics its subscriptions must have matched (DDS level,
# as the node reports in its /diagnostics matched_in) before the replay starts; scene_state is
# the replay's own wait (wait_for_subscribers)
INTERNAL_EDGES = {'planner': ('/beliefs',), 'comm_monitor': ('/beliefs', '/decision')}


def node_params_files(name: str, extra: list[str]) -> list[Path]:
    files = []
    default = config_path(f'{name}.params.yaml')
    if default.is_file():
        files.append(default)
    for f in extra:
        if not Path(f).is_file():
            raise ConfigError(f'{f}: no such parameter file.')
        files.append(Path(f).resolve())
    return files


class Watcher:
    """In-process node of the runner: counts what the suite publishes for the summary."""

    def __init__(self) -> None:
        import rclpy
        from comm_planner_msgs.msg import CommPlanes, Decision, PlannerStatus, SceneState
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        from comm_planner.nodes.diagnostics import DIAGNOSTICS_QOS, DIAGNOSTICS_TOPIC

        from comm_planner.nodes.common import RECORD_QOS as STREAM_QOS   # counts: keep all
        from comm_planner.nodes.common import STATUS_QOS
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, args=[])
        self.node = rclpy.create_node('comm_planner_run', context=self.ctx)
        self.states = 0
        self.decisions = 0
        self.plans = 0
        self.no_plan_reasons: dict[str, int] = {}
        self.planes: list[Any] = []
        self.status: dict[str, str] = {}
        self._lifecycle: dict[str, Any] = {}   # node name -> ChangeState client
        n = self.node
        n.create_subscription(SceneState, 'scene_state', self._on_state, STREAM_QOS)
        self._sub_decision = n.create_subscription(Decision, 'decision', self._on_decision,
                                                   STREAM_QOS)
        self._sub_planes = n.create_subscription(CommPlanes, 'comm_planes', self._on_planes,
                                                 STREAM_QOS)
        n.create_subscription(PlannerStatus, 'status', self._on_status, STATUS_QOS)
        self.matched_in: dict[str, dict[str, int]] = {}   # node -> topic -> matched publishers
        n.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics,
                              DIAGNOSTICS_QOS)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(n)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self.ctx.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 - context shut down while spinning
                return

    def _on_state(self, _msg: Any) -> None:
        self.states += 1

    def _on_decision(self, msg: Any) -> None:
        self.decisions += 1
        if msg.valid:
            self.plans += 1
        else:
            key = msg.status.split(':')[0][:60]
            self.no_plan_reasons[key] = self.no_plan_reasons.get(key, 0) + 1

    def _on_planes(self, msg: Any) -> None:
        self.planes.append(msg)

    def _on_diagnostics(self, msg: Any) -> None:
        from comm_planner.nodes.diagnostics import parse_edges
        for st in msg.status:
            node = st.name.split(':')[0].lstrip('/')
            for kv in st.values:
                if kv.key == 'matched_in':
                    self.matched_in[node] = parse_edges(kv.value)

    def edges_matched(self) -> bool:
        """Every internal edge (INTERNAL_EDGES) matched at the DDS level, as the subscribing
        node reports it."""
        return all(self.matched_in.get(node, {}).get(topic, 0) >= 1
                   for node, topics in INTERNAL_EDGES.items() for topic in topics)

    def _on_status(self, msg: Any) -> None:
        self.status[msg.node] = f'{("OK", "WARN", "ERROR")[min(msg.level, 2)]}: {msg.message}'

    def change_state(self, name: str, transition: str, check: Callable[[], None],
                     t_end: float) -> bool:
        """Ask managed node `name` for a lifecycle transition ('configure', 'activate', ...)
        over its change_state service; its success. `check()` raises when a node died."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        client = self._lifecycle.get(name)
        if client is None:
            client = self._lifecycle[name] = self.node.create_client(
                ChangeState, f'{name}/change_state')

        def wait(done: Callable[[], bool], what: str, poll_s: float) -> None:
            while not done():
                check()
                if time.monotonic() > t_end:
                    raise CommPlannerError(f'{what} within {START_TIMEOUT_S:g} s')
                time.sleep(poll_s)

        wait(client.service_is_ready, f'{name}/change_state did not appear', 0.05)
        fut = client.call_async(ChangeState.Request(transition=Transition(label=transition)))
        wait(fut.done, f'{name} did not answer {transition}', 0.02)
        return bool(fut.result().success)

    def ready(self, state_readers: int) -> bool:
        """All nodes discovered (graph counts; `state_readers` subscribe to scene_state), the
        runner's own subscriptions to what it counts (decision, comm_planes) matched at the DDS
        level, and every internal edge matched at the DDS level (edges_matched)."""
        n = self.node
        return (n.count_subscribers('scene_state') >= state_readers
                and n.count_subscribers('beliefs') >= 1
                and n.count_subscribers('decision') >= 2 and n.count_publishers('comm_planes') >= 1
                and n.count_publishers('decision') >= 1 and n.count_publishers('beliefs') >= 1
                and self._sub_decision.get_publisher_count() >= 1
                and self._sub_planes.get_publisher_count() >= 1
                and self.edges_matched())

    def close(self) -> None:
        import rclpy
        rclpy.try_shutdown(context=self.ctx)
        self._thread.join(timeout=2.0)
        self.node.destroy_node()


def summarize(w: Watcher, wall_s: float, dead: dict[str, int] | None = None,
              restarts: dict[str, int] | None = None) -> str:
    """The end-of-run summary; a node that died (and was not respawned) is shown as dead with
    its exit status, never with the last status it published."""
    valid = [p for p in w.planes if p.valid]
    played = w.status.get('perception_replay', '')
    played = played.split('finished: ')[1].split(' frames')[0] if 'finished: ' in played else '?'
    lines = [f'summary: {played} frames played, {w.decisions} decisions ({w.plans} plans), '
             f'{len(w.planes)} plane values ({len(valid)} valid) in {wall_s:.1f} s']
    if w.no_plan_reasons:
        lines.append('  no plan: ' + ', '.join(f'{k} x{v}' for k, v in w.no_plan_reasons.items()))
    if valid:
        for name in ('pride', 'inquiry', 'prejudice', 'pi_tendency', 'pi_intensity',
                     'pp_tendency', 'pp_intensity'):
            xs = [getattr(p, name) for p in valid if math.isfinite(getattr(p, name))]
            if xs:
                lines.append(f'  {name:13s} mean {sum(xs) / len(xs):+.4f}  min {min(xs):+.4f}  '
                             f'max {max(xs):+.4f}')
    dead = dead or {}
    restarts = restarts or {}
    for node in sorted(set(w.status) | set(dead)):
        s = w.status.get(node, '(no status)')
        extra = f' [restarted {restarts[node]}x]' if restarts.get(node) else ''
        if node in dead:
            lines.append(f'  {node}: DEAD (exit status {dead[node]}; its last status was '
                         f'"{s}"){extra}')
        else:
            lines.append(f'  {node}: {s}{extra}')
    return '\n'.join(lines)


def drain(watcher: Watcher, quiet_s: float = DRAIN_QUIET_S) -> None:
    """End of bag: let the frames in flight through planner and monitor. Waits until every
    scene state the runner saw has its plane values, or until none came for `quiet_s` (a dead
    node): a fixed quiet time after the last plane values would stop the nodes with frames still
    queued on a loaded machine."""
    t_last, n_last = time.monotonic(), len(watcher.planes)
    while len(watcher.planes) < watcher.states:
        if len(watcher.planes) != n_last:
            t_last, n_last = time.monotonic(), len(watcher.planes)
        elif time.monotonic() - t_last > quiet_s:
            return
        time.sleep(0.05)


@dataclass
class SuiteRun:
    """The processes of one `run` and what the steps of `run_suite` learn about them."""

    group: Any                          # runner.ProcessGroup
    watcher: Watcher
    nodes: tuple[str, ...]              # started before the driver
    serving: list[str] = field(default_factory=list)   # foxglove_bridge's 'serving' line
    dead: dict[str, int] = field(default_factory=dict)
    restarts: dict[str, int] = field(default_factory=dict)

    def check_started(self) -> None:
        """CommPlannerError naming the node that exited during start-up, with its reason."""
        from comm_planner.nodes.runner import startup_error
        for name in self.nodes:
            code = self.group.returncode(name)
            if code is not None:
                raise CommPlannerError(f'{name} exited with status {code} during start-up: '
                                       f'{startup_error(self.group.children[name].lines)}')


def output_printer(quiet: bool, serving: list[str]) -> Callable[[str, str], None]:
    """What `run` prints of its nodes' output: the monitor's P-I / P-P lines and the bridge's
    address on stdout, everything else on stderr (nothing with `quiet`)."""
    def printer(name: str, line: str) -> None:
        if name == 'comm_monitor' and line.startswith('PI '):
            print(line, flush=True)
        elif name == 'foxglove_bridge' and line.startswith('foxglove_bridge: serving'):
            serving.append(line)
            print(line, flush=True)
        elif not quiet:
            print(f'[{name}] {line}', file=sys.stderr, flush=True)
    return printer


def activate_managed(run: SuiteRun, t_end: float) -> None:
    """Configure (weights loaded and checked), then activate, every managed node; a refusal
    raises CommPlannerError with the status the node gave as its reason."""
    watcher = run.watcher
    for name in MANAGED_NODES:
        for transition in ('configure', 'activate'):
            if not watcher.change_state(name, transition, run.check_started, t_end):
                t_why = time.monotonic() + 5.0   # the status with the reason, on its topic
                while 'failed' not in watcher.status.get(name, '') and \
                        time.monotonic() < t_why:
                    time.sleep(0.05)
                raise CommPlannerError(f'{name} refused to {transition}: '
                                       f'{watcher.status.get(name, "(no status)")}')


def await_discovery(run: SuiteRun, state_readers: int, t_end: float) -> None:
    """Wait until the nodes discovered each other (and the bridge serves, if it runs)."""
    while not (run.watcher.ready(state_readers)
               and (run.serving or 'foxglove_bridge' not in run.nodes)):
        run.check_started()
        if time.monotonic() > t_end:
            raise CommPlannerError(
                f'the nodes did not start and discover each other within '
                f'{START_TIMEOUT_S:g} s (check ROS_DOMAIN_ID / '
                'ROS_AUTOMATIC_DISCOVERY_RANGE, and the machine load).')
        time.sleep(0.05)


def handle_exit(run: SuiteRun, name: str, code: int, respawn: bool,
                respawn_delay_s: float) -> None:
    """A node other than the driver exited: respawn it (`respawn`, up to MAX_RESPAWNS), or
    record it as dead and let the others run on."""
    if respawn and run.restarts.get(name, 0) < MAX_RESPAWNS:
        time.sleep(respawn_delay_s)
        if name in MANAGED_NODES:   # nobody drives a respawned one: it starts itself
            run.group.children[name].cmd += ['-p', 'autostart:=true']
        run.group.restart(name)
        run.restarts[name] = run.group.children[name].restarts
        print(f'comm-planner run: {name} exited with status {code}; respawned '
              f'(restart {run.restarts[name]})', file=sys.stderr, flush=True)
        return
    run.dead[name] = code
    why = (f'it was respawned {MAX_RESPAWNS} times already' if respawn
           else 'use --respawn to restart dead nodes')
    print(f'comm-planner run: {name} exited with status {code}; the others '
          f'keep running ({why})', file=sys.stderr, flush=True)


def supervise(run: SuiteRun, driver: str, t0: float, timeout_s: float, respawn: bool,
              respawn_delay_s: float) -> int:
    """Until the driver ends (its exit status) or `timeout_s` passes (0): every other node
    that exits is respawned or recorded (`handle_exit`)."""
    while True:
        time.sleep(0.1)
        if timeout_s and time.monotonic() - t0 > timeout_s:
            return 0
        code = run.group.returncode(driver)
        if code is not None:
            drain(run.watcher)
            return int(code)
        for name in run.nodes:
            code = run.group.returncode(name)
            if code is not None and name not in run.dead:
                handle_exit(run, name, code, respawn, respawn_delay_s)


def run_suite(overrides: dict[str, dict[str, Any]], params: list[str], *,
              closed_loop: bool = False, timeout_s: float = 0.0, respawn: bool = False,
              respawn_delay_s: float = 0.5, quiet: bool = False) -> int:
    """Start the suite's nodes as processes with their parameter files (`params` after the
    package's) and `overrides` (node -> parameter -> value), drive the managed nodes through
    configure and activate, wait until all of them discovered each other, then start the driver
    (perception_replay, or the simulator with `closed_loop`); print the P-I / P-P line of every
    cycle, respawn dead nodes with `respawn`, stop at the driver's end (or after `timeout_s`,
    or on Ctrl-C) and print the summary. Returns the exit status of the run."""
    from comm_planner.nodes.runner import ProcessGroup, check_before_start, node_command
    for var, default in (('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'),):
        os.environ.setdefault(var, default)
    driver = 'simulator' if closed_loop else 'perception_replay'
    # what a node would refuse at start-up is refused here, before any node starts
    check_before_start([n for n in overrides if n != ('perception_replay' if closed_loop
                                                      else 'simulator')],
                       lambda n: node_params_files(n, params), overrides)
    serving: list[str] = []
    run = SuiteRun(ProcessGroup(output_printer(quiet, serving)), Watcher(),
                   ('belief_updater', 'planner', 'comm_monitor') + (
                       ('foxglove_bridge',) if 'foxglove_bridge' in overrides else ()),
                   serving)
    t0 = time.monotonic()
    rc = 0
    stopped: KeyboardInterrupt | None = None
    try:
        for name in run.nodes:
            run.group.start(name, node_command(name, node_params_files(name, params),
                                               overrides[name]))
        t_end = time.monotonic() + START_TIMEOUT_S
        activate_managed(run, t_end)
        await_discovery(run, overrides['perception_replay']['wait_for_subscribers'], t_end)
        run.group.start(driver, node_command(driver, node_params_files(driver, params),
                                             overrides[driver]))
        rc = supervise(run, driver, t0, timeout_s, respawn, respawn_delay_s)
    except KeyboardInterrupt as exc:
        stopped = exc
        print('comm-planner run: interrupted, stopping the nodes', file=sys.stderr, flush=True)
    finally:
        codes = run.group.stop(['perception_replay', 'simulator', 'comm_monitor', 'planner',
                                'belief_updater', 'foxglove_bridge'])
        if driver in run.group.children:   # it ran: say what came out
            print(summarize(run.watcher, time.monotonic() - t0, run.dead, run.restarts),
                  flush=True)
        run.watcher.close()
    bad = {n: c for n, c in codes.items() if c not in (0, None, -2, 130)}
    bad.update(run.dead)
    if bad:
        print(f'comm-planner run: exit codes {bad}', file=sys.stderr)
    if stopped is not None:   # the dispatcher's one line and status 130 / 143, never 0
        raise stopped
    return rc or (1 if bad else 0)
