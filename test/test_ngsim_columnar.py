"""The columnar NGSIM reader gives exactly what the hand-written reader gave.

The hand-written reader (csv / str.split line by line, two passes, pair finding with loops over
vehicles) is kept in test/ngsim_legacy.py as the reference. Over every official fixture, its CSV
variants, gzip / CRLF / blank-line copies and official-format copies of the shared extracts, the
two must give identical tables (every column, dtype, row order), the same pairs, lane ends, row
counts and reject counts; and malformed files must be refused naming the same file, line and
column.
"""
from __future__ import annotations

import csv
import gzip
import re
from pathlib import Path

import ngsim_legacy as legacy
import numpy as np
import pytest

from comm_planner.errors import InputDataError
from comm_planner.io import extract, ngsim, ngsim_extract
from comm_planner.io.ngsim import Rejects

FIX = Path(__file__).resolve().parent / 'fixtures'
COMBINED = FIX / 'ngsim_official' / 'combined_us101_i80.csv'
PERIOD_TXT = FIX / 'ngsim_official' / 'trajectories-0750am-0805am.txt'


def _variants(tmp: Path) -> dict[str, tuple[Path, str]]:
    """name -> (file, location) of every official-format input the tests compare on."""
    out = {'combined us-101': (COMBINED, 'us-101'), 'combined i-80': (COMBINED, 'i-80'),
           'per-period txt': (PERIOD_TXT, 'us-101')}
    lines = PERIOD_TXT.read_text().splitlines()
    names = [n.upper() if i % 2 else n.lower() for i, n in enumerate(ngsim.OFFICIAL_18)]
    p = tmp / 'trajectories-0750am-0805am.csv'
    p.write_text(','.join(names + ['Location']) + '\n'
                 + ''.join(','.join(ln.split() + ['us-101']) + '\n' for ln in lines))
    out['csv 19 columns'] = (p, 'us-101')
    p = tmp / 'plain.csv'
    p.write_text(','.join(names) + '\n' + ''.join(','.join(ln.split()) + '\n' for ln in lines))
    out['csv 18 columns'] = (p, 'us-101')
    p = tmp / 'combined.csv.gz'
    p.write_bytes(gzip.compress(COMBINED.read_bytes(), mtime=0))
    out['combined gzip'] = (p, 'us-101')
    p = tmp / 'crlf.csv'
    p.write_bytes(COMBINED.read_bytes().replace(b'\n', b'\r\n'))
    out['combined CRLF'] = (p, 'us-101')
    text = COMBINED.read_text().splitlines()
    p = tmp / 'blank.csv'   # blank lines count in the line numbers and are skipped
    p.write_text('\n'.join(ln if i % 97 else ln + '\n' for i, ln in enumerate(text)) + '\n')
    out['combined blank lines'] = (p, 'us-101')
    p = tmp / 'trajectories-ragged.txt'   # tabs, leading and trailing blanks
    p.write_text(''.join(('  ' if i % 3 else '') + '\t '.join(ln.split()) + ' \n'
                         for i, ln in enumerate(lines)))
    out['txt ragged blanks'] = (p, 'us-101')
    return out


def _shared_as_official(shared: Path, tmp: Path) -> list[tuple[Path, str]]:
    """Every shared/ngsim*/ extract rewritten as a 19-column official CSV (values as they are:
    the readers do not care about units), one file per extract."""
    out = []
    for folder in sorted(shared.glob('ngsim*')):
        if not (folder / 'tracks.csv.gz').is_file():
            continue
        with gzip.open(folder / 'tracks.csv.gz', 'rt') as fh:
            rows = list(csv.DictReader(fh))
        cols = list(ngsim.OFFICIAL_18)
        p = tmp / f'{folder.name}.csv'
        with open(p, 'w') as fh:
            fh.write(','.join(cols + ['Location']) + '\n')
            for r in rows:
                low = {k.lower(): v for k, v in r.items()}
                fh.write(','.join(low.get(c.lower(), '0') or '' for c in cols) + ',us-101\n')
        out.append((p, 'us-101'))
    return out


