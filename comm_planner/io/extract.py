"""Conversion planning over input files: which pairs each input holds and how to build them.

Official NGSIM files are scanned once (columnar, validated, all periods), their pairs found
(`comm_planner.io.pair_building.find_pairs`) and only the rows the pairs need kept; pair-extract
folders are read whole. The plan lists one job per pair; periods of official files are
collected in batches of at most MAX_ROWS_IN_MEMORY rows and released after their last pair.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from comm_planner.errors import InputDataError
from comm_planner.io import ngsim, ngsim_extract
from comm_planner.io.ngsim import Rejects, Tracks
from comm_planner.io.pair_building import (
    MAX_SCENES, OTHERS_RANGE_M, SG_WINDOW, BuiltPair, PairSpec, PeriodCounts, TrackIndex,
    build_pair, find_pairs, observed_lane_ends, scan_x, specs_from_extract,
)
from comm_planner.io.sites import FREEWAYS, SITES


# ----------------------------------------------------------------------------- official scan
def _official_table(paths: list[Path], location: str, rejects: Rejects,
                    progress: Callable[[str, int, int], None] | None
                    ) -> tuple[Tracks, list[int], np.ndarray]:
    """All rows of `location` of the official files, validated, SI, deduplicated, in file order.

    Periods are keyed by Global_Time - 100 * Frame_ID, so reused vehicle IDs of different
    periods (also inside one combined file) never mix. Returns (tracks, offset of each period,
    group_order of the tracks).
    """
    import polars as pl
    parts = []
    for fcode, path in enumerate(paths):
        cb = (lambda n, b, _p=str(path): progress(_p, n, b)) if progress else None
        cols = ngsim.read_official_columns(path, location, rejects, cb)
        cols['file'] = np.full(len(cols['vid']), fcode, np.int32)
        parts.append(cols)
    cols = {}
    for k in list(parts[0]):   # column by column: about 1x the final memory
        cols[k] = np.concatenate([p.pop(k) for p in parts]) if len(parts) > 1 else parts[0][k]
    off = cols.pop('offset_ms')
    first = pl.Series(off).arg_unique().to_numpy()   # first row of each period, in file order
    offsets = off[first]
    srt = np.argsort(offsets)
    code = srt[np.searchsorted(offsets[srt], off)].astype(np.int32)
    del off
    names = [ngsim.period_name(location, int(o), Path(paths[int(cols['file'][r])]))
             for o, r in zip(offsets.tolist(), first.tolist())]
    if len(set(names)) != len(names):   # two offsets mapped to one file name
        names = [f'{n}@{o}' for n, o in zip(names, offsets.tolist())]
    cols['period'] = code
    assumed = cols.pop('size_assumed')
    tcols = {k: cols.pop(k) for k in ngsim.TRACK_DTYPES}
    tracks = Tracks(location, names, [str(p) for p in paths], tcols, assumed)
    del cols, parts
    tracks, order = ngsim.dedupe_ordered(tracks, rejects, ', '.join(str(p) for p in paths))
    return tracks, [int(o) for o in offsets.tolist()], order


def _wanted_mask(tracks: Tracks, order: np.ndarray, specs: list[PairSpec]) -> np.ndarray:
    """Rows the pairs need: the role vehicles and every vehicle within 100 m (+1 m margin) of
    the ego at a frame of the window, each over the hull of the windows it is needed for, plus
    a smoothing margin of SG_WINDOW frames on each side. Joins on the columnar table."""
    import polars as pl
    c = tracks.cols
    mask = np.zeros(len(tracks), bool)
    if not specs:
        return mask
    code = {name: i for i, name in enumerate(tracks.periods)}
    sp = pl.DataFrame({
        'spec': np.arange(len(specs)), 'period': [code[s.period] for s in specs],
        'ego': [s.ego_id for s in specs], 'object': [s.object_id for s in specs],
        'lt': [s.lead_target_id for s in specs], 'lo_': [s.lead_origin_id for s in specs],
        'start': [s.start_frame for s in specs], 'end': [s.end_frame for s in specs]},
        schema_overrides={'period': pl.Int32})
    rows = pl.DataFrame({'row': np.arange(len(tracks)), 'period': c['period'], 'vid': c['vid'],
                         'frame': c['frame'], 'x': scan_x(c['x_m'])})
    roles = pl.concat([sp.select('spec', 'period', 'start', 'end', pl.col(r).alias('vid'))
                       for r in ('ego', 'object', 'lt', 'lo_')]).filter(pl.col('vid') > 0)
    wanted = [roles.select('period', 'vid', 'start', 'end')]
    step = 512   # specs per join: bounds the joined rows (window frames x vehicles)
    for a in range(0, len(specs), step):
        part = sp.slice(a, step)
        ego = part.join(rows, left_on=['period', 'ego'], right_on=['period', 'vid']) \
            .filter(pl.col('frame').is_between(pl.col('start'), pl.col('end'))) \
            .select('spec', 'period', 'start', 'end', 'frame', pl.col('x').alias('ex'))
        near = ego.join(rows, on=['period', 'frame']) \
            .filter((pl.col('x') - pl.col('ex')).abs() <= OTHERS_RANGE_M + 1.0) \
            .select('spec', 'period', 'start', 'end', 'vid').unique()
        near = near.join(roles.select('spec', 'vid'), on=['spec', 'vid'], how='anti')
        wanted.append(near.select('period', 'vid', 'start', 'end'))
    hull = pl.concat(wanted).group_by('period', 'vid').agg(
        (pl.col('start').min() - SG_WINDOW).alias('lo'), (pl.col('end').max() + SG_WINDOW)
        .alias('hi'))
    hit = rows.select('row', 'period', 'vid', 'frame').join(hull, on=['period', 'vid']) \
        .filter(pl.col('frame').is_between(pl.col('lo'), pl.col('hi'))).get_column('row')
    mask[hit.to_numpy()] = True
    return mask


@dataclass
class OfficialScan:
    """The official files read: the pairs and the rows they need (all periods)."""

    paths: list[Path]
    location: str
    specs: list[PairSpec]
    ends: dict[int, dict[int, float]]
    periods: list[str]
    offsets: list[int]
    tracks: Tracks                                    # the rows the pairs need, file order
    period_rows: dict[int, int]                       # rows of `location` per period code
    n_rows: int
    per_period: dict[int, PeriodCounts] = field(default_factory=dict)


def scan_official_pairs(paths: list[Path], location: str, rejects: Rejects,
                        progress: Callable[[str, int, int], None] | None = None
                        ) -> OfficialScan:
    """Read the official files once (columnar, validated), find the pairs from Lane_ID /
    Preceding / Following, and keep only the rows the pairs need."""
    if location not in ngsim.LOCATIONS:
        raise InputDataError(f'unknown location {location!r}; NGSIM locations are '
                             f'{", ".join(ngsim.LOCATIONS)}.')
    if location not in FREEWAYS:
        raise InputDataError(f'location {location!r} is an arterial; lane-change pairs are '
                             f'extracted for the freeways {", ".join(FREEWAYS)} only.')
    paths = [Path(p) for p in paths]
    layout = SITES[location]
    table, offsets, order = _official_table(paths, location, rejects, progress)
    per_period: dict[int, PeriodCounts] = {}
    specs = find_pairs(table, layout, rejects, [str(p) for p in paths], order, per_period)
    counts = np.bincount(table.cols['period'], minlength=len(table.periods))
    ends = observed_lane_ends(table, layout)
    need = _wanted_mask(table, order, specs)
    del order
    n_rows = len(table)
    if not need.all():
        table.keep_only(need)
    return OfficialScan(paths, location, specs, ends, table.periods, offsets, table,
                        {i: int(n) for i, n in enumerate(counts.tolist()) if n}, n_rows,
                        per_period)


def collect_tracks(scan: OfficialScan, periods: set[int] | None = None) -> Tracks:
    """The full rows (SI) of the pairs' vehicles, optionally of some periods only."""
    if periods is None:
        return scan.tracks
    return scan.tracks.select(np.isin(scan.tracks.cols['period'], sorted(periods)))


