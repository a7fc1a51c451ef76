"""Pair bags and weights files -> the pure closed-loop simulator's inputs (core.sim)."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from comm_planner.closed_loop import PLANNER_SETTINGS
from comm_planner.config import to_mapping
from comm_planner.core.names import CHOICE_RULES, EGO_DRIVERS, FOLLOWER_MODELS
from comm_planner.core.sim import STATE_COLS, EpisodeInput, SimModel, crossing
from comm_planner.io.pair_building import DT_S
from comm_planner.errors import BagError, ConfigError
from comm_planner.io.scenes import LoadedPair, load_pair, vehicle_state


OTHER_COLS = ('x_m', 'y_m', 'vx_mps', 'vy_mps', 'ax_mps2', 'ay_mps2', 'length_m', 'width_m')


def others_arrays(msgs: list[tuple[int, Any]], k0: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The further vehicles (SceneState.others) from frame k0 on, one track per logged id:
    (m,) ids, (n, m, 8) states (OTHER_COLS), (n, m) validity; None when there are none."""
    rows = [m.others for _, m in msgs[k0:]]
    ids = sorted({int(v.id) for r in rows for v in r if v.valid})
    if not ids:
        return None
    col = {vid: j for j, vid in enumerate(ids)}
    out = np.zeros((len(rows), len(ids), len(OTHER_COLS)))
    ok = np.zeros((len(rows), len(ids)), dtype=bool)
    for k, r in enumerate(rows):
        for v in r:
            if not v.valid:
                continue
            vals = [float(getattr(v, c)) for c in OTHER_COLS]
            if all(np.isfinite(vals)):
                out[k, col[int(v.id)]] = vals
                ok[k, col[int(v.id)]] = True
    return np.array(ids, dtype=np.int64), out, ok


def episode_input(pair: LoadedPair, msgs: list[tuple[int, Any]] | None = None) -> EpisodeInput:
    """The episode of a pair: from the first frame where ego and object are both logged and
    the ego's centre is inside the road model (the origin and the target lane). A pair window
    can open while the ego is still in a third lane, finishing an earlier lane change into the
    origin lane (C014 of the shared extract starts 1.1 m outside the two lanes); planning from
    there would put the ego off the modelled road at once.

    msgs: the pair bag's messages (io.bagio.read_messages), for the further vehicles; None:
    the episode has none."""
    ego, obj = pair.roles['ego'], pair.roles['object']
    r = pair.road
    lo = min(r.origin_center_y_m, r.target_center_y_m) - 0.5 * r.lane_width_m
    hi = max(r.origin_center_y_m, r.target_center_y_m) + 0.5 * r.lane_width_m
    y = np.asarray(ego.values['y_m'])
    inside = np.isfinite(y) & (y >= lo) & (y <= hi)
    both = np.flatnonzero(ego.valid & obj.valid & inside)
    if len(both) == 0:
        raise BagError(f'{pair.bag_dir}: no frame has ego and object both logged with the ego '
                       f'inside the two lanes (y in [{lo:.2f}, {hi:.2f}] m); no episode can '
                       'start.')
    k0 = int(both[0])
    sl = slice(k0, None)
    o = np.stack([obj.values[c][sl] for c in STATE_COLS], axis=1)

    def lead(role: str) -> tuple[np.ndarray | None, np.ndarray | None]:
        r = pair.roles[role]
        if not r.valid[sl].any():
            return None, None
        t = np.stack([r.values[c][sl] for c in ('x_m', 'y_m', 'vx_mps', 'length_m')], axis=1)
        return np.nan_to_num(t), r.valid[sl].copy()

    lt, lt_ok = lead('lead_target')
    lo_track, lo_ok = lead('lead_origin')
    if msgs is not None and len(msgs) != len(pair.frames):
        raise BagError(f'{pair.bag_dir}: {len(msgs)} messages for {len(pair.frames)} frames; '
                       'read the messages of the same bag.')
    oth = others_arrays(msgs, k0) if msgs is not None else None
    ok = ego.valid[sl] & obj.valid[sl]      # the human's crossing, as the planner's (sim.crossing)
    h_t, h_gap = crossing(np.where(ok, ego.values['x_m'][sl], np.nan),
                          np.where(ok, y[sl], np.nan), obj.values['x_m'][sl], r,
                          float(ego.values['length_m'][k0]), float(obj.values['length_m'][k0]),
                          DT_S)
    ego_log = np.stack([ego.values[c][sl] for c in STATE_COLS], axis=1)
    return EpisodeInput(
        pair_id=pair.pair_id, kind=pair.kind, road=pair.road,
        t0_s=float(pair.t_ns[k0]) * 1e-9, frame0=int(pair.frames[k0]), ego=vehicle_state(ego, k0),
        obj_size=(float(obj.values['length_m'][k0]), float(obj.values['width_m'][k0])),
        obj=np.nan_to_num(o), obj_valid=obj.valid[sl].copy(), lead_target=lt,
        lead_target_valid=lt_ok, lead_origin=lo_track, lead_origin_valid=lo_ok,
        t0_ns=int(pair.t_ns[k0]), human_cross_t_s=h_t, human_gap=h_gap,
        others_ids=None if oth is None else oth[0], others=None if oth is None else oth[1],
        others_valid=None if oth is None else oth[2],
        ego_log=np.nan_to_num(ego_log), ego_log_valid=ego.valid[sl].copy())


