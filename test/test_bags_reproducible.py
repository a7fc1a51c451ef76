"""Bag bytes that do not depend on the CPU: every float is quantised before it is written.

A CPU with other SIMD kernels (AVX-512 against AVX2) rounds the last bits of the smoothing and the
lane geometry differently. These tests make that difference here, by moving every float of a pair
by a few ulps before writing, and require the same bytes; and they check the grid itself on the
shipped bags, which a fresh machine rebuilds in test_bags_roundtrip."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from comm_planner.io import bagio, extract, pair_building

FIX = Path(__file__).resolve().parent / 'fixtures'
EXTRACT = FIX / 'ngsim_extract'
REPO = Path(__file__).resolve().parents[1]


def _nudge(a: np.ndarray, ulps: int) -> np.ndarray:
    """`a` moved by `ulps` units in the last place (towards +inf for ulps > 0), NaN kept."""
    out = np.array(a, dtype=np.float64, copy=True)
    step = np.inf if ulps > 0 else -np.inf
    for _ in range(abs(ulps)):
        out = np.nextafter(out, step)
    return out


def _perturbed(pd: pair_building.BuiltPair, ulps: int) -> pair_building.BuiltPair:
    def series(s: pair_building.Series) -> pair_building.Series:
        return pair_building.Series(vid=s.vid, valid=s.valid, lane=s.lane, rows=s.rows,
                              size_assumed=s.size_assumed,
                              values={k: _nudge(v, ulps) if k in bagio.QUANTISED_FIELDS else v
                                      for k, v in s.values.items()})
    return pair_building.BuiltPair(
        spec=pd.spec, frames=pd.frames, t_ns=pd.t_ns,
        roles={r: series(s) for r, s in pd.roles.items()}, others_k=pd.others_k,
        others=series(pd.others), others_vid=pd.others_vid,
        road={k: float(_nudge(np.array(v), ulps)) for k, v in pd.road.items()},
        lane_end_source=pd.lane_end_source, scenes=pd.scenes, n_valid_starts=pd.n_valid_starts)


def test_floats_a_few_ulps_apart_give_the_same_bytes(tmp_path):
    """Kills: writing the smoothed doubles as computed (no quantisation), or a grid so fine
    (e.g. 1e-15) that ulp-level differences survive it. (The raw columns are exact conversions of
    the log's text, the same on every CPU, and are not perturbed.)"""
    conv = extract.convert_inputs([EXTRACT], 'us-101', 0)
    assert conv.pairs
    for d in ('base', 'u3', 'u-3'):
        (tmp_path / d).mkdir()
    for pd in conv.pairs:
        bagio.write_pair_bag(pd, tmp_path / 'base', 0)
        for ulps in (3, -3):
            bagio.write_pair_bag(_perturbed(pd, ulps), tmp_path / f'u{ulps}', 0)
    for pd in conv.pairs:
        name = pd.spec.pair_id
        for ulps in (3, -3):
            for f in (tmp_path / 'base' / name).iterdir():
                assert f.read_bytes() == (tmp_path / f'u{ulps}' / name / f.name).read_bytes(), \
                    (ulps, f.name)


def test_quantise_is_the_micro_grid():
    """Worked values: 1e-6 grid, half-way cases to even (rint), NaN and inf unchanged."""
    x = np.array([1.23456749, 1.2345675, -0.0000004, 2.5e-6, 3.5e-6, math.nan, math.inf])
    q = bagio.quantise(x)
    assert q[0] == 1.234567 and q[1] == 1.234568 and q[2] == 0.0
    assert q[3] == 2e-6 and q[4] == 4e-6
    assert math.isnan(q[5]) and q[6] == math.inf


def test_shipped_bags_hold_only_grid_values():
    """Every finite derived float of every shipped message is an integer number of micro-units
    (kills shipping bags written before quantisation: a fresh machine could not rebuild them)."""
    fields = bagio.QUANTISED_FIELDS
    n = 0
    for bag in bagio.find_pair_bags(REPO / 'bags'):
        for _t, msg in bagio.read_messages(bag):
            for v in (msg.ego, msg.object, msg.lead_target, msg.lead_origin, *msg.others):
                for f in fields:
                    x = getattr(v, f)
                    if math.isfinite(x):
                        k = round(x * 1e6)
                        assert k / 1e6 == x, (bag.name, f, x)
                        n += 1
            for f in ('origin_center_y_m', 'target_center_y_m', 'lane_width_m'):
                x = getattr(msg, f)
                assert round(x * 1e6) / 1e6 == x, (bag.name, f, x)
    assert n > 10_000
