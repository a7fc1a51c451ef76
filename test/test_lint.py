"""House lint and type checks run as part of the suite (ruff.toml, mypy.ini at the repo root)."""
from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', *args], cwd=REPO, capture_output=True,
                          text=True, timeout=600)


def test_ruff_is_clean() -> None:
    """ruff over the whole repository: line length 99, single quotes, pyflakes, bugbear."""
    proc = _run('ruff', 'check', '--no-cache', '--output-format', 'concise', '.')
    assert proc.returncode == 0, f'ruff found problems:\n{proc.stdout}{proc.stderr}'


def test_mypy_pure_modules() -> None:
    """mypy over the whole package (mypy.ini: files = comm_planner), strict on definitions."""
    proc = _run('mypy', '--config-file', 'mypy.ini')
    assert proc.returncode == 0, f'mypy found problems:\n{proc.stdout}{proc.stderr}'
    assert 'Success' in proc.stdout, proc.stdout


def test_core_imports_nothing_above_it() -> None:
    """The pure core imports neither io, calib, nodes, the CLI nor ROS (imports run one way:
    nodes / io / calib -> core -> config). Kills a command or any I/O moved back into core/."""
    banned = ('comm_planner.io', 'comm_planner.calib', 'comm_planner.nodes', 'comm_planner.cli',
              'rclpy', 'rosbags', 'mcap')
    found = []
    for path in sorted((REPO / 'comm_planner' / 'core').glob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ''] if isinstance(node, ast.ImportFrom) else [])
            found += [f'{path.name}: {n}' for n in names
                      if any(n == b or n.startswith(b + '.') for b in banned)]
    assert not found, found


def _package_sources() -> list[Path]:
    return sorted((REPO / 'comm_planner').rglob('*.py'))


def test_the_core_reads_no_file() -> None:
    """core/ takes configs and arrays: no open(), no read_text / write_text, no YAML (io.model
    reads config/core.yaml)."""
    pattern = re.compile(r'\bopen\(|\.read_text\(|\.write_text\(|\.read_bytes\(|load_yaml|'
                         r'^\s*import yaml|^\s*from yaml', re.MULTILINE)
    found = [f'{p.name}: {m.group(0).strip()}'
             for p in sorted((REPO / 'comm_planner' / 'core').glob('*.py'))
             for m in pattern.finditer(p.read_text())]
    assert not found, found


def test_one_resource_locator_and_one_model_loader() -> None:
    """Only comm_planner/resources.py locates files from the package's own location
    (__file__), and only io/model.py turns a weights file into core objects (to_core)."""
    by_file = [p for p in _package_sources() if '__file__' in p.read_text()]
    assert [str(p.relative_to(REPO)) for p in by_file] == ['comm_planner/resources.py']
    callers = [str(p.relative_to(REPO)) for p in _package_sources()
               if re.search(r'(?<!def )\bto_core\(', p.read_text())]
    assert callers == ['comm_planner/io/model.py'], callers


def _ours(module: str) -> bool:
    return module == 'comm_planner' or module.startswith('comm_planner.')


def _package(module: str) -> str:
    """The part of the suite a module belongs to: comm_planner.io.scenes -> io,
    comm_planner.errors -> errors."""
    parts = module.split('.')
    return parts[1] if len(parts) > 1 else parts[0]


def _imports() -> list[tuple[str, str, str]]:
    """(importing file, imported module, imported name or '') of every comm_planner import in
    the package, function-level imports included; `import a.b as m` / `from a import b as m`
    followed by `m._x` counts as importing `_x` from the module."""
    out = []
    for path in _package_sources():
        rel = path.relative_to(REPO).with_suffix('')
        tree = ast.parse(path.read_text(), str(path))
        aliases: dict[str, str] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and _ours(node.module):
                for a in node.names:
                    out.append((str(rel), node.module, a.name))
                    aliases[a.asname or a.name] = f'{node.module}.{a.name}'
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if _ours(a.name):
                        out.append((str(rel), a.name, ''))
                        aliases[a.asname or a.name] = a.name
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                    and node.value.id in aliases:
                out.append((str(rel), aliases[node.value.id], node.attr))
    return out


def _is_private(name: str) -> bool:
    return name.startswith('_') and not name.startswith('__')


def test_no_private_name_crosses_a_package() -> None:
    """A name with a leading underscore is used only inside its own part of the suite (core,
    io, calib, nodes, closed_loop, cli): what another part needs is public where it lives."""
    found = []
    for importer, module, name in _imports():
        me = _package('.'.join(Path(importer).parts))
        # `from comm_planner.io import scenes` imports the module comm_planner.io.scenes
        target = module if module != 'comm_planner' else f'comm_planner.{name}'
        if _package(target) != me and (_is_private(name) or
                                       any(_is_private(p) for p in target.split('.'))):
            found.append(f'{importer}: {module} {name}')
    assert not found, found


LAYERS_HEADING = re.compile(r'^## Layout \(imports go one way: ([a-z_ ->]+?)(?:;|\))',
                            re.MULTILINE)


def documented_layers() -> list[str]:
    """The layer order docs/design.md's Layout heading states, top first: ['cli', 'nodes',
    ..., 'core']; the top-level modules (config, errors, ...) sit below the last."""
    match = LAYERS_HEADING.search((REPO / 'docs' / 'design.md').read_text())
    assert match, 'docs/design.md: no "## Layout (imports go one way: a -> b -> ...)" heading'
    return [name.strip() for name in match.group(1).split('->')]


