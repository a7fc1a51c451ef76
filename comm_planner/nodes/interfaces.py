"""The suite's interfaces as tables: every topic (type, QoS, rate, the nodes on each end) and
every node's parameters. docs/nodes.md's "Topics and parameters (generated)" section is printed
from them:

    python -m comm_planner.nodes.interfaces            # the Markdown section
    python -m comm_planner.nodes.interfaces --write    # replace it in docs/nodes.md

test/test_nodes_interfaces.py fails when docs/nodes.md and this output differ, and
test/test_nodes_diagnostics.py checks TOPICS against the endpoints (names, types, QoS) the
running nodes really have, over DDS.
"""
from __future__ import annotations

import argparse
import importlib
import re
from dataclasses import dataclass
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from comm_planner.io.files import emit_generated_section, generated_section
from comm_planner.nodes import common
from comm_planner.nodes.diagnostics import DIAGNOSTICS_QOS
from comm_planner.resources import checkout_root

# the node modules (comm_planner/nodes/<name>.py), each with its PARAMS table
NODES = ('perception_replay', 'belief_updater', 'planner', 'comm_monitor', 'foxglove_bridge',
         'simulator')
VIEWERS = 'viewers (RViz, Foxglove, echo)'


@dataclass(frozen=True)
class Topic:
    name: str                       # as the nodes name it (relative unless it starts with /)
    type: str                       # pkg/msg/Type
    qos: QoSProfile                 # the publishers' QoS
    rate: str
    publishers: tuple[str, ...]     # nodes of the suite
    subscribers: tuple[str, ...]    # nodes of the suite (and, in words, who else reads it)
    readers_note: str = ''


TOPICS = (
    Topic('scene_state', 'comm_planner_msgs/msg/SceneState', common.STREAM_QOS,
          '10 Hz x `rate` (log frames)', ('perception_replay', 'simulator'),
          ('belief_updater', 'planner', 'comm_monitor', 'foxglove_bridge'),
          'comm_monitor with record_path only'),
    Topic('/clock', 'rosgraph_msgs/msg/Clock', common.LATEST_QOS, 'with every frame',
          ('perception_replay', 'simulator'),
          ('belief_updater', 'planner', 'comm_monitor', 'foxglove_bridge'),
          'every node with use_sim_time'),
    Topic('beliefs', 'comm_planner_msgs/msg/Beliefs', common.STREAM_QOS,
          'one per scene state', ('belief_updater',),
          ('planner', 'comm_monitor', 'perception_replay', 'simulator', 'foxglove_bridge'),
          'perception_replay in as-fast mode'),
    Topic('decision', 'comm_planner_msgs/msg/Decision', common.STREAM_QOS,
          'one per scene state (valid=false: no plan, and why)', ('planner',),
          ('comm_monitor', 'perception_replay', 'simulator', 'foxglove_bridge'),
          'perception_replay in as-fast mode'),
    Topic('planned_path', 'nav_msgs/msg/Path', common.STREAM_QOS, 'one per plan',
          ('planner',), ('foxglove_bridge',), VIEWERS),
    Topic('comm_planes', 'comm_planner_msgs/msg/CommPlanes', common.STREAM_QOS,
          'one per decision', ('comm_monitor',), ('foxglove_bridge',), VIEWERS),
    Topic('status', 'comm_planner_msgs/msg/PlannerStatus', common.STATUS_QOS,
          'on every change and 1 Hz', NODES,
          ('belief_updater', 'planner', 'comm_monitor', 'foxglove_bridge'),
          'the planner, the belief updater and the monitor read the replay\'s "finished"'),
    Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', DIAGNOSTICS_QOS,
          '1 Hz (a fixed period, as diagnostic_updater)', NODES, (),
          'comm-planner run, set-weights, diagnostic aggregators'),
    Topic('markers', 'visualization_msgs/msg/MarkerArray', common.LATEST_QOS,
          'planner every `markers_every`-th plan, comm_monitor every cycle',
          ('planner', 'comm_monitor'), ('foxglove_bridge',), VIEWERS),
)
INPUT_TOPICS = ('scene_state', 'beliefs', 'decision')   # subscribed with INPUT_QOS


