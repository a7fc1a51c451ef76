"""Pair bags: one rosbag2 MCAP folder per pair plus its `pair.yaml` record (CDR/rosbags code).

Layout of a pair folder ``<out>/<pair_id>/``: ``metadata.yaml``, ``<pair_id>_0.mcap`` (topic
``/scene_state``, comm_planner_msgs/msg/SceneState, one message per log frame at its stamp) and
``pair.yaml`` (PairRecord). ``<out>/index.yaml`` lists the pairs and the conversion counts.

Writes are deterministic (no wall-clock anywhere; rosbags' MCAP writer stores only the message
stamps) and reproducible across CPUs: every *derived* float written (the smoothed state
``QUANTISED_FIELDS`` and the road geometry, in the messages and in `pair.yaml`) is first
quantised to ``QUANTUM`` (1e-6 in its SI unit: 1 um, 1 um/s, 1 um/s^2), 300x finer than NGSIM's
own 0.001 ft. The smoothing and the lane geometry use numpy / scipy kernels whose SIMD paths round
the last bits of a double differently on different CPUs; quantisation maps those ulp-level
differences onto the same grid value (docs/bags.md gives the residual chance that a value lies
within an ulp of a grid boundary). The raw columns (``*_raw_*``, sizes) are the file's decimal
text parsed with correct rounding and multiplied once by the exact 0.3048: IEEE-754 makes those
the same on every CPU, and they stay bit-exact copies of the log.

Writes are also atomic: a pair is written under ``<out>/.partial-<pair_id>/`` and renamed into
place when complete, so a crashed run never leaves a folder that looks like a finished bag.
"""
from __future__ import annotations

import math
import os
import shutil
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from comm_planner.errors import BagError
from comm_planner.interrupts import deferred_signals
from comm_planner.io.files import atomic_write_text, missing_text
from comm_planner.io.pair_building import ROLES, DT_S, MAX_SCENES, BuiltPair, Series
from comm_planner.io.msgtypes import SCENE_STATE, VEHICLE_STATE, get_comm_typestore, type_hash
from comm_planner.io.sites import DEFAULT_LENGTH_M, DEFAULT_WIDTH_M

TOPIC = '/scene_state'
RECORD_FORMAT = 'comm_planner.pair/1'
INDEX_FORMAT = 'comm_planner.bag_index/1'
RECORD_NAME = 'pair.yaml'
INDEX_NAME = 'index.yaml'
FRAME_ID = 'road'
# libyaml when present (same bytes as the pure-Python dumper, ~10x faster)
_Dumper = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)
_Loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def dump_yaml(data: Any) -> str:
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=99)


def load_yaml_text(text: str) -> Any:
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a safe loader


@dataclass
class PairRecord:
    """The sidecar of one pair bag (`pair.yaml`)."""

    pair_id: str
    kind: str
    source: dict[str, Any]
    window: dict[str, Any]
    road: dict[str, Any]
    scenes: list[dict[str, Any]]
    seed: int
    counts: dict[str, Any]
    assumptions: dict[str, Any] = field(default_factory=dict)
    format: str = RECORD_FORMAT
    topic: str = TOPIC
    msgtype: str = SCENE_STATE
    type_hash: str = ''
    # SHA-256 of each MCAP file as written: rosbags stores no chunk CRCs, so this is what lets
    # bag-info detect a changed byte anywhere (empty in bags written before it existed)
    digests: dict[str, str] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str) -> PairRecord:
        if not isinstance(data, dict) or data.get('format') != RECORD_FORMAT:
            raise BagError(f'{where}: not a comm_planner pair record (format '
                           f'{data.get("format") if isinstance(data, dict) else None!r}, '
                           f'expected {RECORD_FORMAT!r}).')
        names = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - names)
        if unknown:
            raise BagError(f'{where}: unknown key(s) {", ".join(unknown)}.')
        try:
            return cls(**data)
        except TypeError as exc:
            raise BagError(f'{where}: {exc}.') from exc

    @property
    def n_scenes(self) -> int:
        return len(self.scenes)


