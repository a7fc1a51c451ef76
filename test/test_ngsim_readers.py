"""NGSIM readers on real rows: official 25-col CSV, 18-col txt, CSV variants, pair extract."""
from __future__ import annotations

import csv
import gzip
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from comm_planner.errors import InputDataError
from comm_planner.io import extract, ngsim, ngsim_extract
from comm_planner.io.ngsim import Rejects

FIX = Path(__file__).resolve().parent / 'fixtures'
COMBINED = FIX / 'ngsim_official' / 'combined_us101_i80.csv'
PERIOD_TXT = FIX / 'ngsim_official' / 'trajectories-0750am-0805am.txt'
EXTRACT = FIX / 'ngsim_extract'
FT = 0.3048


def _rows(cols: dict[str, np.ndarray]) -> dict[tuple, dict]:
    out = {}
    for i in range(len(cols['vid'])):
        v = {k: a[i].item() for k, a in cols.items()}
        out[(v['offset_ms'], v['vid'], v['frame'])] = v
    return out


def official_rows(path: Path, location: str = 'us-101') -> dict[tuple, dict]:
    """(period offset, vid, frame) -> parsed row, through the columnar reader."""
    return _rows(ngsim.read_official_columns(path, location, Rejects()))


def extract_rows() -> dict[tuple, dict]:
    with gzip.open(EXTRACT / 'tracks.csv.gz', 'rt') as fh:
        rows = list(csv.DictReader(fh))
    return {(int(r['Global_Time']) - 100 * int(r['Frame_ID']), int(r['Vehicle_ID']),
             int(r['Frame_ID'])): r for r in rows}


def test_official_formats_give_the_extract_rows_in_si():
    """The 18-col txt (feet) reads back to the real SI extract rows it was made from."""
    txt = official_rows(PERIOD_TXT)
    ref = extract_rows()
    assert set(txt) == set(ref)
    for key, r in ref.items():
        v = txt[key]
        assert v['x_m'] == pytest.approx(float(r['Local_Y']), abs=6e-4)   # 0.001 ft rounding
        assert v['y_m'] == pytest.approx(float(r['Local_X']), abs=6e-4)
        assert v['v_mps'] == pytest.approx(float(r['v_Vel']), abs=2e-3)
        assert v['a_mps2'] == pytest.approx(float(r['v_Acc']), abs=2e-3)
        assert v['lane'] == int(r['Lane_ID'])
        assert v['t_ms'] == int(r['Global_Time'])
        assert v['size_assumed']   # the fixture has no sizes (0): the default is assumed


def test_combined_csv_filters_location_and_matches_the_txt():
    rej = Rejects()
    comb = _rows(ngsim.read_official_columns(COMBINED, 'us-101', rej))
    assert rej.as_dict() == {'skipped row: location i-80 (not us-101)': 3}
    txt = official_rows(PERIOD_TXT)
    assert set(txt) <= set(comb)
    for key in txt:
        for col in ('x_m', 'y_m', 'v_mps', 'a_mps2', 'lane', 'preceding', 'following'):
            assert comb[key][col] == txt[key][col]
    periods = {k[0] for k in comb}
    assert {ngsim.period_name('us-101', p, None) for p in periods} == {
        '0750am-0805am', '0805am-0820am', '0820am-0835am'}
    i80 = official_rows(COMBINED, 'i-80')   # the three real I-80 rows of the notes
    assert len(i80) == 3
    row = i80[(1113437421700 - 100 * 6548, 2224, 6548)]
    assert row['x_m'] == pytest.approx(472.901 * FT)
    assert row['length_m'] == pytest.approx(14.3 * FT)
    assert not row['size_assumed']


def test_csv_variants_header_case_and_19th_location(tmp_path):
    lines = PERIOD_TXT.read_text().splitlines()
    names = [n.upper() if i % 2 else n.lower() for i, n in enumerate(ngsim.OFFICIAL_18)]
    with_loc = tmp_path / 'trajectories-0750am-0805am.csv'
    with_loc.write_text(','.join(names + ['Location']) + '\n'
                        + ''.join(','.join(ln.split() + ['us-101']) + '\n' for ln in lines))
    no_loc = tmp_path / 'plain.csv'
    no_loc.write_text(','.join(names) + '\n'
                      + ''.join(','.join(ln.split()) + '\n' for ln in lines))
    ref = official_rows(PERIOD_TXT)
    for path in (with_loc, no_loc):
        got = official_rows(path)
        assert set(got) == set(ref)
        k = next(iter(ref))
        assert got[k]['x_m'] == ref[k]['x_m']


