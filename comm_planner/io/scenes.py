"""Pair bags -> core Scene objects (offline: the logged leader motion over the horizon).

A scene (docs/design.md, "Bags") starts at frame k of a pair and spans N_H = 31 samples
(k .. k+30, 3 s at 10 Hz). Ego and object states at t0 are the smoothed logged states; the
humans' futures are their smoothed logged positions; the leaders' (n_t, 4) tracks [x, y, vx,
length] are logged where the leader is present and extrapolated at constant speed from its
nearest valid state otherwise (section 3-1, level-0 motion of surrounding vehicles).

Symbols: n_t = N_H horizon samples; dt = 0.1 s; x, y road frame [m]; vx [m/s]; L length [m].
"""
from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from comm_planner.core.scene import (Road, Scene, VehicleState, constant_speed_track,  # noqa: F401
                                     fill_track, snapshot_scene)
from comm_planner.errors import BagError
from comm_planner.io.bagio import (
    PairRecord, find_pair_bags, load_record, read_messages,
)
from comm_planner.io.pair_building import DT_S, ROLES, SCENE_SAMPLES

if TYPE_CHECKING:
    from comm_planner.core.plan import ScenePlan

log = logging.getLogger('comm_planner.plan_scene')

STATE_FIELDS = ('x_m', 'y_m', 'vx_mps', 'vy_mps', 'ax_mps2', 'ay_mps2', 'x_raw_m', 'y_raw_m',
                'v_raw_mps', 'a_raw_mps2', 'length_m', 'width_m')


@dataclass(frozen=True)
class RoleArrays:
    """One role's states over the pair's frames: id (n,), valid (n,), lane (n,), fields (n,)."""

    ids: np.ndarray
    valid: np.ndarray
    lane: np.ndarray
    values: dict[str, np.ndarray]


@dataclass(frozen=True)
class LoadedPair:
    """A loaded pair bag: per-frame arrays (n frames) and its record."""

    record: PairRecord
    bag_dir: Path
    frames: np.ndarray          # (n,) Frame_ID
    t_ns: np.ndarray            # (n,) log stamps [ns]
    roles: dict[str, RoleArrays]
    road: Road
    n_others: np.ndarray        # (n,) number of further vehicles per frame

    @property
    def pair_id(self) -> str:
        return self.record.pair_id

    @property
    def kind(self) -> str:
        return self.record.kind

    @property
    def n_scenes(self) -> int:
        return self.record.n_scenes

    def scene(self, i: int) -> Scene:
        """Scene i of the record (a 31-sample horizon from its start frame)."""
        if not 0 <= i < self.n_scenes:
            raise BagError(f'{self.bag_dir}: scene {i} does not exist (the pair has '
                           f'{self.n_scenes} scenes).')
        start = self.record.scenes[i]['start_frame']
        k = int(np.searchsorted(self.frames, start))
        h = SCENE_SAMPLES
        if k + h > len(self.frames) or self.frames[k] != start or \
                self.frames[k + h - 1] - start != h - 1:
            raise BagError(f'{self.bag_dir}: scene {i} (start frame {start}) has no full '
                           f'{h}-frame horizon in the bag; the bag does not match pair.yaml.')
        sl = slice(k, k + h)
        for role in ('ego', 'object'):
            if not self.roles[role].valid[sl].all():
                raise BagError(f'{self.bag_dir}: scene {i}: the {role} is missing at some '
                               'frame of the horizon; the bag does not match pair.yaml.')
        ego, obj = (self.roles[r] for r in ('ego', 'object'))
        return Scene(
            pair_id=self.pair_id, index=i, t0_s=float(self.t_ns[k]) * 1e-9, kind=self.kind,
            ego=vehicle_state(ego, k), obj=vehicle_state(obj, k), road=self.road,
            lead_target=leader_track(self.frames, self.roles['lead_target'], k, h),
            lead_origin=leader_track(self.frames, self.roles['lead_origin'], k, h),
            ego_future=np.stack([ego.values['x_m'][sl], ego.values['y_m'][sl]], axis=1),
            obj_future=np.stack([obj.values['x_m'][sl], obj.values['y_m'][sl]], axis=1))

    def scenes(self, split: str | None = None) -> Iterator[Scene]:
        for s in self.record.scenes:
            if split is None or s['split'] == split:
                yield self.scene(s['index'])


def vehicle_state(r: RoleArrays, k: int) -> VehicleState:
    """The VehicleState of role arrays `r` at sample `k`."""
    v = r.values
    return VehicleState(x_m=float(v['x_m'][k]), y_m=float(v['y_m'][k]),
                        vx_mps=float(v['vx_mps'][k]), vy_mps=float(v['vy_mps'][k]),
                        ax_mps2=float(v['ax_mps2'][k]), ay_mps2=float(v['ay_mps2'][k]),
                        length_m=float(v['length_m'][k]), width_m=float(v['width_m'][k]))


def leader_track(frames: np.ndarray, r: RoleArrays, k: int, h: int) -> np.ndarray | None:
    v = r.values
    return fill_track(frames, r.valid, v['x_m'], v['y_m'], v['vx_mps'], v['length_m'], k, h, DT_S)