def make_record(pd: BuiltPair, seed: int) -> PairRecord:
    s = pd.spec
    cross = int(np.searchsorted(pd.frames, s.cross_frame))
    pre_s = round(float(s.cross_frame - pd.frames[0]) * DT_S, 3)
    post_s = round(float(pd.frames[-1] - s.cross_frame) * DT_S, 3)
    assumed = sorted(int(r.vid) for r in pd.roles.values() if r.size_assumed and r.vid > 0)
    return PairRecord(
        pair_id=s.pair_id, kind=s.kind,
        source={'format': s.source_format, 'files': [os.path.basename(f) for f in s.source_files],
                'site': s.site, 'layout': s.layout, 'period': s.period,
                'ego_id': s.ego_id, 'object_id': s.object_id,
                'lead_target_id': s.lead_target_id, 'lead_origin_id': s.lead_origin_id,
                'origin_lane': s.origin_lane, 'target_lane': s.target_lane,
                'direction': s.direction, 'cross_frame': s.cross_frame,
                'frames': [int(pd.frames[0]), int(pd.frames[-1])],
                'ambiguous': bool(s.ambiguous), 'notes': s.notes},
        window={'start_frame': int(pd.frames[0]), 'end_frame': int(pd.frames[-1]),
                'cross_frame': s.cross_frame, 'cross_index': cross, 'pre_s': pre_s,
                'post_s': post_s, 'n_frames': int(len(pd.frames)),
                'start_stamp_ns': int(pd.t_ns[0]), 'end_stamp_ns': int(pd.t_ns[-1])},
        road={**{k: float(quantise(v)) for k, v in pd.road.items()},
              'lane_end_source': pd.lane_end_source},
        scenes=[{'index': c.index, 'start_frame': c.start_frame,
                 'start_stamp_ns': c.start_stamp_ns, 'split': c.split} for c in pd.scenes],
        seed=int(seed),
        counts={'messages': int(len(pd.frames)), 'scenes': len(pd.scenes),
                'scenes_wanted': MAX_SCENES, 'usable_starts': int(pd.n_valid_starts),
                'train': sum(c.split == 'train' for c in pd.scenes),
                'test': sum(c.split == 'test' for c in pd.scenes),
                'rows': {r: int(pd.roles[r].valid.sum()) for r in ROLES},
                'others': int(len(pd.others_vid))},
        assumptions={'size_assumed_vehicle_ids': assumed,
                     'assumed_length_m': DEFAULT_LENGTH_M, 'assumed_width_m': DEFAULT_WIDTH_M}
        if assumed else {},
        type_hash=type_hash(SCENE_STATE))


# ----------------------------------------------------------------------------- writing
QUANTUM = 1e-6   # [SI unit of the field] resolution of the derived floats written to a bag
QUANTISED_FIELDS = ('x_m', 'y_m', 'vx_mps', 'vy_mps', 'ax_mps2', 'ay_mps2')   # smoothed state
_QUANTUM_INV = 1e6   # 1 / QUANTUM, exact


def quantise(x: np.ndarray | float) -> np.ndarray:
    """`x` on the grid of QUANTUM: rint(x * 1e6) / 1e6, elementwise (NaN and inf pass through).

    Only IEEE-754 multiplication, rounding to integer and division are used: each is correctly
    rounded, so the result is the same on every CPU for the same input, and inputs that differ by
    a few ulps (CPU-dependent kernels upstream) land on the same grid value."""
    a = np.asarray(x, dtype=np.float64)
    with np.errstate(over='ignore'):   # |x| > 1.8e302 becomes inf: no such value is finite data
        return np.rint(a * _QUANTUM_INV) / _QUANTUM_INV


def _quantised(s: Series) -> Series:
    return Series(vid=s.vid, valid=s.valid, lane=s.lane, rows=s.rows, size_assumed=s.size_assumed,
                  values={k: quantise(v) if k in QUANTISED_FIELDS else v
                          for k, v in s.values.items()})


def _vehicle(cls: type, vid: int, s: Series | None, k: int) -> Any:
    if s is None or not s.valid[k]:
        nan = math.nan
        return cls(id=int(vid), valid=False, x_m=nan, y_m=nan, vx_mps=nan, vy_mps=nan,
                   ax_mps2=nan, ay_mps2=nan, x_raw_m=nan, y_raw_m=nan, v_raw_mps=nan,
                   a_raw_mps2=nan, lane=0, length_m=nan, width_m=nan)
    v = s.values
    return cls(id=int(vid), valid=True, x_m=float(v['x_m'][k]), y_m=float(v['y_m'][k]),
               vx_mps=float(v['vx_mps'][k]), vy_mps=float(v['vy_mps'][k]),
               ax_mps2=float(v['ax_mps2'][k]), ay_mps2=float(v['ay_mps2'][k]),
               x_raw_m=float(v['x_raw_m'][k]), y_raw_m=float(v['y_raw_m'][k]),
               v_raw_mps=float(v['v_raw_mps'][k]), a_raw_mps2=float(v['a_raw_mps2'][k]),
               lane=int(s.lane[k]), length_m=float(v['length_m'][k]),
               width_m=float(v['width_m'][k]))


