"""SUMO as the closed loop's world (closed_loop/sumo_world.py), with the real libsumo.

The worlds agree (every other vehicle on its log: the same ego trajectory as the pure world),
our IDM object against SUMO's IDM, SUMO's collision detection, and bad input.
"""
from __future__ import annotations

import dataclasses
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import yaml
import pytest

from comm_planner.closed_loop.inputs import load_episode_input, load_sim_model
from comm_planner.core.scene import VehicleState
from comm_planner.core.sim import Episode, EpisodeInput, SimConfig
from comm_planner.errors import ConfigError

libsumo = pytest.importorskip('libsumo', reason='libsumo is not installed (bash scripts/setup.sh)')

from comm_planner.closed_loop.sumo_world import (  # noqa: E402
    SumoError, SumoSettings, SumoWorld, episode_network, netconvert_path,
)

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / 'bags' / 'S001'
LOG = SumoSettings(traffic='log', leaders='log')


def _with_others(inp: EpisodeInput) -> EpisodeInput:
    """S001 with three further vehicles on logs of their own: one two lanes beside the object
    (the object's log moved by 2 lane widths), one ahead of the ego in its lane that leaves the
    log at frame 12, one in the target lane far ahead that appears at frame 8."""
    n = len(inp.obj)
    r = inp.road
    side = np.sign(r.target_center_y_m - r.origin_center_y_m)
    o = np.zeros((n, 3, 8))
    ok = np.zeros((n, 3), dtype=bool)
    o[:, 0, :6] = inp.obj
    o[:, 0, 1] += 2 * side * r.lane_width_m
    ok[:, 0] = inp.obj_valid
    t = np.arange(n) * 0.1
    o[:, 1, 0] = inp.ego.x_m + 60.0 + 9.0 * t
    o[:, 1, 1] = r.origin_center_y_m
    o[:, 1, 2] = 9.0
    ok[:12, 1] = True
    o[:, 2, 0] = inp.obj[0, 0] + 120.0 + 12.0 * t
    o[:, 2, 1] = r.target_center_y_m + 0.3
    o[:, 2, 2] = 12.0
    ok[8:, 2] = True
    o[:, :, 6], o[:, :, 7] = 4.5, 1.8
    return dataclasses.replace(inp, others_ids=np.array([901, 902, 903]), others=o,
                               others_valid=ok)


def _run(inp, model, cfg, world):
    ep = Episode(inp, model, cfg, world=world)
    rec = ep.run()
    return ep, rec


# -- the worlds agree -----------------------------------------------------------------------------

@pytest.mark.parametrize('pair, object_model', [('S001', 'log'), ('S001', 'idm'),
                                                 ('S001', 'level1'), ('S008', 'idm')])
def test_worlds_agree_with_every_other_vehicle_on_its_log(pair, object_model, model):
    # 3.5 s: the last steps plan with beliefs observed over a full window; S008 has leaders
    inp = _with_others(load_episode_input(REPO / 'bags' / pair))
    cfg = SimConfig(object_model=object_model, duration_s=3.5,
                    true_thwf=-1.5 if object_model == 'level1' else None, level1_choice='mode')
    ep_p, pure = _run(inp, model, cfg, None)
    ep_s, sumo = _run(inp, model, cfg, SumoWorld(LOG))
    assert pure['stop_reason'] == sumo['stop_reason'] == 'duration'
    assert not sumo['flags'] and sumo['world']['refused'] == {}
    # SUMO put every vehicle exactly where we placed it (lane geometry, y sign, x origin)
    assert sumo['world']['max_placement_residual_m'] <= 1e-6
    a, b = np.array(pure['trace']['ego']), np.array(sumo['trace']['ego'])
    assert a.shape == b.shape == (36, 6)
    assert np.abs(a - b).max() <= 1e-6
    assert pure['trace']['chosen'] == sumo['trace']['chosen']
    np.testing.assert_allclose(sumo['trace']['obj'], pure['trace']['obj'], rtol=0, atol=1e-6)
    # the further vehicles come and go as in the pure world, in the planner's scene too
    for sp, ss in zip(ep_p.steps, ep_s.steps):
        assert sp.others_ids == ss.others_ids
        if sp.others is not None:
            np.testing.assert_allclose(ss.others, sp.others, rtol=0, atol=1e-6)
    assert ep_p.steps[0].others_ids == ('other_901', 'other_902')
    assert ep_p.steps[20].others_ids == ('other_901', 'other_903')
    if pair == 'S008':   # the logged leaders, placed in SUMO, are the pure world's
        assert sum(s.lead_target is not None or s.lead_origin is not None
                   for s in ep_s.steps) == 36
        for sp, ss in zip(ep_p.steps, ep_s.steps):
            for name in ('lead_target', 'lead_origin'):
                a_, b_ = getattr(sp, name), getattr(ss, name)
                assert (a_ is None) == (b_ is None)
                if a_ is not None:
                    np.testing.assert_allclose(b_, a_, rtol=0, atol=1e-6)
    assert ep_p.scene(ep_p.steps[20]).others.shape == (2, model.lattice.n_t, 5)