def read_official(paths: list[Path], location: str, rejects: Rejects,
                  progress: Callable[[str, int, int], None] | None = None
                  ) -> tuple[Tracks, list[PairSpec], dict[int, dict[int, float]], int]:
    """Official NGSIM files -> (full rows of the pairs' vehicles, pair specs, lane ends, rows),
    all periods at once."""
    scan = scan_official_pairs(paths, location, rejects, progress)
    return collect_tracks(scan), scan.specs, scan.ends, scan.n_rows


# ----------------------------------------------------------------------------- driver
UNUSED_ROWS = 'not used: row in no pair (outside the windows, or beyond 100 m of the ego)'
MAX_ROWS_IN_MEMORY = 1_500_000   # periods are collected in batches of at most this many rows


class _Source:
    """The TrackIndex a job is built from: given, or collected on first use (one batch of
    periods of official files) and released after the batch's last pair."""

    def __init__(self, index: TrackIndex | None = None, scan: OfficialScan | None = None,
                 periods: set[int] | None = None, rejects: Rejects | None = None) -> None:
        self._index, self._scan, self._periods, self._rejects = index, scan, periods, rejects

    def get(self) -> TrackIndex:
        if self._index is None:
            assert self._scan is not None and self._rejects is not None
            self._index = TrackIndex(collect_tracks(self._scan, self._periods), self._rejects)
        return self._index

    def finish(self, rejects: Rejects) -> None:
        """Count the rows that went into no pair, then release collected rows."""
        if self._index is not None:
            n = int((~self._index.used).sum())
            if self._scan is not None:   # rows no pair needed (not kept after reading)
                n += sum(self._scan.period_rows[p] for p in self._periods or ()) - \
                    len(self._index.tracks)
            rejects.add(UNUSED_ROWS, n)
        if self._scan is not None:
            self._index = None


