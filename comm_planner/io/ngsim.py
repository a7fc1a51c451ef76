"""NGSIM readers: the only place that knows feet, NGSIM column names and file layouts.

Formats (docs/bags.md, "Inputs", describes them for users):

- official combined "Vehicle Trajectories and Supporting Data" CSV: 25 columns with a header,
  every location in one file (filter by ``Location``), feet;
- official per-period files: 18 whitespace-separated columns without a header (``.txt``), or
  CSV re-publications with a header and optionally ``Location`` as a 19th column, feet;
- the pair-extract format of shared/ngsim*: ``pairs.csv`` + ``tracks.csv.gz``, SI units
  (its readers are in `comm_planner.io.ngsim_extract`, on this module's block reader).

Official files are read by a columnar reader (`read_official_columns`, on polars) in blocks
of CHUNK_BYTES: typed columns straight from the bytes, the location filtered block by block.
Column names are matched case-insensitively; every cell is validated and a bad one raises
InputDataError naming file, line and column (a failing block is re-read as text to find it).
Output is a columnar `Tracks` table in SI units in
the road frame: ``x_m`` = Local_Y (longitudinal, front bumper), ``y_m`` = Local_X (lateral).

Symbols: ft -> m factor 0.3048 (exact); t_ms NGSIM Global_Time [ms]; frame NGSIM Frame_ID (0.1 s).
"""
from __future__ import annotations

import csv
import gzip
import io
import logging
import math
import re
import zlib
from collections import Counter
from collections.abc import Callable, Generator, Iterable, Iterator
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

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
OFFICIAL_18 = ('Vehicle_ID', 'Frame_ID', 'Total_Frames', 'Global_Time', 'Local_X', 'Local_Y',
               'Global_X', 'Global_Y', 'v_Length', 'v_Width', 'v_Class', 'v_Vel', 'v_Acc',
               'Lane_ID', 'Preceding', 'Following', 'Space_Headway', 'Time_Headway')