REAL_PAIRS = ('C001', 'C009', 'C011', 'C016', 'C019', 'C021', 'S016')


@pytest.mark.parametrize('pair', REAL_PAIRS)
def test_worlds_agree_on_converted_real_pairs(pair, model):
    # opt-in: the pairs of ../shared converted to bags (comm-planner convert-ngsim ... --out D),
    # with their logged others; COMM_PLANNER_REAL_BAGS=D
    import os
    root = os.environ.get('COMM_PLANNER_REAL_BAGS')
    if not root or not (Path(root) / pair).is_dir():
        pytest.skip('set COMM_PLANNER_REAL_BAGS to a folder of converted shared pairs')
    inp = load_episode_input(Path(root) / pair)
    cfg = SimConfig(object_model='idm', duration_s=4.0)
    a = Episode(inp, model, cfg).run()
    b = Episode(inp, model, cfg, world=SumoWorld(LOG)).run()
    assert a['stop_reason'] == b['stop_reason'] and not b['flags']
    assert b['world']['refused'] == {} and b['world']['max_placement_residual_m'] <= 1e-6
    assert np.abs(np.array(a['trace']['ego']) - np.array(b['trace']['ego'])).max() <= 1e-6


def test_nearest_leaders_come_and_go(inp, model):
    # leaders re-found every step: the planted vehicle ahead in the origin lane is lead_origin
    # until it leaves the log (frame 12), then there is none; the belief window over steps
    # 0..30 has it as a gap (extrapolated, as the belief updater node does)
    ep = Episode(_with_others(inp), model, SimConfig(object_model='idm', duration_s=3.5),
                 world=SumoWorld(SumoSettings(traffic='log', leaders='nearest')))
    lo0 = ep.current.lead_origin
    assert lo0 is not None and lo0[0] == pytest.approx(inp.ego.x_m + 60.0)
    assert 'other_902' not in ep.current.others_ids
    rec = ep.run()
    assert rec['stop_reason'] == 'duration'
    assert ep.steps[11].lead_origin is not None and ep.steps[12].lead_origin is None
    assert ep.steps[30].beliefs_observed


def test_sumo_traffic_inserts_vehicles_that_enter_the_log_later(inp, model):
    # other_903 enters the log at frame 8: inserted there at its logged state, then SUMO's
    # (IDM: it speeds up from 12 m/s towards v0, ahead of its constant-speed log)
    src = _with_others(inp)
    traffic = SumoSettings(leaders='log')   # (nearest: it would be the target-lane leader)
    ep = Episode(src, model, SimConfig(object_model='sumo', duration_s=2.0),
                 world=SumoWorld(traffic))
    rec = ep.run()
    assert rec['world']['inflow'] == {'other_903': 'inserted at t = 0.8 s'} and not rec['flags']
    assert 'other_903' not in ep.steps[7].others_ids
    row = dict(zip(ep.steps[8].others_ids, ep.steps[8].others))['other_903']
    np.testing.assert_allclose(row[:3], src.others[8, 2, :3], atol=1e-6)
    end = dict(zip(ep.steps[20].others_ids, ep.steps[20].others))['other_903']
    assert end[2] > 12.0 and end[0] > src.others[20, 2, 0]
    # its spot taken (a vehicle on the same path from t0, driven by SUMO): skipped
    o = np.concatenate([src.others, src.others[:, 2:3]], axis=1)
    ok = np.concatenate([src.others_valid, np.ones((len(o), 1), bool)], axis=1)
    o[:8, 3, :3] = src.others[8, 2, :3] + np.outer(np.arange(-8, 0) * 0.1, [12.0, 0, 0])
    busy = dataclasses.replace(src, others_ids=np.array([901, 902, 903, 904]), others=o,
                               others_valid=ok)
    rec = Episode(busy, model, SimConfig(object_model='sumo', duration_s=1.0),
                  world=SumoWorld(traffic)).run()
    assert rec['world']['inflow'] == {
        'other_903': 'skipped at t = 0.8 s: its logged spot is taken'}