def _legacy_table(path: Path, location: str, rejects: Rejects) -> dict[str, np.ndarray]:
    parts = [legacy.chunk_to_track_columns(path, c)
             for c in legacy.iter_official_chunks(path, location, rejects)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _assert_same_table(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert set(a) == set(b)
    for k in a:
        assert a[k].dtype == b[k].dtype, k
        assert np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == 'f'), k


def _assert_same_result(path: Path, location: str) -> None:
    r_old, r_new = Rejects(), Rejects()
    old = _legacy_table(path, location, r_old)
    _assert_same_table(old, ngsim.read_official_columns(path, location, r_new))
    r_old.add('repaired: time_headway 9999.99 sentinel -> inf',   # counted by its pass 1
              int(np.isinf(old['time_headway_s']).sum()))
    assert r_old.as_dict() == r_new.as_dict()
    if location not in extract.FREEWAYS:
        return
    r_old, r_new = Rejects(), Rejects()
    t_old, s_old, e_old, n_old = legacy.read_official([path], location, r_old)
    t_new, s_new, e_new, n_new = extract.read_official([path], location, r_new)
    assert t_old.site == t_new.site and t_old.periods == t_new.periods
    assert t_old.files == t_new.files
    _assert_same_table(t_old.cols, t_new.cols)
    assert np.array_equal(t_old.size_assumed, t_new.size_assumed)
    assert [vars(s) for s in s_old] == [vars(s) for s in s_new]
    assert e_old == e_new and n_old == n_new
    assert r_old.counts == r_new.counts


@pytest.mark.parametrize('name', ['combined us-101', 'combined i-80', 'per-period txt',
                                  'csv 19 columns', 'csv 18 columns', 'combined gzip',
                                  'combined CRLF', 'combined blank lines', 'txt ragged blanks'])
def test_columnar_reader_equals_the_hand_written_one_on_every_fixture(tmp_path, name):
    path, location = _variants(tmp_path)[name]
    _assert_same_result(path, location)


def test_columnar_reader_equals_the_hand_written_one_on_many_periods(tmp_path):
    """Several files at once, recurring vehicle ids in 30 periods, duplicates (identical and
    conflicting), rows of another location: tables, pairs and counts still identical."""
    lines = COMBINED.read_text().splitlines()
    header, body = lines[0], lines[1:]
    j_t = header.split(',').index('Global_Time')
    out = [header]
    for k in range(10):
        for ln in body:
            c = ln.split(',')
            c[j_t] = str(int(c[j_t]) + k * 10_000_000)
            out.append(','.join(c))
    conflicting = body[40].split(',')
    conflicting[5] = str(float(conflicting[5]) + 0.5)
    out += body[100:110] + [','.join(conflicting)]
    a = tmp_path / 'a.csv'
    a.write_text('\n'.join(out) + '\n')
    b = tmp_path / 'trajectories-0750am-0805am.txt'
    b.write_text(PERIOD_TXT.read_text())
    r_old, r_new = Rejects(), Rejects()
    t_old, s_old, e_old, n_old = legacy.read_official([a, b], 'us-101', r_old)
    t_new, s_new, e_new, n_new = extract.read_official([a, b], 'us-101', r_new)
    assert len(s_new) == 4 * 10   # the period file repeats copy 0 (its rows are duplicates)
    assert t_old.periods == t_new.periods
    _assert_same_table(t_old.cols, t_new.cols)
    assert [vars(s) for s in s_old] == [vars(s) for s in s_new]
    assert e_old == e_new and n_old == n_new
    assert r_new.counts['rejected row: duplicate (identical)'] == \
        r_old.counts['rejected row: duplicate (identical)'] > 0
    assert r_new.counts['rejected row: duplicate (conflicting values, first kept)'] == \
        r_old.counts['rejected row: duplicate (conflicting values, first kept)'] > 0


@pytest.mark.shared_data
def test_columnar_reader_equals_the_hand_written_one_on_the_shared_extracts(shared_dir,
                                                                          tmp_path):
    files = _shared_as_official(shared_dir, tmp_path)
    assert files
    for path, location in files:
        _assert_same_result(path, location)


def _edit(tmp: Path, src: Path, line: int, col: int, value: str, name: str) -> Path:
    lines = src.read_text().splitlines()
    sep = ',' if src.suffix == '.csv' else None
    cells = lines[line - 1].split(sep)
    cells[col - 1] = value
    lines[line - 1] = (sep or '   ').join(cells)
    p = tmp / name
    p.write_text('\n'.join(lines) + '\n')
    return p


def _message(fn, *args) -> str:
    with pytest.raises(InputDataError) as exc:
        fn(*args)
    return str(exc.value)


@pytest.mark.parametrize('case', [
    ('combined', 900, 6, '12.3x'), ('combined', 2, 1, ''), ('combined', 1300, 14, '2.5'),
    ('combined', 5, 12, 'nan'), ('combined', 1353, 23, 'inf'), ('txt', 700, 12, 'fast'),
    ('combined', 77, 10, 'wide'),
])
def test_malformed_cell_is_reported_like_the_hand_written_reader(tmp_path, case):
    """File, line and column of the bad cell (one per file) are those of the old reader."""
    which, line, col, value = case
    src = COMBINED if which == 'combined' else PERIOD_TXT
    p = _edit(tmp_path, src, line, col, value, 'bad' + src.suffix)
    old = _message(lambda: _legacy_table(p, 'us-101', Rejects()))
    new = _message(ngsim.read_official_columns, p, 'us-101', Rejects())
    assert new == old
    assert re.search(rf'bad{src.suffix}: line {line}, column {col} \(', new)


def test_truncated_and_ragged_files_are_named_like_the_hand_written_reader(tmp_path):
    text = COMBINED.read_text()
    cut = tmp_path / 'cut.csv'
    at = text.index('\n', len(text) * 2 // 3) + 30   # in the middle of a line
    cut.write_text(text[:at])
    short = tmp_path / 'short.csv'
    lines = text.splitlines()
    lines[500] = ','.join(lines[500].split(',')[:-2])
    short.write_text('\n'.join(lines) + '\n')
    long = tmp_path / 'long.csv'
    lines = text.splitlines()
    lines[600] += ',7'
    long.write_text('\n'.join(lines) + '\n')
    gz = tmp_path / 'cut.csv.gz'
    gz.write_bytes(gzip.compress(text.encode())[:6000])
    for p, pattern in ((cut, 'truncated'), (short, 'line 501: 23 columns, expected 25'),
                       (long, 'line 601: 26 columns, expected 25')):
        old = _message(lambda p=p: _legacy_table(p, 'us-101', Rejects()))
        new = _message(ngsim.read_official_columns, p, 'us-101', Rejects())
        assert new == old and pattern in new and str(p) in new
    new = _message(ngsim.read_official_columns, gz, 'us-101', Rejects())
    assert 'truncated or corrupt compressed file' in new and str(gz) in new


def test_block_boundaries_do_not_matter(tmp_path, monkeypatch):
    """Blocks of a few hundred bytes (lines split across reads) give the same table and the
    same error line as one block."""
    whole = ngsim.read_official_columns(COMBINED, 'us-101', Rejects())
    monkeypatch.setattr(ngsim, 'CHUNK_BYTES', 997)
    _assert_same_table(whole, ngsim.read_official_columns(COMBINED, 'us-101', Rejects()))
    p = _edit(tmp_path, COMBINED, 1200, 6, 'x', 'bad.csv')
    assert 'line 1200, column 6 (Local_Y)' in _message(ngsim.read_official_columns, p, 'us-101',
                                                       Rejects())


# ----------------------------------------------------------------------------- pair extract
def _assert_same_extract(path: Path) -> None:
    r_old, r_new = Rejects(), Rejects()
    a = legacy.read_extract_tracks(path, r_old)
    b = ngsim_extract.read_extract_tracks(path, r_new)
    assert a.site == b.site and a.periods == b.periods and a.files == b.files
    _assert_same_table(a.cols, b.cols)
    assert np.array_equal(a.size_assumed, b.size_assumed)
    assert r_old.counts == r_new.counts and r_old.first == r_new.first


def test_extract_reader_equals_the_hand_written_one(tmp_path):
    src = FIX / 'ngsim_extract' / 'tracks.csv.gz'
    _assert_same_extract(src)
    text = gzip.decompress(src.read_bytes()).decode()
    plain = tmp_path / 'tracks.csv'
    lines = text.splitlines()
    plain.write_text('\n'.join(lines + lines[5:9]) + '\n')   # + duplicates
    _assert_same_extract(plain)
    bad = tmp_path / 'bad.csv'
    cells = lines[30].split(',')
    cells[7] = 'north'
    bad.write_text('\n'.join(lines[:30] + [','.join(cells)] + lines[31:]) + '\n')
    old = _message(legacy.read_extract_tracks, bad, Rejects())
    assert _message(ngsim_extract.read_extract_tracks, bad, Rejects()) == old
    assert 'line 31, column 8' in old
    other = tmp_path / 'site.csv'
    j = lines[0].split(',').index('site')
    cells = lines[12].split(',')
    cells[j] = 'i-80'
    other.write_text('\n'.join(lines[:12] + [','.join(cells)] + lines[13:]) + '\n')
    assert _message(ngsim_extract.read_extract_tracks, other, Rejects()) == \
        _message(legacy.read_extract_tracks, other, Rejects())


@pytest.mark.shared_data
def test_extract_reader_equals_the_hand_written_one_on_the_shared_extracts(shared_dir):
    found = sorted(shared_dir.glob('ngsim*/tracks.csv.gz'))
    assert found
    for path in found:
        _assert_same_extract(path)