def layer_violations(edges: set[tuple[str, str]], layers: list[str]) -> list[str]:
    """The imports (importer part, imported part) that go up or sideways in `layers` (top
    first). A part not in `layers` is a top-level module: it sits below every layer, and
    top-level modules may import one another."""
    rank = {name: len(layers) - i for i, name in enumerate(layers)}
    return sorted(f'{a} -> {b}' for a, b in edges
                  if a != b and rank.get(a, 0) <= rank.get(b, 0)
                  and not (a not in rank and b not in rank))


def test_the_parts_import_one_way() -> None:
    """Every import between two parts of the suite goes down the order docs/design.md states
    (cli -> nodes -> closed_loop -> calib -> io -> core -> the top-level modules), and every
    subpackage has its place in that order. Kills an upward import that nothing imports back
    (calib importing nodes), which a check of mutual pairs misses."""
    layers = documented_layers()
    subpackages = sorted(p.parent.name for p in (REPO / 'comm_planner').glob('*/__init__.py'))
    assert sorted(layers) == subpackages, (layers, subpackages)
    edges = {(_package('.'.join(Path(i).parts)), _package(m if m != 'comm_planner' else
                                                          f'comm_planner.{n}'))
             for i, m, n in _imports()}
    assert not layer_violations(edges, layers), layer_violations(edges, layers)


def test_the_layer_rule_refuses_what_it_should() -> None:
    """The rule itself: a downward import passes, an upward or sideways one between layers and
    a top-level module importing a layer fail, top-level modules among themselves pass."""
    layers = ['cli', 'nodes', 'core']
    assert layer_violations({('cli', 'core'), ('nodes', 'errors'), ('config', 'errors')},
                            layers) == []
    assert layer_violations({('core', 'nodes'), ('nodes', 'nodes'), ('errors', 'core')},
                            layers) == ['core -> nodes', 'errors -> core']


# an absolute path of a machine: a folder tmp, work, home, root or Users under the root
MACHINE_PATH = re.compile(r'(?<![\w.~$/-])/(?:tmp|work|home|root|Users)/')


def test_no_committed_file_holds_a_machine_path() -> None:
    """Docs, code and data name paths relative to the repository, by placeholder (BAGS/,
    RESULTS/) or by $COMM_PLANNER_SHARED / ../shared: never a folder of the machine that wrote
    them. Text files only (a NUL byte in the first 8 kB marks a binary)."""
    proc = subprocess.run(['git', 'ls-files', '-z'], cwd=REPO, capture_output=True, timeout=60)
    if proc.returncode != 0:
        pytest.skip(f'not a git checkout: {proc.stderr.decode(errors="replace").strip()}')
    found = []
    for name in proc.stdout.decode().split('\0'):
        path = REPO / name
        if not name or not path.is_file():
            continue
        data = path.read_bytes()
        if b'\0' in data[:8192]:
            continue
        for i, line in enumerate(data.decode('utf-8', errors='replace').splitlines(), 1):
            if MACHINE_PATH.search(line):
                found.append(f'{name}:{i}: {line.strip()[:120]}')
    assert not found, '\n'.join(found)


# a reference to a tracker: the word issue with a number, the possessive, a closing note
TRACKER_REFERENCE = re.compile(r"\bissues? \d+|\bthe issue's\b|\bclosing note of\b", re.IGNORECASE)
# the one place that keeps the story of superseded results
ARCHIVE = 'docs/results/archive.md'


def test_no_file_points_at_an_issue_tracker() -> None:
    """No code, comment, docstring, script, configuration or user document cites an issue of
    a tracker the repository does not hold: each says what it is and does; how a figure came
    to be is in the commit messages and docs/results/archive.md."""
    proc = subprocess.run(['git', 'ls-files'], cwd=REPO, capture_output=True, text=True,
                          timeout=60)
    if proc.returncode != 0:
        pytest.skip(f'not a git checkout: {proc.stderr.strip()}')
    found = []
    for name in proc.stdout.split():
        if name == ARCHIVE or not name.endswith(('.py', '.sh', '.md', '.yaml', '.cfg', '.ini',
                                                 '.toml', '.txt', '.xml', '.msg')):
            continue
        for i, line in enumerate((REPO / name).read_text(errors='replace').splitlines(), 1):
            if TRACKER_REFERENCE.search(line):
                found.append(f'{name}:{i}: {line.strip()[:100]}')
    assert not found, '\n'.join(found)


def test_design_doc_lists_every_module() -> None:
    """docs/design.md's layout tree has one line per module of the package, and none more."""
    text = (REPO / 'docs' / 'design.md').read_text()
    tree = text[text.index('\ncomm_planner/\n'):]
    tree = tree[:tree.index('```')]
    listed, folder = set(), ''
    for line in tree.splitlines()[2:]:
        name = line.split()[0] if line.strip() else ''
        if line.startswith('  ') and not line.startswith('    ') and name.endswith('/'):
            folder = name
        elif name.endswith('.py'):
            listed.add((folder if line.startswith('    ') else '') + name)
    modules = {str(p.relative_to(REPO / 'comm_planner')) for p in _package_sources()
               if p.name != '__init__.py' or p.parent.name == 'closed_loop' or
               p.parent == REPO / 'comm_planner' or p.parent.name == 'cli'}
    assert listed == modules, (sorted(modules - listed), sorted(listed - modules))


def test_no_single_letter_module_alias() -> None:
    """A module is imported under its own name or a word (`import ... as evaluate`), never as
    `E`, `M`, `RS`: the name says which module a call goes to (xml.etree.ElementTree as ET,
    the convention of its own documentation, excepted)."""
    found = []
    for path in _package_sources():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                found += [f'{path.relative_to(REPO)}: {a.name} as {a.asname}' for a in node.names
                          if a.asname and len(a.asname) <= 2 and a.asname.isupper()
                          and a.asname != 'ET']
    assert not found, found