def test_network_geometry_and_lane_end(inp, model):
    # target lane ending 40 m ahead of the object: two edges, the lane has no successor
    r = inp.road
    end = float(inp.obj[0, 0] + 40.0)
    bad = dataclasses.replace(inp, road=dataclasses.replace(r, target_lane_end_x_m=end))
    w = SumoWorld(LOG)
    ep = Episode(bad, model, SimConfig(object_model='log', duration_s=0.5), world=w)
    net = w.net
    assert net.cuts()[1] == pytest.approx(end) and len(net.cuts()) == 3
    j_t = net.lane_of(r.target_center_y_m)
    assert j_t in net.alive(0) and j_t not in net.alive(1)
    for y in (r.origin_center_y_m, r.target_center_y_m):   # S001: 12.58 / 9.16 m, w 3.5 m
        assert abs(net.centre_y(net.lane_of(y)) - y) < 0.05
    # SUMO: index 0 is the rightmost lane, SUMO y = -our y; the ending lane has no successor
    for seg in (0, 1):
        for i, j in enumerate(net.alive(seg)):
            ys = {round(p[1], 9) for p in libsumo.lane.getShape(f'e{seg}_{i}')}
            assert ys == {round(-net.centre_y(j), 9)}
    ends = [len(libsumo.lane.getLinks(f'e0_{i}')) == 0 for i in range(len(net.alive(0)))]
    assert ends == [j == j_t for j in net.alive(0)]
    rec = ep.run()
    assert rec['stop_reason'] == 'duration' and rec['world']['max_placement_residual_m'] <= 1e-6


# -- IDM: ours against SUMO's -------------------------------------------------------------------

def _idm_input(inp: EpisodeInput) -> EpisodeInput:
    """The object 40 m behind a leader in the target lane that brakes from 15 to 6 m/s and
    speeds up again; the ego far behind in the origin lane (never a leader of the object)."""
    r = inp.road
    n = 151
    t = np.arange(n) * 0.1
    v = np.where(t < 3, 15.0, np.where(t < 7, 15.0 - 2.25 * (t - 3), np.minimum(
        6.0 + 1.0 * (t - 7), 15.0)))
    x = 140.0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)])
    lead = np.stack([x, np.full(n, r.target_center_y_m), v, np.full(n, 4.5)], axis=1)
    obj = np.zeros((n, 6))
    obj[0] = (100.0, r.target_center_y_m, 15.0, 0, 0, 0)
    return dataclasses.replace(
        inp, ego=VehicleState(-100.0, r.origin_center_y_m, 15.0), obj=obj,
        obj_valid=np.r_[True, np.zeros(n - 1, bool)], lead_target=lead,
        lead_target_valid=np.ones(n, bool), lead_origin=None, lead_origin_valid=None,
        others=None, others_ids=None, others_valid=None)