def load_episode_input(bag_dir: str | Path) -> EpisodeInput:
    """The episode input of a pair bag, with its further vehicles."""
    from comm_planner.io.bagio import read_messages
    pair = load_pair(bag_dir)
    msgs = read_messages(Path(bag_dir)) if int(pair.n_others.sum()) else None
    return episode_input(pair, msgs)


def parse_planner_settings(text: str) -> dict[str, Any]:
    """'gate=off,choice=manoeuvre,theta_inquiry=3' -> {'gate': False, 'choice': 'manoeuvre',
    'theta_inquiry': 3.0} (ConfigError with the reason on an unknown key or a bad value);
    follower=idm|acc sets the gate's model of the new follower (safety.follower_model);
    ego=idm_mobil|constant_velocity|log_replay drives the ego by a rule instead of the planner
    (core.ego_drivers; SimConfig.ego)."""
    out: dict[str, Any] = {}
    for item in filter(None, (t.strip() for t in text.split(','))):
        key, eq, value = item.partition('=')
        if not eq or key not in PLANNER_SETTINGS:
            raise ConfigError(f'planner setting {item!r}: expected KEY=VALUE with KEY one of '
                              f'{", ".join(PLANNER_SETTINGS)}.')
        if key == 'gate':
            if value not in ('on', 'off'):
                raise ConfigError(f'planner setting gate={value!r}: expected on or off.')
            out[key] = value == 'on'
        elif key in ('choice', 'follower', 'ego'):
            allowed = {'choice': CHOICE_RULES, 'follower': FOLLOWER_MODELS,
                       'ego': EGO_DRIVERS}[key]
            if value not in allowed:
                raise ConfigError(f'planner setting {key}={value!r}: expected one of '
                                  f'{", ".join(allowed)}.')
            out[key] = value
        else:
            try:
                out[key] = float(value)
            except ValueError:
                raise ConfigError(f'planner setting {key}={value!r}: not a number.') from None
            if not math.isfinite(out[key]):
                raise ConfigError(f'planner setting {key}={value!r}: must be finite.')
            if key == 'change_min' and not 0.0 <= out[key] < 1.0:
                raise ConfigError(f'planner setting change_min={value!r}: a lateral fraction '
                                  'in [0, 1).')
    return out


def load_sim_model(weights_path: str | Path | None, core_config: str | Path | None = None,
                   planner: dict[str, Any] | None = None) -> tuple[SimModel, dict[str, Any]]:
    """SimModel of a weights file (default: the shipped config/default_weights.yaml) and a
    description of it. ConfigError when the file's lattice differs from the simulator's (the
    core configuration, default config/core.yaml): candidate indices would not mean the same
    motions in the planner and in the simulator. `planner`: settings of PLANNER_SETTINGS
    (gate on / off, theta_pride / theta_inquiry replacing the file's), as the planner node's
    parameters."""
    from comm_planner.core.plan import override_theta_sc
    from comm_planner.io.model import load_core_config, load_model
    base = load_core_config(core_config)
    m = load_model(weights_path, base)
    p, wf, weights, core, scales = m.path, m.file, m.weights, m.core, m.scales
    want, got = to_mapping(base.lattice), to_mapping(core.lattice)
    diff = sorted(k for k in want if want[k] != got[k])
    if diff:
        raise ConfigError(
            f"{p}: the weights file's lattice differs from the simulator's "
            f'({core_config or "config/core.yaml"}) in {", ".join(diff)} (' + '; '.join(
                f'{k}: file {got[k]} vs simulator {want[k]}' for k in diff) + '). Calibrate '
            "the weights on the simulator's lattice, or give the matching --core-config.")
    planner = {k: v for k, v in (planner or {}).items() if k != 'ego'}   # SimConfig.ego
    sc = {k[len('theta_'):]: planner[k] for k in ('theta_pride', 'theta_inquiry') if k in planner}
    if sc:
        weights = override_theta_sc(weights, **sc)
    if 'gate' in planner:
        core = dataclasses.replace(core, safety=dataclasses.replace(core.safety,
                                                                    enabled=planner['gate']))
    if 'follower' in planner:
        core = dataclasses.replace(core, safety=dataclasses.replace(
            core.safety, follower_model=planner['follower']))
    if 'choice' in planner:
        core = dataclasses.replace(core, planner=dataclasses.replace(core.planner,
                                                                     choice=planner['choice']))
    if 'change_min' in planner:
        core = dataclasses.replace(core, planner=dataclasses.replace(
            core.planner, change_min_fraction=planner['change_min']))
    return SimModel(weights, core, scales), {'path': str(p), 'model': wf.model,
                                             'description': wf.description,
                                             'planner': planner,
                                             'theta_sc': weights.theta_sc.tolist(),
                                             'gate': core.safety.enabled,
                                             'choice': core.planner.choice,
                                             'change_min': core.planner.change_min_fraction,
                                             'follower_model': core.safety.follower_model}