def pair_messages(pd: BuiltPair) -> Iterator[tuple[int, Any]]:
    """(stamp ns, SceneState) for every frame of the pair's window, in time order."""
    store = get_comm_typestore()
    S = store.types[SCENE_STATE]
    V = store.types[VEHICLE_STATE]
    Header = store.types['std_msgs/msg/Header']
    Time = store.types['builtin_interfaces/msg/Time']
    spec = pd.spec
    ids = {'ego': spec.ego_id, 'object': spec.object_id, 'lead_target': spec.lead_target_id,
           'lead_origin': spec.lead_origin_id}
    bounds = np.searchsorted(pd.others_k, np.arange(len(pd.frames) + 1))
    roles = {r: _quantised(s) for r, s in pd.roles.items()}
    others = _quantised(pd.others)
    road = {key: float(quantise(v)) for key, v in pd.road.items()}
    for k, frame in enumerate(pd.frames):
        t = int(pd.t_ns[k])
        others_k = [_vehicle(V, int(pd.others_vid[j]), others, j)
                    for j in range(bounds[k], bounds[k + 1])]
        msg = S(header=Header(stamp=Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000),
                              frame_id=FRAME_ID),
                pair_id=spec.pair_id, frame=int(frame), kind=spec.kind,
                ego=_vehicle(V, ids['ego'], roles['ego'], k),
                object=_vehicle(V, ids['object'], roles['object'], k),
                lead_target=_vehicle(V, ids['lead_target'], roles['lead_target'], k),
                lead_origin=_vehicle(V, ids['lead_origin'], roles['lead_origin'], k),
                others=others_k, origin_lane=spec.origin_lane, target_lane=spec.target_lane,
                **{key: road[key] for key in (
                    'origin_center_y_m', 'target_center_y_m', 'lane_width_m',
                    'origin_lane_end_x_m', 'target_lane_end_x_m')})
        yield t, msg


def check_out_dir(out_dir: Path) -> None:
    """Create `out_dir` if needed and check that it is writable (clear BagError otherwise)."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise BagError(f'{out_dir}: exists and is not a folder; choose another --out.')
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BagError(f'{out_dir}: cannot create the output folder ({exc.strerror}); choose '
                       'another --out.') from exc
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise BagError(f'{out_dir}: output folder is not writable; choose another --out.')


def write_pair_bag(pd: BuiltPair, out_dir: Path, seed: int, force: bool = False) -> PairRecord:
    """Write `<out_dir>/<pair_id>/` atomically; refuse to replace an existing one unless force.

    Returns the PairRecord written to its pair.yaml."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    out_dir = Path(out_dir)
    final = out_dir / pd.spec.pair_id
    if final.exists() and not force:
        raise BagError(f'{final} exists already, not overwriting (use --force to replace it).')
    stage = out_dir / f'.partial-{pd.spec.pair_id}'
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir()
    bag_path = stage / pd.spec.pair_id
    try:
        store = get_comm_typestore()
        writer = Writer(bag_path, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        conn = writer.add_connection(TOPIC, SCENE_STATE, typestore=store)
        for t, msg in pair_messages(pd):
            writer.write(conn, t, store.serialize_cdr(msg, SCENE_STATE))
        writer.close()
        record = make_record(pd, seed)
        record.digests = {f.name: file_sha256(f) for f in sorted(bag_path.glob('*.mcap'))}
        text = dump_yaml(asdict(record))
        (bag_path / RECORD_NAME).write_text(text, encoding='utf-8')
        with deferred_signals():   # a stop between the two renames would lose the old bag
            if final.exists():
                old = out_dir / f'.replaced-{pd.spec.pair_id}'
                if old.exists():
                    shutil.rmtree(old)
                final.rename(old)
                bag_path.rename(final)
                shutil.rmtree(old)
            else:
                bag_path.rename(final)
    except OSError as exc:
        raise BagError(f'{final}: writing failed ({exc.strerror or exc}); nothing was left in '
                       'place.') from exc
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)
    return record


