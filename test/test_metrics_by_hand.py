"""The evaluation metrics (calib/evaluate.py) worked by hand on a tiny case.

Five ego candidates with known probabilities and end points, one human end point: best-of-3 FDE,
top-1 FDE, the cross-entropy H and H_obj follow from the module docstring's definitions with a
pencil; no production code computes the expected values.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from comm_planner.calib import evaluate as E

# P(zeta_E | x0) of the five candidates; ranked: 3 (0.40), 1 (0.30), 4 (0.15), 2 (0.10), 0 (0.05)
P_EGO = [0.05, 0.30, 0.10, 0.40, 0.15]
# candidate end points [m]; the human ends at (10, 0): distances 0.5, 5, 1, 10, 3
ENDS = [(10.0, 0.5), (13.0, 4.0), (10.0, 1.0), (16.0, 8.0), (10.0, 3.0)]
HUMAN_END = (10.0, 0.0)
# P(zeta_O | zeta_E) (5 x 3): row e is the object's response to ego candidate e
P_OBJ = [[0.2, 0.3, 0.5], [0.5, 0.25, 0.25], [1 / 3, 1 / 3, 1 / 3], [0.6, 0.3, 0.1],
         [0.1, 0.8, 0.1]]


def _case(human_ego: int, human_obj: int, split: str = 'train', index: int = 0):
    scene = SimpleNamespace(ego_end_xy=np.array(ENDS), human_end_xy=np.array(HUMAN_END),
                            human_ego=human_ego, human_obj=human_obj, split=split, index=index)
    result = SimpleNamespace(log_p_ego=torch.log(torch.tensor(P_EGO, dtype=torch.float64)),
                             log_p_obj_given_ego=torch.log(torch.tensor(P_OBJ,
                                                                        dtype=torch.float64)))
    return scene, result


def test_fde3_fde1_h_by_hand():
    """Kills: ranking the top 3 by least probability (FDE3 would be 0.5 m, FDE1 0.5 m), FDE1
    taken from the closest instead of the most probable candidate, H of another candidate or
    without the minus sign, H_obj read from the wrong row/column of P(zeta_O | zeta_E).

    Top 3 = candidates 3, 1, 4 at 10, 5, 3 m: FDE3 = 3 m, FDE1 = 10 m. The human chose ego 1
    (P 0.30) and object 2 after it (P 0.25): H = -ln 0.30, H_obj = -ln 0.25."""
    m = E.scene_metrics(*_case(1, 2))
    assert m['top'] == [3, 1, 4]
    assert m['fde3'] == pytest.approx(3.0, abs=1e-12)
    assert m['fde1'] == pytest.approx(10.0, abs=1e-12)
    assert m['h'] == pytest.approx(1.2039728043259361, abs=1e-12)        # -ln 0.3
    assert m['h_obj'] == pytest.approx(math.log(4.0), abs=1e-12)
    m = E.scene_metrics(*_case(4, 1))
    assert m['h'] == pytest.approx(-math.log(0.15), abs=1e-12)
    assert m['h_obj'] == pytest.approx(-math.log(0.8), abs=1e-12)


def test_fde3_is_not_always_the_nearest_candidate():
    """Kills: FDE3 as the minimum over all candidates (0.5 m here): the nearest candidate 0 is
    the least probable and not in the top 3."""
    m = E.scene_metrics(*_case(0, 0))
    assert m['fde3'] == pytest.approx(3.0) and m['fde3'] > 0.5 + 1


def test_summary_means_by_split():
    """Kills: a summary that mixes the splits or takes another statistic than the mean.
    Train scenes: H = -ln .3, -ln .15; test: -ln .05. FDEs are the same for every scene."""
    per = []
    for i, (e, o, sp) in enumerate([(1, 2, 'train'), (4, 1, 'train'), (0, 0, 'test')]):
        m = E.scene_metrics(*_case(e, o))
        m.update(index=i, split=sp)
        per.append(m)
    s = E.summarise(per)
    assert s['train']['n'] == 2 and s['test']['n'] == 1
    assert s['train']['h'] == pytest.approx((-math.log(0.3) - math.log(0.15)) / 2)
    assert s['test']['h'] == pytest.approx(-math.log(0.05))
    assert s['train']['h_obj'] == pytest.approx((math.log(4) - math.log(0.8)) / 2)
    assert s['test']['h_obj'] == pytest.approx(-math.log(0.2))
    for sp in ('train', 'test'):
        assert s[sp]['fde3'] == pytest.approx(3.0) and s[sp]['fde1'] == pytest.approx(10.0)
    empty = E.summarise(per[:2])
    assert empty['test'] == {'fde3': None, 'fde1': None, 'h': None, 'h_obj': None, 'n': 0}


def test_ties_go_to_the_lower_candidate_index():
    """Kills (mutation survivors of scene_metrics): a top 3 that depends on the sort algorithm.
    35 candidates, the last five tied at P 0.08 (the rest 0.02): the top 3 are 30, 31, 32 (the
    lower indices of the tie; numpy's default quicksort gives 30, 31, 33 here). Only candidate 32
    ends at the human's end point, so FDE3 is 0 m."""
    n = 35
    p = np.r_[np.full(30, 0.02), np.full(5, 0.08)]
    ends = np.column_stack([np.arange(n, dtype=float) * 10.0, np.zeros(n)])
    scene = SimpleNamespace(ego_end_xy=ends, human_end_xy=ends[32].copy(), human_ego=32,
                            human_obj=0, split='test', index=0)
    result = SimpleNamespace(log_p_ego=torch.log(torch.tensor(p, dtype=torch.float64)),
                             log_p_obj_given_ego=torch.zeros((n, 1), dtype=torch.float64))
    m = E.scene_metrics(scene, result)
    assert m['top'] == [30, 31, 32]
    assert m['fde3'] == 0.0 and m['fde1'] == pytest.approx(20.0)
    assert m['h'] == pytest.approx(-math.log(0.08)) and m['h_obj'] == 0.0
