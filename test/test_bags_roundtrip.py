"""Pair bags: every row in comes out (both readers), type hashes, determinism, atomic writes."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from comm_planner.errors import BagError
from comm_planner.io import bagio, extract, msgtypes
from comm_planner.io.ngsim import Rejects

FIX = Path(__file__).resolve().parent / 'fixtures'
COMBINED = FIX / 'ngsim_official' / 'combined_us101_i80.csv'
EXTRACT = FIX / 'ngsim_extract'
REPO = Path(__file__).resolve().parents[1]
ROLE_ATTR = {'ego': 'ego', 'object': 'object', 'lead_target': 'lead_target',
             'lead_origin': 'lead_origin'}


def _share_dir() -> Path | None:
    try:
        import comm_planner_msgs
    except ImportError:
        return None
    for parent in Path(comm_planner_msgs.__file__).resolve().parents:
        cand = parent / 'share' / 'comm_planner_msgs' / 'msg'
        if cand.is_dir():
            return cand
    return None


MSG_NAMES = sorted(p.stem for p in (REPO / 'msg_defs' / 'msg').glob('*.msg'))


@pytest.mark.parametrize('name', MSG_NAMES)
def test_rosbags_type_hashes_equal_rosidl(name):
    """rosidl writes the RIHS01 hashes into share/comm_planner_msgs/msg/*.json at build time."""
    share = _share_dir()
    # Kills: a type-hash mismatch hidden behind a stale or missing build (this used to skip).
    # scripts/setup.sh builds the messages, so both mean the set-up is out of date: fail with
    # the fix.
    assert share is not None, ('comm_planner_msgs is not built/installed here: run '
                               'bash scripts/build_msgs.sh (or bash scripts/setup.sh)')
    src = (REPO / 'msg_defs' / 'msg' / f'{name}.msg').read_text()
    assert (share / f'{name}.msg').read_text() == src, (
        f'installed {name}.msg ({share}) differs from msg_defs/msg/{name}.msg: the message '
        'build is stale; run bash scripts/build_msgs.sh, then rerun this test')
    desc = json.loads((share / f'{name}.json').read_text())
    want = {h['type_name']: h['hash_string'] for h in desc['type_hashes']}
    assert f'comm_planner_msgs/msg/{name}' in want
    for type_name, rihs in want.items():
        assert msgtypes.type_hash(type_name) == rihs, type_name


def test_msg_dir_is_found_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv('COMM_PLANNER_MSG_DIR', str(tmp_path))
    assert msgtypes.msg_dir() != tmp_path   # no SceneState.msg there: next candidate
    for p in (REPO / 'msg_defs' / 'msg').glob('*.msg'):
        (tmp_path / p.name).write_text(p.read_text())
    assert msgtypes.msg_dir() == tmp_path


def _convert(inputs, out: Path, seed: int = 0) -> list[bagio.PairRecord]:
    conv = extract.convert_inputs(inputs, 'us-101', seed)
    bagio.check_out_dir(out)
    records = []
    for pd in conv.pairs:
        records.append(bagio.write_pair_bag(pd, out, seed))
    bagio.write_index(out, records, conv.rejects.as_dict(), conv.rows_read,
                      [str(i) for i in inputs], seed)
    return conv


def _rows_by_key(tracks, pd):
    """The pair's role-vehicle rows as the reader gave them: (vid, frame) -> raw values (SI)."""
    c = tracks.cols
    pcode = tracks.periods.index(pd.spec.period)
    ids = [v for v in (pd.spec.ego_id, pd.spec.object_id, pd.spec.lead_target_id,
                       pd.spec.lead_origin_id) if v > 0]
    sel = np.flatnonzero((c['period'] == pcode) & np.isin(c['vid'], ids)
                         & (c['frame'] >= pd.frames[0]) & (c['frame'] <= pd.frames[-1]))
    # the window's frames are the ego's frames: rows of other roles at other frames have no
    # message (the ego defines the instants), so only frames in pd.frames count
    sel = sel[np.isin(c['frame'][sel], pd.frames)]
    return {(int(c['vid'][i]), int(c['frame'][i])): (c['x_m'][i], c['y_m'][i], c['v_mps'][i],
                                                      c['a_mps2'][i], int(c['lane'][i]))
            for i in sel}


def _rows_from_messages(msgs):
    out = {}
    for _t, m in msgs:
        for attr in ROLE_ATTR.values():
            v = getattr(m, attr)
            if v.valid:
                out[(int(v.id), int(m.frame))] = (v.x_raw_m, v.y_raw_m, v.v_raw_mps,
                                                  v.a_raw_mps2, int(v.lane))
    return out


@pytest.mark.parametrize('source', ['official', 'extract'])
def test_every_row_comes_out_with_both_readers(tmp_path, source):
    inputs = [COMBINED] if source == 'official' else [EXTRACT]
    conv = _convert(inputs, tmp_path)
    if source == 'official':
        tracks, _specs, _ends, _ = extract.read_official(inputs, 'us-101', Rejects())
    else:
        from comm_planner.io import ngsim_extract
        _pairs, tracks = ngsim_extract.read_extract_folder(EXTRACT, Rejects())
    assert conv.pairs
    for pd in conv.pairs:
        bag = tmp_path / pd.spec.pair_id
        want = _rows_by_key(tracks, pd)
        a = bagio.read_messages(bag)
        b = bagio.read_messages_mcap(bag)
        assert len(a) == len(b) == len(pd.frames) == bagio.load_record(bag).counts['messages']
        assert [t for t, _ in a] == [t for t, _ in b] == pd.t_ns.tolist()
        assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in a] == \
            pd.t_ns.tolist()
        for msgs in (a, b):
            got = _rows_from_messages(msgs)
            assert set(got) == set(want)
            for key, vals in want.items():
                assert got[key] == pytest.approx(vals, abs=0, rel=0), key
        # SI: NGSIM feet values were converted (positions within the 640 m section, speeds
        # below ~40 m/s, Local_X within the ~20 m wide road)
        ego_x = np.array([m.ego.x_m for _, m in a])
        assert np.all((ego_x > 0) & (ego_x < 700))
        assert all(0 < m.ego.y_m < 25 and 0 <= m.ego.vx_mps < 40 for _, m in a)
        assert all(m.ego.length_m == 4.8 and m.ego.width_m == 1.9 for _, m in a)
        assert all(m.kind == pd.spec.kind and m.pair_id == pd.spec.pair_id for _, m in a)
        assert all(math.isnan(m.lead_target.x_m) != m.lead_target.valid for _, m in a)


def test_conversion_is_byte_identical(tmp_path):
    _convert([COMBINED, EXTRACT], tmp_path / 'a')
    _convert([COMBINED, EXTRACT], tmp_path / 'b')
    files_a = sorted(p.relative_to(tmp_path / 'a') for p in (tmp_path / 'a').rglob('*')
                     if p.is_file())
    files_b = sorted(p.relative_to(tmp_path / 'b') for p in (tmp_path / 'b').rglob('*')
                     if p.is_file())
    assert files_a == files_b and len(files_a) == 6 * 3 + 1
    for rel in files_a:
        assert (tmp_path / 'a' / rel).read_bytes() == (tmp_path / 'b' / rel).read_bytes(), rel


def test_seed_changes_only_the_split(tmp_path):
    _convert([EXTRACT], tmp_path / 'a', seed=0)
    _convert([EXTRACT], tmp_path / 'b', seed=5)
    ra, rb = (bagio.load_record(tmp_path / d / 'S001') for d in 'ab')
    assert [s['start_frame'] for s in ra.scenes] == [s['start_frame'] for s in rb.scenes]
    assert [s['split'] for s in ra.scenes] != [s['split'] for s in rb.scenes]
    assert (tmp_path / 'a/S001/S001.mcap').read_bytes() == \
        (tmp_path / 'b/S001/S001.mcap').read_bytes()


def test_existing_output_is_not_overwritten_without_force(tmp_path):
    conv = extract.convert_inputs([EXTRACT], 'us-101', 0)
    pd = conv.pairs[0]
    bagio.write_pair_bag(pd, tmp_path, 0)
    before = (tmp_path / 'S001' / 'pair.yaml').read_bytes()
    with pytest.raises(BagError, match='exists already, not overwriting'):
        bagio.write_pair_bag(pd, tmp_path, 0)
    bagio.write_pair_bag(pd, tmp_path, 1, force=True)
    assert (tmp_path / 'S001' / 'pair.yaml').read_bytes() != before
    assert sorted(p.name for p in tmp_path.iterdir()) == ['S001']


def test_a_failed_write_leaves_nothing_that_looks_complete(tmp_path, monkeypatch):
    conv = extract.convert_inputs([EXTRACT], 'us-101', 0)
    pd = conv.pairs[0]
    calls = {'n': 0}

    def failing(msgs):
        for i, item in enumerate(msgs):
            if i == 40:
                calls['n'] += 1
                raise OSError(28, 'No space left on device')
            yield item
    original = bagio.pair_messages
    monkeypatch.setattr(bagio, 'pair_messages', lambda p: failing(original(p)))
    with pytest.raises(BagError, match='writing failed'):
        bagio.write_pair_bag(pd, tmp_path, 0)
    assert calls['n'] == 1
    assert list(tmp_path.iterdir()) == []


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    with pytest.raises(BagError, match='cannot create the output folder'):
        bagio.check_out_dir(blocker / 'bags')
    with pytest.raises(BagError, match='not a folder'):
        bagio.check_out_dir(blocker)


def test_metadata_and_record(tmp_path):
    _convert([EXTRACT], tmp_path)
    rec = bagio.load_record(tmp_path / 'S002')
    assert rec.kind == 'discretionary' and rec.source['period'] == '0750am-0805am'
    assert rec.source['ego_id'] == 115 and rec.source['lead_origin_id'] == 116
    assert rec.type_hash == msgtypes.type_hash()
    assert rec.counts['train'] == 35 and rec.counts['test'] == 15
    assert rec.window['pre_s'] == 10.0 and rec.window['post_s'] == 5.0
    assert rec.assumptions['assumed_length_m'] == 4.8
    import yaml
    meta = yaml.safe_load((tmp_path / 'S002' / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['storage_identifier'] == 'mcap' and info['version'] == 9
    topic = info['topics_with_message_count'][0]
    assert topic['topic_metadata']['name'] == '/scene_state'
    assert topic['topic_metadata']['type_description_hash'] == msgtypes.type_hash()
    assert topic['message_count'] == 151


def test_shipped_sample_bags_are_complete():
    bags = bagio.find_pair_bags(REPO / 'bags')
    assert 4 <= len(bags) <= 6
    total = sum(f.stat().st_size for b in bags for f in b.iterdir())
    assert total < 3_000_000
    for bag in bags:
        rec = bagio.load_record(bag)
        assert rec.source['format'] == 'pair-extract' and rec.pair_id.startswith('S')
        assert len(bagio.read_messages(bag)) == rec.counts['messages']


@pytest.mark.shared_data
def test_shipped_sample_bags_rebuild_byte_identical(shared_dir, tmp_path):
    if not (shared_dir / 'ngsim' / 'pairs.csv').is_file():
        pytest.skip('shared/ngsim is not here')
    conv = extract.convert_inputs([shared_dir / 'ngsim'], 'us-101', 0)
    shipped = {b.name for b in bagio.find_pair_bags(REPO / 'bags')}
    for pd in conv.pairs:
        if pd.spec.pair_id in shipped:
            bagio.write_pair_bag(pd, tmp_path, 0)
    for name in shipped:
        for f in (REPO / 'bags' / name).iterdir():
            assert f.read_bytes() == (tmp_path / name / f.name).read_bytes(), f


@pytest.mark.shared_data
def test_all_shared_pairs_round_trip(shared_dir, tmp_path):
    folders = sorted(p for p in shared_dir.glob('ngsim*') if (p / 'pairs.csv').is_file())
    conv = _convert(folders, tmp_path)
    from comm_planner.io import ngsim_extract
    n_pairs = 0
    for folder in folders:
        _p, tracks = ngsim_extract.read_extract_folder(folder, Rejects())
        for pd in conv.pairs:
            if Path(pd.spec.source_files[0]).parent != folder:
                continue
            bag = tmp_path / pd.spec.pair_id
            want = _rows_by_key(tracks, pd)
            for reader in (bagio.read_messages, bagio.read_messages_mcap):
                msgs = reader(bag)
                assert len(msgs) == len(pd.frames)
                got = _rows_from_messages(msgs)
                assert got == want
                assert sum(len(m.others) for _, m in msgs) == len(pd.others_vid)
            n_pairs += 1
    assert n_pairs == len(conv.pairs) == 44


def test_period_batches_give_the_same_bags(tmp_path):
    """Pass 2 in batches of periods (bounded memory) writes the same bytes as one batch."""
    outs = {}
    for name, limit in (('one', 10**9), ('many', 1)):
        plan = extract.plan_inputs([COMBINED], 'us-101', max_rows=limit)
        sources = {id(j.source) for j in plan.jobs}
        assert len(sources) == (1 if name == 'one' else 3)
        out = tmp_path / name
        out.mkdir()
        for _job, pd in plan.build_all(0):
            bagio.write_pair_bag(pd, out, 0)
        outs[name] = out
    files = sorted(p.relative_to(outs['one']) for p in outs['one'].rglob('*') if p.is_file())
    assert len(files) == 12
    for rel in files:
        assert (outs['one'] / rel).read_bytes() == (outs['many'] / rel).read_bytes()