def write_index(out_dir: Path, records: list[PairRecord], rejects: dict[str, int],
                rows_read: int, inputs: list[str], seed: int) -> Path:
    """`<out_dir>/index.yaml`: the pairs of this folder and the conversion counts (atomic)."""
    out_dir = Path(out_dir)
    data = {
        'format': INDEX_FORMAT, 'seed': int(seed),
        'inputs': [os.path.basename(os.path.normpath(p)) for p in inputs],
        'rows_read': int(rows_read),
        'pairs': [{'pair_id': r.pair_id, 'kind': r.kind, 'scenes': r.n_scenes,
                   'messages': r.counts['messages'], 'period': r.source['period'],
                   'ego_id': r.source['ego_id'], 'object_id': r.source['object_id']}
                  for r in sorted(records, key=lambda r: r.pair_id)],
        'rejects': dict(rejects),
    }
    return atomic_write_text(out_dir / INDEX_NAME, dump_yaml(data))


# ----------------------------------------------------------------------------- reading
def is_pair_bag(path: Path) -> bool:
    return (Path(path) / 'metadata.yaml').is_file()


def find_pair_bags(path: Path) -> list[Path]:
    """A pair folder itself, or the pair folders inside a folder of bags (sorted)."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: {missing_text(path)}.')
    if not path.is_dir():
        raise BagError(f'{path}: is a file, not a folder; give the pair bag folder that holds '
                       f'it ({path.parent}) or a folder of pair bags.')
    if is_pair_bag(path):
        return [path]
    _refuse_incomplete(path)
    subdirs = sorted(p for p in path.iterdir() if p.is_dir() and not p.name.startswith('.'))
    for p in subdirs:   # a pair folder without metadata.yaml is named, never skipped
        _refuse_incomplete(p)
    bags = [p for p in subdirs if is_pair_bag(p)]
    if not bags:
        raise BagError(f'{path}: no pair bags here (a pair bag is a folder with metadata.yaml '
                       'and pair.yaml); run comm-planner convert-ngsim first.')
    return bags


def _refuse_incomplete(path: Path) -> None:
    """BagError when `path` holds the parts of a pair bag (pair.yaml, an MCAP) but no
    metadata.yaml."""
    if is_pair_bag(path):
        return
    parts = [f.name for f in (path / RECORD_NAME, *sorted(path.glob('*.mcap'))) if f.is_file()]
    if parts:
        raise BagError(f'{path}: holds {", ".join(parts)} but no metadata.yaml: the pair bag is '
                       f'incomplete; {reconvert_hint(path)}.')


def reconvert_hint(bag_dir: Path, pair_id: str | None = None) -> str:
    """The command that replaces the pair bag `bag_dir` (for the messages that refuse it)."""
    bag_dir = Path(bag_dir)
    pid = pair_id or bag_dir.name
    source = 'SOURCE'
    try:   # the conversion's input, as index.yaml beside the bags records it
        index = load_yaml_text((bag_dir.parent / INDEX_NAME).read_text(encoding='utf-8'))
        source = ' '.join(index['inputs']) or source
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        pass
    return (f'replace it with comm-planner convert-ngsim {source} --out {bag_dir.parent} '
            f'--pairs {pid} --force ({source}: the NGSIM input it was converted from; the '
            'shipped sample: scripts/rebuild_sample_bags.sh)')


def load_record(bag_dir: Path) -> PairRecord:
    path = Path(bag_dir) / RECORD_NAME
    if not path.is_file():
        raise BagError(f'{bag_dir}: no {RECORD_NAME}; this is not a comm_planner pair bag (or '
                       f'it was not completely written): {reconvert_hint(bag_dir)}.')
    try:
        data = load_yaml_text(path.read_text(encoding='utf-8'))
    except yaml.YAMLError as exc:
        raise BagError(f'{path}: not valid YAML ({exc}); {reconvert_hint(Path(bag_dir))}.'
                       ) from exc
    return PairRecord.from_dict(data, str(path))


# (resolved path, size, mtime ns) of every MCAP whose SHA-256 matched its pair.yaml in this
# process: a pair bag is hashed once per process, again only when the file changed
_VERIFIED: dict[tuple[str, int, int], str] = {}


def verify_pair_bag(bag_dir: Path) -> PairRecord:
    """The pair record of `bag_dir`, after checking each MCAP against the SHA-256 its pair.yaml
    recorded (BagError, with the command that replaces the bag, when pair.yaml is missing, holds
    no digest, or a file differs). Every reader of a pair bag calls this first: rosbags stores
    no CRCs, so a changed byte would otherwise be read as a valid position."""
    bag_dir = Path(bag_dir)
    record = load_record(bag_dir)
    files = sorted(bag_dir.glob('*.mcap'))
    if not files:
        raise BagError(f'{bag_dir}: no .mcap file; {reconvert_hint(bag_dir, record.pair_id)}.')
    if not record.digests:
        raise BagError(f'{bag_dir / RECORD_NAME}: records no SHA-256 of the MCAP file(s) (written '
                       f'before digests existed), so the bag cannot be checked; '
                       f'{reconvert_hint(bag_dir, record.pair_id)}.')
    for f in files:
        want = record.digests.get(f.name)
        if want is None:
            raise BagError(f'{f}: not named in the digests of {RECORD_NAME}; '
                           f'{reconvert_hint(bag_dir, record.pair_id)}.')
        st = f.stat()
        key = (str(f.resolve()), st.st_size, st.st_mtime_ns)
        if _VERIFIED.get(key) == want:
            continue
        if file_sha256(f) != want:
            raise BagError(f'{f}: content fails the SHA-256 recorded in {RECORD_NAME} (the file '
                           f'was changed, truncated or damaged after it was written); '
                           f'{reconvert_hint(bag_dir, record.pair_id)}.')
        _VERIFIED[key] = want
    missing = sorted(set(record.digests) - {f.name for f in files})
    if missing:
        raise BagError(f'{bag_dir}: {", ".join(missing)} (named in {RECORD_NAME}) missing; '
                       f'{reconvert_hint(bag_dir, record.pair_id)}.')
    return record


def read_messages(bag_dir: Path) -> list[tuple[int, Any]]:
    """(stamp ns, SceneState) of a pair bag, read with rosbags' AnyReader (types from the bag)."""
    from rosbags.highlevel import AnyReader

    bag_dir = Path(bag_dir)
    if not is_pair_bag(bag_dir):
        raise BagError(f'{bag_dir}: no metadata.yaml; not a rosbag2 folder.')
    verify_pair_bag(bag_dir)
    out: list[tuple[int, Any]] = []
    try:
        with AnyReader([bag_dir], default_typestore=get_comm_typestore()) as reader:
            conns = [c for c in reader.connections if c.topic == TOPIC]
            if not conns:
                raise BagError(f'{bag_dir}: no {TOPIC} topic in the bag.')
            if conns[0].msgtype != SCENE_STATE:
                raise BagError(f'{bag_dir}: {TOPIC} has type {conns[0].msgtype}, expected '
                               f'{SCENE_STATE}.')
            for conn, t, raw in reader.messages(connections=conns):
                out.append((t, reader.deserialize(raw, conn.msgtype)))
    except BagError:
        raise
    except Exception as exc:   # noqa: BLE001 - rosbags raises many types on a damaged file
        raise BagError(f'{bag_dir}: cannot read the bag ({type(exc).__name__}: {exc}); it is '
                       'truncated or damaged, convert it again.') from exc
    return out


