"""Fault injection over real `comm-planner` processes (issue 25): every bad input a clear answer,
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