@dataclass
class Job:
    """One pair to build: its spec, where its rows come from and the observed lane ends."""

    spec: PairSpec
    source: _Source
    ends: dict[int, float] | None = None

    def build(self, seed: int, rejects: Rejects) -> BuiltPair | None:
        return build_pair(self.spec, self.source.get(), seed, rejects, self.ends)


@dataclass
class PeriodSummary:
    """What the conversion did with one period of one site (the summary's entries)."""

    site: str
    period: str
    source: str                       # ngsim-official / pair-extract
    rows: int = 0
    lane_changes: int | None = None   # None: the pairs were given (pair extract)
    rejected_lane_changes: Counter[str] = field(default_factory=Counter)
    pairs_found: Counter[str] = field(default_factory=Counter)     # kind -> n
    pairs_written: Counter[str] = field(default_factory=Counter)   # kind -> n
    rejected_pairs: Counter[str] = field(default_factory=Counter)  # reason -> n
    scenes: list[int] = field(default_factory=list)                # per written pair

    def as_dict(self) -> dict:
        sc = sorted(self.scenes)
        return {
            'site': self.site, 'period': self.period, 'source': self.source,
            'rows': int(self.rows),
            'lane_changes_found': self.lane_changes,
            'lane_changes_rejected': dict(sorted(self.rejected_lane_changes.items())),
            'pairs_found': dict(sorted(self.pairs_found.items())),
            'pairs_kept': dict(sorted(self.pairs_written.items())),
            'pairs_rejected': dict(sorted(self.rejected_pairs.items())),
            'scenes': {'total': int(sum(sc)), 'per_pair_min': sc[0] if sc else 0,
                       'per_pair_median': float(np.median(sc)) if sc else 0.0,
                       'per_pair_max': sc[-1] if sc else 0,
                       f'pairs_with_fewer_than_{MAX_SCENES}': sum(s < MAX_SCENES for s in sc)},
        }


@dataclass
class ConversionPlan:
    """Every pair of the inputs, not yet built. `build_all` builds them one at a time, in
    batches of periods, so memory grows neither with the number of pairs nor with the file."""

    jobs: list[Job]
    rejects: Rejects
    rows_read: int
    inputs: list[str]
    periods: dict[tuple[str, str, str], PeriodSummary] = field(default_factory=dict)

    def build_all(self, seed: int, jobs: list[Job] | None = None
                  ) -> Iterator[tuple[Job, BuiltPair | None]]:
        jobs = self.jobs if jobs is None else jobs
        for i, job in enumerate(jobs):
            local = Rejects()
            pd = job.build(seed, local)
            self.rejects.update(local)
            summ = self.periods.get((job.spec.site, job.spec.period, job.spec.source_format))
            if summ is not None:
                if pd is None:
                    for reason, n in local.counts.items():
                        if reason.startswith('rejected pair'):
                            summ.rejected_pairs[reason] += n
                else:
                    summ.pairs_written[job.spec.kind] += 1
                    summ.scenes.append(len(pd.scenes))
            yield job, pd
            if i + 1 == len(jobs) or jobs[i + 1].source is not job.source:
                job.source.finish(self.rejects)

    def summary(self) -> list[dict]:
        """Per site and period: lane changes found / rejected (by reason), pairs found, kept
        and rejected (by reason) per kind, scenes per pair."""
        return [self.periods[k].as_dict() for k in sorted(self.periods)]


@dataclass
class Conversion:
    pairs: list[BuiltPair]
    rejects: Rejects
    rows_read: int
    inputs: list[str]


def _batches(period_rows: dict[int, int], limit: int) -> list[set[int]]:
    out: list[set[int]] = []
    total = limit + 1
    for p in sorted(period_rows):
        if total + period_rows[p] > limit:
            out.append(set())
            total = 0
        out[-1].add(p)
        total += period_rows[p]
    return out