def scene_from_snapshot(pair_id: str, index: int, t0_s: float, kind: str, ego: VehicleState,
                        obj: VehicleState, road: Road,
                        lead_target: tuple[float, float, float, float] | None,
                        lead_origin: tuple[float, float, float, float] | None,
                        n_t: int = SCENE_SAMPLES, dt_s: float = DT_S,
                        others: np.ndarray | None = None) -> Scene:
    """Online scene from one instant (core.scene.snapshot_scene with the bags' horizon)."""
    return snapshot_scene(pair_id, index, t0_s, kind, ego, obj, road, lead_target, lead_origin,
                          n_t, dt_s, others)


def messages_to_arrays(msgs: list[tuple[int, Any]], where: str
                       ) -> tuple[np.ndarray, np.ndarray, dict[str, RoleArrays], np.ndarray]:
    """Per-frame arrays from decoded SceneState messages (either reader's objects)."""
    n = len(msgs)
    frames = np.array([m.frame for _, m in msgs], dtype=np.int64)
    t_ns = np.array([t for t, _ in msgs], dtype=np.int64)
    if n and (np.diff(frames) <= 0).any():
        raise BagError(f'{where}: frames are not strictly increasing in the bag.')
    attr = {'ego': 'ego', 'object': 'object', 'lead_target': 'lead_target',
            'lead_origin': 'lead_origin'}
    roles = {}
    for role in ROLES:
        states = [getattr(m, attr[role]) for _, m in msgs]
        roles[role] = RoleArrays(
            ids=np.array([s.id for s in states], dtype=np.int64),
            valid=np.array([s.valid for s in states], dtype=bool),
            lane=np.array([s.lane for s in states], dtype=np.int64),
            values={f: np.array([getattr(s, f) for s in states], dtype=float)
                    for f in STATE_FIELDS})
    n_others = np.array([len(m.others) for _, m in msgs], dtype=np.int64)
    return frames, t_ns, roles, n_others


def load_pair(bag_dir: str | Path) -> LoadedPair:
    """Read a pair bag folder (rosbags AnyReader) and its pair.yaml into a LoadedPair."""
    bag_dir = Path(bag_dir)
    record = load_record(bag_dir)
    if record.n_scenes == 0:
        raise BagError(f'{bag_dir}: pair.yaml lists no scenes; the pair has no full 3 s '
                       'horizon and cannot be used.')
    msgs = read_messages(bag_dir)
    if len(msgs) != record.counts['messages']:
        raise BagError(f'{bag_dir}: the bag holds {len(msgs)} messages, pair.yaml says '
                       f'{record.counts["messages"]}; the bag is truncated. Convert it again.')
    frames, t_ns, roles, n_others = messages_to_arrays(msgs, str(bag_dir))
    m0 = msgs[0][1]
    road = Road(origin_center_y_m=m0.origin_center_y_m, target_center_y_m=m0.target_center_y_m,
                lane_width_m=m0.lane_width_m, origin_lane_end_x_m=m0.origin_lane_end_x_m,
                target_lane_end_x_m=m0.target_lane_end_x_m)
    return LoadedPair(record, bag_dir, frames, t_ns, roles, road, n_others)


def iter_pairs(path: str | Path) -> Iterator[LoadedPair]:
    """Every pair bag in a folder of bags (or the one pair folder given)."""
    for bag in find_pair_bags(Path(path)):
        yield load_pair(bag)


def iter_scenes(path: str | Path, split: str | None = None) -> Iterator[Scene]:
    """Every scene of every pair under `path` (optionally only 'train' or 'test')."""
    for pair in iter_pairs(path):
        yield from pair.scenes(split)


@dataclass(frozen=True)
class PlannedScene:
    """`plan_bag_scene`'s answer: the plan, its scene, where the weights came from and the
    number of object candidates."""

    plan: ScenePlan
    scene: Scene
    source: str
    n_obj: int


def plan_bag_scene(bag: Path, index: int, weights_path: Path | None = None,
                   core_config: Path | None = None, top_k: int = 5,
                   gate: bool = True) -> PlannedScene:
    """Plan scene `index` of a pair bag (core.plan.plan_prepared) with a weights file, or
    without one the documented default weights (core.game.default_weights) with feature
    scales over all scenes of the pair. The prejudice uses the logged object motion."""
    import torch

    from comm_planner.core.features import compute_features, feature_scales
    from comm_planner.core.game import default_weights
    from comm_planner.core.plan import plan_prepared, prepare_scene
    from comm_planner.io.model import load_core_config, load_model

    torch.set_num_threads(1)   # small tensors: threads only add overhead (bench/bench_game.py)
    core_cfg = load_core_config(core_config)
    pair = load_pair(bag)
    scene = pair.scene(index)
    if weights_path is not None:
        m = load_model(weights_path, core_cfg)
        weights, core_cfg, scales = m.weights, m.core, m.scales
        source = f'{weights_path} (model {m.file.model}), scales from the file'
    else:
        weights = default_weights()
        log.info('computing feature scales over the %d scenes of %s', pair.n_scenes,
                 pair.pair_id)
        scales = feature_scales([compute_features(pair.scene(i), core_cfg.lattice,
                                                  core_cfg.features)
                                 for i in range(pair.n_scenes)])
        source = (f'built-in defaults (core.game.default_weights), scales over the '
                  f'{pair.n_scenes} scenes of {pair.pair_id}')
    prep = prepare_scene(scene, core_cfg, scales)
    plan = plan_prepared(prep, weights, core_cfg.game, observed_obj=prep.features.human_obj,
                         top_k=top_k, safety=core_cfg.safety if gate else None,
                         choice=core_cfg.planner.choice)
    return PlannedScene(plan, scene, source, prep.tensors.n_obj)