def read_messages_mcap(bag_dir: Path) -> list[tuple[int, Any]]:
    """(log time ns, decoded SceneState) with the `mcap` library + mcap_ros2's decoder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    files = sorted(Path(bag_dir).glob('*.mcap'))
    if not files:
        raise BagError(f'{bag_dir}: no .mcap file.')
    verify_pair_bag(bag_dir)
    out: list[tuple[int, Any]] = []
    try:
        for f in files:
            with open(f, 'rb') as fh:
                reader = make_reader(fh, decoder_factories=[DecoderFactory()])
                for _schema, _channel, message, decoded in reader.iter_decoded_messages(
                        topics=[TOPIC]):
                    out.append((message.log_time, decoded))
    except Exception as exc:   # noqa: BLE001 - mcap raises many types on a damaged file
        raise BagError(f'{bag_dir}: cannot read {f.name} with mcap ({type(exc).__name__}: '
                       f'{exc}); it is truncated or damaged.') from exc
    return out


MCAP_MAGIC = b'\x89MCAP0\r\n'


def file_sha256(path: Path) -> str:
    import hashlib
    h = hashlib.sha256()
    with open(path, 'rb') as fh:
        for block in iter(lambda: fh.read(1 << 20), b''):
            h.update(block)
    return h.hexdigest()


def check_bag(bag_dir: Path) -> list[str]:
    """What is wrong with a pair bag on disk ([] = intact), reading every byte of its MCAP.

    Checks: metadata.yaml parses and names existing files; the SHA-256 of each MCAP equals the
    one pair.yaml recorded at writing (where recorded); each MCAP starts and ends with the
    magic (a truncated file loses its end); every record parses, with the chunk and data CRCs
    validated where the writer stored them (rosbags stores the chunk CRC); the summary's
    statistics agree with the messages actually read; the /scene_state count equals
    metadata.yaml's and pair.yaml's."""
    from mcap.records import Message, Statistics
    from mcap.stream_reader import StreamReader

    bag_dir = Path(bag_dir)
    problems: list[str] = []
    meta_path = bag_dir / 'metadata.yaml'
    try:
        meta = load_yaml_text(meta_path.read_text(encoding='utf-8'))
        info = meta['rosbag2_bagfile_information']
        files = [bag_dir / f for f in info['relative_file_paths']]
        want = {t['topic_metadata']['name']: int(t['message_count'])
                for t in info['topics_with_message_count']}
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        return [f'metadata.yaml unreadable ({type(exc).__name__}: {exc})']
    digests: dict[str, str] = {}
    try:
        record = load_record(bag_dir)
        expected_msgs: int | None = int(record.counts['messages'])
        digests = dict(record.digests or {})
    except (BagError, KeyError, TypeError, ValueError) as exc:
        problems.append(f'pair.yaml: {exc}')
        expected_msgs = None
    got: dict[int, int] = {}
    topics: dict[int, str] = {}
    for f in files:
        if not f.is_file():
            problems.append(f'{f.name}: missing (named in metadata.yaml)')
            continue
        size = f.stat().st_size
        if f.name in digests and file_sha256(f) != digests[f.name]:
            problems.append(f'{f.name}: content differs from the SHA-256 recorded in pair.yaml '
                            'when it was written (changed or corrupted bytes)')
        with open(f, 'rb') as fh:
            head = fh.read(8)
            fh.seek(max(0, size - 8))
            tail = fh.read(8)
            fh.seek(0)
            if head != MCAP_MAGIC:
                problems.append(f'{f.name}: not an MCAP file (bad leading magic)')
                continue
            if tail != MCAP_MAGIC:
                problems.append(f'{f.name}: truncated ({size} bytes; the MCAP footer and '
                                'closing magic are missing)')
            stats: Statistics | None = None
            try:
                for rec in StreamReader(fh, validate_crcs=True, skip_magic=False).records:
                    if isinstance(rec, Message):
                        got[rec.channel_id] = got.get(rec.channel_id, 0) + 1
                    elif isinstance(rec, Statistics):
                        stats = rec
                    elif type(rec).__name__ == 'Channel':
                        topics[rec.id] = rec.topic   # type: ignore[attr-defined]
            except Exception as exc:  # noqa: BLE001 - mcap raises many types on damage
                problems.append(f'{f.name}: damaged after {sum(got.values())} messages '
                                f'({type(exc).__name__}: {exc})')
                continue
            if stats is None:
                if tail == MCAP_MAGIC:
                    problems.append(f'{f.name}: no summary statistics')
            elif stats.message_count != sum(got.values()):
                problems.append(f'{f.name}: summary says {stats.message_count} messages, '
                                f'{sum(got.values())} read')
    by_topic: dict[str, int] = {}
    for cid, n in got.items():
        by_topic[topics.get(cid, f'channel {cid}')] = by_topic.get(
            topics.get(cid, f'channel {cid}'), 0) + n
    n_scene = by_topic.get(TOPIC, 0)
    if want.get(TOPIC) is not None and want[TOPIC] != n_scene:
        problems.append(f'{TOPIC}: metadata.yaml says {want[TOPIC]} messages, {n_scene} read')
    if expected_msgs is not None and expected_msgs != n_scene:
        problems.append(f'{TOPIC}: pair.yaml says {expected_msgs} messages, {n_scene} read')
    return problems


def select_bags(path: Path, pairs: list[str] | None) -> list[Path]:
    """The pair bags of BAGS (a folder of bags or one bag), optionally only `pairs`."""
    if not Path(path).exists():
        raise BagError(f'{path}: {missing_text(Path(path))}; give a folder of pair bags or one '
                       'pair bag.')
    if Path(path).is_dir() and not any(Path(path).iterdir()):
        raise BagError(f'{path}: the folder is empty; convert NGSIM pairs into it first '
                       '(comm-planner convert-ngsim INPUT --out FOLDER).')
    bags = find_pair_bags(Path(path))
    if pairs:
        want = set(pairs)
        bags = [b for b in bags if b.name in want]
        missing = sorted(want - {b.name for b in bags})
        if missing:
            raise BagError(f'{path}: no pair bag(s) {", ".join(missing)} here.')
    return bags
