"""Fault injection over real `comm-planner` processes: every bad input a clear answer,
every interrupt a clean stop, no result lost or overwritten.

Each case runs the command as a user would (a process of its own, in a session of its own, so
that a signal can go to it alone or to its process group) on copies of the shipped bags, and
checks what the user sees: a non-zero exit, one clear line (no traceback, from the command or
from a child), no process of the command left afterwards (found by a marker in the environment
every child inherits) and no earlier result changed (the output folder hashed before and after).
"""
from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import psutil
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'
WEIGHTS = REPO / 'config' / 'default_weights.yaml'
OFFICIAL = REPO / 'test' / 'fixtures' / 'ngsim_official' / 'trajectories-0750am-0805am.txt'
TAG = 'COMM_PLANNER_FAULT_TAG'   # every process of a case inherits it (pool workers, nodes)


@dataclass
class Result:
    rc: int
    out: str   # stdout and stderr, interleaved

    def clear_error(self, *words: str) -> None:
        """A non-zero exit with a message holding `words`, and no traceback anywhere."""
        assert self.rc != 0, self.out
        assert 'Traceback' not in self.out, self.out
        for w in words:
            assert w in self.out, (w, self.out)


def tag_processes(tag: str) -> list[psutil.Process]:
    """The live processes whose environment carries `tag` (the command and all it started)."""
    found = []
    for p in psutil.process_iter():
        try:
            if p.status() == psutil.STATUS_ZOMBIE:
                continue
            if p.environ().get(TAG) == tag:
                found.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
    return found


def assert_no_process_left(tag: str, wait_s: float = 10.0) -> None:
    t_end = time.monotonic() + wait_s
    while (left := tag_processes(tag)) and time.monotonic() < t_end:
        time.sleep(0.1)
    for p in left:   # do not leave them to the next test either
        p.kill()
    assert not left, f'left running: {[(p.pid, p.cmdline()[:4]) for p in left]}'


