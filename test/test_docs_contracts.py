"""The documents' contracts held against the code they describe.

docs/design.md's contract blocks (dataclass fields, function signatures, message fields, the
topics), README.md's Layout (against the tree and setup.py's executables) and the `simulate
--planner` keys the documents name (against the code's table). Each test reads the document
and the code separately, so that an edit to either side alone fails it.
"""
from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import re
import subprocess
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
DESIGN = REPO / 'docs' / 'design.md'
README = REPO / 'README.md'


def section(text: str, heading: str) -> str:
    """The text of the `## heading...` section (up to the next `## ` heading)."""
    match = re.search(rf'^## {re.escape(heading)}.*?$(.*?)(?=^## |\Z)', text,
                      re.MULTILINE | re.DOTALL)
    assert match, f'no section "## {heading}"'
    return match.group(1)


def fenced(text: str, lang: str) -> list[str]:
    """The bodies of the ```lang blocks of `text`."""
    return re.findall(rf'^```{lang}\n(.*?)^```', text, re.MULTILINE | re.DOTALL)


# --------------------------------------------------------------------------------------------
# design.md's Python contract blocks

def _normal(annotation: str) -> str:
    return ast.unparse(ast.parse(annotation, mode='eval'))


def _annotation(value: Any) -> str:
    return _normal(value if isinstance(value, str) else inspect.formatannotation(value))


def signature_differences(where: str, doc: ast.FunctionDef, fn: Any) -> list[str]:
    """How the documented `def` differs from the function: parameter names and order, which
    have defaults (a written-out default must equal the code's), annotations, return type."""
    sig = inspect.signature(fn)
    a = doc.args
    positional = a.posonlyargs + a.args
    doc_defaults: dict[str, ast.expr | None] = {arg.arg: None for arg in positional}
    for arg, default in zip(positional[len(positional) - len(a.defaults):], a.defaults):
        doc_defaults[arg.arg] = default
    for arg, kw_default in zip(a.kwonlyargs, a.kw_defaults):
        doc_defaults[arg.arg] = kw_default
    doc_args = positional + a.kwonlyargs
    code = list(sig.parameters.values())
    names = [p.name for p in code]
    if [arg.arg for arg in doc_args] != names:
        return [f'{where}: parameters {[arg.arg for arg in doc_args]} documented, {names} in '
                'the code']
    out = []
    for arg, param in zip(doc_args, code):
        default = doc_defaults[arg.arg]
        has_default = param.default is not inspect.Parameter.empty
        if (default is not None) != has_default:
            out.append(f'{where}: {arg.arg} {"has" if has_default else "has no"} default in '
                       'the code')
        elif default is not None and not (isinstance(default, ast.Constant)
                                          and default.value is Ellipsis) \
                and ast.literal_eval(default) != param.default:
            out.append(f'{where}: {arg.arg} defaults to {param.default!r} in the code, '
                       f'{ast.unparse(default)} documented')
        if arg.annotation is not None and param.annotation is not inspect.Parameter.empty \
                and _normal(ast.unparse(arg.annotation)) != _annotation(param.annotation):
            out.append(f'{where}: {arg.arg}: {param.annotation} in the code, '
                       f'{ast.unparse(arg.annotation)} documented')
    if doc.returns is not None and _normal(ast.unparse(doc.returns)) != \
            _annotation(sig.return_annotation):
        out.append(f'{where}: returns {sig.return_annotation} in the code, '
                   f'{ast.unparse(doc.returns)} documented')
    return out


def _frozen_documented(node: ast.ClassDef) -> bool | None:
    """True / False for `@dataclass(frozen=True)` / `@dataclass`; None: not a dataclass."""
    for dec in node.decorator_list:
        if isinstance(dec, ast.Name) and dec.id == 'dataclass':
            return False
        if isinstance(dec, ast.Call) and getattr(dec.func, 'id', '') == 'dataclass':
            return any(k.arg == 'frozen' and getattr(k.value, 'value', False)
                       for k in dec.keywords)
    return None


def class_differences(where: str, doc: ast.ClassDef, cls: type) -> list[str]:
    """How the documented class differs from the code: a dataclass's fields (names, order,
    types) and frozen flag, and the signature of each documented method."""
    out = []
    frozen = _frozen_documented(doc)
    if frozen is not None:
        if not dataclasses.is_dataclass(cls):
            return [f'{where}: documented as a dataclass, is not one']
        fields = [(f.name, _annotation(f.type)) for f in dataclasses.fields(cls)]
        documented = [(s.target.id, _normal(ast.unparse(s.annotation))) for s in doc.body
                      if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name)]
        if [n for n, _ in documented] != [n for n, _ in fields]:
            out.append(f'{where}: fields {[n for n, _ in documented]} documented, '
                       f'{[n for n, _ in fields]} in the code')
        else:
            out += [f'{where}.{n}: {t} in the code, {d} documented'
                    for (n, d), (_, t) in zip(documented, fields) if d != t]
        if cls.__dataclass_params__.frozen != frozen:    # type: ignore[attr-defined]
            out.append(f'{where}: frozen={not frozen} in the code')
    for s in doc.body:
        if isinstance(s, ast.FunctionDef):
            if not hasattr(cls, s.name):
                out.append(f'{where}.{s.name}: no such method')
            else:
                out += signature_differences(f'{where}.{s.name}', s, getattr(cls, s.name))
    return out


