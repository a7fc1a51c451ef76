"""bag-info checks the MCAP itself, not only the sidecars: truncated, corrupted and miscounted
bags are named, with what to do, and a non-zero exit."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from comm_planner.io import bagio

REPO = Path(__file__).resolve().parents[1]


def _copy(tmp_path: Path, *names: str) -> Path:
    root = tmp_path / 'bags'
    root.mkdir()
    for n in names:
        shutil.copytree(REPO / 'bags' / n, root / n)
    return root


def _bag_info(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'comm_planner.cli', 'bag-info', str(path)],
                          capture_output=True, text=True, timeout=300, cwd=REPO)


def test_intact_shipped_bags_pass_the_check():
    for bag in bagio.find_pair_bags(REPO / 'bags'):
        assert bagio.check_bag(bag) == [], bag


def test_truncated_bag_is_named_and_exits_1(tmp_path):
    """Kills: a bag-info that reads only metadata.yaml and pair.yaml (reported OK before)."""
    root = _copy(tmp_path, 'S001', 'S002')
    f = root / 'S001' / 'S001.mcap'
    os.truncate(f, f.stat().st_size * 2 // 3)
    proc = _bag_info(root)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'S001 is DAMAGED' in proc.stderr and 'truncated' in proc.stderr
    assert 'S002' not in proc.stderr.split('damaged;')[0]   # the intact one is not blamed
    assert '--pairs S001 --force' in proc.stderr            # what to do
    assert 'S002' in proc.stdout                              # the intact one is listed


def test_a_flipped_byte_is_found_by_the_recorded_digest(tmp_path):
    root = _copy(tmp_path, 'S002')
    f = root / 'S002' / 'S002.mcap'
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0x01    # inside a message payload: still parses, no CRC stored
    f.write_bytes(bytes(data))
    problems = bagio.check_bag(root / 'S002')
    assert any('SHA-256' in p for p in problems), problems
    assert _bag_info(root).returncode == 1


def test_message_count_disagreeing_with_the_sidecars_is_reported(tmp_path):
    root = _copy(tmp_path, 'S008')
    meta_path = root / 'S008' / 'metadata.yaml'
    meta = yaml.safe_load(meta_path.read_text())
    meta['rosbag2_bagfile_information']['topics_with_message_count'][0]['message_count'] += 1
    meta_path.write_text(yaml.safe_dump(meta))
    problems = bagio.check_bag(root / 'S008')
    assert problems == ['/scene_state: metadata.yaml says 135 messages, 134 read'], problems


def test_missing_mcap_file_is_reported(tmp_path):
    root = _copy(tmp_path, 'S008')
    (root / 'S008' / 'S008.mcap').unlink()
    problems = bagio.check_bag(root / 'S008')
    assert any('missing' in p for p in problems), problems
