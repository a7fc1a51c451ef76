"""`comm-planner diagnose-channel` on a shipped bag: files, rows against the core, invariants."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from comm_planner.cli import main
from comm_planner.core.channel import cut_in_scene, scene_channel
from comm_planner.core.features import FeatureConfig, compute_features
from comm_planner.core.game import play, to_tensors
from comm_planner.io.model import load_core_config
from comm_planner.core.scene import Road, VehicleState, snapshot_scene
from comm_planner.calib.channel_diagnosis import leader_thw_t0
from comm_planner.io.scenes import load_pair
from comm_planner.io.weights import load_weights, to_core

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / 'bags' / 'S001'
WEIGHTS = REPO / 'config' / 'default_weights.yaml'
EVERY = 10
FILES = ('scenes.csv', 'pairs.md', 'summary.json', 'golden.md', 'response.png')


@pytest.fixture(scope='module')
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict[str, str]], str]:
    out = tmp_path_factory.mktemp('diag')
    torch.set_num_threads(1)
    assert main(['diagnose-channel', str(BAG), '--every', str(EVERY), '--out', str(out)]) == 0
    with (out / 'scenes.csv').open(newline='') as fh:
        rows = list(csv.DictReader(fh))
    return out, rows, (out / 'pairs.md').read_text()


def test_writes_every_file_and_one_row_per_selected_scene(run) -> None:
    out, rows, table = run
    for name in FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    n = load_pair(BAG).n_scenes
    assert [int(r['index']) for r in rows] == list(range(0, n, EVERY))
    assert {r['pair_id'] for r in rows} == {'S001'}
    assert '| S001 | 5 |' in table and '| all | 5 |' in table
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['all']['n_scenes'] == len(rows)
    assert [g['gap_m'] for g in summary['golden']] == [8.0, 10.0, 12.0]
    assert (out / 'response.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_written_files_show_the_weights_relative_to_the_repository(run) -> None:
    """The shipped weights are found by an absolute path; the files name them as the
    repository does (docs/results/channel.md is made from them)."""
    out, _, pairs_md = run
    assert 'Weights: config/default_weights.yaml (model ' in pairs_md
    assert json.loads((out / 'summary.json').read_text())['weights'] == \
        'config/default_weights.yaml'
    for name in ('pairs.md', 'golden.md', 'summary.json', 'scenes.csv'):
        assert str(REPO) not in (out / name).read_text(), name


def test_a_row_equals_the_core_figures_of_its_scene(run) -> None:
    """Scene 10 recomputed from the core API (features, tensors, game, scene_channel)."""
    _, rows, _ = run
    row = next(r for r in rows if r['index'] == '10')
    weights, core, scales = to_core(load_weights(WEIGHTS), load_core_config())
    f = compute_features(load_pair(BAG).scene(10), core.lattice, core.features)
    with torch.inference_mode():
        res = play(to_tensors(f, scales, core.game.feature_scales, core.features.thw_cap_s),
                   weights, core.game)
        m = scene_channel(res, f.ego.lateral_target).as_dict()
    for k, v in m.items():
        if isinstance(v, int):
            assert int(row[k]) == v, k
        else:
            assert float(row[k]) == pytest.approx(v, rel=1e-9, abs=1e-12), k


def test_figures_lie_in_their_ranges(run) -> None:
    _, rows, _ = run
    for r in rows:
        x = {k: float(v) for k, v in r.items()
             if k not in ('pair_id', 'kind', 'leader_in_range', 'thw_lead_t0_s')}
        for k in ('tv_thwf_chosen', 'tv_thwf_max', 'tv_md_chosen', 'tv_md_median', 'p_lc_min',
                  'p_lc_max', 'p_lc_interior', 'pbar_min', 'pbar_max', 'pbar_chosen',
                  'pbar_keep_max'):
            assert -1e-12 <= x[k] <= 1.0 + 1e-12, (r['index'], k, x[k])
        assert 0.0 <= x['mi_chosen_nats'] <= x['mi_best_nats'] <= x['h_thwf_nats'] + 1e-9
        assert x['h_thwf_nats'] <= math.log(4) + 1e-12           # 4 theta_THWF bins
        assert r['leader_in_range'] in ('True', 'False')


def test_leader_in_range_by_hand() -> None:
    """Object at x 0, 15 m/s; FV2's front bumper 40 m ahead, 4.8 m long: 35.2 m / 15 m/s."""
    fc = FeatureConfig()
    assert leader_thw_t0(cut_in_scene(10.0), fc) == pytest.approx(35.2 / 15.0)
    assert leader_thw_t0(cut_in_scene(10.0, leader_ahead_m=200.0), fc) > fc.thw_cap_s
    road = Road(origin_center_y_m=1.8, target_center_y_m=5.4)
    ego = VehicleState(x_m=10.0, y_m=1.8, vx_mps=15.0)
    slow = VehicleState(x_m=0.0, y_m=5.4, vx_mps=0.0)
    none = snapshot_scene('T', 0, 0.0, 'discretionary', ego, slow, road, None, None)
    assert leader_thw_t0(none, fc) == math.inf
    behind = snapshot_scene('T', 0, 0.0, 'discretionary', ego, slow, road,
                            (-1.0, 5.4, 15.0, 4.8), None)
    assert leader_thw_t0(behind, fc) == math.inf            # front bumper not ahead: no leader
    stopped = snapshot_scene('T', 0, 0.0, 'discretionary', ego, slow, road,
                             (20.0, 5.4, 0.0, 4.8), None)
    assert leader_thw_t0(stopped, fc) == pytest.approx(15.2 / fc.speed_floor_mps)
    assert np.isfinite(leader_thw_t0(stopped, fc))


@pytest.mark.parametrize(('scene', 'says'), [
    ('S001', 'expected PAIR:INDEX'),
    ('S001:x', 'expected PAIR:INDEX'),
    ('S999:0', "no pair 'S999'"),
    ('S001:50', 'has 50 scene(s)'),
])
def test_bad_scene_is_a_clear_error(scene: str, says: str, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['diagnose-channel', str(BAG), '--out', str(tmp_path / 'd'),
                 '--scene', scene]) == 2
    err = capsys.readouterr().err
    assert 'diagnose-channel: error: --scene' in err and says in err, err
    assert not (tmp_path / 'd').exists()


def test_missing_bag_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['diagnose-channel', str(tmp_path / 'no_such_bag'), '--out',
                 str(tmp_path / 'd')]) == 2
    assert 'no_such_bag' in capsys.readouterr().err
