"""Test reference: the hand-written NGSIM reader and pair finder that the columnar reader
(comm_planner/io/ngsim.py, ngsim_extract.py, pair_building.py, extract.py) replaced, kept
verbatim for the equivalence test (test/test_ngsim_columnar.py) and the speed ratio of
bench/bench_convert.py. Not used by the product.

Line by line with the csv module / str.split, numpy per block of 10,000 lines, two passes
(pass 1: compact columns and pair finding with Python loops over vehicles; pass 2: the full
rows of the pairs' vehicles).
"""
from __future__ import annotations

import csv
import itertools
import math
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from comm_planner.errors import InputDataError
from comm_planner.io.ngsim import (
    CANON_TO_TRACK, FIELDS, LOCATIONS, OFFICIAL_18, TIME_HEADWAY_SENTINEL_S, TRACK_DTYPES,
    OfficialFormat, Rejects, Tracks, check_width, column_map, open_text, parse_cell,
    period_name, sniff_official, text_lines,
)
from comm_planner.io.ngsim_extract import EXTRACT_TRACK_COLUMNS
from comm_planner.io.pair_building import (
    HOLD_FRAMES, OTHERS_RANGE_M, POST_FRAMES, PRE_FRAMES, SG_WINDOW, PairSpec, _group_index,
    _official_pair_id, lateral_lane,
)
from comm_planner.io.sites import FREEWAYS, FT_M, SITES, SiteLayout

