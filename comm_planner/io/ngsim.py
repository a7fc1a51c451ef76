"""NGSIM readers: the only place that knows feet, NGSIM column names and file layouts.

Formats (see shared/notes/ngsim-formats.md and the READMEs of shared/ngsim*):

- official combined "Vehicle Trajectories and Supporting Data" CSV: 25 columns with a header,
  every location in one file (filter by ``Location``), feet;
- official per-period files: 18 whitespace-separated columns without a header (``.txt``), or
  CSV re-publications with a header and optionally ``Location`` as a 19th column, feet;
- the pair-extract format of shared/ngsim*: ``pairs.csv`` + ``tracks.csv.gz``, SI units.

Column names are matched case-insensitively; every cell is validated and a bad one raises
InputDataError naming file, line and column. Output is a columnar `Tracks` table in SI units in
the road frame: ``x_m`` = Local_Y (longitudinal, front bumper), ``y_m`` = Local_X (lateral).

Symbols: ft -> m factor 0.3048 (exact); t_ms NGSIM Global_Time [ms]; frame NGSIM Frame_ID (0.1 s).
"""
from __future__ import annotations

import csv
import gzip
import io
import itertools
import math
import re
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from comm_planner.errors import InputDataError
from comm_planner.io.sites import FT_M, LOCATIONS, PERIOD_OFFSETS_MS

TIME_HEADWAY_SENTINEL_S = 9999.99   # NGSIM writes this when the speed is 0

# canonical column -> (kind, feet?) ; kind 'i' integer, 'f' float, 'fo' optional float (empty ok)
FIELDS: dict[str, tuple[str, bool]] = {
    'vehicle_id': ('i', False), 'frame_id': ('i', False), 'total_frames': ('i', False),
    'global_time': ('i', False), 'local_x': ('f', True), 'local_y': ('f', True),
    'global_x': ('f', True), 'global_y': ('f', True), 'v_length': ('fo', True),
    'v_width': ('fo', True), 'v_class': ('io', False), 'v_vel': ('f', True),
    'v_acc': ('f', True), 'lane_id': ('i', False), 'preceding': ('i', False),
    'following': ('i', False), 'space_headway': ('f', True), 'time_headway': ('f', False),
}
REQUIRED = ('vehicle_id', 'frame_id', 'global_time', 'local_x', 'local_y', 'v_length',
            'v_width', 'v_vel', 'v_acc', 'lane_id', 'preceding', 'following', 'space_headway',
            'time_headway')
OFFICIAL_25 = ('Vehicle_ID', 'Frame_ID', 'Total_Frames', 'Global_Time', 'Local_X', 'Local_Y',
               'Global_X', 'Global_Y', 'v_length', 'v_Width', 'v_Class', 'v_Vel', 'v_Acc',
               'Lane_ID', 'O_Zone', 'D_Zone', 'Int_ID', 'Section_ID', 'Direction', 'Movement',
               'Preceding', 'Following', 'Space_Headway', 'Time_Headway', 'Location')
OFFICIAL_18 = ('Vehicle_ID', 'Frame_ID', 'Total_Frames', 'Global_Time', 'Local_X', 'Local_Y',
               'Global_X', 'Global_Y', 'v_Length', 'v_Width', 'v_Class', 'v_Vel', 'v_Acc',
               'Lane_ID', 'Preceding', 'Following', 'Space_Headway', 'Time_Headway')
EXTRACT_TRACK_COLUMNS = ('site', 'period', 'Vehicle_ID', 'Frame_ID', 'Total_Frames',
                         'Global_Time', 'Local_X', 'Local_Y', 'v_Length', 'v_Width', 'v_Class',
                         'v_Vel', 'v_Acc', 'Lane_ID', 'Preceding', 'Following', 'Space_Headway',
                         'Time_Headway')
PAIR_COLUMNS = ('pair_id', 'site', 'period', 'ego_id', 'object_id', 'lead_target_id',
                'lead_origin_id', 'origin_lane', 'target_lane', 'direction', 't_cross',
                'cross_frame', 'start_frame', 'end_frame', 'kind')

# Columns of a Tracks table (SI, road frame) and their dtypes.
TRACK_DTYPES: dict[str, type] = {
    'period': np.int32, 'vid': np.int64, 'frame': np.int64, 't_ms': np.int64,
    'x_m': np.float64, 'y_m': np.float64, 'length_m': np.float64, 'width_m': np.float64,
    'v_class': np.int64, 'v_mps': np.float64, 'a_mps2': np.float64, 'lane': np.int64,
    'preceding': np.int64, 'following': np.int64, 'space_headway_m': np.float64,
    'time_headway_s': np.float64, 'line': np.int64, 'file': np.int32,
}
_CANON_TO_TRACK = {'vehicle_id': 'vid', 'frame_id': 'frame', 'global_time': 't_ms',
                   'local_y': 'x_m', 'local_x': 'y_m', 'v_length': 'length_m',
                   'v_width': 'width_m', 'v_class': 'v_class', 'v_vel': 'v_mps',
                   'v_acc': 'a_mps2', 'lane_id': 'lane', 'preceding': 'preceding',
                   'following': 'following', 'space_headway': 'space_headway_m',
                   'time_headway': 'time_headway_s'}