def test_idm_object_matches_sumos_idm(inp, model):
    src = _idm_input(inp)
    keep = 0
    eps = {}
    for name, obj_model, world in (('ours', 'idm', None),
                                   ('sumo', 'sumo', SumoWorld(LOG))):
        ep = Episode(src, model, SimConfig(object_model=obj_model, duration_s=15.0), world=world)
        if world is not None:   # car-following only: SUMO's driver must not change lanes
            libsumo.vehicle.setLaneChangeMode('object', 0)
        chosen = _keep_lane(ep, model, keep)   # the same fixed ego motion in both worlds
        while not ep.done:
            ep.advance(chosen)
        ep.close()
        eps[name] = ep
    assert eps['ours'].stop_reason == eps['sumo'].stop_reason == 'duration'
    v_ours = np.array([s.obj[2] for s in eps['ours'].steps])
    v_sumo = np.array([s.obj[2] for s in eps['sumo'].steps])
    assert len(v_ours) == 151 and v_ours.min() < 9.0   # the object did brake for the leader
    assert np.abs(v_ours - v_sumo).max() <= 1e-6   # measured 2.6e-9 m/s (docs)
    x_diff = np.abs(np.array([s.obj[0] for s in eps['ours'].steps])
                    - np.array([s.obj[0] for s in eps['sumo'].steps])).max()
    assert x_diff <= 1e-6


def _keep_lane(ep: Episode, model, speed_index: int) -> int:
    """Index of the ego candidate that moves least sideways, then changes speed least."""
    from comm_planner.core.lattice import sample_ego
    c = sample_ego(ep.scene(), model.lattice)
    y, v = np.asarray(c.y_m), np.asarray(c.vx_mps)
    return min(range(y.shape[0]), key=lambda i: (round(abs(y[i, -1] - y[i, 0]), 1),
                                                 abs(v[i, -1] - v[i, 0])))


# -- collisions ---------------------------------------------------------------------------------

def test_sumo_reports_a_planted_collision(inp, model):
    # a stopped vehicle 15 m ahead of the ego in its lane, and two others placed overlapping
    # each other in a far lane: SUMO reports both; the ego's stops the episode, as ours does
    r = inp.road
    n = 40
    o = np.zeros((n, 3, 8))
    o[:, 0, :3] = (inp.ego.x_m + 15.0, inp.ego.y_m, 0.0)
    x2 = inp.ego.x_m + 200.0 + 10.0 * np.arange(n) * 0.1
    far = r.origin_center_y_m + 2 * (r.origin_center_y_m - r.target_center_y_m)
    o[:, 1, :3] = np.stack([x2, np.full(n, far), np.full(n, 10.0)], axis=1)
    o[:, 2, :3] = np.stack([x2 - 2.0, np.full(n, far), np.full(n, 10.0)], axis=1)
    o[:, :, 6], o[:, :, 7] = 4.5, 1.8
    src = dataclasses.replace(inp, others_ids=np.array([7, 8, 9]), others=o,
                              others_valid=np.ones((n, 3), bool))
    ep = Episode(src, model, SimConfig(object_model='log', duration_s=3.0), world=SumoWorld(LOG))
    keep = _keep_lane(ep, model, 0)
    while not ep.done:
        ep.advance(keep)
    rec = ep.record()
    m = rec['metrics']
    assert m['collision'] and m['collision_with'] == ['other_7']
    assert m['world_collision_ego']
    pairs = {(c['collider'], c['victim']) for c in m['world_collisions']}
    assert ('ego', 'other_7') in pairs
    assert ('other_9', 'other_8') in pairs or ('other_8', 'other_9') in pairs
    assert rec['stop_reason'].startswith('collision with other_7')
    # SUMO's SSM device on the ego logged the conflict with the stopped vehicle: at t0 the gap
    # is 15 - 4.5 m at the ego's speed, so TTC <= 10.5 / v0, falling towards 0 at the contact
    ssm = m['ssm_by_vehicle']['other_7']
    assert m['ssm_min_ttc_s'] == ssm['min_ttc_s'] <= 10.5 / inp.ego.vx_mps
    assert ssm['max_drac_mps2'] > 3.0


# -- bad input ----------------------------------------------------------------------------------