def qos_text(q: QoSProfile) -> str:
    """'reliable, keep last 200, volatile' of a profile."""
    rel = {ReliabilityPolicy.RELIABLE: 'reliable',
           ReliabilityPolicy.BEST_EFFORT: 'best effort'}.get(q.reliability, str(q.reliability))
    hist = (f'keep last {q.depth}' if q.history == HistoryPolicy.KEEP_LAST else 'keep all')
    dur = {DurabilityPolicy.VOLATILE: 'volatile',
           DurabilityPolicy.TRANSIENT_LOCAL: 'transient local'}.get(q.durability,
                                                                     str(q.durability))
    return f'{rel}, {hist}, {dur}'


def params_of(node: str) -> tuple[Any, ...]:
    """PARAMS of node module `node` (+ AUTOSTART for the managed nodes)."""
    from comm_planner.nodes.lifecycle import AUTOSTART, MANAGED_NODES
    specs = tuple(importlib.import_module(f'comm_planner.nodes.{node}').PARAMS)
    return specs + ((AUTOSTART,) if node in MANAGED_NODES else ())


UNIT_SUFFIXES = {'_s': 's', '_hz': 'Hz', '_m': 'm', '_mps': 'm/s'}


def unit(spec: Any) -> str:
    """The unit of a parameter: a bracketed unit in its description, else its name's suffix."""
    m = re.search(r'\[([^\]]+)\]', spec.description)
    if m:
        return m.group(1)
    for suffix, u in UNIT_SUFFIXES.items():
        if spec.name.endswith(suffix):
            return u
    return ''


def value_text(v: Any) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, str):
        return f"'{v}'"
    if isinstance(v, list):
        return '[' + ', '.join(value_text(x) for x in v) + ']'
    return repr(v)


def range_text(spec: Any) -> str:
    if spec.choices:
        return ' \\| '.join(spec.choices)
    if spec.min is None and spec.max is None:
        return ''
    lo = '' if spec.min is None else f'{spec.min:g}'
    hi = '' if spec.max is None else f'{spec.max:g}'
    return f'{lo} .. {hi}'


def cell(text: str) -> str:
    return text.replace('|', '\\|')


def markdown() -> str:
    """The generated section of docs/nodes.md."""
    out = ['| topic | type | QoS (publishers) | rate | published by | read by |',
           '|-------|------|------------------|------|--------------|---------|']
    for t in TOPICS:
        readers = ', '.join(t.subscribers)
        if t.readers_note:
            readers = f'{readers} ({t.readers_note})' if readers else t.readers_note
        out.append(f'| `{t.name}` | `{t.type}` | {qos_text(t.qos)} | {cell(t.rate)} | '
                   f'{", ".join(t.publishers)} | {cell(readers)} |')
    out += ['', f'Subscriptions to {", ".join(INPUT_TOPICS)}: {qos_text(common.INPUT_QOS)} '
                '(a starved node still answers every message); recorders and counting probes: '
                f'{qos_text(common.RECORD_QOS)}.']
    for node in NODES:
        out += ['', f'**{node}** (`comm_planner/nodes/{node}.py`, `PARAMS`)', '',
                '| parameter | type | default | unit | range / choices | live | description |',
                '|-----------|------|---------|------|-----------------|------|-------------|']
        for s in params_of(node):
            out.append(f'| `{s.name}` | {type(s.default).__name__} | '
                       f'{cell(value_text(s.default))} | {unit(s)} | {range_text(s)} | '
                       f'{"no" if s.read_only else "yes"} | {cell(s.description)} |')
    return '\n'.join(out) + '\n'


BEGIN = '<!-- generated by python -m comm_planner.nodes.interfaces: do not edit -->\n'
END = '<!-- end of the generated section -->\n'
DOC = checkout_root() / 'docs' / 'nodes.md'


def documented(text: str) -> str:
    """The generated section as docs/nodes.md holds it ('' when the markers are missing)."""
    return generated_section(text, BEGIN, END)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description='print (or write into docs/nodes.md) the topic and '
                                             'parameter tables of the node suite')
    ap.add_argument('--write', action='store_true', help='replace the section in docs/nodes.md')
    args = ap.parse_args(argv)
    return emit_generated_section(DOC, BEGIN, END, markdown(), args.write)

if __name__ == '__main__':
    raise SystemExit(main())