OFFICIAL_PATTERNS = ('*.txt', '*.csv', '*.txt.gz', '*.csv.gz')


def official_files_in(folder: Path) -> list[Path]:
    """The NGSIM trajectory files of a folder (per-period .txt / .csv, the combined CSV)."""
    found = sorted({p for pat in OFFICIAL_PATTERNS for p in Path(folder).glob(pat)
                    if p.is_file() and p.name.lower() not in ('pairs.csv', 'tracks.csv',
                                                              'tracks.csv.gz')})
    if not found:
        raise InputDataError(f'{folder}: a folder with neither pairs.csv (pair extract) nor '
                             'NGSIM trajectory files (trajectories-*.txt, *.csv, .gz); give '
                             'NGSIM trajectory files or a pair-extract folder (pairs.csv + '
                             'tracks.csv.gz).')
    return found


def plan_inputs(inputs: list[Path], location: str, rejects: Rejects | None = None,
                progress: Callable[[str, int, int], None] | None = None,
                max_rows: int = MAX_ROWS_IN_MEMORY) -> ConversionPlan:
    """Read every input (pair-extract folders, official files, folders of official files) and
    list its pairs."""
    rejects = rejects or Rejects()
    jobs: list[Job] = []
    rows = 0
    periods: dict[tuple[str, str, str], PeriodSummary] = {}
    official: list[Path] = []
    for p in [Path(p) for p in inputs if not ngsim_extract.is_extract_folder(Path(p))]:
        if not p.exists():
            raise InputDataError(f'{p}: no such file or folder.')
        official += official_files_in(p) if p.is_dir() else [p]
    for folder in [Path(p) for p in inputs if ngsim_extract.is_extract_folder(Path(p))]:
        ex_pairs, tracks = ngsim_extract.read_extract_folder(folder, rejects)
        rows += len(tracks)
        source = _Source(TrackIndex(tracks, rejects))
        files = [str(folder / 'pairs.csv'), tracks.files[0]]
        specs = specs_from_extract(ex_pairs, tracks, files, rejects)
        jobs += [Job(spec, source) for spec in specs]
        n_rows = np.bincount(tracks.cols['period'], minlength=len(tracks.periods))
        for code, name in enumerate(tracks.periods):
            periods.setdefault((tracks.site, name, 'pair-extract'), PeriodSummary(
                tracks.site, name, 'pair-extract')).rows += int(n_rows[code])
        for spec in specs:
            periods[(spec.site, spec.period, 'pair-extract')].pairs_found[spec.kind] += 1
    if official:
        scan = scan_official_pairs(official, location, rejects, progress)
        rows += scan.n_rows
        for code, name in enumerate(scan.periods):
            s = periods.setdefault((location, name, 'ngsim-official'),
                                   PeriodSummary(location, name, 'ngsim-official'))
            s.rows += scan.period_rows.get(code, 0)
            pc = scan.per_period.get(code, PeriodCounts())
            s.lane_changes = (s.lane_changes or 0) + pc.lane_changes
            s.rejected_lane_changes.update(pc.rejected)
            s.pairs_found.update(pc.pairs)
        code_of = {name: i for i, name in enumerate(scan.periods)}
        by_code: dict[int, list[PairSpec]] = {}
        for spec in scan.specs:
            by_code.setdefault(code_of[spec.period], []).append(spec)
        for batch in _batches(scan.period_rows, max_rows):
            source = _Source(scan=scan, periods=batch, rejects=rejects)
            for code in sorted(batch):
                jobs += [Job(spec, source, scan.ends.get(code)) for spec in by_code.get(code, [])]
    counts = Counter(j.spec.pair_id for j in jobs)
    dup = sorted(i for i, n in counts.items() if n > 1)
    if dup:
        raise InputDataError(f'pair id(s) {", ".join(dup[:5])} come from more than one input; '
                             'convert those inputs into separate output folders.')
    return ConversionPlan(jobs, rejects, rows, [str(p) for p in inputs], periods)


def convert_inputs(inputs: list[Path], location: str, seed: int, rejects: Rejects | None = None,
                   progress: Callable[[str, int, int], None] | None = None) -> Conversion:
    """plan_inputs + every pair built (in memory: for tests and small inputs)."""
    plan = plan_inputs(inputs, location, rejects, progress)
    pairs = [pd for _job, pd in plan.build_all(seed) if pd is not None]
    return Conversion(pairs, plan.rejects, plan.rows_read, plan.inputs)