def block_differences(block: str) -> list[str]:
    """Every difference between one contract block (its first line `# comm_planner.x.y`
    names the module) and that module."""
    first = block.splitlines()[0]
    match = re.match(r'#\s*(comm_planner(?:\.\w+)+)', first)
    assert match, f'a design.md contract block must open with its module: {first!r}'
    module = importlib.import_module(match.group(1))
    out = []
    for node in ast.parse(block).body:
        name = getattr(node, 'name', None) or (
            node.targets[0].id if isinstance(node, ast.Assign)
            and isinstance(node.targets[0], ast.Name) else None)
        if name is None:
            continue
        where = f'{module.__name__}.{name}'
        if not hasattr(module, name):
            out.append(f'{where}: not in the code')
        elif isinstance(node, ast.ClassDef):
            out += class_differences(where, node, getattr(module, name))
        elif isinstance(node, ast.FunctionDef):
            out += signature_differences(where, node, getattr(module, name))
        elif isinstance(node, ast.Assign) and ast.literal_eval(node.value) != \
                getattr(module, name):
            out.append(f'{where}: {getattr(module, name)!r} in the code')
    return out


def contract_blocks() -> list[str]:
    blocks = [b for b in fenced(DESIGN.read_text(), 'python')
              if b.lstrip().startswith('# comm_planner')]
    assert len(blocks) >= 5, 'docs/design.md: the contract blocks are gone'
    return blocks


@pytest.mark.parametrize('index', range(len(contract_blocks())))
def test_design_contract_block_matches_the_code(index: int) -> None:
    """Each contract block of docs/design.md: every dataclass, function, method and constant
    it shows exists, with the fields, parameters, defaults and types the code has."""
    block = contract_blocks()[index]
    assert not block_differences(block), '\n'.join(block_differences(block))


def test_the_contract_check_sees_a_drift() -> None:
    """The checker itself: a field dropped, a parameter renamed, a default changed, a frozen
    flag or a type changed are each reported; the true block passes."""
    road = ('# comm_planner.core.scene\n@dataclass(frozen=True)\nclass Road:\n'
            '    origin_center_y_m: float; target_center_y_m: float; lane_width_m: float\n'
            '    origin_lane_end_x_m: float; target_lane_end_x_m: float\n')
    plan = ('# comm_planner.core.plan\n'
            'def plan_scene(scene: Scene, weights: Weights, core_cfg: CoreConfig, scales: Any,'
            ' observed_obj: int | None = None, top_k: int = 3) -> ScenePlan: ...\n')
    assert block_differences(road) == [] and block_differences(plan) == []
    drifts = [road.replace(' target_lane_end_x_m: float', ''),
              road.replace('(frozen=True)', ''),
              road.replace('lane_width_m: float', 'lane_width_m: int'),
              plan.replace('top_k: int = 3', 'k: int = 3'),
              plan.replace('top_k: int = 3', 'top_k: int = 5'),
              plan.replace('None = None, top_k: int = 3', 'None, top_k: int'),
              plan.replace('-> ScenePlan', '-> dict')]
    for drift in drifts:
        assert block_differences(drift), drift


# --------------------------------------------------------------------------------------------
# messages and topics

def msg_fields(path: Path) -> list[str]:
    """Field names of a .msg file in order (constants `TYPE NAME=VALUE` left out)."""
    out = []
    for line in path.read_text().splitlines():
        words = line.split('#', 1)[0].split()
        if len(words) >= 2 and '=' not in words[1]:
            out.append(words[1])
    return out


def documented_messages() -> dict[str, list[str]]:
    (block,) = fenced(section(DESIGN.read_text(), 'Messages'), 'text')
    out: dict[str, list[str]] = {}
    name = ''
    for line in block.splitlines():
        if line[:1].isspace():
            out[name] += line.split()
        elif line.strip():
            name, fields = line.split(':', 1)
            out[name] = fields.split()
    return out


def test_design_messages_match_msg_defs() -> None:
    """docs/design.md's Messages list names every .msg of msg_defs/msg with its fields in
    order (Kills: a field added to Decision.msg and not to the contract)."""
    code = {p.stem: msg_fields(p) for p in sorted((REPO / 'msg_defs' / 'msg').glob('*.msg'))}
    assert documented_messages() == code


@pytest.mark.parametrize('doc', [DESIGN, README], ids=['design.md', 'README.md'])
def test_topic_tables_match_the_interfaces_table(doc: Path) -> None:
    """The topic tables of docs/design.md and README.md are nodes/interfaces.py's TOPICS:
    names and types (Kills: a topic the nodes have, such as /diagnostics, missing from one)."""
    from comm_planner.nodes.interfaces import TOPICS
    rows = re.findall(r'^\| `([^`]+)` \| `([^`]+)` \|', section(doc.read_text(), 'Topics'),
                      re.MULTILINE)
    assert sorted(rows) == sorted((t.name, t.type) for t in TOPICS)


