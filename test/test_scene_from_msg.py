"""SceneState message -> core Scene (nodes/convert.scene_from_msg, what the planner plans) against
expected scenes built independently: from the bag's per-frame arrays (io.scenes, the offline
reader) and, for the leaders, the constant-speed extrapolation x + vx t written out here.

The pipeline test compares the online planner with `plan_scene(scene_from_msg(msg))`, the same
conversion the node uses, so it cannot see a conversion bug; this test can.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from comm_planner.io import bagio
from comm_planner.io.scenes import load_pair
from comm_planner.nodes import convert
from comm_planner.nodes import planner_model

REPO = Path(__file__).resolve().parents[1]
FIELDS = ('x_m', 'y_m', 'vx_mps', 'vy_mps', 'ax_mps2', 'ay_mps2', 'length_m', 'width_m')


def test_scene_from_msg_equals_the_offline_state_and_hand_extrapolated_leaders():
    """Kills: ego and object swapped, a state field read into another (vx <-> vy, length <->
    width), the origin and target lanes swapped, leaders extrapolated with the wrong time step or
    speed, a stamp converted with the wrong unit, an invalid leader planned as present."""
    pid = 'S008'                                            # a pair with leaders
    pair = load_pair(REPO / 'bags' / pid)
    msgs = dict(bagio.read_messages_mcap(pair.bag_dir))    # the independent mcap decoder
    model = planner_model.load_planner_model(None)
    n_t, dt = 31, 0.1                                       # 3 s horizon at 10 Hz (paper 5-1)
    leaders_seen = 0
    for sc in pair.record.scenes[::7]:
        msg = msgs[int(sc['start_stamp_ns'])]
        offline = pair.scene(sc['index'])
        got, reason = convert.scene_from_msg(msg, model)
        assert reason == '' and got.ego_future is None and got.obj_future is None
        # float64 at 1e9 s: 1e-6 s
        assert got.t0_s == pytest.approx(int(sc['start_stamp_ns']) * 1e-9, abs=1e-6)
        assert got.t0_s == pytest.approx(offline.t0_s, abs=1e-6)
        assert (got.pair_id, got.kind) == (pid, pair.kind)
        for role in ('ego', 'obj'):
            for f in FIELDS:
                assert getattr(getattr(got, role), f) == pytest.approx(
                    getattr(getattr(offline, role), f), abs=1e-9), (role, f)
        for f in ('origin_center_y_m', 'target_center_y_m', 'lane_width_m'):
            assert getattr(got.road, f) == pytest.approx(getattr(offline.road, f)), f
        for role, track in (('lead_target', got.lead_target), ('lead_origin', got.lead_origin)):
            v = getattr(msg, role)
            if not v.valid:
                assert track is None
                continue
            leaders_seen += 1
            t = np.arange(n_t) * dt
            want = np.stack([v.x_m + v.vx_mps * t, np.full(n_t, v.y_m), np.full(n_t, v.vx_mps),
                             np.full(n_t, v.length_m)], axis=1)
            np.testing.assert_allclose(track, want, atol=1e-9)
            off = getattr(offline, role)
            assert off is not None
            np.testing.assert_allclose(track[0, :2], off[0, :2], atol=1e-9)   # same start
    assert leaders_seen > 0