def test_sumo_absent_names_the_set_up_step(inp, model, monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, 'libsumo', None)
    with pytest.raises(ConfigError, match=r'libsumo.*bash scripts/setup\.sh'):
        Episode(inp, model, SimConfig(object_model='log', duration_s=0.2), world=SumoWorld())
    from comm_planner.cli import main
    assert main(['simulate', str(BAG), '--object', 'sumo', '--world', 'sumo',
                 '--out', str(tmp_path)]) == 2
    assert 'bash scripts/setup.sh' in capsys.readouterr().err
    monkeypatch.undo()
    monkeypatch.setattr(sys, 'executable', str(tmp_path / 'python'))
    monkeypatch.setenv('PATH', str(tmp_path))
    with pytest.raises(ConfigError, match=r'netconvert.*bash scripts/setup\.sh'):
        netconvert_path()


def test_object_sumo_needs_the_sumo_world(inp, model, tmp_path, capsys):
    with pytest.raises(ConfigError, match="object model 'sumo' needs another world"):
        Episode(inp, model, SimConfig(object_model='sumo', duration_s=0.2))
    from comm_planner.cli import main
    assert main(['simulate', str(BAG), '--object', 'sumo', '--out', str(tmp_path)]) == 2
    assert 'needs --world sumo' in capsys.readouterr().err


def test_weights_with_another_lattice_are_refused_for_the_sumo_world(tmp_path, capsys):
    from comm_planner.cli import main
    text = (REPO / 'config' / 'default_weights.yaml').read_text()
    text = text.replace('ego_speed_offsets_mps: [-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0]',
                        'ego_speed_offsets_mps: [-2.0, 0.0, 2.0]')
    f = tmp_path / 'w.yaml'
    f.write_text(text)
    assert main(['simulate', str(BAG), '--object', 'sumo', '--world', 'sumo', '--weights',
                 str(f), '--out', str(tmp_path / 'o')]) == 2
    assert "lattice differs from the simulator's" in capsys.readouterr().err
    assert not (tmp_path / 'o' / 'episodes').exists()


def test_network_that_cannot_be_built_is_named(inp, model):
    r = inp.road   # origin and target two lane widths apart: not a lane change of one lane
    far = dataclasses.replace(inp, road=dataclasses.replace(
        r, target_center_y_m=r.origin_center_y_m + 2 * (r.target_center_y_m
                                                         - r.origin_center_y_m)))
    with pytest.raises(SumoError, match='S001: the origin and target lane centres .* cannot be '
                                        'built'):
        Episode(far, model, SimConfig(object_model='log', duration_s=0.2), world=SumoWorld())
    early = dataclasses.replace(inp, road=dataclasses.replace(r, origin_lane_end_x_m=-500.0))
    with pytest.raises(SumoError, match='S001: the origin lane ends at x = -500.0 m'):
        episode_network(Episode(early, model, SimConfig(object_model='log', duration_s=0.2)))


def test_refused_vehicle_is_named_and_flagged_and_the_episode_goes_on(inp, model):
    # a further vehicle logged beyond the end of the lane it is in
    r = inp.road
    end = float(inp.obj[0, 0] + 30.0)
    road = dataclasses.replace(r, target_lane_end_x_m=end)
    n = 10
    o = np.zeros((n, 1, 8))
    o[:, 0, :3] = (end + 20.0, r.target_center_y_m, 10.0)
    o[:, 0, 6:] = (4.5, 1.8)
    src = dataclasses.replace(inp, road=road, others_ids=np.array([5]), others=o,
                              others_valid=np.ones((n, 1), bool))
    ep = Episode(src, model, SimConfig(object_model='log', duration_s=0.3), world=SumoWorld(LOG))
    rec = ep.run()
    assert 'sumo_refused_vehicle' in rec['flags'] and rec['stop_reason'] == 'duration'
    assert 'outside the network' in rec['world']['refused']['other_5']


