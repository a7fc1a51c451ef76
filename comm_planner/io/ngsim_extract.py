"""Readers of the pair-extract format of shared/ngsim*: ``pairs.csv`` + ``tracks.csv.gz``, SI.

The tracks file is read by the columnar block reader of `comm_planner.io.ngsim` (the same
parser and cell checks as the official files); the pairs file row by row. A bad cell raises
InputDataError naming file, line and column.
"""
from __future__ import annotations

import csv
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from comm_planner.errors import InputDataError
from comm_planner.io.ngsim import (
    CANON_TO_TRACK, TIME_HEADWAY_SENTINEL_S, TRACK_DTYPES, BlockError, NegativeSpeeds,
    OfficialFormat, Rejects, Tracks, block_lines, check_block_widths, check_width, column_map,
    dedupe, iter_blocks, note_sentinels, open_text, parse_cell, parse_strings, parse_typed,
    prefetch_blocks, text_lines,
)

EXTRACT_TRACK_COLUMNS = ('site', 'period', 'Vehicle_ID', 'Frame_ID', 'Total_Frames',
                         'Global_Time', 'Local_X', 'Local_Y', 'v_Length', 'v_Width', 'v_Class',
                         'v_Vel', 'v_Acc', 'Lane_ID', 'Preceding', 'Following', 'Space_Headway',
                         'Time_Headway')
PAIR_COLUMNS = ('pair_id', 'site', 'period', 'ego_id', 'object_id', 'lead_target_id',
                'lead_origin_id', 'origin_lane', 'target_lane', 'direction', 't_cross',
                'cross_frame', 'start_frame', 'end_frame', 'kind')


# ----------------------------------------------------------------------------- pair extract
@dataclass(frozen=True)
class ExtractPair:
    """One row of a pair-extract `pairs.csv` (ids: 0 = none, -1 = exists but not in the copy)."""

    pair_id: str
    site: str
    period: str
    ego_id: int
    object_id: int
    lead_target_id: int
    lead_origin_id: int
    origin_lane: int
    target_lane: int
    direction: str
    t_cross_ms: int
    cross_frame: int
    start_frame: int
    end_frame: int
    kind: str
    ambiguous: bool
    notes: str
    line: int


def read_extract_pairs(path: Path) -> list[ExtractPair]:
    """Read and validate a pair-extract `pairs.csv`."""
    path = Path(path)
    with open_text(path) as fh:
        reader = csv.reader(text_lines(path, fh))
        try:
            header = next(reader)
        except StopIteration:
            raise InputDataError(f'{path}: empty file; expected a header with '
                                 f'{", ".join(PAIR_COLUMNS)}.') from None
        cm = {c: i for i, c in enumerate(h.strip() for h in header)}
        missing = [c for c in PAIR_COLUMNS if c not in cm]
        if missing:
            raise InputDataError(f'{path}: line 1: missing column(s) {", ".join(missing)}.')
        pairs: list[ExtractPair] = []
        for lineno, row in enumerate(reader, 2):
            if not row:
                continue
            check_width(path, lineno, row, len(header), False)

            def num(name: str, _row: list[str] = row, _ln: int = lineno) -> int:
                return int(parse_cell(path, _ln, name, cm[name] + 1, _row[cm[name]], 'i'))
            kind = row[cm['kind']].strip()
            if kind not in ('mandatory', 'discretionary'):
                raise InputDataError(f'{path}: line {lineno}, column {cm["kind"] + 1} (kind): '
                                     f'{kind!r}; expected mandatory or discretionary.')
            amb = row[cm['ambiguous']].strip() if 'ambiguous' in cm else '0'
            pairs.append(ExtractPair(
                pair_id=row[cm['pair_id']].strip(), site=row[cm['site']].strip().lower(),
                period=row[cm['period']].strip(), ego_id=num('ego_id'),
                object_id=num('object_id'), lead_target_id=num('lead_target_id'),
                lead_origin_id=num('lead_origin_id'), origin_lane=num('origin_lane'),
                target_lane=num('target_lane'), direction=row[cm['direction']].strip(),
                t_cross_ms=num('t_cross'), cross_frame=num('cross_frame'),
                start_frame=num('start_frame'), end_frame=num('end_frame'), kind=kind,
                ambiguous=amb in ('1', 'true', 'True'),
                notes=row[cm['notes']].strip() if 'notes' in cm else '', line=lineno))
    ids = [p.pair_id for p in pairs]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise InputDataError(f'{path}: duplicate pair_id(s) {", ".join(dup)}.')
    return pairs