# --------------------------------------------------------------------------------------------
# README: the executables and the Layout

def setup_nodes() -> tuple[str, ...]:
    """setup.py's NODES, read without running setup.py."""
    for node in ast.parse((REPO / 'setup.py').read_text()).body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', '') == 'NODES':
            return tuple(ast.literal_eval(node.value))
    raise AssertionError('setup.py: no NODES')


def test_readme_names_every_installed_node() -> None:
    """README's list of ROS 2 nodes and its list of installed executables are setup.py's
    NODES (and the comm-planner command)."""
    text = README.read_text()
    nodes_line = re.search(r'^- ROS 2 nodes: (.*?)(?:,\n- |\n- )', text, re.MULTILINE | re.DOTALL)
    assert nodes_line, 'README: no "- ROS 2 nodes: ..." line'
    assert sorted(re.findall(r'`([^`]+)`', nodes_line.group(1))) == sorted(setup_nodes())
    exes = re.search(r'The executables \((.*?)\)', text, re.DOTALL)
    assert exes, 'README: no "The executables (...)" sentence'
    assert sorted(re.findall(r'`([^`]+)`', exes.group(1))) == \
        sorted(setup_nodes() + ('comm-planner',))


def readme_layout() -> list[str]:
    """The repository paths README's Layout block names: a name on an indented line is inside
    the folder of the last unindented line; a line indented further continues a description.
    Names are separated by one space, a description by two or more."""
    (block,) = fenced(section(README.read_text(), 'Layout'), '')
    paths, folder = [], ''
    for line in block.splitlines():
        if not line.strip() or line.startswith('    '):
            continue
        names = re.split(r'\s{2,}', line.strip(), maxsplit=1)[0].split(' ')
        if line.startswith('  '):
            paths += [folder + n for n in names]
        else:
            paths += names
            folder = names[-1] if names[-1].endswith('/') else ''
    return paths


def tracked_files() -> list[str]:
    proc = subprocess.run(['git', 'ls-files'], cwd=REPO, capture_output=True, text=True,
                          timeout=60)
    if proc.returncode != 0:
        pytest.skip(f'not a git checkout: {proc.stderr.strip()}')
    return proc.stdout.split()


def test_readme_layout_matches_the_tree() -> None:
    """Every path README's Layout names exists; it names every top-level entry of the
    repository, every subpackage and top-level module of comm_planner/ and every file of
    scripts/ (Kills: a Layout listing cli.py for the cli/ package, or 4 of 13 scripts)."""
    listed = readme_layout()
    missing = [p for p in listed if not (REPO / p.rstrip('/')).exists()]
    assert not missing, f'README Layout names paths that do not exist: {missing}'
    names = {p.rstrip('/') for p in listed}
    top = {f.split('/')[0] for f in tracked_files()} - {'.gitignore'}
    package = {p.name for p in (REPO / 'comm_planner').iterdir()
               if (p / '__init__.py').exists() or (p.suffix == '.py' and p.name != '__init__.py')}
    scripts = {p.name for p in (REPO / 'scripts').iterdir() if p.is_file()}
    unlisted = sorted(top - {n.split('/')[0] for n in names}) + \
        sorted(f'comm_planner/{n}' for n in package if f'comm_planner/{n}' not in names) + \
        sorted(f'scripts/{n}' for n in scripts if f'scripts/{n}' not in names)
    assert not unlisted, f'README Layout does not name: {unlisted}'


# --------------------------------------------------------------------------------------------
# simulate --planner

def test_planner_keys_documented_as_the_code_takes_them() -> None:
    """docs/closed_loop.md's table of `--planner` keys is the code's table, the --help text
    names every key, and every `--planner LABEL:KEY=VALUE` the documents use has a key the
    code takes (Kills: the help and docs listing gate, theta_pride and theta_inquiry only)."""
    from comm_planner.cli import build_parser
    from comm_planner.closed_loop import PLANNER_SETTINGS
    table = section((REPO / 'docs' / 'closed_loop.md').read_text(), 'Planner settings')
    documented = re.findall(r'^\| `([a-z_]+)=', table, re.MULTILINE)
    assert documented == list(PLANNER_SETTINGS)
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == 'command').choices['simulate']
    helptext = next(a for a in sub._actions if a.dest == 'planner').help or ''
    assert [k for k in PLANNER_SETTINGS if f'{k}=' not in helptext] == []
    used = set()
    for path in [README, *sorted((REPO / 'docs').rglob('*.md'))]:
        for spec in re.findall(r'--planner((?:\s+[\w.-]+:[\w=.,-]+)+)', path.read_text()):
            used |= {(path.name, kv.split('=')[0]) for item in spec.split()
                     for kv in item.split(':', 1)[1].split(',')}
    unknown = sorted((f, k) for f, k in used if k not in PLANNER_SETTINGS and k != 'K')
    assert not unknown, unknown