# Columns of a Tracks table (SI, road frame) and their dtypes.
TRACK_DTYPES: dict[str, type] = {
    'period': np.int32, 'vid': np.int64, 'frame': np.int64, 't_ms': np.int64,
    'x_m': np.float64, 'y_m': np.float64, 'length_m': np.float64, 'width_m': np.float64,
    'v_class': np.int64, 'v_mps': np.float64, 'a_mps2': np.float64, 'lane': np.int64,
    'preceding': np.int64, 'following': np.int64, 'space_headway_m': np.float64,
    'time_headway_s': np.float64, 'line': np.int64, 'file': np.int32,
}
CANON_TO_TRACK = {'vehicle_id': 'vid', 'frame_id': 'frame', 'global_time': 't_ms',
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


def note_sizes(path: Path | str, length_m: np.ndarray, width_m: np.ndarray,
               lines: np.ndarray) -> None:
    """Count the rows whose vehicle length or width is negative or zero (a default size is
    assumed for them, `size_assumed`, and the pair records the vehicle ids), by kind, and warn
    once per file with the count and the first line; a size that is not given (an empty
    optional cell, NaN) is assumed without a word. (Not a reject: the rows are kept, and the
    bags' recorded rejects stay those of the rows read.)"""
    for kind, bad in (('negative', (length_m < 0) | (width_m < 0)),
                      ('zero', ((length_m == 0) | (width_m == 0))
                       & ~((length_m < 0) | (width_m < 0)))):
        n = int(bad.sum())
        if not n:
            continue
        i = int(np.argmax(bad))
        log.warning('%s: line %d has vehicle length %.2f m, width %.2f m (%s); %d such row(s) '
                    'in this file: a default vehicle size is assumed for them (pair.yaml '
                    'size_assumed_vehicle_ids)', path, int(lines[i]), float(length_m[i]),
                    float(width_m[i]), kind, n)


def note_sentinels(rejects: Rejects, path: Path | str, time_headway: np.ndarray,
                    lines: np.ndarray) -> None:
    """Count one block's time_headway sentinels (repaired to inf), with the first line seen."""
    sent = time_headway == TIME_HEADWAY_SENTINEL_S
    if sent.any():
        rejects.add('repaired: time_headway 9999.99 sentinel -> inf', int(sent.sum()),
                    f'{path}:{int(lines[np.argmax(sent)])}')


class NegativeSpeeds:
    """Rows of one file whose raw speed (v_Vel) is negative: kept as logged (the bags' smoothed
    state comes from the positions), but a speed cannot be negative, so the reader warns once
    per file with the first line, column and value and the count."""

    def __init__(self, path: Path | str, colno: int) -> None:
        self.path, self.colno, self.n, self.first = path, colno, 0, ''

    def note(self, v: np.ndarray, lines: np.ndarray) -> None:
        neg = np.asarray(v, dtype=float) < 0
        if neg.any():
            if not self.first:
                i = int(np.argmax(neg))
                self.first = (f'line {int(lines[i])}, column {self.colno} (v_Vel): '
                              f'{float(v[i]):g}')
            self.n += int(neg.sum())

    def warn(self) -> None:
        if self.n:
            log.warning('%s: %s is a negative raw speed (%d such row(s) in this file); kept as '
                        'logged: the bags take their speeds from the smoothed positions, but '
                        'check the file', self.path, self.first, self.n)


log = logging.getLogger('comm_planner.io')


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

    def select(self, mask: np.ndarray) -> Tracks:
        return Tracks(self.site, self.periods, self.files,
                      {k: v[mask] for k, v in self.cols.items()}, self.size_assumed[mask])

    def keep_only(self, mask: np.ndarray) -> Tracks:
        """select() that gives up this table column by column (peak: the table + 1 column)."""
        for k in list(self.cols):
            self.cols[k] = self.cols[k][mask]
        self.size_assumed = self.size_assumed[mask]
        return self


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


def text_lines(path: Path, fh: IO[str]) -> Iterator[str]:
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


def parse_cell(path: Path, lineno: int, colname: str, colno: int, text: str, kind: str) -> float:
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


def column_map(path: Path, header: list[str], required: Iterable[str]) -> dict[str, int]:
    canon = [_canon(h) for h in header]
    dup = sorted({c for c in canon if canon.count(c) > 1})
    if dup:
        raise InputDataError(f'{path}: line 1: duplicate column(s) {", ".join(dup)}.')
    missing = [c for c in required if c not in canon]
    if missing:
        raise InputDataError(f'{path}: line 1: missing column(s) {", ".join(missing)} '
                             f'(matched case-insensitively); header is {", ".join(header)}.')
    return {c: i for i, c in enumerate(canon)}


def check_width(path: Path, lineno: int, fields: list[str], width: int, last: bool) -> None:
    """A line of another width than the header's: say where and what it looks like (`last`:
    it is the file's last line and has no newline, i.e. the file ends in it)."""
    if len(fields) == width:
        return
    n = len(fields)
    if last:
        hint = (f' The file ends in the middle of line {lineno} (it stops after column {n} of '
                f'{width}, without a newline): it is truncated; download it again.')
    elif n < width:
        hint = (f' Line {lineno} is cut after column {n} of {width}, in the middle of the file '
                '(not at its end): a damaged copy or an edit; fix that line or '
                'download the file again.')
    else:
        hint = f' Line {lineno} has {n - width} cell(s) too many: a stray separator?'
    raise InputDataError(f'{path}: line {lineno}: {n} columns, expected {width}.' + hint)


def row_key(period: np.ndarray, vid: np.ndarray, frame: np.ndarray) -> np.ndarray | None:
    """(period, vid, frame) as one sortable int64 (19 + 22 + 22 bits), or None where a value
    does not fit (the caller then sorts on the three columns)."""
    if len(period) == 0:
        return np.zeros(0, np.int64)
    for a, bits in ((period, 19), (vid, 22), (frame, 22)):
        if int(a.min()) < 0 or int(a.max()) >= 1 << bits:
            return None
    return (period.astype(np.int64) << 44) | (vid.astype(np.int64) << 22) | \
        frame.astype(np.int64)


def dedupe_ordered(tracks: Tracks, rejects: Rejects, where: str) -> tuple[Tracks, np.ndarray]:
    """Drop repeated (period, vid, frame) rows: identical copies and conflicting ones (counted;
    of conflicting rows the first in the file is kept). Rows keep their file order; the
    input table is given up (its columns are replaced column by column).

    Returns (tracks, order) where order lists the rows of the result sorted by (period, vid,
    frame), ready for grouping by vehicle.
    """
    c = tracks.cols
    n = len(tracks)
    if n == 0:
        return tracks, np.zeros(0, np.int64)
    key = row_key(c['period'], c['vid'], c['frame'])
    fileorder = (c['file'].astype(np.int64) << 40) | c['line']
    if key is None or not (np.diff(fileorder) > 0).all():
        order = np.lexsort((c['line'], c['file'], c['frame'], c['vid'], c['period']))
        ks = np.stack([c['period'][order], c['vid'][order], c['frame'][order]], axis=1)
        same = np.zeros(n, bool)
        same[1:] = (ks[1:] == ks[:-1]).all(axis=1)
    else:   # rows in file order: a stable sort on the one key keeps the first copy first
        order = np.argsort(key, kind='stable')
        ks1 = key[order]
        same = np.zeros(n, bool)
        same[1:] = ks1[1:] == ks1[:-1]
    if not same.any():
        return tracks, order
    dup = np.flatnonzero(same)
    vals = np.stack([c[k][order[dup]] - c[k][order[dup - 1]]
                     for k in ('x_m', 'y_m', 'v_mps', 'a_mps2', 'lane', 'preceding',
                               'following') if k in c], 1)
    identical = (np.abs(vals) <= 1e-9).all(axis=1)
    first = c['line'][order][dup[0]]
    rejects.add('rejected row: duplicate (identical)', int(identical.sum()), f'{where}:{first}')
    rejects.add('rejected row: duplicate (conflicting values, first kept)',
                int((~identical).sum()), f'{where}:{first}')
    keep_sorted = order[~same]
    keep = np.sort(keep_sorted)
    pos = np.empty(n, np.int64)
    pos[keep] = np.arange(len(keep))
    return tracks.keep_only(keep), pos[keep_sorted]


def dedupe(tracks: Tracks, rejects: Rejects, where: str) -> Tracks:
    """dedupe_ordered without the order (the input table is given up)."""
    return dedupe_ordered(tracks, rejects, where)[0]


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
        cm = column_map(path, cells, REQUIRED)
        return OfficialFormat(delim, cells, cm, len(cells), 'location' in cm)
    if len(cells) == 18:
        cm = {_canon(c): i for i, c in enumerate(OFFICIAL_18)}
        return OfficialFormat(delim, None, cm, 18, False)
    raise InputDataError(f'{path}: line 1: {len(cells)} columns and no header; an NGSIM '
                         'per-period file without a header has the 18 columns '
                         + ', '.join(OFFICIAL_18) + '.')


# ----------------------------------------------------------------------------- columnar reader
# Engine: polars (Rust, multi-threaded CSV parser; reads a byte block straight into typed
# columns). The file is read in blocks of CHUNK_BYTES ending at a line end, so memory stays
# bounded by one block plus the kept columns of `location`; rows of other locations are dropped
# block by block before any of their other columns is kept.
CHUNK_BYTES = 32 << 20
_WS = re.compile(rb'[ \t]+')
_WS_EDGE = re.compile(rb'(?m)^[ \t]+|[ \t]+(?=\r?$)')
_PROGRESS_BYTES = 8 << 20
NL = b'\n'


def _names(fmt: OfficialFormat) -> list[str]:
    return fmt.header or list(OFFICIAL_18)


class BlockError(Exception):
    """The fast typed parse of a block failed: re-read it cell by cell (strings)."""


@dataclass
class _Block:
    """One block of complete lines of an official file (separators already commas)."""

    data: bytes
    first_line: int          # file line number of the block's first line
    lines: np.ndarray | None = None   # line numbers when empty lines were dropped
    eof: bool = False        # the block holds the file's last line
    newline_end: bool = True  # the file's last line ends with a newline


def block_lines(block: _Block) -> np.ndarray:
    if block.lines is not None:
        return block.lines
    n = block.data.count(b'\n') + (0 if block.data.endswith(b'\n') else 1)
    return np.arange(block.first_line, block.first_line + n, dtype=np.int64)


def _drop_empty_lines(block: _Block) -> _Block:
    """Empty lines are skipped (they still count in the line numbers)."""
    parts = block.data.split(b'\n')
    if parts and parts[-1] == b'':
        parts.pop()
    keep = np.fromiter((bool(p.strip(b'\r')) for p in parts), bool, count=len(parts))
    lines = np.arange(block.first_line, block.first_line + len(parts), dtype=np.int64)[keep]
    data = b'\n'.join(p for p, k in zip(parts, keep) if k)
    return _Block(data + b'\n' if data else b'', block.first_line, lines, block.eof,
                  block.newline_end)


def check_block_widths(path: Path, block: _Block, fmt: OfficialFormat) -> None:
    """Every line has fmt.width cells (else the error of the first bad line; a short last line
    of the file is called truncated). Fast path: count the separators of the whole block."""
    lines = block_lines(block)
    if b'"' not in block.data and block.data.count(b',') == (fmt.width - 1) * len(lines):
        return   # and polars refuses any line with more cells, so none has fewer
    text = block.data.decode('utf-8', errors='replace')
    rows = list(csv.reader(text.splitlines())) if '"' in text else \
        [ln.split(',') for ln in text.splitlines()]
    for i, (ln, cells) in enumerate(zip(lines, rows)):
        if len(cells) != fmt.width:
            last = block.eof and i == len(rows) - 1 and not block.newline_end
            check_width(path, int(ln), cells, fmt.width, last)


def iter_blocks(path: Path, fmt: OfficialFormat, whitespace: bool,
                 progress: Callable[[int, int], None] | None) -> Iterator[_Block]:
    """Blocks of whole lines after the header, as comma-separated bytes (a whitespace
    separated file has its runs of blanks turned into single commas)."""
    try:
        raw = open(path, 'rb')
        with open(path, 'rb') as fh:
            gz = fh.read(2) == b'\x1f\x8b'
        fh_: IO[bytes] = gzip.open(raw, 'rb') if gz else raw   # type: ignore[assignment]
    except OSError as exc:
        raise InputDataError(f'{path}: cannot read ({exc.strerror or exc}).') from exc
    lineno = 1

    def read(n: int) -> bytes:
        try:
            return fh_.read(n)
        except (EOFError, gzip.BadGzipFile, OSError, zlib.error) as exc:
            done = lineno - 1 + rest.count(NL)
            raise InputDataError(
                f'{path}: truncated or corrupt compressed file after line {done} '
                f'({exc}); download it again.') from exc

    with raw, fh_:
        rest = b''
        if fmt.header is not None:   # skip the header line
            while b'\n' not in rest:
                more = read(1 << 16)
                if not more:
                    return
                rest += more
            rest = rest[rest.index(b'\n') + 1:]
            lineno = 2
        last_report = 0
        while True:
            more = read(CHUNK_BYTES)
            eof = not more
            data = rest + more
            if eof:
                rest = b''
                if not data:
                    if progress is not None:
                        progress(lineno - 1, raw.tell())
                    break
            else:
                cut = data.rfind(b'\n') + 1
                if cut == 0:
                    rest = data
                    continue
                data, rest = data[:cut], data[cut:]
            if whitespace:
                data = _WS.sub(b',', _WS_EDGE.sub(b'', data))
            block = _Block(data, lineno, None, eof, data.endswith(b'\n'))
            if data.startswith(b'\n') or b'\n\n' in data or b'\n\r\n' in data or \
                    data.startswith(b'\r\n'):
                n_lines = data.count(b'\n') + (0 if data.endswith(b'\n') else 1)
                block = _drop_empty_lines(block)
            else:
                n_lines = len(block_lines(block))
            lineno += n_lines
            if len(block.data):
                yield block
            if progress is not None:
                pos = raw.tell()
                if pos - last_report >= _PROGRESS_BYTES or eof:
                    progress(lineno - 1, pos)
                    last_report = pos
            if eof:
                break


def prefetch_blocks(blocks: Iterator[_Block]) -> Generator[_Block, None, None]:
    """Read and split the next block in a thread while the caller parses this one (polars
    releases the GIL): the two cores overlap I/O + splitting with parsing. At most two blocks
    are in memory; the producer's exceptions are raised here, in order."""
    import queue
    import threading
    q: queue.Queue = queue.Queue(maxsize=1)
    stop = threading.Event()

    def produce() -> None:
        try:
            for b in blocks:
                while not stop.is_set():
                    try:
                        q.put(('block', b), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(('end', None))
        except BaseException as exc:   # handed to the consumer
            q.put(('error', exc))

    th = threading.Thread(target=produce, name='ngsim-read', daemon=True)
    th.start()
    try:
        while True:
            kind, item = q.get()
            if kind == 'end':
                return
            if kind == 'error':
                raise item
            yield item
    finally:
        stop.set()
        while th.is_alive():
            try:
                q.get_nowait()
            except queue.Empty:
                th.join(0.05)


_INT_KINDS = ('i', 'io')


def _column_plan(fmt: OfficialFormat, texts: tuple[str, ...] = ()
                 ) -> list[tuple[str, int]]:
    """(canonical name, file column index) of the columns the reader keeps; `texts` are
    kept as text (returned as polars Series), like `location`."""
    cols = [(c, fmt.colmap[c]) for c in CANON_TO_TRACK]
    cols += [(c, fmt.colmap[c]) for c in texts]
    if fmt.has_location:
        cols.append(('location', fmt.colmap['location']))
    return sorted(cols, key=lambda x: x[1])


def _other_locations(loc: Any, mask: np.ndarray) -> Counter[str]:
    """Rows of other locations of a block, by name (the skip reasons name them)."""
    import polars as pl
    if mask.all():
        return Counter()
    names = loc.filter(pl.Series(~mask)).fill_null('').str.strip_chars().str.to_lowercase()
    return Counter({str(k): int(n) for k, n in names.value_counts().iter_rows()})


def parse_typed(block: _Block, fmt: OfficialFormat, location: str,
                 texts: tuple[str, ...] = ()
                 ) -> tuple[dict[str, Any], np.ndarray, Counter[str]]:
    """Fast path: polars parses the kept columns as typed numbers. Returns (columns of the rows
    of `location`, their mask, rows of other locations by name); raises BlockError on
    anything it cannot vouch for."""
    import polars as pl
    plan = _column_plan(fmt, texts)
    overrides: dict[str, Any] = {}
    for canon, j in plan:
        if canon == 'location' or canon in texts:
            overrides[f'column_{j}'] = pl.String
        else:
            overrides[f'column_{j}'] = pl.Int64 if FIELDS[canon][0] in _INT_KINDS \
                else pl.Float64
    try:
        df = pl.read_csv(block.data, has_header=False, columns=[j for _, j in plan],
                         schema_overrides=overrides, infer_schema=False, quote_char='"',
                         )
    except pl.exceptions.PolarsError as exc:   # a cell polars cannot parse: find it below
        raise BlockError(str(exc)) from None
    if df.width != len(plan) or df.height != len(block_lines(block)):
        raise BlockError('shape')
    mask: np.ndarray | None = None
    others: Counter[str] = Counter()
    if fmt.has_location:
        loc = df.get_column(f'column_{fmt.colmap["location"]}')
        mask = (loc.str.strip_chars().str.to_lowercase() == location).fill_null(False).to_numpy()
        others = _other_locations(loc, mask)
    out: dict = {}
    for canon, j in plan:
        if canon == 'location':
            continue
        s = df.get_column(f'column_{j}')
        if canon in texts:
            out[canon] = s if mask is None else s.filter(pl.Series(mask))
            continue
        arr = s.to_numpy()
        if mask is not None and not mask.all():
            arr = arr[mask]
            nulls = bool(s.is_null().to_numpy()[mask].any())
        else:
            nulls = s.null_count() > 0
        kind = FIELDS[canon][0]
        if nulls and kind not in ('fo', 'io'):
            raise BlockError('empty cell')
        if kind in _INT_KINDS:
            if nulls:   # optional integer: empty -> 0
                arr = np.where(np.isnan(arr.astype(np.float64)), 0, arr).astype(np.int64)
        else:
            arr = np.asarray(arr, np.float64)
            fin = np.isfinite(arr)
            if not fin.all() and not (kind == 'fo' and (fin | np.isnan(arr)).all()):
                raise BlockError('non-finite')
        out[canon] = arr
    return out, (np.ones(df.height, bool) if mask is None else mask), others


def parse_strings(path: Path, block: _Block, fmt: OfficialFormat, location: str,
                   texts: tuple[str, ...] = ()
                   ) -> tuple[dict[str, Any], np.ndarray, Counter[str]]:
    """Slow path: every kept cell as text, validated cell by cell (vectorised), so that the
    first bad cell of the block is reported with file, line and column."""
    import polars as pl
    lines = block_lines(block)
    try:
        block.data.decode('utf-8')
    except UnicodeDecodeError as exc:
        at = int(lines[block.data[:exc.start].count(b'\n')])
        raise InputDataError(f'{path}: line {at}: not UTF-8 text ({exc.reason}).') from None
    check_block_widths(path, block, fmt)
    plan = _column_plan(fmt, texts)
    df = pl.read_csv(block.data, has_header=False, columns=[j for _, j in plan],
                     infer_schema=False, quote_char='"')
    names = _names(fmt)
    if fmt.has_location:
        loc = df.get_column(f'column_{fmt.colmap["location"]}')
        mask = (loc.str.strip_chars().str.to_lowercase() == location).fill_null(False).to_numpy()
        others = _other_locations(loc, mask)
    else:
        mask = np.ones(df.height, bool)
        others = Counter()
    df = df.filter(pl.Series(mask))
    rows_lines = lines[mask]
    out: dict = {}
    first_bad: tuple[int, int, str] | None = None   # (row, column index, message)
    for canon, j in plan:
        if canon == 'location':
            continue
        if canon in texts:
            out[canon] = df.get_column(f'column_{j}')
            continue
        kind = FIELDS[canon][0]
        text = df.get_column(f'column_{j}').fill_null('').str.strip_chars()
        empty = (text == '').to_numpy()
        num = text.cast(pl.Float64, strict=False).to_numpy().astype(np.float64)
        unparsable = np.isnan(num) & ~empty & ~text.str.to_lowercase().str.contains(
            r'^[+-]?nan$').to_numpy()
        bad_msg = np.zeros(len(num), np.int8)   # 1 empty, 2 not a number, 3 not finite, 4 int
        if kind not in ('fo', 'io'):
            bad_msg[empty] = 1
        bad_msg[unparsable] = 2
        finite = np.isfinite(num)
        bad_msg[(bad_msg == 0) & ~empty & ~finite] = 3
        if kind in _INT_KINDS:
            bad_msg[(bad_msg == 0) & finite & (num != np.round(num))] = 4
        if bad_msg.any():
            r = int(np.argmax(bad_msg > 0))
            if first_bad is None or (r, j) < first_bad[:2]:
                s = text[r]
                where = f'{path}: line {int(rows_lines[r])}, column {j + 1} ({names[j]}): '
                msg = {1: 'empty cell; every row needs a value here.',
                       2: f'{s!r} is not a number.', 3: f'{s!r} is not a finite number.',
                       4: f'{s!r} should be an integer.'}[int(bad_msg[r])]
                first_bad = (r, j, where + msg)
        if kind == 'io':
            num = np.where(empty, 0.0, num)
        elif kind == 'fo':
            num = np.where(empty, np.nan, num)
        out[canon] = num
    if first_bad is not None:
        raise InputDataError(first_bad[2])
    return out, mask, others


def read_official_columns(path: Path, location: str, rejects: Rejects,
                          progress: Callable[[int, int], None] | None = None
                          ) -> dict[str, np.ndarray]:
    """Every row of `location` of one official NGSIM file as validated SI columns.

    Returns TRACK_DTYPES columns (without period / file) in file order plus 'offset_ms'
    (Global_Time - 100 * Frame_ID, the period key) and 'size_assumed'. Rows of other locations
    are counted as skipped; 9999.99 time headways become +inf (counted); a bad cell raises
    InputDataError naming file, line and column; a wrong number of cells too (a short last line:
    truncated file). progress(lines read, bytes read) is called every few MB.
    """
    path = Path(path)
    if location not in LOCATIONS:
        raise InputDataError(f'unknown location {location!r}; NGSIM locations are '
                             f'{", ".join(LOCATIONS)}.')
    with open_text(path) as fh:
        first = next(text_lines(path, fh), None)
    if first is None:
        raise InputDataError(f'{path}: empty file.')
    fmt = sniff_official(path, first)
    whitespace = fmt.delimiter is None
    if whitespace:
        fmt = OfficialFormat(',', fmt.header, fmt.colmap, fmt.width, fmt.has_location)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (*CANON_TO_TRACK, 'line')}
    n_rows = 0
    seen: Counter[str] = Counter()
    negative = NegativeSpeeds(path, fmt.colmap['v_vel'] + 1)
    # closed here, in the main flow: a stop signal during its clean-up then
    # propagates as the stop, not as an error ignored in a garbage-collected generator
    with closing(prefetch_blocks(iter_blocks(path, fmt, whitespace, progress))) as blocks:
        for block in blocks:
            try:
                check_block_widths(path, block, fmt)
                cols, mask, others = parse_typed(block, fmt, location)
            except BlockError:
                cols, mask, others = parse_strings(path, block, fmt, location)
            seen.update(others)
            lines = block_lines(block)[mask]
            note_sentinels(rejects, path, cols['time_headway'], lines)
            negative.note(cols['v_vel'], lines)
            for k in CANON_TO_TRACK:
                parts[k].append(cols[k])
            parts['line'].append(lines)
            n_rows += len(lines)
    negative.warn()
    for loc, n in sorted(seen.items()):
        rejects.add(f'skipped row: location {loc} (not {location})', n, str(path))
    if n_rows == 0 and not seen:   # --location cannot help: there is nothing to select
        raise InputDataError(f'{path}: no data rows (nothing after the header); give a file '
                             'that holds NGSIM trajectory rows.')
    if n_rows == 0:
        have = ', '.join(sorted(seen))
        raise InputDataError(f'{path}: no rows for location {location!r} (locations in the '
                             f'file: {have}); pass --location.')
    out: dict[str, np.ndarray] = {}
    for canon, tcol in CANON_TO_TRACK.items():   # column by column: ~1x the final memory
        arr = np.concatenate(parts.pop(canon))
        if FIELDS[canon][1]:
            arr = arr * FT_M
        out[tcol] = arr.astype(TRACK_DTYPES[tcol]) if TRACK_DTYPES[tcol] is not np.float64 \
            else arr
    out['line'] = np.concatenate(parts.pop('line'))
    out['time_headway_s'] = np.where(out['time_headway_s'] == TIME_HEADWAY_SENTINEL_S,
                                     np.inf, out['time_headway_s'])
    out['size_assumed'] = ~((out['length_m'] > 0) & (out['width_m'] > 0))
    note_sizes(path, out['length_m'], out['width_m'], out['line'])
    out['offset_ms'] = out['t_ms'] - 100 * out['frame']
    return out