class Rejects:
    """Counts of rejected / repaired rows and pairs, by reason, with the first place seen."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()
        self.first: dict[str, str] = {}

    def add(self, reason: str, n: int = 1, where: str = '') -> None:
        if n <= 0:
            return
        self.counts[reason] += n
        if where and reason not in self.first:
            self.first[reason] = where

    def update(self, other: Rejects) -> None:
        for reason, n in other.counts.items():
            self.add(reason, n, other.first.get(reason, ''))

    def as_dict(self) -> dict[str, int]:
        return {k: int(self.counts[k]) for k in sorted(self.counts)}


@dataclass
class Tracks:
    """Columnar rows of one site in SI units (see TRACK_DTYPES); period/file are codes."""

    site: str
    periods: list[str]
    files: list[str]
    cols: dict[str, np.ndarray]
    size_assumed: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    def __len__(self) -> int:
        return len(self.cols['vid'])

    def period_code(self, name: str) -> int:
        return self.periods.index(name)

    def select(self, mask: np.ndarray) -> Tracks:
        return Tracks(self.site, self.periods, self.files,
                      {k: v[mask] for k, v in self.cols.items()}, self.size_assumed[mask])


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


def open_text(path: Path) -> IO[str]:
    """Open a plain or gzip text file (by magic bytes), with a clear error when unreadable."""
    try:
        with open(path, 'rb') as fh:
            magic = fh.read(2)
        if magic == b'\x1f\x8b':
            return io.TextIOWrapper(gzip.open(path, 'rb'), encoding='utf-8', newline='')
        return open(path, encoding='utf-8', newline='')
    except OSError as exc:
        raise InputDataError(f'{path}: cannot read ({exc.strerror or exc}).') from exc


def _lines(path: Path, fh: IO[str]) -> Iterator[str]:
    """Lines of a text file; a truncated gzip stream or bad encoding is an InputDataError."""
    lineno = 0
    try:
        for lineno, line in enumerate(fh, 1):   # noqa: B007 - lineno used in the error
            yield line
    except (EOFError, gzip.BadGzipFile, OSError) as exc:
        raise InputDataError(f'{path}: truncated or corrupt compressed file after line '
                             f'{lineno} ({exc}); download it again.') from exc
    except UnicodeDecodeError as exc:
        raise InputDataError(f'{path}: line {lineno + 1}: not UTF-8 text ({exc.reason}).') from exc


def _canon(name: str) -> str:
    return name.strip().lower()


def _cell(path: Path, lineno: int, colname: str, colno: int, text: str, kind: str) -> float:
    """Parse one cell; kinds 'i', 'f' (required) and 'io', 'fo' (empty -> NaN / 0)."""
    s = text.strip()
    if not s:
        if kind in ('fo', 'io'):
            return math.nan if kind == 'fo' else 0
        raise InputDataError(f'{path}: line {lineno}, column {colno} ({colname}): empty cell; '
                             'every row needs a value here.')
    try:
        value = float(s)
    except ValueError:
        raise InputDataError(f'{path}: line {lineno}, column {colno} ({colname}): {s!r} is not a '
                             'number.') from None
    if not math.isfinite(value):
        raise InputDataError(f'{path}: line {lineno}, column {colno} ({colname}): {s!r} is not '
                             'a finite number.')
    if kind in ('i', 'io'):
        if value != int(value):
            raise InputDataError(f'{path}: line {lineno}, column {colno} ({colname}): {s!r} '
                                 'should be an integer.')
        return int(value)
    return value


def _colmap(path: Path, header: list[str], required: Iterable[str]) -> dict[str, int]:
    canon = [_canon(h) for h in header]
    dup = sorted({c for c in canon if canon.count(c) > 1})
    if dup:
        raise InputDataError(f'{path}: line 1: duplicate column(s) {", ".join(dup)}.')
    missing = [c for c in required if c not in canon]
    if missing:
        raise InputDataError(f'{path}: line 1: missing column(s) {", ".join(missing)} '
                             f'(matched case-insensitively); header is {", ".join(header)}.')
    return {c: i for i, c in enumerate(canon)}


def _check_width(path: Path, lineno: int, fields: list[str], width: int, last: bool) -> None:
    if len(fields) != width:
        hint = (' The file looks truncated (last line is incomplete); download it again.'
                if last or len(fields) < width else '')
        raise InputDataError(f'{path}: line {lineno}: {len(fields)} columns, expected {width}.'
                             + hint)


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
        reader = csv.reader(_lines(path, fh))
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
            _check_width(path, lineno, row, len(header), False)

            def num(name: str, _row: list[str] = row, _ln: int = lineno) -> int:
                return int(_cell(path, _ln, name, cm[name] + 1, _row[cm[name]], 'i'))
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
    """Read a pair-extract `tracks.csv(.gz)` (SI units) into a Tracks table.

    Duplicate (period, Vehicle_ID, Frame_ID) rows are dropped and counted; empty sizes get the
    assumed default later (`size_assumed`); 9999.99 time headways become +inf (counted).
    """
    path = Path(path)
    periods = [] if periods is None else periods
    buf = _ColumnBuffer()
    site = ''
    with open_text(path) as fh:
        reader = csv.reader(_lines(path, fh))
        try:
            header = next(reader)
        except StopIteration:
            raise InputDataError(f'{path}: empty file.') from None
        cm = _colmap(path, header, [c.lower() for c in EXTRACT_TRACK_COLUMNS
                                    if c not in ('Total_Frames', 'v_Class')])
        width = len(header)
        pending: list[str] | None = None
        for lineno, row in enumerate(reader, 2):
            if pending is not None:
                _check_width(path, lineno - 1, pending, width, False)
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
            for canon, tcol in _CANON_TO_TRACK.items():
                kind, _feet = FIELDS[canon]
                j = cm[canon]
                v = _cell(path, lineno, header[j], j + 1, row[j], kind)
                values[tcol] = v
            if math.isnan(values['length_m']) or math.isnan(values['width_m']):
                size_assumed = True
            if values['time_headway_s'] == TIME_HEADWAY_SENTINEL_S:
                values['time_headway_s'] = math.inf
                rejects.add('repaired: time_headway 9999.99 sentinel -> inf', 1,
                            f'{path}:{lineno}')
            buf.append(values, size_assumed)
        if pending:
            _check_width(path, lineno, pending, width, True)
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


# ----------------------------------------------------------------------------- official
_PERIOD_RE = re.compile(r'trajectories-(.+?)(?:\.(?:txt|csv))?(?:\.gz)?$', re.IGNORECASE)


def _file_period(path: Path) -> str | None:
    m = _PERIOD_RE.search(path.name)
    return m.group(1) if m else None


def period_name(location: str, offset_ms: int, path: Path | None) -> str:
    """Name of the 15-min period a row belongs to, from Global_Time - 100 * Frame_ID."""
    known = PERIOD_OFFSETS_MS.get(location, {})
    if offset_ms in known:
        return known[offset_ms]
    if path is not None and (fp := _file_period(path)):
        return fp
    return f'offset-{offset_ms}'


@dataclass
class OfficialFormat:
    """How one official file is laid out (found from its first line)."""

    delimiter: str | None    # None = whitespace
    header: list[str] | None
    colmap: dict[str, int]
    width: int
    has_location: bool


def sniff_official(path: Path, first_line: str) -> OfficialFormat:
    """Recognise the 25-col combined CSV, the 18-col whitespace file or their CSV variants."""
    line = first_line.strip()
    if not line:
        raise InputDataError(f'{path}: line 1 is empty; expected an NGSIM header or data row.')
    delim = ',' if ',' in line else None
    cells = next(csv.reader([line])) if delim else line.split()
    try:
        float(cells[0])
        has_header = False
    except ValueError:
        has_header = True
    if has_header:
        cm = _colmap(path, cells, REQUIRED)
        return OfficialFormat(delim, cells, cm, len(cells), 'location' in cm)
    if len(cells) == 18:
        cm = {_canon(c): i for i, c in enumerate(OFFICIAL_18)}
        return OfficialFormat(delim, None, cm, 18, False)
    raise InputDataError(f'{path}: line 1: {len(cells)} columns and no header; an NGSIM '
                         'per-period file without a header has the 18 columns '
                         + ', '.join(OFFICIAL_18) + '.')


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
                _cell(path, int(ln), names[j], j + 1, t, kind)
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
        lines = _lines(path, fh)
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
                    _check_width(path, int(linenos[i]), cells[i], width, last)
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
    for canon, tcol in _CANON_TO_TRACK.items():
        kind, feet = FIELDS[canon]
        j = fmt.colmap[canon]
        x = _cell(path, lineno, names[j], j + 1, cells[j], kind)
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
    for canon, tcol in _CANON_TO_TRACK.items():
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