class _ColumnBuffer:
    """Growable columns (amortised doubling) so that streaming needs no Python row lists."""

    def __init__(self) -> None:
        self.n = 0
        self.cap = 4096
        self.cols: dict[str, np.ndarray] = {k: np.empty(self.cap, dt)
                                            for k, dt in TRACK_DTYPES.items()}
        self.size_assumed = np.empty(self.cap, bool)

    def append(self, row: dict[str, float | int], size_assumed: bool) -> None:
        if self.n == self.cap:
            self.cap *= 2
            for k in self.cols:
                self.cols[k] = np.resize(self.cols[k], self.cap)
            self.size_assumed = np.resize(self.size_assumed, self.cap)
        i = self.n
        for k, v in row.items():
            self.cols[k][i] = v
        self.size_assumed[i] = size_assumed
        self.n += 1

    def finish(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        return ({k: v[:self.n].copy() for k, v in self.cols.items()},
                self.size_assumed[:self.n].copy())


def read_extract_tracks(path: Path, rejects: Rejects, periods: list[str] | None = None,
                        file_code: int = 0, files: list[str] | None = None) -> Tracks:
    """Read a pair-extract `tracks.csv(.gz)` (SI units) into a Tracks table.

    Duplicate (period, Vehicle_ID, Frame_ID) rows are dropped and counted; empty sizes get the
    assumed default later (`size_assumed`); 9999.99 time headways become +inf (counted).
    """
    path = Path(path)
    periods = [] if periods is None else periods
    buf = _ColumnBuffer()
    site = ''
    with open_text(path) as fh:
        reader = csv.reader(text_lines(path, fh))
        try:
            header = next(reader)
        except StopIteration:
            raise InputDataError(f'{path}: empty file.') from None
        cm = column_map(path, header, [c.lower() for c in EXTRACT_TRACK_COLUMNS
                                    if c not in ('Total_Frames', 'v_Class')])
        width = len(header)
        pending: list[str] | None = None
        for lineno, row in enumerate(reader, 2):
            if pending is not None:
                check_width(path, lineno - 1, pending, width, False)
            pending = row
            if not row:
                pending = None
                continue
            if len(row) != width:
                continue   # checked on the next line (or at the end: truncated)
            rowsite = row[cm['site']].strip().lower()
            if site and rowsite != site:
                raise InputDataError(f'{path}: line {lineno}, column {cm["site"] + 1} (site): '
                                     f'{rowsite!r}; one file holds one site ({site!r}).')
            site = rowsite
            per = row[cm['period']].strip()
            if per not in periods:
                periods.append(per)
            values: dict[str, float | int] = {'period': periods.index(per), 'line': lineno,
                                              'file': file_code}
            size_assumed = False
            for canon, tcol in CANON_TO_TRACK.items():
                kind, _feet = FIELDS[canon]
                j = cm[canon]
                v = parse_cell(path, lineno, header[j], j + 1, row[j], kind)
                values[tcol] = v
            if math.isnan(values['length_m']) or math.isnan(values['width_m']):
                size_assumed = True
            if values['time_headway_s'] == TIME_HEADWAY_SENTINEL_S:
                values['time_headway_s'] = math.inf
                rejects.add('repaired: time_headway 9999.99 sentinel -> inf', 1,
                            f'{path}:{lineno}')
            buf.append(values, size_assumed)
        if pending:
            check_width(path, lineno, pending, width, True)
    cols, assumed = buf.finish()
    tracks = Tracks(site or 'us-101', periods, files if files is not None else [str(path)],
                    cols, assumed)
    return dedupe(tracks, rejects, str(path))


def dedupe(tracks: Tracks, rejects: Rejects, where: str) -> Tracks:
    """Drop repeated (period, vid, frame) rows: identical copies and conflicting ones (counted;
    of conflicting rows the first in the file is kept)."""
    c = tracks.cols
    if len(tracks) == 0:
        return tracks
    order = np.lexsort((c['line'], c['file'], c['frame'], c['vid'], c['period']))
    key = np.stack([c['period'][order], c['vid'][order], c['frame'][order]], axis=1)
    same = np.zeros(len(order), bool)
    same[1:] = (key[1:] == key[:-1]).all(axis=1)
    if same.any():
        vals = np.stack([c[k][order] for k in ('x_m', 'y_m', 'v_mps', 'a_mps2', 'lane',
                                               'preceding', 'following') if k in c], 1)
        identical = np.zeros(len(order), bool)
        identical[1:] = np.isclose(vals[1:], vals[:-1], rtol=0, atol=1e-9).all(axis=1)
        first = c['line'][order][np.argmax(same)]
        rejects.add('rejected row: duplicate (identical)', int((same & identical).sum()),
                    f'{where}:{first}')
        rejects.add('rejected row: duplicate (conflicting values, first kept)',
                    int((same & ~identical).sum()), f'{where}:{first}')
    keep = order[~same]
    keep.sort()
    return tracks.select(keep)


CHUNK_LINES = 10_000   # lines per parsing block (~15 MB of Python strings at 25 columns)


@dataclass
class Chunk:
    """Rows of one location from a block of lines: line numbers (n,) and cell lists (n)."""

    lines: np.ndarray
    cells: list[list[str]]
    fmt: OfficialFormat
    _by_column: list[tuple[str, ...]] | None = None

    def text_column(self, j: int) -> tuple[str, ...]:
        if self._by_column is None:
            self._by_column = list(zip(*self.cells))
        return self._by_column[j]

    def __len__(self) -> int:
        return len(self.cells)

    def column(self, path: Path, canon: str, select: np.ndarray | None = None) -> np.ndarray:
        """One column as float64 (NaN for empty optional cells), validated.

        Vectorised through numpy; on any failure the cells are re-checked one by one, which
        raises InputDataError naming file, line and column.
        """
        j = self.fmt.colmap[canon]
        kind = FIELDS[canon][0]
        col = self.text_column(j)
        text = col if select is None else [col[i] for i in select]
        try:
            if kind in ('fo', 'io'):
                text = [t if t.strip() else 'nan' for t in text]
            arr = np.array(text, dtype=np.float64)
            bad = ~np.isfinite(arr)
            if kind in ('fo', 'io'):
                bad &= ~np.isnan(arr)
            if kind in ('i', 'io'):
                bad |= np.isfinite(arr) & (arr != np.round(arr))
            if bad.any():
                raise ValueError
        except ValueError:
            lines = self.lines if select is None else self.lines[select]
            names = _names(self.fmt)
            for ln, t in zip(lines, col if select is None else [col[i] for i in select]):
                parse_cell(path, int(ln), names[j], j + 1, t, kind)
            raise AssertionError('unreachable: a cell failed in bulk but not alone') from None
        if kind == 'io':
            arr = np.where(np.isnan(arr), 0.0, arr)
        return arr


def iter_official_chunks(path: Path, location: str, rejects: Rejects,
                         progress: Callable[[int], None] | None = None) -> Iterator[Chunk]:
    """Stream the rows of `location` of one official NGSIM file in blocks of CHUNK_LINES lines.

    Rows of other locations are counted (not yielded); a row with the wrong number of cells is
    an InputDataError (a short last line: truncated file). Memory: one block at a time.
    """
    path = Path(path)
    if location not in LOCATIONS:
        raise InputDataError(f'unknown location {location!r}; NGSIM locations are '
                             f'{", ".join(LOCATIONS)}.')
    with open_text(path) as fh:
        lines = text_lines(path, fh)
        try:
            first = next(lines)
        except StopIteration:
            raise InputDataError(f'{path}: empty file.') from None
        fmt = sniff_official(path, first)
        lineno = 2 if fmt.header else 1
        body = lines if fmt.header else _chain_first(first, lines)
        loc_j = fmt.colmap.get('location')
        seen_locations: Counter[str] = Counter()
        n_yield = 0
        delim, width = fmt.delimiter, fmt.width
        done = False
        while not done:
            block = list(itertools.islice(body, CHUNK_LINES))
            done = len(block) < CHUNK_LINES
            if not block:
                break
            linenos = np.arange(lineno, lineno + len(block))
            lineno += len(block)
            if delim:
                if any('"' in ln for ln in block):
                    cells = list(csv.reader(block))
                else:
                    cells = [ln.rstrip('\r\n').split(delim) for ln in block]
            else:
                cells = [ln.split() for ln in block]
            lens = np.fromiter(map(len, cells), dtype=np.int64, count=len(cells))
            if (lens != width).any():
                keep = np.ones(len(cells), bool)
                for i in np.flatnonzero(lens != width):
                    if not cells[i] or cells[i] == ['']:
                        keep[i] = False
                        continue
                    last = done and i == len(block) - 1 and not block[i].endswith('\n')
                    check_width(path, int(linenos[i]), cells[i], width, last)
                cells = [c for c, k in zip(cells, keep) if k]
                linenos = linenos[keep]
            if loc_j is not None:
                locs = [c[loc_j].strip().lower() for c in cells]
                mine = np.fromiter((x == location for x in locs), dtype=bool, count=len(locs))
                if not mine.all():
                    seen_locations.update(x for x, m in zip(locs, mine) if not m)
                    cells = [c for c, m in zip(cells, mine) if m]
                    linenos = linenos[mine]
            if cells:
                n_yield += len(cells)
                yield Chunk(linenos, cells, fmt)
            if progress is not None and (lineno - 1) // 1_000_000 != \
                    (lineno - 1 - len(block)) // 1_000_000:
                progress(lineno - 1)
        for loc, n in sorted(seen_locations.items()):
            rejects.add(f'skipped row: location {loc} (not {location})', n, str(path))
        if n_yield == 0:
            have = ', '.join(sorted(seen_locations)) or 'none'
            raise InputDataError(f'{path}: no rows for location {location!r} (locations in the '
                                 f'file: {have}); pass --location.')


def iter_official_cells(path: Path, location: str, rejects: Rejects
                        ) -> Iterator[tuple[int, list[str], OfficialFormat]]:
    """Row by row view of iter_official_chunks: (line number, cells, format)."""
    for chunk in iter_official_chunks(path, location, rejects):
        for ln, cells in zip(chunk.lines, chunk.cells):
            yield int(ln), cells, chunk.fmt


def _names(fmt: OfficialFormat) -> list[str]:
    return fmt.header or list(OFFICIAL_18)


def parse_official_row(path: Path, lineno: int, cells: list[str], fmt: OfficialFormat
                       ) -> dict:
    """All columns of one official row, validated, in SI with road-frame names (TRACK_DTYPES);
    also 'offset_ms' (Global_Time - 100 * Frame_ID, the period key) and 'size_assumed'."""
    names = _names(fmt)
    v: dict = {}
    for canon, tcol in CANON_TO_TRACK.items():
        kind, feet = FIELDS[canon]
        j = fmt.colmap[canon]
        x = parse_cell(path, lineno, names[j], j + 1, cells[j], kind)
        v[tcol] = x * FT_M if feet else x
    v['size_assumed'] = (math.isnan(v['length_m']) or math.isnan(v['width_m'])
                         or v['length_m'] <= 0 or v['width_m'] <= 0)
    if v['time_headway_s'] == TIME_HEADWAY_SENTINEL_S:
        v['time_headway_s'] = math.inf
    v['offset_ms'] = v['t_ms'] - 100 * v['frame']
    return v


def chunk_to_track_columns(path: Path, chunk: Chunk, select: np.ndarray | None = None
                           ) -> dict[str, np.ndarray]:
    """Every required column of (selected rows of) a chunk, validated, SI, TRACK_DTYPES names;
    plus 'offset_ms', 'line' and 'size_assumed'. Sentinel time headways become +inf."""
    out: dict[str, np.ndarray] = {}
    for canon, tcol in CANON_TO_TRACK.items():
        arr = chunk.column(path, canon, select)
        if FIELDS[canon][1]:
            arr = arr * FT_M
        out[tcol] = arr.astype(TRACK_DTYPES[tcol]) if TRACK_DTYPES[tcol] is not np.float64 \
            else arr
    out['size_assumed'] = ~((out['length_m'] > 0) & (out['width_m'] > 0))
    out['time_headway_s'] = np.where(out['time_headway_s'] == TIME_HEADWAY_SENTINEL_S,
                                     np.inf, out['time_headway_s'])
    out['offset_ms'] = out['t_ms'] - 100 * out['frame']
    out['line'] = chunk.lines if select is None else chunk.lines[select]
    return out


# pass-1 columns of the official scan (compact: about 30 bytes a row)
SCAN_DTYPES = {'offset_ms': np.int64, 'vid': np.int32, 'frame': np.int32, 'lane': np.int8,
               'preceding': np.int32, 'following': np.int32, 'x_m': np.float32,
               'line': np.int32}


def scan_official(path: Path, location: str, rejects: Rejects,
                  progress: Callable[[int], None] | None = None) -> dict[str, np.ndarray]:
    """Pass 1 over an official file: validate every required cell, keep compact columns.

    Returns SCAN_DTYPES columns for every row of `location` (feet -> m for x_m = Local_Y).
    Counts 9999.99 time-headway sentinels. Memory: about 30 bytes a row plus one block.
    """
    path = Path(path)
    parts: list[dict[str, np.ndarray]] = []
    n_sentinel = 0
    first_sentinel = ''
    for chunk in iter_official_chunks(path, location, rejects, progress):
        full = chunk_to_track_columns(path, chunk)
        sent = np.isinf(full['time_headway_s'])
        if sent.any():
            n_sentinel += int(sent.sum())
            first_sentinel = first_sentinel or f'{path}:{int(chunk.lines[np.argmax(sent)])}'
        parts.append({k: full[k].astype(dt) for k, dt in SCAN_DTYPES.items()})
    rejects.add('repaired: time_headway 9999.99 sentinel -> inf', n_sentinel, first_sentinel)
    return {k: np.concatenate([c[k] for c in parts]) for k in SCAN_DTYPES}


def collect_official(path: Path, location: str, wanted: dict[tuple[int, int], tuple[int, int]]
                     ) -> Iterator[dict[str, np.ndarray]]:
    """Pass 2: full columns (chunk_to_track_columns) of the rows of (offset_ms, vid) whose
    frame is in the wanted range [lo, hi]."""
    sink = Rejects()   # pass 1 counted everything already
    for chunk in iter_official_chunks(path, location, sink):
        vid = chunk.column(path, 'vehicle_id').astype(np.int64)
        frame = chunk.column(path, 'frame_id').astype(np.int64)
        off = chunk.column(path, 'global_time').astype(np.int64) - 100 * frame
        sel = np.fromiter(
            ((r := wanted.get((o, v))) is not None and r[0] <= f <= r[1]
             for o, v, f in zip(off.tolist(), vid.tolist(), frame.tolist())),
            dtype=bool, count=len(vid))
        if sel.any():
            yield chunk_to_track_columns(path, chunk, np.flatnonzero(sel))


def _chain_first(first: str, rest: Iterator[str]) -> Iterator[str]:
    yield first
    yield from rest


def find_pairs(tracks: Tracks, layout: SiteLayout, rejects: Rejects,
               source_files: list[str]) -> list[PairSpec]:
    """Lane-change interaction pairs in official NGSIM rows (Lane_ID, Preceding, Following).

    A change is a step of the lateral lane by one between consecutive frames with the lane held
    for HOLD_FRAMES (1.0 s) on both sides. Object = the ego's `Following` at the crossing frame
    f_c (the follower in the target lane); lead_target = `Preceding` at f_c; lead_origin =
    `Preceding` at f_c - 1. Kind: mandatory when the origin lane is one of the site's ending
    lanes (US-101: 6 aux, 7 on-ramp; I-80: 7 on-ramp).
    """
    c = tracks.cols
    groups = _group_index(tracks)
    specs: list[PairSpec] = []
    for (pcode, vid), idx in sorted(groups.items()):
        fr = c['frame'][idx]
        lat = lateral_lane(layout, c['lane'][idx])
        lane = c['lane'][idx]
        steps = np.flatnonzero((np.diff(lat) != 0) & (np.diff(fr) == 1)) + 1
        for i in steps:
            if abs(int(lat[i]) - int(lat[i - 1])) != 1:
                rejects.add('rejected lane change: lane jump of more than one lane', 1,
                            f'{tracks.periods[pcode]} vehicle {vid} frame {fr[i]}')
                continue
            lo, hi = i - HOLD_FRAMES, i + HOLD_FRAMES
            if lo < 0 or hi > len(idx) or (lat[lo:i] != lat[i - 1]).any() or \
                    (lat[i:hi] != lat[i]).any() or fr[hi - 1] - fr[lo] != hi - 1 - lo:
                rejects.add('rejected lane change: lane not held 1.0 s on both sides', 1,
                            f'{tracks.periods[pcode]} vehicle {vid} frame {fr[i]}')
                continue
            row_c, row_b = idx[i], idx[i - 1]
            obj = int(c['following'][row_c])
            where = f'{tracks.periods[pcode]} vehicle {vid} frame {fr[i]}'
            if obj <= 0:
                rejects.add('rejected pair: no follower in the target lane at the crossing', 1,
                            where)
                continue
            if (pcode, obj) not in groups:
                rejects.add('rejected pair: follower has no rows', 1, where)
                continue
            seg_lo = i
            while seg_lo > 0 and fr[seg_lo] - fr[seg_lo - 1] == 1 and fr[i] - fr[seg_lo - 1] <= \
                    PRE_FRAMES:
                seg_lo -= 1
            seg_hi = i
            while seg_hi + 1 < len(fr) and fr[seg_hi + 1] - fr[seg_hi] == 1 and \
                    fr[seg_hi + 1] - fr[i] <= POST_FRAMES:
                seg_hi += 1
            origin, target = int(lane[i - 1]), int(lane[i])
            kind = layout.kind_of(origin)
            direction = 'left' if lat[i] < lat[i - 1] else 'right'
            others_lc = np.flatnonzero(np.diff(lat[seg_lo:seg_hi + 1]) != 0).size > 1
            period = tracks.periods[pcode]
            specs.append(PairSpec(
                pair_id=_official_pair_id(tracks.site, period, vid, int(fr[i])),
                site=tracks.site, layout=layout.name, period=period, kind=kind, ego_id=vid,
                object_id=obj, lead_target_id=int(c['preceding'][row_c]),
                lead_origin_id=int(c['preceding'][row_b]), origin_lane=origin,
                target_lane=target, direction=direction, cross_frame=int(fr[i]),
                start_frame=int(fr[seg_lo]), end_frame=int(fr[seg_hi]),
                source_files=source_files,
                notes='ego changes lane again inside the window' if others_lc else '',
                ambiguous=others_lc, source_format='ngsim-official'))
    return specs


def observed_lane_ends(tracks: Tracks, layout: SiteLayout) -> dict[int, dict[int, float]]:
    """period code -> {lane: largest Local_Y seen in that lane} for the layout's ending lanes."""
    c = tracks.cols
    out: dict[int, dict[int, float]] = {}
    for lane in layout.observed_end_lanes:
        sel = c['lane'] == lane
        for p in np.unique(c['period'][sel]):
            m = sel & (c['period'] == p)
            out.setdefault(int(p), {})[lane] = float(c['x_m'][m].max())
    return out


def _official_scan(paths: list[Path], location: str, rejects: Rejects,
                   progress: Callable[[str, int], None] | None
                   ) -> tuple[Tracks, list[int]]:
    """Pass 1 over all official files: compact, deduplicated Tracks (no kinematics yet).

    Periods are keyed by Global_Time - 100 * Frame_ID, so reused vehicle IDs of different
    periods (also inside one combined file) never mix. Returns (tracks, offset of each period).
    """
    parts = []
    for fcode, path in enumerate(paths):
        cb = (lambda n, _p=str(path): progress(_p, n)) if progress else None
        cols = scan_official(path, location, rejects, cb)
        cols['file'] = np.full(len(cols['vid']), fcode, np.int32)
        parts.append(cols)
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    offsets, first = np.unique(cols['offset_ms'], return_index=True)
    order = np.argsort(first, kind='stable')           # periods in order of appearance
    offsets = offsets[order]
    code_of = {int(o): i for i, o in enumerate(offsets)}
    names = []
    for o, f in zip(offsets, first[order]):
        names.append(period_name(location, int(o), Path(paths[int(cols['file'][f])])))
    if len(set(names)) != len(names):   # two offsets mapped to one file name
        names = [f'{n}@{o}' for n, o in zip(names, offsets)]
    period = np.searchsorted(np.sort(offsets), cols['offset_ms'])
    remap = np.array([code_of[int(o)] for o in np.sort(offsets)], np.int32)
    tcols: dict[str, np.ndarray] = {
        'period': remap[period], 'vid': cols['vid'].astype(np.int64),
        'frame': cols['frame'].astype(np.int64), 'lane': cols['lane'].astype(np.int64),
        'preceding': cols['preceding'].astype(np.int64),
        'following': cols['following'].astype(np.int64),
        'x_m': cols['x_m'].astype(np.float64), 'line': cols['line'].astype(np.int64),
        'file': cols['file'],
    }
    tracks = Tracks(location, names, [str(p) for p in paths], tcols,
                    np.zeros(len(tcols['vid']), bool))
    return dedupe(tracks, rejects, ', '.join(str(p) for p in paths)), [int(o) for o in
                                                                             offsets]


def _wanted_rows(scan: Tracks, specs: list[PairSpec]) -> dict[tuple[int, int], tuple[int, int]]:
    """(period code, vid) -> frame range whose full rows pass 2 must collect."""
    c = scan.cols
    wanted: dict[tuple[int, int], tuple[int, int]] = {}

    def want(p: int, vid: int, lo: int, hi: int) -> None:
        old = wanted.get((p, vid))
        wanted[(p, vid)] = (lo, hi) if old is None else (min(lo, old[0]), max(hi, old[1]))

    by_period = {int(p): np.flatnonzero(c['period'] == p) for p in np.unique(c['period'])}
    for s in specs:
        p = scan.periods.index(s.period)
        lo, hi = s.start_frame - SG_WINDOW, s.end_frame + SG_WINDOW
        role_ids = [v for v in (s.ego_id, s.object_id, s.lead_target_id, s.lead_origin_id)
                    if v > 0]
        for vid in role_ids:
            want(p, vid, lo, hi)
        rows = by_period[p]
        rows = rows[(c['frame'][rows] >= s.start_frame) & (c['frame'][rows] <= s.end_frame)]
        ego = rows[c['vid'][rows] == s.ego_id]
        ego = ego[np.argsort(c['frame'][ego], kind='stable')]
        ef, ex = c['frame'][ego], c['x_m'][ego]
        rest = rows[~np.isin(c['vid'][rows], role_ids)]
        if len(ef) == 0 or len(rest) == 0:
            continue
        pos = np.minimum(np.searchsorted(ef, c['frame'][rest]), len(ef) - 1)
        near = (ef[pos] == c['frame'][rest]) & \
            (np.abs(c['x_m'][rest] - ex[pos]) <= OTHERS_RANGE_M + 1.0)
        for vid in np.unique(c['vid'][rest[near]]).tolist():
            want(p, int(vid), lo, hi)
    return wanted


@dataclass
class OfficialScan:
    """Pass-1 result over official files: the pairs and what pass 2 must collect."""

    paths: list[Path]
    location: str
    specs: list[PairSpec]
    ends: dict[int, dict[int, float]]
    periods: list[str]
    offsets: list[int]
    wanted: dict[tuple[int, int], tuple[int, int]]   # (period code, vid) -> frame range
    period_rows: dict[int, int]                       # rows of `location` per period code
    n_rows: int


def scan_official_pairs(paths: list[Path], location: str, rejects: Rejects,
                        progress: Callable[[str, int], None] | None = None) -> OfficialScan:
    """Pass 1: validate every row (compact columns, about 30 bytes a row), find the pairs from
    Lane_ID / Preceding / Following, and list the rows pass 2 must collect."""
    if location not in LOCATIONS:
        raise InputDataError(f'unknown location {location!r}; NGSIM locations are '
                             f'{", ".join(LOCATIONS)}.')
    if location not in FREEWAYS:
        raise InputDataError(f'location {location!r} is an arterial; lane-change pairs are '
                             f'extracted for the freeways {", ".join(FREEWAYS)} only.')
    paths = [Path(p) for p in paths]
    layout = SITES[location]
    scan, offsets = _official_scan(paths, location, rejects, progress)
    specs = find_pairs(scan, layout, rejects, [str(p) for p in paths])
    p_codes, p_counts = np.unique(scan.cols['period'], return_counts=True)
    return OfficialScan(paths, location, specs, observed_lane_ends(scan, layout), scan.periods,
                        offsets, _wanted_rows(scan, specs),
                        {int(p): int(n) for p, n in zip(p_codes, p_counts)}, len(scan))


def collect_tracks(scan: OfficialScan, periods: set[int] | None = None) -> Tracks:
    """Pass 2: the full rows (SI) of the pairs' vehicles, optionally of some periods only."""
    wanted = {(scan.offsets[p], vid): rng for (p, vid), rng in scan.wanted.items()
              if periods is None or p in periods}
    code_of = {o: i for i, o in enumerate(scan.offsets)}
    parts = []
    for fcode, path in enumerate(scan.paths):
        for cols in collect_official(path, scan.location, wanted):
            cols['period'] = np.array([code_of[o] for o in cols.pop('offset_ms').tolist()],
                                      np.int32)
            cols['file'] = np.full(len(cols['vid']), fcode, np.int32)
            parts.append(cols)
    if parts:
        cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    else:
        cols = {k: np.zeros(0, dt) for k, dt in TRACK_DTYPES.items()}
        cols['size_assumed'] = np.zeros(0, bool)
    assumed = cols.pop('size_assumed')
    cols = {k: cols[k].astype(dt) for k, dt in TRACK_DTYPES.items()}
    files = [str(p) for p in scan.paths]
    full = Tracks(scan.location, scan.periods, files, cols, assumed)
    return dedupe(full, Rejects(), ', '.join(files))   # duplicates counted in pass 1


def read_official(paths: list[Path], location: str, rejects: Rejects,
                  progress: Callable[[str, int], None] | None = None
                  ) -> tuple[Tracks, list[PairSpec], dict[int, dict[int, float]], int]:
    """Official NGSIM files -> (full rows of the pairs' vehicles, pair specs, lane ends, rows),
    all periods at once (pass 1 + pass 2)."""
    scan = scan_official_pairs(paths, location, rejects, progress)
    return collect_tracks(scan), scan.specs, scan.ends, scan.n_rows


