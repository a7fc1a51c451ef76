"""NGSIM input -> pair bags: `convert_ngsim` (`comm-planner convert-ngsim`, docs/bags.md) and the
survey of a folder of pair bags (`survey_bags`, `comm-planner bag-info`).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import yaml

from comm_planner.errors import BagError, InputDataError
from comm_planner.io.files import atomic_write_text
from comm_planner.io.sites import LOCATIONS

SUMMARY_NAME = 'summary.yaml'


class ConversionProgress(Protocol):
    """What convert_ngsim reports: rows read, then one call per pair."""

    def read(self, path: str, lines: int, nbytes: int) -> None: ...

    def start_pairs(self, n: int) -> None: ...

    def pair(self, i: int, wrote: bool) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class Conversion:
    """What convert_ngsim wrote: the pair records, the rejects, rows read and the per-site /
    period summary (written to out/summary.yaml)."""

    records: list[Any]
    rejects: dict[str, int]
    rows_read: int
    periods: list[dict[str, Any]]
    summary_path: Path


def convert_ngsim(inputs: Sequence[Path], out: Path, progress: ConversionProgress, *,
                  location: str = 'us-101', seed: int = 0, pairs: str = '',
                  force: bool = False) -> Conversion:
    """Find (or take) the lane-change pairs of NGSIM trajectory files / pair-extract folders and
    write one MCAP pair bag per pair, index.yaml and summary.yaml into `out`. `pairs`: comma-
    separated pair ids to write (default all); `force` replaces existing bags."""
    from comm_planner.io import bagio, extract   # scipy: imported only when used
    if location not in LOCATIONS:
        raise InputDataError(f'unknown location {location!r}; NGSIM locations are '
                             f'{", ".join(LOCATIONS)}.')
    bagio.check_out_dir(out)
    plan = extract.plan_inputs(list(inputs), location, progress=progress.read)
    jobs = plan.jobs
    if pairs:
        wanted = [s.strip() for s in pairs.split(',') if s.strip()]
        have = {j.spec.pair_id for j in jobs}
        unknown = [w for w in wanted if w not in have]
        if unknown:
            raise InputDataError(f'--pairs: {", ".join(unknown)} not among the converted pairs '
                                 f'({len(have)} pairs: {", ".join(sorted(have)[:8])}, ...).')
        jobs = [j for j in jobs if j.spec.pair_id in wanted]
    if not jobs:
        raise InputDataError('no lane-change pair found in the input; see the rejects: '
                             f'{plan.rejects.as_dict()}.')
    existing = [j.spec.pair_id for j in jobs if (out / j.spec.pair_id).exists()]
    if (out / bagio.INDEX_NAME).exists():
        existing.append(bagio.INDEX_NAME)
    if existing and not force:
        raise BagError(f'{out}: {", ".join(existing[:5])}'
                       f'{" ..." if len(existing) > 5 else ""} exist(s) already, not '
                       'overwriting (use --force to replace them).')
    records = []
    progress.start_pairs(len(jobs))
    for i, (_job, pd) in enumerate(plan.build_all(seed, jobs), 1):
        if pd is not None:
            records.append(bagio.write_pair_bag(pd, out, seed, force=force))
        progress.pair(i, pd is not None)
    progress.close()
    if not records:
        raise InputDataError('no pair gave a full 3 s scene; see the rejects: '
                             f'{plan.rejects.as_dict()}.')
    bagio.write_index(out, records, plan.rejects.as_dict(), plan.rows_read,
                      [str(p) for p in inputs], seed)
    periods = [s for s in plan.summary() if not pairs or sum(s['pairs_kept'].values())]
    text = yaml.safe_dump({'format': 'comm_planner/conversion-summary/1', 'seed': seed,
                           'periods': periods}, sort_keys=False)
    summary = atomic_write_text(out / SUMMARY_NAME, text)
    return Conversion(records, plan.rejects.as_dict(), plan.rows_read, periods, summary)


@dataclass(frozen=True)
class BagSurvey:
    """`survey_bags`: (record, scene_state message count) of every intact bag, the problems of
    every damaged one, and the conversion index (index.yaml; {} without one)."""

    bags: list[Path]
    rows: list[tuple[Any, int]]
    damaged: dict[str, list[str]] = field(default_factory=dict)
    index: dict[str, Any] | None = None
    damaged_pairs: dict[str, str] = field(default_factory=dict)   # folder name -> pair id


def survey_bags(path: Path) -> BagSurvey:
    """Check every pair bag under `path` (MCAP records, CRCs, message counts) and read the
    records and message counts of the intact ones."""
    from comm_planner.io import bagio
    bags = bagio.find_pair_bags(path)
    rows = []
    damaged: dict[str, list[str]] = {}
    pair_ids: dict[str, str] = {}
    for bag in bags:
        problems = bagio.check_bag(bag)
        if problems:
            damaged[bag.name] = problems
            pair_ids[bag.name] = damaged_pair_id(bag)
            continue
        rec = bagio.load_record(bag)
        meta = bagio.load_yaml_text((bag / 'metadata.yaml').read_text(encoding='utf-8'))
        info = meta.get('rosbag2_bagfile_information', {})
        topics = {t['topic_metadata']['name']: t['message_count']
                  for t in info.get('topics_with_message_count', [])}
        rows.append((rec, topics.get(bagio.TOPIC, 0)))
    index = Path(path) / bagio.INDEX_NAME
    data = None
    if index.is_file():
        data = yaml.safe_load(index.read_text(encoding='utf-8')) or {}
    return BagSurvey(bags, rows, damaged, data, pair_ids)


def damaged_pair_id(bag: Path) -> str:
    """The pair id a damaged bag was converted as (what `convert-ngsim --pairs` takes): its
    pair.yaml's, when that still reads, else the folder's name (a renamed copy differs)."""
    from comm_planner.io import bagio
    try:
        data = bagio.load_yaml_text((Path(bag) / bagio.RECORD_NAME).read_text(encoding='utf-8'))
        return str(data['pair_id'])
    except (OSError, yaml.YAMLError, KeyError, TypeError, BagError):
        return Path(bag).name
