"""The shipped Foxglove layout: current, well-formed, and every message path names a real field.

A renamed message field, a topic the suite does not publish or a plot of a non-numeric field
would leave a panel empty in Foxglove without any error; this test finds them from the message
definitions (the bags' type store), not from the layout module.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from comm_planner.io.msgtypes import get_comm_typestore
from comm_planner.nodes.comm_monitor import RECORD_TOPICS

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / 'config' / 'foxglove' / 'comm_planner.layout.json'
PATH = re.compile(r'^(?P<topic>/[A-Za-z_][\w/]*)(?:\{(?P<filter>\w+)=="(?P<value>[^"]*)"\})?'
                  r'(?P<fields>(?:\.\w+)*)(?P<slice>\[:\])?$')
NUMERIC = {'bool', 'int8', 'uint8', 'int16', 'uint16', 'int32', 'uint32', 'int64', 'uint64',
           'float32', 'float64'}


def panels(node: dict) -> list[dict]:
    """Every panel of a layout content tree (split / tab / stack containers)."""
    if node.get('type') == 'panel':
        return [node]
    children = [i['content'] for i in node.get('items', [])] + \
        [t['content'] for t in node.get('tabs', [])]
    return [p for c in children for p in panels(c)]


def field_type(type_name: str, fields: list[str]) -> tuple[str, bool]:
    """(base type at the end of the field chain, whether it is an array); KeyError if absent."""
    ts = get_comm_typestore()
    is_array = False
    current: object = (2, type_name)
    for f in fields:
        kind, ref = current   # type: ignore[misc]
        assert kind == 2 and not is_array, f'{f}: cannot descend into {current}'
        current = dict(ts.get_msgdef(ref).fields)[f]
        if current[0] in (3, 4):      # array / sequence of ...
            is_array = True
            current = current[1][0]
    kind, ref = current   # type: ignore[misc]
    return (ref[0] if kind == 1 else ref), is_array


def check_path(path: str, want_array: bool = False, numeric: bool = True) -> None:
    m = PATH.match(path)
    assert m, f'{path}: not a message path the test understands'
    topics = {('/' + t.lstrip('/')): ty for t, ty in RECORD_TOPICS.items()}
    assert m['topic'] in topics, f'{path}: the suite publishes no {m["topic"]}'
    type_name = topics[m['topic']]
    if m['filter']:
        assert field_type(type_name, [m['filter']]) == ('string', False), path
    base, is_array = field_type(type_name, [f for f in m['fields'].split('.') if f])
    assert is_array == want_array == bool(m['slice']), f'{path}: array {is_array}'
    if numeric:
        assert base in NUMERIC, f'{path}: {base} is not numeric'


def test_shipped_layout_is_the_generated_one():
    from comm_planner.nodes.foxglove_layout import layout_json
    assert SHIPPED.read_text() == layout_json(), \
        'regenerate: python -m comm_planner.nodes.foxglove_layout'


def test_layout_has_the_panels_and_every_path_names_a_field():
    layout = json.loads(SHIPPED.read_text())
    assert layout['version'] == 1
    ps = panels(layout['content'])
    kinds = [p['panelType'] for p in ps]
    assert kinds.count('ThreeDee') == 2 and 'Indicator' in kinds and 'StateTransitions' in kinds
    plotted = set()
    for p in ps:
        cfg = p['config']
        if p['panelType'] == 'ThreeDee':
            assert cfg['followTf'] in ('road', 'comm_planes')
            for topic in cfg['topics']:
                assert topic.lstrip('/') in RECORD_TOPICS, topic
        elif p['panelType'] == 'Plot':
            index_mode = cfg['xAxisVal'] == 'index'
            for s in cfg['paths']:
                check_path(s['value'], want_array=index_mode)
                plotted.add(s['value'].split('.', 1)[1] if not index_mode else s['value'])
        elif p['panelType'] == 'StateTransitions':
            for s in cfg['paths']:
                check_path(s['value'])
        elif p['panelType'] == 'Indicator':
            check_path(cfg['path'])
            assert [r['rawValue'] for r in cfg['rules']] == ['0', '1', '2']  # PlannerStatus
    # the P-I / P-P values and the belief histograms are all there
    for f in ('pride', 'inquiry', 'prejudice', 'pi_tendency', 'pi_intensity', 'pp_tendency',
              'pp_intensity'):
        assert f in plotted, f
    for b in ('theta_md', 'theta_thwf'):
        for v in ('prior', 'posterior'):
            assert f'/beliefs.{b}.{v}[:]' in plotted


@pytest.mark.parametrize('bad', ['/comm_planes.pride_n', '/plans.pride', '/beliefs.theta_md',
                                 '/beliefs.pair_id', '/status{nod=="planner"}.level'])
def test_the_path_check_refuses_bad_paths(bad):
    with pytest.raises((AssertionError, KeyError)):
        check_path(bad)
