"""scripts/follower_response.py: the real new followers' responses beside the gate's IDM and
ACC predictions, on the shipped bags."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from comm_planner.io.model import load_core_config
from scripts_support import load_script

REPO = Path(__file__).resolve().parents[1]


def test_predictions_are_the_gate_models_at_the_logged_states(tmp_path, capsys):
    out = tmp_path / 'f.json'
    assert load_script('follower_response').main([str(REPO / 'bags'), '--out', str(out)]) == 0
    doc = json.loads(out.read_text())
    rows, summary = doc['pairs'], doc['summary']
    assert rows and summary['pairs'] == len(rows)
    safety = load_core_config().safety
    idm = safety.follower_idm
    for r in rows:
        v, s, vl, al = (np.float64(r[k]) for k in ('v_follower_mps', 'gap_m', 'v_ego_mps',
                                                    'a_ego_mps2'))
        assert r['idm_mps2'] == pytest.approx(float(idm.accel_array(v, s, vl)), abs=1e-12)
        assert r['acc_mps2'] == pytest.approx(float(idm.acc_accel_array(v, s, vl, al)),
                                              abs=1e-12)
        assert r['idm_unsafe'] == (r['idm_mps2'] < -safety.b_safe_mps2)
        assert r['acc_unsafe'] == (r['acc_mps2'] < -safety.b_safe_mps2)
        # the ACC never brakes harder than the IDM it bounds (Kesting et al. 2010)
        assert r['acc_mps2'] >= r['idm_mps2'] - 1e-12
        assert r['actual_hardest_1s_mps2'] <= r['actual_mean_mps2'] + 1e-12
    for name in ('idm', 'acc'):
        assert summary[name]['unsafe_by_b_safe'] == sum(r[f'{name}_unsafe'] for r in rows)
    assert 'followers: braked harder than b_safe' in capsys.readouterr().out
