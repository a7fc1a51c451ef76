"""How the real new followers responded to the human's lane change, against the IDM and the ACC
model that the safety gate's b_safe rule uses to predict them.

    .venv/bin/python scripts/follower_response.py BAGS [--window 2.0] [--out FILE.json]

In every pair the human merged ahead of the object, so the object is the new follower. At the
human's crossing (the ego's centre over the lane line, as the closed loop measures it) the
logged states give the gap s (ego rear to object front), the object's speed v, the ego's speed
v_l and acceleration a_l. The gate's prediction of the follower's acceleration there is the
IDM's a(v, s, v_l) or the ACC model's a(v, s, v_l, a_l) with config/core.yaml's
safety.follower_idm parameters (core.idm). The follower's actual response is its logged speed
change over the next `--window` seconds, divided by the window (its mean acceleration), and the
most negative 1-s mean acceleration within the window (its hardest braking). A follower the
gate would judge unsafe is one whose predicted acceleration is below -b_safe.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from comm_planner.closed_loop.inputs import load_episode_input  # noqa: E402
from comm_planner.io.bagio import find_pair_bags  # noqa: E402
from comm_planner.io.model import load_core_config  # noqa: E402
from comm_planner.io.pair_building import DT_S  # noqa: E402
from comm_planner.io.scenes import load_pair  # noqa: E402


def response(bag: Path, window_s: float, idm, b_safe: float) -> dict | None:
    """The new follower's response in one pair (None: no crossing, or the object's log ends
    within the window)."""
    pair, inp = load_pair(bag), load_episode_input(bag)
    if inp.human_cross_t_s is None:
        return None
    e, o = pair.roles['ego'], pair.roles['object']
    k0 = int(np.flatnonzero(pair.t_ns == inp.t0_ns)[0])
    k = k0 + int(round(inp.human_cross_t_s / DT_S))
    n = int(round(window_s / DT_S))
    if k + n >= len(pair.frames) or not (o.valid[k:k + n + 1].all() and e.valid[k]):
        return None
    ev, ov = e.values, o.values
    gap = float(ev['x_m'][k] - ev['length_m'][k] - ov['x_m'][k])
    v, v_l, a_l = float(ov['vx_mps'][k]), float(ev['vx_mps'][k]), float(ev['ax_mps2'][k])
    speed = np.asarray(ov['vx_mps'][k:k + n + 1], dtype=np.float64)
    sec = int(round(1.0 / DT_S))
    per_second = (speed[sec:] - speed[:-sec]) / 1.0 if len(speed) > sec else speed[-1:] - speed[:1]
    a_idm = float(idm.accel_array(np.float64(v), np.float64(gap), np.float64(v_l)))
    a_acc = float(idm.acc_accel_array(np.float64(v), np.float64(gap), np.float64(v_l),
                                      np.float64(a_l)))
    return {'pair': pair.pair_id, 'gap_m': gap, 'v_follower_mps': v, 'v_ego_mps': v_l,
            'a_ego_mps2': a_l, 'thw_s': gap / max(v, 0.1),
            'actual_mean_mps2': float((speed[-1] - speed[0]) / window_s),
            'actual_hardest_1s_mps2': float(per_second.min()),
            'idm_mps2': a_idm, 'acc_mps2': a_acc,
            'idm_unsafe': a_idm < -b_safe, 'acc_unsafe': a_acc < -b_safe}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('bags', type=Path, help='a folder of pair bags, or one pair folder')
    ap.add_argument('--window', type=float, default=2.0, help='response window [s]')
    ap.add_argument('--core-config', type=Path, default=None)
    ap.add_argument('--out', type=Path, default=None, help='JSON of every pair (optional)')
    args = ap.parse_args(argv)
    safety = load_core_config(args.core_config).safety
    rows = []
    for bag in find_pair_bags(args.bags):
        r = response(bag, args.window, safety.follower_idm, safety.b_safe_mps2)
        if r is None:
            print(f'{bag.name}: no crossing with the object logged for {args.window} s after it;'
                  ' skipped', file=sys.stderr)
            continue
        rows.append(r)
        print(f"{r['pair']}  gap {r['gap_m']:5.1f} m  THW {r['thw_s']:4.2f} s  "
              f"v {r['v_follower_mps']:5.2f} -> ego {r['v_ego_mps']:5.2f} m/s  "
              f"actual {r['actual_mean_mps2']:+5.2f} "
              f"(hardest 1 s {r['actual_hardest_1s_mps2']:+5.2f})"
              f"  IDM {r['idm_mps2']:+5.2f}  ACC {r['acc_mps2']:+5.2f} m/s^2")
    if not rows:
        print('no pair with a crossing', file=sys.stderr)
        return 1
    act = np.array([r['actual_mean_mps2'] for r in rows])
    hard = np.array([r['actual_hardest_1s_mps2'] for r in rows])
    summary = {'pairs': len(rows), 'window_s': args.window, 'b_safe_mps2': safety.b_safe_mps2,
               'actual_braking_beyond_b_safe': int((hard < -safety.b_safe_mps2).sum()),
               'median_actual_mps2': float(np.median(act)),
               'median_hardest_1s_mps2': float(np.median(hard))}
    for name in ('idm', 'acc'):
        pred = np.array([r[f'{name}_mps2'] for r in rows])
        summary[name] = {'unsafe_by_b_safe': int((pred < -safety.b_safe_mps2).sum()),
                         'median_mps2': float(np.median(pred)),
                         'median_abs_error_mps2': float(np.median(np.abs(pred - act))),
                         'mean_error_mps2': float(np.mean(pred - act))}
    print(f"{len(rows)} followers: braked harder than b_safe = {safety.b_safe_mps2} m/s^2 "
          f"(hardest 1-s mean) in {summary['actual_braking_beyond_b_safe']}; median response "
          f"{summary['median_actual_mps2']:+.2f} m/s^2")
    for name in ('idm', 'acc'):
        s = summary[name]
        print(f"  {name.upper()}: judged unsafe {s['unsafe_by_b_safe']}, median prediction "
              f"{s['median_mps2']:+.2f}, median |error| {s['median_abs_error_mps2']:.2f}, "
              f"mean error {s['mean_error_mps2']:+.2f} m/s^2")
    if args.out is not None:
        args.out.write_text(json.dumps({'summary': summary, 'pairs': rows}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