def tree_hash(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under `folder` by relative path ({} for no folder)."""
    if not folder.exists():
        return {}
    if folder.is_file():
        return {'.': hashlib.sha256(folder.read_bytes()).hexdigest()}
    return {str(f.relative_to(folder)): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(folder.rglob('*')) if f.is_file()}


def start(args: list[str], cwd: Path, env: dict[str, str] | None = None
          ) -> tuple[subprocess.Popen, str]:
    tag = uuid.uuid4().hex
    full = {**(env or os.environ), TAG: tag, 'PYTHONUNBUFFERED': '1'}
    full['PYTHONPATH'] = os.pathsep.join([str(REPO)] + (
        [full['PYTHONPATH']] if full.get('PYTHONPATH') else []))
    proc = subprocess.Popen([sys.executable, '-m', 'comm_planner.cli', *args], cwd=cwd,
                            env=full, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, text=True, start_new_session=True)
    return proc, tag


def cli(args: list[str], cwd: Path, env: dict[str, str] | None = None,
        timeout_s: float = 300.0) -> Result:
    """Run `comm-planner ARGS` to its end; check that it left no process behind."""
    proc, tag = start(args, cwd, env)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert_no_process_left(tag)
    return Result(proc.returncode, out)


def copy_bags(tmp: Path, *names: str) -> Path:
    root = tmp / 'bags'
    root.mkdir()
    for n in names or ('S001',):
        shutil.copytree(BAGS / n, root / n)
    shutil.copy(BAGS / 'index.yaml', root / 'index.yaml')
    return root


def flip_byte(f: Path, at: int) -> None:
    """Change one byte of `f` in the middle of the data, keeping size and magic intact."""
    data = bytearray(f.read_bytes())
    data[at] ^= 0x5A
    f.write_bytes(bytes(data))


# -- 1. a reader of a pair bag checks the digest pair.yaml recorded ----------------------------
# (command, arguments after the bag, output the command would write): every reader of a pair bag
def _readers(out: str) -> list[tuple[str, list[str]]]:
    return [
        ('bag-info', []),
        ('plan-scene', ['--scene', '3']),
        ('diagnose-channel', ['--every', '25', '--out', out]),
        ('calibrate', ['--out', f'{out}.yaml', '--iterations', '2', '--sc-iterations', '2']),
        ('evaluate', ['--out', out, '--iterations', '2', '--sc-iterations', '2',
                      '--models', 'mirl', '--priors', '--workers', '1']),
        ('compare-readings', ['--out', out, '--iterations', '2', '--sc-iterations', '2',
                              '--workers', '1']),
        ('simulate', ['--object', 'idm', '--duration', '1', '--workers', '1', '--out', out]),
        ('run', ['--as-fast', '--quiet']),
    ]


READERS = [c for c, _ in _readers('x')]


def _reader_args(command: str, bag: Path, out: Path) -> list[str]:
    extra = dict(_readers(str(out)))[command]
    if command == 'run':
        return ['run', '--bag', str(bag), *extra]
    return [command, str(bag), *extra]


@pytest.mark.ros
@pytest.mark.parametrize('command', READERS)
def test_a_bag_whose_bytes_fail_its_digest_is_refused_by_every_reader(command, tmp_path,
                                                                       ros_env):
    """Kills: plan-scene / the replay / calibrate ... reading a bag whose content fails the
    SHA-256 of its pair.yaml (plan-scene planned from a position of -400 km)."""
    root = copy_bags(tmp_path, 'S001')
    mcap = root / 'S001' / 'S001.mcap'
    flip_byte(mcap, mcap.stat().st_size // 2)
    out = tmp_path / 'out'
    r = cli(_reader_args(command, root / 'S001', out), tmp_path, ros_env.env)
    r.clear_error('S001.mcap', 'SHA-256', 'convert-ngsim', '--pairs S001 --force')
    assert not out.exists() and not Path(f'{out}.yaml').exists(), 'wrote an output'


@pytest.mark.ros
@pytest.mark.parametrize('command', ['plan-scene', 'calibrate', 'simulate', 'run'])
def test_a_bag_without_pair_yaml_is_refused_with_the_command_that_replaces_it(command, tmp_path,
                                                                              ros_env):
    """Kills: a bag without pair.yaml that `run` played silently."""
    root = copy_bags(tmp_path, 'S001')
    (root / 'S001' / 'pair.yaml').unlink()
    out = tmp_path / 'out'
    r = cli(_reader_args(command, root / 'S001', out), tmp_path, ros_env.env)
    r.clear_error('no pair.yaml', 'convert-ngsim', '--pairs S001 --force')


def test_the_digest_is_checked_once_per_file_and_again_when_it_changes(tmp_path):
    """The cache is keyed by path, size and mtime: a file rewritten in place (same size) after a
    first good read is hashed again and refused."""
    from comm_planner.errors import BagError
    from comm_planner.io import bagio
    root = copy_bags(tmp_path, 'S001')
    bag = root / 'S001'
    assert bagio.verify_pair_bag(bag).pair_id == 'S001'
    mcap = bag / 'S001.mcap'
    st = mcap.stat()
    flip_byte(mcap, st.st_size // 2)
    os.utime(mcap, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    with pytest.raises(BagError, match='SHA-256'):
        bagio.read_messages(bag)


def test_a_bag_whose_record_holds_no_digest_is_refused(tmp_path):
    from comm_planner.errors import BagError
    from comm_planner.io import bagio
    bag = copy_bags(tmp_path, 'S001') / 'S001'
    rec = yaml.safe_load((bag / 'pair.yaml').read_text())
    rec['digests'] = {}
    (bag / 'pair.yaml').write_text(yaml.safe_dump(rec, sort_keys=False))
    with pytest.raises(BagError, match='records no SHA-256'):
        bagio.read_messages(bag)


# -- a path of the wrong kind -------------------------------------------------------------------
@pytest.mark.ros
@pytest.mark.parametrize('command', ['bag-info', 'plan-scene', 'calibrate', 'simulate', 'run'])
def test_a_file_given_where_a_bag_folder_is_wanted_is_named(command, tmp_path, ros_env):
    """Kills: `bag-info bags/S001/S001.mcap` ending in a NotADirectoryError traceback."""
    root = copy_bags(tmp_path, 'S001')
    out = tmp_path / 'out'
    r = cli(_reader_args(command, root / 'S001' / 'S001.mcap', out), tmp_path, ros_env.env)
    r.clear_error('S001.mcap', 'not a folder')


# -- 2. clean stops: a signal at a seeded random point of the work -------------------------------
@dataclass(frozen=True)
class StopCase:
    command: str
    args: tuple[str, ...]   # {bags} {out} {fixture} are filled in
    marker: str             # a line of the output once the work runs; the signal follows it
    max_delay_s: float      # ... after a seeded random delay in [0, max_delay_s]
    sig: signal.Signals
    to_group: bool          # the whole process group (a terminal's Ctrl-C) or the command alone
    out: str = 'out'        # what the command writes (a folder, or a file name)


STOPS = [
    StopCase('calibrate', ('{bags}', '--out', '{out}', '--workers', '2'),
             'computing features once per scene', 1.5, signal.SIGINT, True, 'w.yaml'),
    StopCase('evaluate', ('{bags}', '--pairs', 'S001', 'S002', '--out', '{out}', '--workers', '2',
                          '--models', 'mirl', '--priors', '--iterations', '20'),
             'pair bag(s) ->', 3.0, signal.SIGTERM, False),
    StopCase('compare-readings', ('{bags}', '--pairs', 'S001', 'S002', '--out', '{out}',
                                  '--only', 's30_raw', '--workers', '2', '--iterations', '20'),
             'reading(s) ->', 3.0, signal.SIGINT, False),
    StopCase('simulate', ('{bags}', '--object', 'idm', '--duration', '4', '--workers', '2',
                          '--figures', '0', '--out', '{out}'),
             'episodes (2 workers)', 4.0, signal.SIGTERM, True),
    StopCase('run', ('--bag', '{bags}/S001', '--quiet'), 'PI ', 3.0, signal.SIGTERM, False),
    StopCase('convert-ngsim', ('{fixture}', '--out', '{out}'), 'comm_planner.io: read', 0.2,
             signal.SIGINT, True),
]


def _fill(case: StopCase, bags: Path, out: Path) -> list[str]:
    fixture = REPO / 'test' / 'fixtures' / 'ngsim_official'
    return [case.command] + [a.format(bags=bags, out=out, fixture=fixture) for a in case.args]


def interrupt(args: list[str], cwd: Path, env: dict[str, str], marker: str, delay_s: float,
              sig: signal.Signals, to_group: bool, timeout_s: float = 300.0) -> Result:
    """Start `comm-planner ARGS`, send `sig` `delay_s` after the first output line holding
    `marker`, wait for the end; check that no process of it is left."""
    import threading
    proc, tag = start(args, cwd, env)
    lines: list[str] = []
    seen = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if marker in line:
                seen.set()
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        t_end = time.monotonic() + timeout_s
        while not seen.wait(0.1) and proc.poll() is None and time.monotonic() < t_end:
            pass
        assert seen.is_set(), f'{marker!r} never came:\n{"".join(lines)}'
        time.sleep(delay_s)
        assert proc.poll() is None, f'ended before the signal:\n{"".join(lines)}'
        (os.killpg(proc.pid, sig) if to_group else proc.send_signal(sig))
        proc.wait(timeout=120)
        reader.join(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert_no_process_left(tag)
    return Result(proc.returncode, ''.join(lines))


def assert_clean_stop(r: Result, command: str, sig: signal.Signals) -> None:
    """Status 128 + the signal, one line saying what was stopped, no traceback from anyone."""
    assert r.rc == 128 + int(sig), r.out
    assert 'Traceback' not in r.out and 'KeyboardInterrupt' not in r.out, r.out
    said = [ln for ln in r.out.splitlines()
            if ln.startswith(f'comm-planner {command}: interrupted by {sig.name}')]
    assert len(said) == 1, r.out


def assert_kept(before: dict[str, str], after: dict[str, str]) -> None:
    """Every file that was there before is there unchanged; no temporary file was left."""
    changed = {f for f, h in before.items() if after.get(f) != h}
    assert not changed, f'earlier results changed or lost: {sorted(changed)}'
    temps = [f for f in after if Path(f).name.startswith('.') and f.endswith('.tmp')]
    assert not temps, temps


@pytest.mark.ros
@pytest.mark.parametrize('case', STOPS, ids=[c.command for c in STOPS])
def test_a_stop_signal_at_a_random_point_stops_the_command_cleanly(case, tmp_path, ros_env):
    """Kills: pool workers left running after SIGTERM (evaluate, ~540 MB each); SIGINT to the
    parent alone not stopping it; `run` exiting 0 after SIGTERM mid-replay; a KeyboardInterrupt
    traceback from a child; an earlier result replaced by a stopped run."""
    import random
    rng = random.Random(f'faults-{case.command}')   # seeded: the same points on every run
    bags = copy_bags(tmp_path, 'S001', 'S002', 'S008', 'S019', 'S022', 'S023')
    out = tmp_path / case.out
    if case.out.endswith('.yaml'):   # an earlier weights file that a stopped run must keep
        shutil.copy(WEIGHTS, out)
    else:                            # an earlier result in the folder
        out.mkdir()
        (out / 'earlier.txt').write_text('an earlier result\n')
    before = tree_hash(out)
    r = interrupt(_fill(case, bags, out), tmp_path, ros_env.env, case.marker,
                  rng.uniform(0.0, case.max_delay_s), case.sig, case.to_group)
    assert_clean_stop(r, case.command, case.sig)
    assert_kept(before, tree_hash(out))
    if case.command == 'run':
        assert 'perception_replay: OK: finished' not in r.out, r.out
    if case.command == 'convert-ngsim':   # no half bag: every pair folder is complete
        for d in out.iterdir():
            if d.is_dir():
                assert not d.name.startswith('.'), d
                from comm_planner.io import bagio
                assert bagio.check_bag(d) == [], d


@pytest.mark.ros
def test_a_stopped_simulate_resumes_where_it_stopped_and_keeps_what_it_had(tmp_path, ros_env):
    """Two stops at seeded random points, then a run to the end: each run keeps every episode
    the earlier ones finished (unchanged) and does only the rest."""
    import random
    rng = random.Random('faults-resume')
    bags = copy_bags(tmp_path, 'S001', 'S002', 'S008', 'S019', 'S022', 'S023')
    out = tmp_path / 'sim'
    # 18 episodes of 10 s, one at a time per worker: long enough for a stop 2-5 s in to land
    # while episodes run (6 batched 4-s episodes and the report end within 3 s)
    args = ['simulate', str(bags), '--object', 'idm', '--duration', '10', '--episodes', '3',
            '--batch', '1', '--workers', '2', '--figures', '0', '--out', str(out)]
    r = interrupt(args, tmp_path, ros_env.env, 'episodes (2 workers)',
                  rng.uniform(2.0, 5.0), signal.SIGINT, True)
    assert_clean_stop(r, 'simulate', signal.SIGINT)
    kept = tree_hash(out / 'episodes')
    n = len(kept)
    assert f'{n} episode(s) finished before the stop' in r.out, r.out
    assert not (out / 'README.md').exists()
    r = cli(args, tmp_path, ros_env.env)
    assert r.rc == 0, r.out
    if n:
        assert f'resume: {n} of 18 episodes already in' in r.out, r.out
    assert_kept(kept, tree_hash(out / 'episodes'))
    assert len(list((out / 'episodes').rglob('*.json'))) == 18
    assert (out / 'README.md').is_file()


# -- 3. arguments checked before any work ------------------------------------------------------
# (arguments; {bags} {tmp} filled in; files made first: 'folder/', 'file', 'empty.yaml'), words
# the answer holds. Each is answered before any work: within the start-up time, nothing written.
BAD_ARGS = [
    (['calibrate', '{bags}', '--out', '{tmp}/folder'], ['--out', 'is a folder']),
    (['calibrate', '{bags}', '--out', '{tmp}/w.yaml', '--init', '{tmp}/empty.yaml'],
     ['empty.yaml', 'empty']),
    (['calibrate', '{bags}', '--out', '{tmp}/w.yaml', '--iterations', '0'],
     ['--iterations', 'in [1, 100000]']),   # was one iteration and a weights file written
    (['calibrate', '{bags}', '--out', '{tmp}/w.yaml', '--gtol', '-1'], ['--gtol', 'in (0, 1000]']),
    (['evaluate', '{bags}', '--out', '{tmp}/file'], ['--out', 'is a file']),
    (['evaluate', '{bags}', '--out', '{bags}'], ['--out', 'holds bags']),
    (['simulate', '{bags}', '--object', 'idm', '--duration', '0', '--out', '{tmp}/o'],
     ['--duration', 'in (0, 600]']),
    (['simulate', '{bags}', '--object', 'idm', '--forgetting', '2', '--out', '{tmp}/o'],
     ['--forgetting', 'in [0, 1]']),
    (['simulate', '{bags}', '--object', 'idm', '--batch', '0', '--out', '{tmp}/o'],
     ['--batch', 'in [1, ']),
    (['simulate', '{bags}', '--object', 'idm', '--weights', '{tmp}/folder', '--out', '{tmp}/o'],
     ['--weights', 'is a folder']),
    (['diagnose-channel', '{bags}', '--out', '{tmp}/file/x'], ['cannot create the output']),
    (['plan-scene', '{bags}/S001', '--scene', '-1'], ['--scene', 'in [0, 1000000]']),
    (['plot-planes', '{tmp}/folder', '--out', '{tmp}/folder'], ['--out', 'is a folder']),
    (['run', '--bag', '{bags}', '--record', '{bags}'], ['--record', 'exists already']),
    (['run', '--bag', '{bags}', '--timeout', 'nan'],
     ['--timeout', 'must be a finite number, got nan']),
    (['convert-ngsim', '{tmp}/nothing.csv', '--out', '{tmp}/o'], ['nothing.csv', 'no such']),
    (['report', '{tmp}/nothing', '--out', '{tmp}/o'], ['RESULTS', 'no such folder']),
    (['run', '--bag', '{bags}', '--pairs', 'S999'], ['--pairs', 'S999', 'holds S001']),
    (['evaluate', '{bags}', '--mirl-from', '{bags}/S001', '--out', '{tmp}/o'],
     ['--mirl-from', 'not an evaluate output folder']),
    (['simulate', '{bags}', '--object', 'level1', '--true-thwf', 'abc', '--out', '{tmp}/o'],
     ['--true-thwf must be a number', "'abc'"]),
    (['calibrate', '{tmp}/folder', '--out', '{tmp}/w.yaml'], ['folder', 'no pair bags']),
    (['simulate', '{bags}', '--object', 'idm', '--diff', 'a', '--out', '{tmp}/o'],
     ['--diff', 'expected A:B']),   # was found only after every episode had run
    # a finite weight far beyond a finite game (huge.yaml: theta_e.speed 1e308): was P = nan
    (['plan-scene', '{bags}/S001', '--scene', '3', '--weights', '{tmp}/huge.yaml'],
     ['theta_e.speed is 1e+308', '<= 1e+06']),
    (['set-weights', '{tmp}/huge.yaml'], ['theta_e.speed is 1e+308']),
    (['simulate', '{bags}', '--object', 'idm', '--weights', '{tmp}/huge.yaml', '--out',
      '{tmp}/o'], ['theta_e.speed is 1e+308']),
]


@pytest.mark.parametrize('args,words', BAD_ARGS, ids=[' '.join(a[:2] + a[-2:-1]) for a, _ in
                                                      BAD_ARGS])
def test_a_bad_argument_is_named_before_any_work(args, words, tmp_path):
    bags = copy_bags(tmp_path, 'S001')
    (tmp_path / 'folder').mkdir()
    (tmp_path / 'file').write_text('an earlier result\n')
    (tmp_path / 'empty.yaml').write_text('')
    huge = yaml.safe_load(WEIGHTS.read_text())
    huge['theta_e']['speed'] = 1e308
    (tmp_path / 'huge.yaml').write_text(yaml.safe_dump(huge))
    before = tree_hash(tmp_path)
    r = cli([a.format(bags=bags, tmp=tmp_path) for a in args], tmp_path)
    r.clear_error(*words)
    assert r.rc == 2 and 'INFO' not in r.out, r.out   # no work began
    assert tree_hash(tmp_path) == before


# -- 3b. every number of every command -------------------------------------------------------
# the arguments each command needs besides the one under test ({bags} {tmp} {official} filled in)
BASE_ARGS = {
    'convert-ngsim': ['{official}', '--out', '{tmp}/o'],
    'plan-scene': ['{bags}/S001', '--scene', '3'],
    'diagnose-channel': ['{bags}', '--out', '{tmp}/o'],
    'calibrate': ['{bags}', '--out', '{tmp}/w.yaml'],
    'evaluate': ['{bags}', '--out', '{tmp}/o'],
    'compare-readings': ['{bags}', '--out', '{tmp}/o'],
    'run': ['--bag', '{bags}/S001'],
    'echo': ['decision'],
    'set-weights': [str(WEIGHTS)],
    'simulate': ['{bags}', '--object', 'idm', '--out', '{tmp}/o'],
    'finetune': ['{bags}', '--pairs', 'S001', '--weights', str(WEIGHTS), '--out',
                 '{tmp}/w.yaml'],
}
FLOAT_BAD = ('inf', 'nan', '1e300')
INT_BAD = ('-1', '1000000000000')


def numeric_arguments() -> list[tuple[str, str, str]]:
    """(command, option, kind) of every option of every subcommand that takes a number
    (argparse type int or float, and simulate's --true-thwf list), read from the parser: a
    new numeric option is in the sweep below without being listed."""
    import argparse

    from comm_planner.cli import build_parser
    out = []
    for action in build_parser()._actions:
        if not isinstance(action, argparse._SubParsersAction):
            continue
        for command, sub in action.choices.items():
            for a in sub._actions:
                if a.option_strings and (a.type in (int, float) or a.dest == 'true_thwf'):
                    out.append((command, a.option_strings[-1],
                                'int' if a.type is int else 'float'))
    return out


NUMERIC = [(c, o, v) for c, o, kind in numeric_arguments()
           for v in (INT_BAD if kind == 'int' else FLOAT_BAD)]


def test_every_numeric_argument_has_a_rule_with_bounds():
    """Every numeric option of every command is checked by io/checks.RULES (so the sweep
    below reaches a rule, not the command's own code).

    Kills: the seeds of simulate and convert-ngsim without a rule (--seed -1 ended in a
    traceback from numpy)."""
    from comm_planner.io.checks import RULES
    missing = [(c, o) for c, o, _ in numeric_arguments()
               if o.lstrip('-').replace('-', '_') not in RULES.get(c, {})]
    assert not missing, missing
    assert {c for c, _, _ in numeric_arguments()} <= set(BASE_ARGS)


@pytest.mark.parametrize('command,option,value', NUMERIC,
                         ids=[f'{c} {o} {v}' for c, o, v in NUMERIC])
def test_a_bad_number_is_refused_in_one_line_and_leaves_nothing(command, option, value,
                                                                tmp_path):
    """Each numeric option of each command given a non-finite value (inf, nan), an absurd
    finite one (1e300; 1e12 for counts) or a negative count or seed: exit 2, one line naming
    the option and why (a non-finite value as non-finite, an absurd one with the bound), no
    traceback, nothing written.

    Kills: inf refused as "must be > 0, got inf"; `simulate --duration 1e12`, `simulate --seed
    -1` and `convert-ngsim --seed -1` ending in tracebacks; `calibrate --iterations 0`
    running an iteration (BAD_ARGS holds that case)."""
    bags = REPO / 'bags'
    base = [a.format(bags=bags, tmp=tmp_path, official=OFFICIAL) for a in BASE_ARGS[command]]
    before = tree_hash(tmp_path)
    r = cli([command, *base, option, value], tmp_path, timeout_s=120.0)
    r.clear_error(option)
    assert r.rc == 2, r.out
    lines = [ln for ln in r.out.splitlines() if ln.strip()]
    assert len(lines) == 1, r.out
    if value in ('inf', 'nan'):
        assert 'must be a finite number' in r.out, r.out
    else:
        assert 'must be in [' in r.out or 'must be in (' in r.out, r.out
    assert tree_hash(tmp_path) == before


@pytest.mark.ros
@pytest.mark.parametrize('params,words', [
    ('planner:\n  ros__parameters:\n    weights_path: {tmp}/empty.yaml\n', ['empty']),
    ('planner:\n  ros__parameters:\n    top_k: 0\n', ['node planner', 'top_k', 'params.yaml']),
    ('[1, 2\n', ['params.yaml', 'YAML']),
], ids=['empty weights', 'out of range', 'not YAML'])
def test_run_checks_weights_and_parameters_before_starting_a_node(params, words, tmp_path,
                                                                  ros_env):
    """Kills: a broken weights file passed to `run` reported 5-10 s later by the planner, with
    a child's KeyboardInterrupt traceback in the output."""
    (tmp_path / 'empty.yaml').write_text('')
    (tmp_path / 'params.yaml').write_text(params.format(tmp=tmp_path))
    r = cli(['run', '--bag', str(BAGS / 'S001'), '--params', str(tmp_path / 'params.yaml')],
            tmp_path, ros_env.env)
    r.clear_error(*words)
    assert 'Nothing was started' in r.out or 'nothing was started' in r.out or 'YAML' in r.out
    assert '[planner]' not in r.out and '[belief_updater]' not in r.out, r.out


# -- 4. messages that say what to do -----------------------------------------------------------


def _official_copy(tmp: Path, edit) -> Path:
    """A copy of the 18-column official fixture with `edit(lines) -> text` applied."""
    d = tmp / 'ngsim'
    d.mkdir()
    f = d / OFFICIAL.name
    f.write_text(edit(OFFICIAL.read_text().splitlines()))
    return f


def _cut(line: str, cells: int) -> str:
    return '   '.join(line.split()[:cells])


@pytest.mark.parametrize('where,words', [
    ('middle', ['line 21: 7 columns, expected 18', 'Line 21 is cut after column 7 of 18',
                'middle of the file']),
    ('end', ['line 754: 7 columns, expected 18', 'ends in the middle of line 754',
             'truncated']),
])
def test_a_cut_line_is_named_with_where_it_is(where, words, tmp_path):
    """Kills: a line cut in the middle of a file called "the last line"."""
    def edit(lines: list[str]) -> str:
        if where == 'middle':
            lines[20] = _cut(lines[20], 7)
            return '\n'.join(lines) + '\n'
        return '\n'.join(lines) + '\n' + _cut(lines[30], 7)   # no newline: the file ends in it
    f = _official_copy(tmp_path, edit)
    r = cli(['convert-ngsim', str(f), '--out', str(tmp_path / 'o')], tmp_path)
    r.clear_error(f.name, *words)
    if where == 'middle':
        assert 'last line' not in r.out
    assert not (tmp_path / 'o' / 'index.yaml').exists()


def test_a_negative_raw_speed_is_warned_with_file_line_and_column(tmp_path):
    """Kills: negative raw speeds passing without a word."""
    def edit(lines: list[str]) -> str:
        for k, v in ((4, '-36.28'), (9, '-2.5')):
            cells = lines[k].split()
            cells[11] = v
            lines[k] = '   '.join(cells)
        return '\n'.join(lines) + '\n'
    f = _official_copy(tmp_path, edit)
    r = cli(['convert-ngsim', str(f), '--out', str(tmp_path / 'o')], tmp_path)
    assert r.rc == 0, r.out
    warned = [ln for ln in r.out.splitlines() if 'negative raw speed' in ln]
    assert len(warned) == 1, r.out   # once per file, with the count
    assert f'{f.name}: line 5, column 12 (v_Vel): -36.28' in warned[0]
    assert '2 such row(s)' in warned[0]


def test_a_start_up_error_keeps_the_line_that_names_the_file(tmp_path):
    """Kills: `run --quiet` cutting a node's start-up error to its last three lines, which
    dropped the first line of a multi-line message (the one naming the file)."""
    from comm_planner.errors import WeightsError
    from comm_planner.io.weights import load_weights
    from comm_planner.nodes.runner import startup_error
    bad = tmp_path / 'broken.yaml'
    bad.write_text('model: [cmirl\n')
    with pytest.raises(WeightsError) as exc:
        load_weights(bad)
    said = f'error: {exc.value}'.splitlines()   # what common.run_node prints, line by line
    assert len(said) > 3, said   # a multi-line message: the case that lost the file name
    lines = ['[INFO] [planner]: starting', *said]
    assert str(bad) in startup_error(lines)
    assert startup_error(['a', 'b', 'c', 'd']) == 'b | c | d'   # no error line: the last three


def test_a_pair_folder_without_metadata_is_named_not_skipped(tmp_path):
    """Kills: a folder of bags in which a pair without metadata.yaml was skipped in silence
    (and, given alone, called "no pair bags here")."""
    bags = copy_bags(tmp_path, 'S001', 'S002')
    (bags / 'S002' / 'metadata.yaml').unlink()
    for target in (bags, bags / 'S002'):
        r = cli(['calibrate', str(target), '--out', str(tmp_path / 'w.yaml')], tmp_path)
        r.clear_error('S002', 'no metadata.yaml', 'incomplete', '--pairs S002 --force')


def test_a_symlink_loop_is_named_as_a_loop(tmp_path):
    """Kills: a symbolic link loop given as the bags or the input reported as "no such
    folder" (Path.exists() is False for a loop)."""
    (tmp_path / 'a').symlink_to(tmp_path / 'b')
    (tmp_path / 'b').symlink_to(tmp_path / 'a')
    (tmp_path / 'dead').symlink_to(tmp_path / 'nowhere')
    for args in (['bag-info', 'a'], ['calibrate', 'a', '--out', 'w.yaml'],
                 ['convert-ngsim', 'a', '--out', 'o']):
        r = cli(args, tmp_path)
        r.clear_error('a', 'symbolic link in a loop')
        assert 'no such' not in r.out, r.out
    r = cli(['bag-info', 'dead'], tmp_path)
    r.clear_error('dead', 'symbolic link to', 'nowhere', 'does not exist')
    assert not (tmp_path / 'o').exists() and not (tmp_path / 'w.yaml').exists()


def test_a_header_only_csv_is_named_as_such_and_the_refused_command_leaves_no_folder(tmp_path):
    """Kills: a CSV with a header and no rows answered "no rows for location ...; pass
    --location" (no location can help); the refused convert-ngsim leaving the --out folder it
    had created empty behind."""
    f = tmp_path / 'header_only.csv'
    f.write_text('Vehicle_ID,Frame_ID,Total_Frames,Global_Time,Local_X,Local_Y,Global_X,'
                 'Global_Y,v_length,v_Width,v_Class,v_Vel,v_Acc,Lane_ID,Preceding,Following,'
                 'Space_Headway,Time_Headway\n')
    r = cli(['convert-ngsim', str(f), '--out', str(tmp_path / 'o' / 'bags')], tmp_path)
    r.clear_error('header_only.csv', 'no data rows')
    assert '--location' not in r.out, r.out
    assert not (tmp_path / 'o').exists(), list(tmp_path.rglob('*'))
    (tmp_path / 'kept').mkdir()   # a folder that existed before stays, even empty
    r = cli(['convert-ngsim', str(f), '--out', str(tmp_path / 'kept')], tmp_path)
    assert r.rc == 2 and (tmp_path / 'kept').is_dir()


def test_negative_and_zero_vehicle_sizes_are_counted_and_reported(tmp_path):
    """Kills: a negative (or zero) vehicle length replaced by a default size in silence.
    (The fixture's sizes are all 0.0; every row gets 15 x 6 ft first.)"""
    def edit(lines: list[str]) -> str:
        for k, line in enumerate(lines):
            cells = line.split()
            cells[8], cells[9] = '15.0', '6.0'
            lines[k] = '   '.join(cells)
        for k, col, v in ((4, 8, '-15.0'), (6, 8, '-14.0'), (9, 9, '0.0')):
            cells = lines[k].split()
            cells[col] = v
            lines[k] = '   '.join(cells)
        return '\n'.join(lines) + '\n'
    f = _official_copy(tmp_path, edit)
    r = cli(['convert-ngsim', str(f), '--out', str(tmp_path / 'o')], tmp_path)
    assert r.rc == 0, r.out
    neg = [ln for ln in r.out.splitlines() if '(negative)' in ln]
    zero = [ln for ln in r.out.splitlines() if '(zero)' in ln]
    assert len(neg) == 1 and len(zero) == 1, r.out   # once per file and kind, with the count
    assert f'{f.name}: line 5 has vehicle length -4.57 m' in neg[0] and '2 such row(s)' in neg[0]
    assert 'line 10' in zero[0] and 'width 0.00 m' in zero[0] and '1 such row(s)' in zero[0]


def _planes_recording(folder: Path, n: int = 40) -> Path:
    """A recording with `n` valid comm_planes messages (rclpy's CDR written with rosbags), as
    `comm-planner run --record` writes one."""
    from comm_planner_msgs.msg import CommPlanes
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer

    from comm_planner.io.msgtypes import get_comm_typestore
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/comm_planes', 'comm_planner_msgs/msg/CommPlanes',
                                typestore=get_comm_typestore())
        for k in range(n):
            m = CommPlanes(pair_id='S001', valid=True, pride=0.1 * (k % 5), inquiry=0.2,
                           prejudice=0.3, pride_min=0.0, pride_max=1.0, inquiry_min=0.0,
                           inquiry_max=1.0, prejudice_min=0.0, prejudice_max=1.0)
            m.header.stamp.sec = 100 + k // 10
            m.header.stamp.nanosec = (k % 10) * 100_000_000
            w.write(conn, 100_000_000_000 + k * 100_000_000, serialize_message(m))
    return folder


def test_plot_planes_on_a_cut_recording_and_a_non_figure_out_answers_in_one_line(tmp_path):
    """Kills: `plot-planes` on a truncated recording, and with `--out p.txt`, ending in
    tracebacks (the MCAP reader's error; matplotlib's unknown format)."""
    rec = _planes_recording(tmp_path / 'rec')
    r = cli(['plot-planes', str(rec), '--out', str(tmp_path / 'p.txt')], tmp_path)
    r.clear_error('--out', 'p.txt', '.png')
    assert r.rc == 2 and not (tmp_path / 'p.txt').exists()
    r = cli(['plot-planes', str(rec), '--out', str(tmp_path / 'p.png')], tmp_path)
    assert r.rc == 0 and (tmp_path / 'p.png').is_file(), r.out   # the good recording plots
    mcap = next(rec.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[:mcap.stat().st_size // 2])
    r = cli(['plot-planes', str(rec), '--out', str(tmp_path / 'q.png')], tmp_path)
    r.clear_error(rec.name, 'cannot be read to its end', 'Record it again')
    assert r.rc == 2 and not (tmp_path / 'q.png').exists()


def _workers(proc: subprocess.Popen) -> list[psutil.Process]:
    try:
        return [c for c in psutil.Process(proc.pid).children(recursive=True)
                if 'spawn_main' in ' '.join(c.cmdline())]
    except psutil.NoSuchProcess:
        return []


@pytest.mark.parametrize('when', ['starting', 'running'])
def test_the_workers_of_an_evaluate_whose_parent_is_killed_stop_within_a_second(when, tmp_path):
    """SIGKILL to `evaluate --workers 2` while its workers start (importing torch) or while
    they run jobs: within 1 s no process of the command is left (workers, resource tracker).

    Kills (starting): the workers running on for 5-15 s as orphans, because they asked the
    kernel to signal them at the parent's death only after the imports, with SIGTERM blocked
    until then."""
    bags = copy_bags(tmp_path, 'S001', 'S002')
    proc, tag = start(['evaluate', str(bags), '--out', str(tmp_path / 'o'), '--workers', '2',
                       '--iterations', '50', '--sc-iterations', '50', '--models', 'mirl'],
                      tmp_path)
    try:
        t_end = time.monotonic() + 240.0
        while len(_workers(proc)) < 2 or (when == 'running' and min(
                sum(w.cpu_times()[:2]) for w in _workers(proc)) < 3.0):
            assert proc.poll() is None and time.monotonic() < t_end, proc.poll()
            time.sleep(0.05)
    except psutil.NoSuchProcess:
        pass
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert_no_process_left(tag, wait_s=1.0)


def test_bag_info_on_a_cut_copy_suggests_the_pair_id_convert_ngsim_takes(tmp_path):
    """Kills: bag-info on a truncated bag in a renamed folder suggesting `--pairs <folder>`,
    which convert-ngsim rejects (its pairs are named by the pair id pair.yaml records)."""
    bag = tmp_path / 'copy_of_S001'
    shutil.copytree(BAGS / 'S001', bag)
    mcap = next(bag.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[:mcap.stat().st_size // 2])
    r = cli(['bag-info', str(bag)], tmp_path)
    assert r.rc == 1 and 'Traceback' not in r.out, r.out
    assert 'DAMAGED' in r.out and '--pairs S001 --force' in r.out, r.out
    assert '--pairs copy_of_S001' not in r.out