def test_pair_extract_reader_counts_sentinels_and_keeps_every_row():
    rej = Rejects()
    pairs, tracks = ngsim_extract.read_extract_folder(EXTRACT, rej)
    assert [p.pair_id for p in pairs] == ['S001', 'S002']
    ref = extract_rows()
    assert len(tracks) == len(ref)
    n_sentinel = sum(r['Time_Headway'] == '9999.99' for r in ref.values())
    assert rej.counts['repaired: time_headway 9999.99 sentinel -> inf'] == n_sentinel
    assert np.isinf(tracks.cols['time_headway_s']).sum() == n_sentinel
    assert tracks.size_assumed.all()


# ----------------------------------------------------------------------------- bad input
def _write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def _consume(path: Path, location: str = 'us-101') -> None:
    ngsim.read_official_columns(path, location, Rejects())


def test_missing_column_is_named(tmp_path):
    lines = COMBINED.read_text().splitlines()
    header = lines[0].split(',')
    j = header.index('Local_Y')
    cut = [','.join(c for i, c in enumerate(ln.split(',')) if i != j) for ln in lines[:5]]
    p = _write(tmp_path, 'x.csv', '\n'.join(cut) + '\n')
    with pytest.raises(InputDataError, match=r'x\.csv: line 1: missing column\(s\) local_y'):
        _consume(p)


def test_non_numeric_cell_names_file_line_column(tmp_path):
    lines = COMBINED.read_text().splitlines()
    cells = lines[7].split(',')
    cells[5] = '12.3x'
    lines[7] = ','.join(cells)
    p = _write(tmp_path, 'bad.csv', '\n'.join(lines) + '\n')
    with pytest.raises(InputDataError,
                       match=r"bad\.csv: line 8, column 6 \(Local_Y\): '12\.3x' is not a number"):
        _consume(p)
    with pytest.raises(InputDataError, match=r'line 8, column 6 \(Local_Y\)'):
        extract.read_official([p], 'us-101', Rejects())


def test_non_numeric_cell_in_whitespace_file(tmp_path):
    lines = PERIOD_TXT.read_text().splitlines()
    cells = lines[2].split()
    cells[11] = 'fast'
    lines[2] = '  '.join(cells)
    p = _write(tmp_path, 'trajectories-x.txt', '\n'.join(lines) + '\n')
    with pytest.raises(InputDataError, match=r"line 3, column 12 \(v_Vel\): 'fast'"):
        extract.read_official([p], 'us-101', Rejects())


def test_unknown_location_and_absent_location():
    with pytest.raises(InputDataError, match="unknown location 'us-99'"):
        _consume(COMBINED, 'us-99')
    with pytest.raises(InputDataError, match=r"no rows for location 'peachtree'.*i-80, us-101"):
        _consume(COMBINED, 'peachtree')
    with pytest.raises(InputDataError, match='arterial'):
        extract.read_official([COMBINED], 'lankershim', Rejects())