def _bad_bag(tmp_path: Path) -> Path:
    """A copy of S001 as pair X001 whose origin lane ends behind every vehicle."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from comm_planner.io.bagio import (SCENE_STATE, TOPIC, file_sha256, get_comm_typestore,
                                       read_messages)
    msgs = read_messages(BAG)
    out = tmp_path / 'X001'
    store = get_comm_typestore()
    w = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    conn = w.add_connection(TOPIC, SCENE_STATE, typestore=store)
    for t, m in msgs:
        m = dataclasses.replace(m, pair_id='X001', origin_lane_end_x_m=-500.0)
        w.write(conn, t, store.serialize_cdr(m, SCENE_STATE))
    w.close()
    rec = yaml.safe_load((BAG / 'pair.yaml').read_text())
    rec['pair_id'] = 'X001'
    rec['digests'] = {f.name: file_sha256(f) for f in out.glob('*.mcap')}
    (out / 'pair.yaml').write_text(yaml.safe_dump(rec, sort_keys=False))
    return out


def test_simulate_sumo_world_bad_pair_is_named_and_the_rest_go_on(tmp_path):
    from comm_planner.cli import main
    bad = _bad_bag(tmp_path / 'bags')
    good = tmp_path / 'bags' / 'S001'
    shutil.copytree(BAG, good)
    out = tmp_path / 'sim'
    assert main(['simulate', str(tmp_path / 'bags'), '--object', 'sumo', '--world', 'sumo',
                 '--duration', '0.5', '--workers', '1', '--figures', '0', '--out',
                 str(out)]) == 1
    fails = (out / 'failures.txt').read_text()
    assert 'X001' in fails and 'the origin lane ends at x = -500.0 m' in fails
    files = list((out / 'episodes').rglob('*.json'))
    assert [f.name for f in files] == ['S001-s0.json'] and files[0].parent.name == 'sumo@sumo'
    rec = json.loads(files[0].read_text())
    assert rec['world']['name'] == 'sumo' and rec['stop_reason'] == 'duration'
    assert rec['job']['world'] == {'name': 'sumo', 'traffic': 'sumo', 'leaders': 'nearest'}
    assert bad.is_dir()


# -- the simulator node ---------------------------------------------------------------------------

@pytest.mark.ros
def test_ros_simulator_in_the_sumo_world_equals_offline(ros_env, tmp_path):
    # the simulator node with world sumo (its own libsumo, in its process), planner and belief
    # updater over DDS; the offline SUMO episode in this process: SUMO is deterministic, so the
    # two are the same step by step
    from nodes_support import smallest_bag, start_nodes, start_planning_nodes

    from comm_planner.nodes.runner import ProcessGroup
    bag = smallest_bag()
    duration = 2.0
    out = tmp_path / 'episode.json'
    lines: list[str] = []
    group = ProcessGroup(lambda name, line: lines.append(f'[{name}] {line}'))
    try:
        start_planning_nodes(group, tmp_path)   # per_scene beliefs: the offline loop's priors
        start_nodes(group, ['simulator'], {'simulator': {
            'bag': str(bag), 'object_model': 'sumo', 'world': 'sumo', 'duration_s': duration,
            'belief_mode': 'per_scene', 'out_path': str(out), 'wait_for_subscribers': 2,
            'answer_timeout_s': 60.0, 'wait_timeout_s': 120.0}})
        model, _ = load_sim_model(None)
        offline = Episode(load_episode_input(bag), model,
                          SimConfig(object_model='sumo', duration_s=duration,
                                    belief_mode='per_scene'), world=SumoWorld()).run()
        proc = group.children['simulator'].proc
        try:
            proc.wait(timeout=600.0)
        except Exception:  # noqa: BLE001 - report what the nodes said
            raise AssertionError('the simulator did not finish within 600 s:\n'
                                 + '\n'.join(lines[-30:])) from None
        assert proc.returncode == 0, '\n'.join(lines[-30:])
    finally:
        group.stop()
    online = json.loads(out.read_text())
    assert online['world']['name'] == 'sumo' and online['stop_reason'] == 'duration'
    a, b = offline['trace'], online['trace']
    assert len(a['t_s']) == len(b['t_s']) == 21
    assert b['chosen'][:-1] == a['chosen'][:-1]
    for key in ('ego', 'obj'):
        np.testing.assert_allclose(np.asarray(b[key], dtype=float),
                                   np.asarray(a[key], dtype=float), rtol=0, atol=1e-9,
                                   err_msg=key)