def read_extract_tracks(path: Path, rejects: Rejects, periods: list[str] | None = None,
                        file_code: int = 0, files: list[str] | None = None) -> Tracks:
    """Read a pair-extract `tracks.csv(.gz)` (SI units) into a Tracks table (columnar, in
    blocks, like the official files).

    Duplicate (period, Vehicle_ID, Frame_ID) rows are dropped and counted; empty sizes get the
    assumed default later (`size_assumed`); 9999.99 time headways become +inf (counted).
    """
    import polars as pl
    path = Path(path)
    periods = [] if periods is None else periods
    with open_text(path) as fh:
        first = next(text_lines(path, fh), None)
    if first is None or not first.strip():
        raise InputDataError(f'{path}: empty file.')
    header = next(csv.reader([first.rstrip('\r\n')]))
    cm = column_map(path, header, [c.lower() for c in EXTRACT_TRACK_COLUMNS
                                if c not in ('Total_Frames', 'v_Class')])
    missing = [c for c in CANON_TO_TRACK if c not in cm]
    if missing:
        raise InputDataError(f'{path}: line 1: missing column(s) {", ".join(missing)}.')
    fmt = OfficialFormat(',', header, cm, len(header), False)
    texts = ('site', 'period')
    parts: dict[str, list] = {k: [] for k in (*CANON_TO_TRACK, 'line', 'period')}
    site = ''
    negative = NegativeSpeeds(path, cm['v_vel'] + 1)
    # closed here, in the main flow: a stop signal during its clean-up then
    # propagates as the stop, not as an error ignored in a garbage-collected generator
    with closing(prefetch_blocks(iter_blocks(path, fmt, False, None))) as blocks:
        for block in blocks:
            try:
                check_block_widths(path, block, fmt)
                cols, _mask, _ = parse_typed(block, fmt, '', texts)
            except BlockError:
                cols, _mask, _ = parse_strings(path, block, fmt, '', texts)
            lines = block_lines(block)
            sites = cols['site'].fill_null('').str.strip_chars().str.to_lowercase()
            site = site or sites[0]
            bad = (sites != site).to_numpy()
            if bad.any():
                r = int(np.argmax(bad))
                raise InputDataError(f'{path}: line {int(lines[r])}, column {cm["site"] + 1} '
                                     f'(site): {sites[r]!r}; one file holds one site ({site!r}).')
            per = cols['period'].fill_null('').str.strip_chars()
            for name in per.unique(maintain_order=True).to_list():
                if name not in periods:
                    periods.append(name)
            code = per.replace_strict({n: i for i, n in enumerate(periods)},
                                      return_dtype=pl.Int32).to_numpy()
            note_sentinels(rejects, path, cols['time_headway'], lines)
            negative.note(cols['v_vel'], lines)
            for k in CANON_TO_TRACK:
                parts[k].append(cols[k])
            parts['line'].append(lines)
            parts['period'].append(code)
    negative.warn()
    out: dict[str, np.ndarray] = {}
    for canon, tcol in CANON_TO_TRACK.items():
        arr = np.concatenate(parts.pop(canon)) if parts[canon] else np.zeros(0)
        out[tcol] = arr.astype(TRACK_DTYPES[tcol])
    out['time_headway_s'] = np.where(out['time_headway_s'] == TIME_HEADWAY_SENTINEL_S,
                                     np.inf, out['time_headway_s'])
    for k in ('line', 'period'):
        out[k] = (np.concatenate(parts[k]) if parts[k] else np.zeros(0)).astype(TRACK_DTYPES[k])
    out['file'] = np.full(len(out['vid']), file_code, np.int32)
    assumed = np.isnan(out['length_m']) | np.isnan(out['width_m'])
    tracks = Tracks(site or 'us-101', periods, files if files is not None else [str(path)],
                    {k: out[k] for k in TRACK_DTYPES}, assumed)
    return dedupe(tracks, rejects, str(path))
def read_extract_folder(folder: Path, rejects: Rejects) -> tuple[list[ExtractPair], Tracks]:
    """Read `pairs.csv` and `tracks.csv.gz` (or `tracks.csv`) of one pair-extract folder."""
    folder = Path(folder)
    pairs_path = folder / 'pairs.csv'
    tracks_path = folder / 'tracks.csv.gz'
    if not tracks_path.exists():
        tracks_path = folder / 'tracks.csv'
    for p in (pairs_path, tracks_path):
        if not p.is_file():
            raise InputDataError(f'{folder}: no {p.name}; a pair-extract folder holds pairs.csv '
                                 'and tracks.csv.gz.')
    pairs = read_extract_pairs(pairs_path)
    tracks = read_extract_tracks(tracks_path, rejects, files=[str(tracks_path)])
    return pairs, tracks


def is_extract_folder(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / 'pairs.csv').is_file()