def test_truncated_csv_and_gzip(tmp_path):
    text = COMBINED.read_text()
    p = _write(tmp_path, 'cut.csv', text[: len(text) // 2])   # cut in the middle of a line
    with pytest.raises(InputDataError, match='truncated'):
        _consume(p)
    gz = tmp_path / 'tracks.csv.gz'
    data = (EXTRACT / 'tracks.csv.gz').read_bytes()
    gz.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputDataError, match='truncated or corrupt'):
        ngsim_extract.read_extract_tracks(gz, Rejects())


def test_wrong_column_count_without_header(tmp_path):
    p = _write(tmp_path, 'short.txt', '1 2 3 4 5\n')
    with pytest.raises(InputDataError, match='5 columns and no header'):
        _consume(p)


def test_extract_folder_missing_tracks(tmp_path):
    shutil.copy(EXTRACT / 'pairs.csv', tmp_path / 'pairs.csv')
    with pytest.raises(InputDataError, match='no tracks.csv'):
        ngsim_extract.read_extract_folder(tmp_path, Rejects())


def test_pairs_csv_bad_kind(tmp_path):
    text = (EXTRACT / 'pairs.csv').read_text().replace('discretionary', 'optional', 1)
    p = _write(tmp_path, 'pairs.csv', text)
    with pytest.raises(InputDataError, match=r'pairs\.csv: line 2, column \d+ \(kind\)'):
        ngsim_extract.read_extract_pairs(p)


# ----------------------------------------------------------------------------- repairs
def test_duplicates_are_dropped_and_counted(tmp_path):
    lines = COMBINED.read_text().splitlines()
    conflicting = lines[20].split(',')
    conflicting[5] = str(float(conflicting[5]) + 1.0)
    extra = lines[10:15] + [','.join(conflicting)]
    p = _write(tmp_path, 'dup.csv', '\n'.join(lines + extra) + '\n')
    rej = Rejects()
    tracks, specs, _, n = extract.read_official([p], 'us-101', rej)
    assert n == len(official_rows(COMBINED))   # duplicates are not rows of the result
    assert rej.counts['rejected row: duplicate (identical)'] == 5
    assert rej.counts['rejected row: duplicate (conflicting values, first kept)'] == 1
    ref_tracks, ref_specs, _, _ = extract.read_official([COMBINED], 'us-101', Rejects())
    assert [s.pair_id for s in specs] == [s.pair_id for s in ref_specs]


def test_reused_vehicle_ids_across_periods_do_not_mix(tmp_path):
    """Vehicle 1377 of period 0820 relabelled 124 (S001's ego in period 0750): both pairs stay."""
    lines = COMBINED.read_text().splitlines()
    out = [lines[0]]
    for ln in lines[1:]:
        c = ln.split(',')
        if c[0] == '1377':
            c[0] = '124'
        out.append(','.join(c))
    p = _write(tmp_path, 'reuse.csv', '\n'.join(out) + '\n')
    conv = extract.convert_inputs([p], 'us-101', 0)
    ids = sorted(pd.spec.pair_id for pd in conv.pairs)
    assert 'us-101-0820am-0835am_v124_f6830' in ids
    assert 'us-101-0750am-0805am_v124_f465' in ids
    a = next(pd for pd in conv.pairs if pd.spec.pair_id.endswith('v124_f465'))
    b = next(pd for pd in conv.pairs if pd.spec.pair_id.endswith('v124_f6830'))
    assert a.frames[-1] < 1000 < b.frames[0]
    assert a.roles['ego'].valid.all() and b.roles['ego'].valid.all()


def test_frame_gap_is_repaired_and_no_scene_spans_it(tmp_path):
    lines = PERIOD_TXT.read_text().splitlines()
    gap = {str(f) for f in range(430, 436)}
    kept = [ln for ln in lines if not (ln.split()[0] == '124' and ln.split()[1] in gap)]
    p = _write(tmp_path, 'trajectories-0750am-0805am.txt', '\n'.join(kept) + '\n')
    rej = Rejects()
    conv = extract.convert_inputs([p], 'us-101', 0, rej)
    assert rej.counts['repaired: frame gap (track smoothed in separate segments)'] >= 1
    pd = next(x for x in conv.pairs if x.spec.ego_id == 124)
    assert not np.isin(np.arange(430, 436), pd.frames).any()
    for sc in pd.scenes:
        k = int(np.searchsorted(pd.frames, sc.start_frame))
        assert pd.frames[k + 30] - pd.frames[k] == 30
    assert len(pd.scenes) == 50 and pd.n_valid_starts < 121


SENTINEL = FIX / 'ngsim_sentinel'          # 12 real rows, 9 with Time_Headway 9999.99
SENTINEL_KEYS = {(397, f) for f in range(1090, 1094)} | {(2621, f) for f in range(7532, 7537)}
REAL_HEADWAYS = {(2621, 7530): 41.92, (2621, 7531): 109.29, (2621, 7537): 32.35}


def test_sentinel_headway_becomes_inf():
    """Kills: a wrong sentinel constant (e.g. -12345) or a sentinel read as a 9999.99-s headway.

    Real official-format rows (18-col txt) of two vehicles that stop: exactly the 9 rows with
    v = 0 and 9999.99 become +inf; the real headways next to them stay as written."""
    rows = official_rows(SENTINEL / 'trajectories-0750am-0805am.txt')
    assert len(rows) == 12
    got = {(vid, fr) for (_, vid, fr), v in rows.items() if math.isinf(v['time_headway_s'])}
    assert got == SENTINEL_KEYS
    for (_, vid, fr), v in rows.items():
        if (vid, fr) in REAL_HEADWAYS:
            assert v['time_headway_s'] == pytest.approx(REAL_HEADWAYS[vid, fr])
        if (vid, fr) in SENTINEL_KEYS:
            assert v['v_mps'] == 0.0       # NGSIM writes the sentinel when the speed is 0


def test_pair_extract_reader_counts_real_sentinels():
    """Kills: the extract reader not repairing / not counting 9999.99 sentinels (a wrong
    constant leaves 9999.99-s headways and a zero count). The pair-extract layout of the same 12
    real rows: 9 repaired to +inf, counted once each, with the first one's line."""
    rej = Rejects()
    pairs, tracks = ngsim_extract.read_extract_folder(SENTINEL, rej)
    assert pairs == [] and len(tracks) == 12
    key = 'repaired: time_headway 9999.99 sentinel -> inf'
    assert rej.counts[key] == 9
    th = np.asarray(tracks.cols['time_headway_s'])
    assert np.isinf(th).sum() == 9
    assert sorted(th[np.isfinite(th)].tolist()) == pytest.approx([32.35, 41.92, 109.29])
