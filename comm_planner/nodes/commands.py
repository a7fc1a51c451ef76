"""`comm-planner run`, `comm-planner echo`, `comm-planner plot-planes` (the node suite's CLI).

run:          start perception_replay, belief_updater, planner and comm_monitor as separate
              processes with the same parameter files, show the P-I / P-P line of each cycle,
              stop them cleanly at the end of the bag (or on Ctrl-C) and print a summary.
echo:         print the messages of a topic as YAML (any type the package knows).
set-weights:  swap a running planner's weights file (its weights_path, SetParameters).
plot-planes:  draw the P-I and P-P trajectories of a recorded run (MCAP bag of comm_planes).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

from comm_planner.errors import BagError, CommPlannerError, ConfigError
from comm_planner.nodes.lifecycle import MANAGED_NODES

START_TIMEOUT_S = 180.0   # node start-up (imports, warm-up) + discovery; minutes on a busy machine
DRAIN_QUIET_S = 5.0   # end of bag: give up on the frames in flight after this long without one
MAX_RESPAWNS = 5   # per node and run: a node that keeps dying (bad config) is left dead
# the suite's internal edges, node -> the topics its subscriptions must have matched (DDS level,
# as the node reports in its /diagnostics matched_in) before the replay starts; scene_state is
# the replay's own wait (wait_for_subscribers)
INTERNAL_EDGES = {'planner': ('/beliefs',), 'comm_monitor': ('/beliefs', '/decision')}
CONFIG_DIR = Path(__file__).resolve().parent.parent.parent / 'config'


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'run', help='run the node suite on a bag (replay, beliefs, planner, monitor)',
        description='Start perception_replay, belief_updater, planner and comm_monitor as '
                    'separate processes (what launch/comm_planner.launch.py does on a ROS '
                    'install), print the P-I/P-P values of every cycle, stop at the end of the '
                    'bag or on Ctrl-C, and print a summary.')
    p.add_argument('--bag', default='bags',
                   help='pair bag folder, or a folder of them (default: bags)')
    p.add_argument('--pairs', nargs='*', default=None, help='pair ids to play (default: all)')
    p.add_argument('--rate', type=float, default=None, help='replay rate x log rate (1.0)')
    p.add_argument('--as-fast', action='store_true',
                   help='replay each frame as soon as the planner answered the previous one')
    p.add_argument('--loop', action='store_true', help='loop the bags until Ctrl-C')
    p.add_argument('--once', action='store_true',
                   help='one pass over the bags, then stop (the default unless --loop)')
    p.add_argument('--weights', default=None, help='weights file for the planner')
    p.add_argument('--params', action='append', default=[], metavar='FILE',
                   help='extra ROS 2 parameter file(s) (node_name: ros__parameters: ...)')
    p.add_argument('--record', default=None, metavar='DIR',
                   help='record all topics into this MCAP bag folder (comm_monitor)')
    p.add_argument('--foxglove', action='store_true',
                   help='serve every topic to Foxglove over WebSocket (foxglove_bridge node)')
    p.add_argument('--foxglove-port', type=int, default=8765, metavar='P',
                   help='port of the Foxglove WebSocket server (default 8765; 0 = any free)')
    p.add_argument('--foxglove-host', default='127.0.0.1', metavar='HOST',
                   help='address the Foxglove server binds to (default 127.0.0.1)')
    p.add_argument('--respawn', action='store_true',
                   help="restart a node that dies (as launch's respawn=True); restarts are "
                        'logged and counted in the summary')
    p.add_argument('--respawn-delay', type=float, default=0.5, metavar='S',
                   help='wait this long before restarting a dead node (0.5 s)')
    p.add_argument('--quiet', action='store_true', help='show only the P-I/P-P lines')
    p.add_argument('--closed-loop', action='store_true',
                   help='closed loop: the simulator node (core/sim.py) drives the first pair '
                        "of --bag from the planner's decisions instead of perception_replay")
    p.add_argument('--object', default='idm', choices=('log', 'idm', 'level1'),
                   help='closed loop: object model (default idm)')
    p.add_argument('--true-thwf', type=float, default=None,
                   help='closed loop, level1: the hidden true theta_THWF')
    p.add_argument('--duration', type=float, default=15.0,
                   help='closed loop: episode length [s] (15)')
    p.add_argument('--episode-out', default=None, metavar='FILE',
                   help='closed loop: write the episode record (JSON) here')
    p.add_argument('--timeout', type=float, default=0.0,
                   help='stop after this many seconds (0 = at the end of the bag)')
    p.set_defaults(func=cmd_run)

    e = subparsers.add_parser('echo', help='print the messages of a topic as YAML',
                              description='Subscribe to TOPIC and print each message as YAML '
                                          '(like ros2 topic echo).')
    e.add_argument('topic')
    e.add_argument('--type', default=None,
                   help='message type, e.g. comm_planner_msgs/msg/CommPlanes (default: '
                        'discovered)')
    e.add_argument('--count', type=int, default=0, help='stop after N messages (0 = never)')
    e.add_argument('--timeout', type=float, default=0.0,
                   help='give up after this many seconds (0 = never)')
    e.add_argument('--field', default=None, help='print only this field (dotted, e.g. pride)')
    e.set_defaults(func=cmd_echo)

    sw = subparsers.add_parser(
        'set-weights', help="swap a running planner's weights file (its weights_path)",
        description='Set the weights_path parameter of a running planner (the SetParameters '
                    'service, as `ros2 param set /planner weights_path FILE`): the planner loads '
                    'and validates FILE and swaps it in at its next cycle, or refuses it with '
                    'the reason and keeps its weights. Waits until /diagnostics shows the swap.')
    sw.add_argument('weights', help='weights file (comm_planner.weights/1 YAML)')
    sw.add_argument('--node', default='planner',
                    help='the planner node (default planner; e.g. /car1/planner)')
    sw.add_argument('--timeout', type=float, default=60.0,
                    help='give up after this many seconds (60)')
    sw.set_defaults(func=cmd_set_weights)

    pp = subparsers.add_parser('plot-planes', help='draw P-I / P-P trajectories of a recording',
                               description='Read comm_planes from a recorded MCAP bag and '
                                           'draw the P-I and P-P trajectories.')
    pp.add_argument('bag', help='bag folder recorded with comm-planner run --record')
    pp.add_argument('--out', required=True, help='output image (.png / .pdf / .svg)')
    pp.add_argument('--topic', default='/comm_planes')
    pp.set_defaults(func=cmd_plot_planes)


# -- run ---------------------------------------------------------------------------------------
def node_params_files(name: str, extra: list[str]) -> list[Path]:
    files = []
    default = CONFIG_DIR / f'{name}.params.yaml'
    if default.is_file():
        files.append(default)
    for f in extra:
        if not Path(f).is_file():
            raise ConfigError(f'{f}: no such parameter file.')
        files.append(Path(f).resolve())
    return files


def run_overrides(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """Per-node `-p` overrides from the command line."""
    o: dict[str, dict[str, Any]] = {n: {'use_sim_time': True}
                                    for n in ('perception_replay', 'belief_updater', 'planner',
                                              'comm_monitor')}
    rp = o['perception_replay']
    rp['bag'] = str(Path(args.bag).resolve())
    if args.pairs:
        rp['pairs'] = list(args.pairs)
    if args.rate is not None:
        rp['rate'] = float(args.rate)
    rp['use_sim_time'] = False   # it is the clock
    rp['as_fast_as_planner'] = bool(args.as_fast)
    rp['loop'] = bool(args.loop) and not args.once
    rp['exit_at_end'] = True
    # scene_state readers the replay waits for (DDS-matched): belief_updater, planner, this
    # runner, + the monitor's recorder, + the bridge. A count short of the real one let the
    # replay start before the planner matched: its first frames were lost (stress run)
    rp['wait_for_subscribers'] = 3 + bool(args.record) + bool(getattr(args, 'foxglove', False))
    rp['wait_timeout_s'] = START_TIMEOUT_S   # the graph already lists them: matching follows
    for n in MANAGED_NODES:   # the runner drives their lifecycle (configure, activate)
        o[n]['autostart'] = False
    if args.weights:
        o['planner']['weights_path'] = str(Path(args.weights).resolve())
        o['belief_updater']['weights_path'] = str(Path(args.weights).resolve())
    if args.record:
        o['comm_monitor']['record_path'] = str(Path(args.record).resolve())
    if getattr(args, 'foxglove', False):
        o['foxglove_bridge'] = {'use_sim_time': True, 'host': args.foxglove_host,
                                'port': int(args.foxglove_port)}
    if args.rate is not None and args.rate != 1.0 and not args.as_fast:
        # ages are on the sim clock (x rate) and since receipt (frames 0.1 s / rate apart):
        # scale the stale threshold so that it means the same at every rate
        r = float(args.rate)
        for n in ('planner', 'belief_updater'):
            o[n]['max_input_age_s'] = 0.35 * max(r, 1.0 / r)
    if getattr(args, 'closed_loop', False):
        o['simulator'] = closed_loop_overrides(args, o)
    return o


def closed_loop_overrides(args: argparse.Namespace, o: dict[str, dict[str, Any]]
                          ) -> dict[str, Any]:
    """The simulator node's parameters (and what the planner needs in the loop: the first
    beliefs of an episode may take longer than a replay frame)."""
    from comm_planner.nodes.perception_replay import find_bags
    bags = find_bags(args.bag)
    if args.pairs:
        bags = [b for b in bags if b.name in set(args.pairs)]
    if not bags:
        raise ConfigError(f'--closed-loop: no pair bag under {args.bag} matches '
                          f'{args.pairs}.')
    sim: dict[str, Any] = {'use_sim_time': False, 'bag': str(bags[0].resolve()),
                           'object_model': args.object, 'duration_s': float(args.duration),
                           'exit_at_end': True,
                           'wait_for_subscribers': o['perception_replay']['wait_for_subscribers'],
                           'wait_timeout_s': START_TIMEOUT_S}
    if args.true_thwf is not None:
        sim['true_thwf'] = repr(float(args.true_thwf))
    if args.weights:
        sim['weights_path'] = str(Path(args.weights).resolve())
    if args.episode_out:
        sim['out_path'] = str(Path(args.episode_out).resolve())
    o['planner']['beliefs_wait_s'] = 5.0
    return sim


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

    def change_state(self, name: str, transition: str, check: Any, t_end: float) -> bool:
        """Ask managed node `name` for a lifecycle transition ('configure', 'activate', ...)
        over its change_state service; its success. `check()` raises when a node died."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        client = self._lifecycle.get(name)
        if client is None:
            client = self._lifecycle[name] = self.node.create_client(
                ChangeState, f'{name}/change_state')
        while not client.service_is_ready():
            check()
            if time.monotonic() > t_end:
                raise CommPlannerError(f'{name}/change_state did not appear within '
                                       f'{START_TIMEOUT_S:g} s')
            time.sleep(0.05)
        fut = client.call_async(ChangeState.Request(transition=Transition(label=transition)))
        while not fut.done():
            check()
            if time.monotonic() > t_end:
                raise CommPlannerError(f'{name} did not answer {transition} within '
                                       f'{START_TIMEOUT_S:g} s')
            time.sleep(0.02)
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
    node). The former fixed rule (stop after 1 s without plane values) could stop the nodes with
    frames still queued on a loaded machine."""
    t_last, n_last = time.monotonic(), len(watcher.planes)
    while len(watcher.planes) < watcher.states:
        if len(watcher.planes) != n_last:
            t_last, n_last = time.monotonic(), len(watcher.planes)
        elif time.monotonic() - t_last > quiet_s:
            return
        time.sleep(0.05)


def cmd_run(args: argparse.Namespace) -> int:
    from comm_planner.nodes.perception_replay import find_bags
    from comm_planner.nodes.runner import (ProcessGroup, check_before_start, node_command,
                                           startup_error)
    find_bags(args.bag)   # fail early with a clear message
    for var, default in (('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'),):
        os.environ.setdefault(var, default)
    overrides = run_overrides(args)
    check_before_start([n for n in overrides if n != ('perception_replay' if args.closed_loop
                                                      else 'simulator')],
                       lambda n: node_params_files(n, args.params), overrides)

    serving: list[str] = []   # the foxglove_bridge's 'serving ... on ws://...' line

    def printer(name: str, line: str) -> None:
        if name == 'comm_monitor' and line.startswith('PI '):
            print(line, flush=True)
        elif name == 'foxglove_bridge' and line.startswith('foxglove_bridge: serving'):
            serving.append(line)
            print(line, flush=True)
        elif not args.quiet:
            print(f'[{name}] {line}', file=sys.stderr, flush=True)

    group = ProcessGroup(printer)
    watcher = Watcher()
    t0 = time.monotonic()
    rc = 0
    nodes = ('belief_updater', 'planner', 'comm_monitor') + (
        ('foxglove_bridge',) if 'foxglove_bridge' in overrides else ())
    dead: dict[str, int] = {}
    restarts: dict[str, int] = {}
    driver = 'simulator' if args.closed_loop else 'perception_replay'
    stopped: KeyboardInterrupt | None = None
    try:
        for name in nodes:
            group.start(name, node_command(name, node_params_files(name, args.params),
                                           overrides[name]))
        t_end = time.monotonic() + START_TIMEOUT_S
        state_readers = overrides['perception_replay']['wait_for_subscribers']

        def check_started() -> None:
            for name in nodes:
                code = group.returncode(name)
                if code is not None:
                    raise CommPlannerError(f'{name} exited with status {code} during start-up:'
                                           f' {startup_error(group.children[name].lines)}')

        for name in MANAGED_NODES:   # configure (weights loaded and checked), then activate
            for transition in ('configure', 'activate'):
                if not watcher.change_state(name, transition, check_started, t_end):
                    t_why = time.monotonic() + 5.0   # the status with the reason, on its topic
                    while 'failed' not in watcher.status.get(name, '') and \
                            time.monotonic() < t_why:
                        time.sleep(0.05)
                    raise CommPlannerError(f'{name} refused to {transition}: '
                                           f'{watcher.status.get(name, "(no status)")}')
        while not (watcher.ready(state_readers) and (serving or 'foxglove_bridge' not in nodes)):
            check_started()
            if time.monotonic() > t_end:
                raise CommPlannerError(
                    f'the nodes did not start and discover each other within '
                    f'{START_TIMEOUT_S:g} s (check ROS_DOMAIN_ID / '
                    'ROS_AUTOMATIC_DISCOVERY_RANGE, and the machine load).')
            time.sleep(0.05)
        group.start(driver, node_command(driver, node_params_files(driver, args.params),
                                         overrides[driver]))
        while True:
            time.sleep(0.1)
            if args.timeout and time.monotonic() - t0 > args.timeout:
                break
            code = group.returncode(driver)
            if code is not None:
                rc = code
                drain(watcher)
                break
            for name in nodes:
                code = group.returncode(name)
                if code is None or name in dead:
                    continue
                if args.respawn and restarts.get(name, 0) < MAX_RESPAWNS:
                    time.sleep(args.respawn_delay)
                    if name in MANAGED_NODES:   # nobody drives a respawned one: it starts itself
                        group.children[name].cmd += ['-p', 'autostart:=true']
                    group.restart(name)
                    restarts[name] = group.children[name].restarts
                    print(f'comm-planner run: {name} exited with status {code}; respawned '
                          f'(restart {restarts[name]})', file=sys.stderr, flush=True)
                else:
                    dead[name] = code
                    why = (f'it was respawned {MAX_RESPAWNS} times already' if args.respawn
                           else 'use --respawn to restart dead nodes')
                    print(f'comm-planner run: {name} exited with status {code}; the others '
                          f'keep running ({why})', file=sys.stderr, flush=True)
    except KeyboardInterrupt as exc:
        stopped = exc
        print('comm-planner run: interrupted, stopping the nodes', file=sys.stderr, flush=True)
    finally:
        codes = group.stop(['perception_replay', 'simulator', 'comm_monitor', 'planner',
                            'belief_updater', 'foxglove_bridge'])
        if driver in group.children:   # it ran: say what came out
            print(summarize(watcher, time.monotonic() - t0, dead, restarts), flush=True)
        watcher.close()
    bad = {n: c for n, c in codes.items() if c not in (0, None, -2, 130)}
    bad.update(dead)
    if bad:
        print(f'comm-planner run: exit codes {bad}', file=sys.stderr)
    if stopped is not None:   # the dispatcher's one line and status 130 / 143, never 0
        raise stopped
    return rc or (1 if bad else 0)


# -- echo --------------------------------------------------------------------------------------
def cmd_echo(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from comm_planner.nodes.convert import message_class, msg_to_dict, msg_to_yaml
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=[])
    node = rclpy.create_node('comm_planner_echo', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    topic = node.resolve_topic_name(args.topic)
    t_start = time.monotonic()
    n = 0

    def expired() -> bool:
        return bool(args.timeout) and time.monotonic() - t_start > args.timeout

    try:
        type_name = args.type
        while type_name is None:
            types = dict(node.get_topic_names_and_types())
            if topic in types:
                type_name = types[topic][0]
                break
            if expired():
                raise CommPlannerError(f'no publisher of {topic} seen within {args.timeout} s;'
                                       ' give --type or start the publisher.')
            executor.spin_once(timeout_sec=0.1)
        try:
            cls = message_class(type_name)
        except ValueError as exc:
            raise CommPlannerError(str(exc)) from exc
        durability = DurabilityPolicy.VOLATILE
        pubs = node.get_publishers_info_by_topic(topic)
        if pubs and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                        for p in pubs):
            durability = DurabilityPolicy.TRANSIENT_LOCAL
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=durability)
        if topic == '/clock':
            qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)

        def on_msg(msg: Any) -> None:
            nonlocal n
            n += 1
            if args.field:
                value: Any = msg_to_dict(msg)
                for part in args.field.split('.'):
                    value = value[part]
                print(value, flush=True)
            else:
                print(msg_to_yaml(msg) + '---', flush=True)

        node.create_subscription(cls, topic, on_msg, qos)
        while ctx.ok() and not (args.count and n >= args.count) and not expired():
            executor.spin_once(timeout_sec=0.1)
        if args.count and n < args.count:
            print(f'echo: {n} of {args.count} messages on {topic} before the timeout',
                  file=sys.stderr)
            return 1
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return 0


# -- set-weights -------------------------------------------------------------------------------
def cmd_set_weights(args: argparse.Namespace) -> int:
    """weights_path of a running planner over its set_parameters service; then wait for the
    planner's /diagnostics to show the new file's digest in use."""
    import hashlib

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor

    from comm_planner.nodes.diagnostics import DIAGNOSTICS_QOS, DIAGNOSTICS_TOPIC
    path = Path(args.weights).resolve()
    if not path.is_file():
        raise ConfigError(f'{args.weights}: no such weights file.')
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=[])
    node = rclpy.create_node('comm_planner_set_weights', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    target = args.node if args.node.startswith('/') else f'/{args.node}'
    t_end = time.monotonic() + args.timeout
    seen: dict[str, str] = {}

    def on_diag(msg: Any) -> None:
        for st in msg.status:
            if st.name == f'{target}: status':
                seen.update({kv.key: kv.value for kv in st.values})
                seen['message'] = st.message

    def spin_until(cond: Any, what: str) -> None:
        while not cond():
            if time.monotonic() > t_end:
                raise CommPlannerError(f'{what} within {args.timeout:g} s (is the planner '
                                       f'running in ROS_DOMAIN_ID '
                                       f'{os.environ.get("ROS_DOMAIN_ID", "0")}?)')
            executor.spin_once(timeout_sec=0.1)

    try:
        node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diag, DIAGNOSTICS_QOS)
        client = node.create_client(SetParameters, f'{target}/set_parameters')
        spin_until(client.service_is_ready, f'no {target}/set_parameters service')
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(path))
        fut = client.call_async(SetParameters.Request(
            parameters=[Parameter(name='weights_path', value=value)]))
        spin_until(fut.done, f'no answer from {target}/set_parameters')
        result = fut.result().results[0]
        if not result.successful:
            print(f'comm-planner set-weights: {target} refused {path}: {result.reason}',
                  file=sys.stderr)
            return 1
        print(f'{target}: weights_path {path} accepted (digest {digest}); waiting for the swap',
              flush=True)
        spin_until(lambda: seen.get('weights_digest') == digest,
                   f'{target} did not report the swap on {DIAGNOSTICS_TOPIC}')
        print(f'{target}: planning with {path} (digest {digest}) from cycle '
              f'{seen.get("weights_since_cycle", "?")}', flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return 0


# -- plot-planes -------------------------------------------------------------------------------
def read_planes(bag: str | Path, topic: str = '/comm_planes') -> list[dict[str, Any]]:
    """comm_planes messages of a recorded bag as dicts, in stamp order."""
    from rosbags.highlevel import AnyReader
    path = Path(bag)
    if not (path / 'metadata.yaml').is_file():
        raise BagError(f'{path}: not a rosbag2 folder (no metadata.yaml).')
    out = []
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            raise BagError(f'{path}: no {topic} topic; record with comm-planner run --record.')
        for conn, _t, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            d = {k: getattr(m, k) for k in ('pair_id', 'valid', 'pride', 'inquiry', 'prejudice',
                                            'pride_min', 'pride_max', 'inquiry_min',
                                            'inquiry_max', 'prejudice_min', 'prejudice_max',
                                            'pi_tendency', 'pi_intensity', 'pp_tendency',
                                            'pp_intensity')}
            d['t_s'] = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            out.append(d)
    out.sort(key=lambda d: d['t_s'])
    return out


def cmd_plot_planes(args: argparse.Namespace) -> int:
    """Draw the planes of a recording (planes_figure) into args.out."""
    rows = [r for r in read_planes(args.bag, args.topic) if r['valid']]
    if not rows:
        raise BagError(f'{args.bag}: no valid comm_planes messages to plot.')
    fig = planes_figure(rows)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    from comm_planner.io.files import save_figure
    save_figure(fig, out, dpi=120)
    n_pairs = len({r['pair_id'] for r in rows})
    print(f'wrote {out} ({len(rows)} plane values, {n_pairs} pair(s))')
    return 0


def planes_figure(rows: list[dict[str, Any]]) -> Any:
    """The P-I and P-P planes as in the paper's plane figure, and the values over time.

    Row 1: pride against inquiry (P-I) and against prejudice (P-P), each normalised by its
    bounds (the frame the tendency / intensity diagonals are defined in, core.planes), both
    diagonals drawn, the trajectory of each pair coloured by the time since its start.
    Row 2: pride, inquiry, prejudice over time (raw: pride [-], inquiry and prejudice [nats]).
    Row 3: the tendencies and intensities over time. `rows` as read_planes gives them (valid).
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    from comm_planner.core.planes import normalise
    fig, axes = plt.subplots(3, 2, figsize=(10, 12), layout='constrained',
                             gridspec_kw={'height_ratios': [3, 2, 2]})
    twins = [ax.twinx() for ax in axes[1]]   # inquiry / prejudice [nats] beside pride [-]
    pairs = sorted({r['pair_id'] for r in rows})
    sc = None
    for pair in pairs:
        rs = [r for r in rows if r['pair_id'] == pair]
        t = np.array([r['t_s'] for r in rs])
        t = t - t[0]
        p_n = np.array([normalise(r['pride'], r['pride_min'], r['pride_max']) for r in rs])
        for ax, key in zip(axes[0], ('inquiry', 'prejudice')):
            b_n = np.array([normalise(r[key], r[f'{key}_min'], r[f'{key}_max']) for r in rs])
            ax.plot(p_n, b_n, '-', lw=0.7, alpha=0.5, color='0.5')
            sc = ax.scatter(p_n, b_n, c=t, cmap='viridis', s=14, zorder=3)
            ax.annotate(f'{pair} start', (p_n[0], b_n[0]), fontsize=7)
        label = f' {pair}' if len(pairs) > 1 else ''
        for ax, twin, key in zip(axes[1], twins, ('inquiry', 'prejudice')):
            ax.plot(t, [r['pride'] for r in rs], label=f'pride{label}')
            twin.plot(t, [r[key] for r in rs], '--', color='C1', label=f'{key}{label}')
        for ax, name in zip(axes[2], ('pi', 'pp')):
            ax.plot(t, [r[f'{name}_tendency'] for r in rs], label=f'tendency{label}')
            ax.plot(t, [r[f'{name}_intensity'] for r in rs], '--', label=f'intensity{label}')
    panels = ((axes[0][0], 'inquiry', 'P-I plane', ('expression', 'elicitation')),
              (axes[0][1], 'prejudice', 'P-P plane', ('directive', 'compliance')))
    for ax, yk, name, ends in panels:
        ax.set_xlim(-0.05, 1.05)
        ax.set_ylim(-0.05, 1.05)
        ax.set_aspect('equal')
        ax.plot([0, 1], [0, 1], ':', color='0.6', lw=0.8)
        ax.plot([0, 1], [1, 0], ':', color='0.6', lw=0.8)
        ax.text(0.98, 0.02, f'{ends[0]} ->', ha='right', fontsize=8)
        ax.text(0.02, 0.98, f'<- {ends[1]}', va='top', fontsize=8)
        ax.set_xlabel('pride, normalised by its bounds')
        ax.set_ylabel(f'{yk}, normalised by its bounds')
        ax.set_title(name)
        ax.grid(alpha=0.3)
    titles = ('P-I values', 'P-P values', 'P-I diagonals', 'P-P diagonals')
    for ax, name in zip([*axes[1], *axes[2]], titles):
        ax.set_xlabel('time since the start of the pair [s]')
        ax.set_title(name)
        ax.axhline(0.0, color='0.6', lw=0.8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc='upper left')
    for ax, twin, key in zip(axes[1], twins, ('inquiry', 'prejudice')):
        ax.set_ylabel('pride [-]')
        twin.set_ylabel(f'{key} [nats]')
        twin.legend(fontsize=7, loc='upper right')
    fig.colorbar(sc, ax=list(axes[0]), label='time since the start of the pair [s]',
                 shrink=0.8)
    return fig
