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
from pathlib import Path
from typing import Any

from comm_planner.core.names import OBJECT_MODELS
from comm_planner.errors import ConfigError
from comm_planner.nodes.lifecycle import MANAGED_NODES
from comm_planner.nodes.suite import START_TIMEOUT_S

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
    p.add_argument('--object', default='idm',
                   choices=tuple(m for m in OBJECT_MODELS if m != 'sumo'),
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
    # runner, + the monitor's recorder, + the bridge. A count short of the real one would let
    # the replay start before the planner matched, and its first frames would be lost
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


def cmd_run(args: argparse.Namespace) -> int:
    from comm_planner.nodes.perception_replay import find_bags
    from comm_planner.nodes.suite import run_suite
    find_bags(args.bag)   # fail early with a clear message
    return run_suite(run_overrides(args), args.params, closed_loop=args.closed_loop,
                     timeout_s=args.timeout, respawn=args.respawn,
                     respawn_delay_s=args.respawn_delay, quiet=args.quiet)


def cmd_echo(args: argparse.Namespace) -> int:
    from comm_planner.nodes.remote import echo_topic
    return echo_topic(args.topic, args.type, args.count, args.timeout, args.field)


def cmd_set_weights(args: argparse.Namespace) -> int:
    from comm_planner.nodes.remote import set_weights
    return set_weights(args.weights, args.node, args.timeout)


def cmd_plot_planes(args: argparse.Namespace) -> int:
    from comm_planner.io.planes_plot import plot_planes
    out, n_rows, n_pairs = plot_planes(args.bag, args.out, args.topic)
    print(f'wrote {out} ({n_rows} plane values, {n_pairs} pair(s))')
    return 0
