"""convert-ngsim on folders of official files, its summary.yaml, its progress output, and the
vectorised pair finding against the loop-based one it replaced (test/ngsim_legacy.py)."""
from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import ngsim_legacy as legacy
import numpy as np
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from comm_planner.cli import main
from comm_planner.io import extract, pair_building
from comm_planner.cli.bags import Progress
from comm_planner.io.ngsim import TRACK_DTYPES, Rejects, Tracks
from comm_planner.io.sites import SITES

FIX = Path(__file__).resolve().parent / 'fixtures'
COMBINED = FIX / 'ngsim_official' / 'combined_us101_i80.csv'
PERIOD_TXT = FIX / 'ngsim_official' / 'trajectories-0750am-0805am.txt'
REPO = Path(__file__).resolve().parents[1]


def _copies(path: Path, n: int) -> Path:
    lines = COMBINED.read_text().splitlines()
    j_t = lines[0].split(',').index('Global_Time')
    out = [lines[0]]
    for k in range(n):
        for ln in lines[1:]:
            c = ln.split(',')
            c[j_t] = str(int(c[j_t]) + k * 10_000_000)
            out.append(','.join(c))
    path.write_text('\n'.join(out) + '\n')
    return path


def test_folder_of_official_files_is_converted(tmp_path, capsys):
    folder = tmp_path / 'ngsim'
    folder.mkdir()
    shutil.copy(PERIOD_TXT, folder)
    shutil.copy(COMBINED, folder / 'combined.csv.gz.part')   # not an NGSIM file name: ignored
    out = tmp_path / 'bags'
    assert main(['convert-ngsim', str(folder), '--out', str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ['index.yaml', 'summary.yaml', 'us-101-0750am-0805am_v115_f656',
                     'us-101-0750am-0805am_v124_f465']
    empty = tmp_path / 'empty'
    empty.mkdir()
    capsys.readouterr()
    assert main(['convert-ngsim', str(empty), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert 'neither pairs.csv' in err and str(empty) in err


def test_summary_per_site_and_period_agrees_with_the_bags(tmp_path, capsys):
    # the period file duplicates the combined file's first period: same pairs, different ids
    # are impossible, so convert the combined CSV with a pair-extract folder beside it
    out = tmp_path / 'bags'
    assert main(['convert-ngsim', str(COMBINED), str(FIX / 'ngsim_extract'), '--out',
                 str(out)]) == 0
    printed = capsys.readouterr().out
    summary = yaml.safe_load((out / 'summary.yaml').read_text())
    index = yaml.safe_load((out / 'index.yaml').read_text())
    periods = summary['periods']
    assert {(p['period'], p['source']) for p in periods} == {
        ('0750am-0805am', 'ngsim-official'), ('0805am-0820am', 'ngsim-official'),
        ('0820am-0835am', 'ngsim-official'), ('0750am-0805am', 'pair-extract')}
    kept = sum(sum(p['pairs_kept'].values()) for p in periods)
    assert kept == len(index['pairs']) == 6
    assert sum(p['scenes']['total'] for p in periods) == sum(p['scenes'] for p in index['pairs'])
    for p in periods:
        found = sum(p['pairs_found'].values())
        assert found == sum(p['pairs_kept'].values()) + sum(p['pairs_rejected'].values())
        if p['source'] == 'ngsim-official':
            assert p['lane_changes_found'] == found + sum(p['lane_changes_rejected'].values())
        else:
            assert p['lane_changes_found'] is None   # given pairs, no lane-change search
        assert f'{p["site"]} {p["period"]} ({p["source"]}): {p["rows"]} rows' in printed
    assert sum(p['rows'] for p in periods) == index['rows_read']


def test_summary_counts_rejected_lane_changes_by_reason(tmp_path):
    """A follower relabelled to a vehicle without rows: the pair is rejected, and the summary of
    its period says so."""
    lines = COMBINED.read_text().splitlines()
    out = [lines[0]]
    for ln in lines[1:]:
        c = ln.split(',')
        if c[0] == '1377':        # ego of the 0820 pair: its follower vanishes
            c[21] = '99999'
        out.append(','.join(c))
    p = tmp_path / 'x.csv'
    p.write_text('\n'.join(out) + '\n')
    plan = extract.plan_inputs([p], 'us-101')
    s = {x['period']: x for x in plan.summary()}['0820am-0835am']
    assert s['lane_changes_rejected'] == {'rejected pair: follower has no rows': 1}
    assert s['pairs_found'] == {}


def test_progress_is_plain_lines_off_a_terminal(tmp_path):
    big = _copies(tmp_path / 'big.csv', 6)   # 24 pairs: per-tenth pair lines
    env = {**os.environ, 'PYTHONPATH': str(REPO)}
    r = subprocess.run([sys.executable, '-m', 'comm_planner.cli', 'convert-ngsim', str(big),
                        '--out', str(tmp_path / 'o')], capture_output=True, text=True, env=env,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert '\r' not in r.stderr
    assert 'read 100 %' in r.stderr
    pair_lines = [ln for ln in r.stderr.splitlines() if ' pairs, ' in ln and 'ETA' in ln]
    assert len(pair_lines) >= 5 and pair_lines[-1].split('INFO comm_planner.io: ')[-1] \
        .startswith('24 / 24 pairs, 24 bags')


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_is_a_bar_on_a_terminal(tmp_path):
    stream = _Tty()
    prog = Progress([COMBINED], stream=stream)
    size = COMBINED.stat().st_size
    prog.read(str(COMBINED), 1000, size // 2)
    prog.read(str(COMBINED), 1352, size)
    prog.start_pairs(3)
    for i in range(1, 4):
        prog.pair(i, i != 2)
    prog.close()
    text = stream.getvalue()
    assert '\r' in text and 'read' in text and '3/3' in text and '2 bags' in text


# ----------------------------------------------------------------------------- pair finding
def _tracks(period, vid, frame, lane, following, preceding) -> Tracks:
    n = len(vid)
    cols = {k: np.zeros(n, dt) for k, dt in TRACK_DTYPES.items()}
    cols.update(period=np.asarray(period, np.int32), vid=np.asarray(vid, np.int64),
                frame=np.asarray(frame, np.int64), lane=np.asarray(lane, np.int64),
                following=np.asarray(following, np.int64),
                preceding=np.asarray(preceding, np.int64), line=np.arange(n, dtype=np.int64))
    return Tracks('us-101', ['p0', 'p1'], ['f'], cols, np.zeros(n, bool))


def _both(t: Tracks) -> tuple[list, list, dict, dict]:
    r_old, r_new = Rejects(), Rejects()
    a = legacy.find_pairs(t, SITES['us-101'], r_old, ['f'])
    b = pair_building.find_pairs(t, SITES['us-101'], r_new, ['f'])
    return [vars(s) for s in a], [vars(s) for s in b], dict(r_old.counts), dict(r_new.counts)


def test_pair_finding_golden_rejections():
    """Vehicle 1: 2->3 held (follower 9 has rows): a pair. 2: 2->4 jump. 3: 2->3 after 5
    frames. 4: held, no follower. 5: held, follower 77 without rows. 9: the follower."""
    rows = []
    def veh(v, lanes, fol=9):
        rows.extend((0, v, 100 + k, ln, fol, 0) for k, ln in enumerate(lanes))
    veh(1, [2] * 30 + [3] * 30)
    veh(2, [2] * 30 + [4] * 30)
    veh(3, [2] * 5 + [3] * 30)
    veh(4, [2] * 30 + [3] * 30, fol=0)
    veh(5, [2] * 30 + [3] * 30, fol=77)
    veh(9, [3] * 60, fol=0)
    t = _tracks(*map(list, zip(*rows)))
    a, b, ra, rb = _both(t)
    assert a == b and ra == rb
    assert [(s['ego_id'], s['object_id'], s['cross_frame'], s['start_frame'], s['end_frame'])
            for s in b] == [(1, 9, 130, 100, 159)]
    assert rb == {'rejected lane change: lane jump of more than one lane': 1,
                  'rejected lane change: lane not held 1.0 s on both sides': 1,
                  'rejected pair: no follower in the target lane at the crossing': 1,
                  'rejected pair: follower has no rows': 1}


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 1), st.integers(1, 4),
                          st.lists(st.tuples(st.integers(1, 8), st.integers(1, 40),
                                             st.integers(0, 2)), min_size=1, max_size=6),
                          st.integers(0, 5)), min_size=1, max_size=6))
def test_pair_finding_equals_the_loop_based_one(vehicles):
    """Random vehicles (lane runs, frame gaps, followers, periods, recurring ids): the
    vectorised pair finding gives the loop-based one's pairs and reject counts."""
    rows, seen = [], set()
    for period, vid, runs, fol in vehicles:
        if (period, vid) in seen:
            continue
        seen.add((period, vid))
        f = 0
        for lane, length, gap in runs:
            for _ in range(length):
                rows.append((period, vid, f, lane, fol, (vid % 3)))
                f += 1
            f += gap
    t = _tracks(*map(list, zip(*rows)))
    a, b, ra, rb = _both(t)
    assert a == b
    assert ra == rb
