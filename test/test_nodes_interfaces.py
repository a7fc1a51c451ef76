"""docs/nodes.md's generated topic and parameter tables equal what the code's tables print
(comm_planner/nodes/interfaces.py: TOPICS and every node's PARAMS). The tables themselves are
checked against the running nodes' endpoints over DDS in test_nodes_diagnostics.py."""
from __future__ import annotations

from pathlib import Path

from comm_planner.nodes import interfaces

REPO = Path(__file__).resolve().parents[1]


def test_the_generated_section_of_docs_nodes_md_is_current():
    doc = interfaces.documented((REPO / 'docs' / 'nodes.md').read_text())
    assert doc, 'docs/nodes.md has no generated section (its markers are missing)'
    assert doc == interfaces.markdown(), \
        'docs/nodes.md is out of date: run python -m comm_planner.nodes.interfaces --write'


def test_every_parameter_of_every_node_is_in_the_tables():
    doc = interfaces.documented((REPO / 'docs' / 'nodes.md').read_text())
    for node in interfaces.NODES:
        for spec in interfaces.params_of(node):
            assert f'| `{spec.name}` |' in doc, (node, spec.name)


def test_units_come_from_the_descriptions_or_the_names():
    specs = {s.name: s for s in interfaces.params_of('planner')}
    assert interfaces.unit(specs['max_input_age_s']) == 's'
    assert interfaces.unit(specs['rate_hz']) == 'Hz'
    assert interfaces.unit(specs['top_k']) == ''
