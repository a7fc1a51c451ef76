"""Lane-change interaction pairs: finding them, smoothing, scene cutting and the train/test split.

A pair (paper sections 3-1, 5-1): the ego changes lane; the object is the follower in the target
lane at the crossing; the leaders are the ego's leaders in the target lane (FV2) and in the
origin lane (FV1). The window is up to 10 s before and 5 s after the crossing; it is cut into up
to 50 three-second scenes (31 samples at 10 Hz), evenly spread over the starts that leave a full
horizon, and the scenes are split 70/30 train/test with a seeded generator per pair.

Symbols: k frame index within the window; f_c crossing frame (first frame in the target lane);
N_H = 31 samples per scene (3 s); SG Savitzky-Golay filter (window 21 samples = 2.1 s, order 3)
giving smoothed x, y and their first/second derivatives vx, vy, ax, ay [m, m/s, m/s^2].
"""
from __future__ import annotations

import zlib
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import savgol_filter

from comm_planner.errors import InputDataError
from comm_planner.io import ngsim
from comm_planner.io.ngsim import Rejects, Tracks
from comm_planner.io.ngsim_extract import ExtractPair
from comm_planner.io.sites import (
    DEFAULT_LENGTH_M, DEFAULT_WIDTH_M, SITES, SiteLayout, layout_for,
)

DT_S = 0.1                # [s] NGSIM frame period
SCENE_SAMPLES = 31        # N_H: samples per 3 s scene (k .. k+30)
MAX_SCENES = 50           # scenes per pair (paper)
TRAIN_SHARE = 0.7
PRE_FRAMES = 100          # 10 s before the crossing
POST_FRAMES = 50          # 5 s after
SG_WINDOW = 21            # samples
SG_ORDER = 3
HOLD_FRAMES = 10          # a lane must hold 1.0 s on each side of a change (official data)
OTHERS_RANGE_M = 100.0    # [m] |x - x_ego| for the `others` of a frame
ROLES = ('ego', 'object', 'lead_target', 'lead_origin')
SERIES_FIELDS = ('x_m', 'y_m', 'vx_mps', 'vy_mps', 'ax_mps2', 'ay_mps2', 'x_raw_m', 'y_raw_m',
                 'v_raw_mps', 'a_raw_mps2', 'length_m', 'width_m')


# ----------------------------------------------------------------------------- smoothing
def smooth_track(frames: np.ndarray, x: np.ndarray, y: np.ndarray,
                 rejects: Rejects | None = None, where: str = '') -> dict[str, np.ndarray]:
    """Savitzky-Golay smoothing of one vehicle's positions, per gap-free segment.

    frames: (n,) sorted Frame_IDs; x, y: (n,) raw positions [m]. Returns x_m, y_m, vx_mps,
    vy_mps, ax_mps2, ay_mps2, each (n,). A segment shorter than 21 samples uses the largest
    odd window it holds (order min(3, window - 1)); one of 1-2 samples keeps the raw positions
    with finite-difference (or zero) derivatives. Frame gaps split segments (counted).
    """
    n = len(frames)
    out = {k: np.empty(n) for k in ('x_m', 'y_m', 'vx_mps', 'vy_mps', 'ax_mps2', 'ay_mps2')}
    cuts = np.flatnonzero(np.diff(frames) != 1) + 1
    if rejects is not None and len(cuts):
        rejects.add('repaired: frame gap (track smoothed in separate segments)', len(cuts), where)
    for seg in np.split(np.arange(n), cuts):
        m = len(seg)
        for name, raw in (('x', x[seg]), ('y', y[seg])):
            if m >= 3:
                w = min(SG_WINDOW, m if m % 2 else m - 1)
                order = min(SG_ORDER, w - 1)
                pos = savgol_filter(raw, w, order, deriv=0, mode='interp')
                vel = savgol_filter(raw, w, order, deriv=1, delta=DT_S, mode='interp')
                acc = (savgol_filter(raw, w, order, deriv=2, delta=DT_S, mode='interp')
                       if order >= 2 else np.zeros(m))
            else:
                pos = raw.astype(float)
                vel = (np.gradient(raw, DT_S) if m == 2 else np.zeros(m))
                acc = np.zeros(m)
            out[f'{name}_m'][seg] = pos
            out[f'v{name}_mps'][seg] = vel
            out[f'a{name}_mps2'][seg] = acc
    return out


# ----------------------------------------------------------------------------- pair data
@dataclass
class PairSpec:
    """What defines a pair before its rows are gathered."""

    pair_id: str
    site: str
    layout: str
    period: str
    kind: str
    ego_id: int
    object_id: int
    lead_target_id: int
    lead_origin_id: int
    origin_lane: int
    target_lane: int
    direction: str
    cross_frame: int
    start_frame: int
    end_frame: int
    source_files: list[str]
    notes: str = ''
    ambiguous: bool = False
    source_format: str = 'pair-extract'


@dataclass
class Series:
    """One vehicle over the pair's frames (n,); invalid frames hold NaN."""

    vid: int
    valid: np.ndarray
    lane: np.ndarray
    values: dict[str, np.ndarray]
    size_assumed: bool = False
    rows: np.ndarray | None = None   # source row indices of the valid entries


@dataclass
class SceneCut:
    index: int
    start_frame: int
    start_stamp_ns: int
    split: str


@dataclass
class BuiltPair:
    """A pair built from the tracks, in memory: the roles' smoothed series over the window, the
    further vehicles, the road and the scene cuts (what one pair bag is written from)."""

    spec: PairSpec
    frames: np.ndarray            # (n,) ego frames of the window
    t_ns: np.ndarray              # (n,) log stamps [ns]
    roles: dict[str, Series]
    others_k: np.ndarray          # (m,) frame index of each `others` entry
    others: Series                # (m,) flattened further vehicles (vid per entry in `lane`?)
    others_vid: np.ndarray        # (m,)
    road: dict[str, float]
    lane_end_source: str
    scenes: list[SceneCut] = field(default_factory=list)
    n_valid_starts: int = 0


def _group_index(tracks: Tracks) -> dict[tuple[int, int], np.ndarray]:
    """(period code, vid) -> row indices sorted by frame."""
    c = tracks.cols
    order = np.lexsort((c['frame'], c['vid'], c['period']))
    p, v = c['period'][order], c['vid'][order]
    cut = np.flatnonzero((np.diff(p) != 0) | (np.diff(v) != 0)) + 1
    groups: dict[tuple[int, int], np.ndarray] = {}
    for seg in np.split(order, cut):
        if len(seg):
            groups[(int(c['period'][seg[0]]), int(c['vid'][seg[0]]))] = seg
    return groups


class TrackIndex:
    """Per-vehicle access to a Tracks table, with smoothed kinematics computed once."""

    def __init__(self, tracks: Tracks, rejects: Rejects) -> None:
        self.tracks = tracks
        self.rejects = rejects
        self.groups = _group_index(tracks)
        self._smooth: dict[tuple[int, int], dict[str, np.ndarray]] = {}
        c = tracks.cols
        self._by_time = np.lexsort((c['frame'], c['period']))   # rows by (period, frame)
        self._time_key = (c['period'][self._by_time].astype(np.int64) * (1 << 40)
                          + c['frame'][self._by_time])
        self.used = np.zeros(len(tracks), bool)   # rows that went into a written pair

    def rows_between(self, period: int, lo: int, hi: int) -> np.ndarray:
        """Row indices of every vehicle of `period` with lo <= frame <= hi."""
        base = int(period) * (1 << 40)
        a = int(np.searchsorted(self._time_key, base + lo, side='left'))
        b = int(np.searchsorted(self._time_key, base + hi, side='right'))
        return self._by_time[a:b]

    def rows(self, period: int, vid: int) -> np.ndarray | None:
        return self.groups.get((period, vid))

    def smoothed(self, period: int, vid: int) -> dict[str, np.ndarray]:
        key = (period, vid)
        if key not in self._smooth:
            idx = self.groups[key]
            c = self.tracks.cols
            where = f'{self.tracks.periods[period]} vehicle {vid}'
            self._smooth[key] = smooth_track(c['frame'][idx], c['x_m'][idx], c['y_m'][idx],
                                             self.rejects, where)
        return self._smooth[key]

    def series(self, period: int, vid: int, frames: np.ndarray) -> Series:
        """The vehicle's states at `frames` (NaN / invalid where it has no row)."""
        n = len(frames)
        vals = {k: np.full(n, np.nan) for k in SERIES_FIELDS}
        lane = np.zeros(n, np.int64)
        valid = np.zeros(n, bool)
        idx = self.rows(period, vid) if vid > 0 else None
        assumed = False
        rows = np.zeros(0, np.int64)
        if idx is not None:
            c = self.tracks.cols
            vf = c['frame'][idx]
            pos = np.searchsorted(vf, frames)
            pos_c = np.minimum(pos, len(vf) - 1)
            hit = vf[pos_c] == frames
            rows = idx[pos_c[hit]]
            sm = self.smoothed(period, vid)
            for k in ('x_m', 'y_m', 'vx_mps', 'vy_mps', 'ax_mps2', 'ay_mps2'):
                vals[k][hit] = sm[k][pos_c[hit]]
            vals['x_raw_m'][hit] = c['x_m'][rows]
            vals['y_raw_m'][hit] = c['y_m'][rows]
            vals['v_raw_mps'][hit] = c['v_mps'][rows]
            vals['a_raw_mps2'][hit] = c['a_mps2'][rows]
            length = c['length_m'][rows]
            width = c['width_m'][rows]
            sa = self.tracks.size_assumed[rows]
            assumed = bool(sa.any())
            vals['length_m'][hit] = np.where(sa, DEFAULT_LENGTH_M, length)
            vals['width_m'][hit] = np.where(sa, DEFAULT_WIDTH_M, width)
            lane[hit] = c['lane'][rows]
            valid = hit
        return Series(vid, valid, lane, vals, assumed, rows)


def cut_scenes(pair_id: str, frames: np.ndarray, t_ns: np.ndarray, ego_valid: np.ndarray,
               obj_valid: np.ndarray, seed: int) -> tuple[list[SceneCut], int]:
    """Up to MAX_SCENES scene starts, evenly spread, each with a full gap-free 3 s horizon.

    A start k is usable when the ego and the object both have all 31 frames k .. k+30. The
    split gives round(0.7 n) scenes to train, chosen by np.random.default_rng([seed,
    crc32(pair_id)]) (reproducible per pair, independent of the other pairs).
    Returns (scenes, number of usable starts).
    """
    n = len(frames)
    h = SCENE_SAMPLES - 1
    if n < SCENE_SAMPLES:
        return [], 0
    ok = ego_valid & obj_valid
    csum = np.concatenate([[0], np.cumsum(ok)])
    k = np.arange(n - h)
    full = (csum[k + SCENE_SAMPLES] - csum[k] == SCENE_SAMPLES) & (frames[k + h] - frames[k] == h)
    starts = k[full]
    if len(starts) == 0:
        return [], 0
    if len(starts) > MAX_SCENES:
        pick = np.unique(np.round(np.linspace(0, len(starts) - 1, MAX_SCENES)).astype(int))
        chosen = starts[pick]
    else:
        chosen = starts
    n_sc = len(chosen)
    rng = np.random.default_rng([seed, zlib.crc32(pair_id.encode())])
    n_train = int(round(TRAIN_SHARE * n_sc))
    train = np.zeros(n_sc, bool)
    train[rng.permutation(n_sc)[:n_train]] = True
    scenes = [SceneCut(i, int(frames[s]), int(t_ns[s]), 'train' if train[i] else 'test')
              for i, s in enumerate(chosen)]
    return scenes, int(len(starts))


def build_pair(spec: PairSpec, index: TrackIndex, seed: int, rejects: Rejects,
               observed_ends: dict[int, float] | None = None) -> BuiltPair | None:
    """Gather a pair's rows, smooth them, fix the road geometry and cut the scenes.

    Returns None (and counts the reason) when the pair cannot give a single full scene.
    """
    tracks = index.tracks
    pcode = tracks.periods.index(spec.period)
    ego_idx = index.rows(pcode, spec.ego_id)
    if ego_idx is None:
        rejects.add('rejected pair: ego has no rows', 1, spec.pair_id)
        return None
    c = tracks.cols
    ef = c['frame'][ego_idx]
    frames = ef[(ef >= spec.start_frame) & (ef <= spec.end_frame)]
    expected = spec.end_frame - spec.start_frame + 1
    if len(frames) < expected:
        rejects.add('repaired: ego frame missing inside the window (no message)',
                    expected - len(frames), spec.pair_id)
    if len(frames) == 0:
        rejects.add('rejected pair: no ego rows in the window', 1, spec.pair_id)
        return None
    rows = ego_idx[np.isin(ef, frames)]
    t_ns = c['t_ms'][rows].astype(np.int64) * 1_000_000
    roles = {
        'ego': index.series(pcode, spec.ego_id, frames),
        'object': index.series(pcode, spec.object_id, frames),
        'lead_target': index.series(pcode, spec.lead_target_id, frames),
        'lead_origin': index.series(pcode, spec.lead_origin_id, frames),
    }
    if not roles['object'].valid.any():
        rejects.add('rejected pair: object has no rows in the window', 1, spec.pair_id)
        return None
    # further vehicles near the ego, per frame (all rows of the period at the window's frames)
    role_ids = {spec.ego_id, spec.object_id, spec.lead_target_id, spec.lead_origin_id}
    in_period = index.rows_between(pcode, int(frames[0]), int(frames[-1]))
    cand = in_period[~np.isin(c['vid'][in_period], list(role_ids))]
    kpos = np.searchsorted(frames, c['frame'][cand])
    kpos_c = np.minimum(kpos, len(frames) - 1)
    at_frame = frames[kpos_c] == c['frame'][cand]
    cand, kpos_c = cand[at_frame], kpos_c[at_frame]
    near = np.abs(c['x_m'][cand] - roles['ego'].values['x_raw_m'][kpos_c]) <= OTHERS_RANGE_M
    cand, kpos_c = cand[near], kpos_c[near]
    order = np.lexsort((c['vid'][cand], kpos_c))
    cand, kpos_c = cand[order], kpos_c[order]
    o_vals = {k: np.full(len(cand), np.nan) for k in SERIES_FIELDS}
    o_lane = c['lane'][cand].astype(np.int64)
    o_vid = c['vid'][cand].astype(np.int64)
    for vid in np.unique(o_vid):
        sel = np.flatnonzero(o_vid == vid)
        s = index.series(pcode, int(vid), frames[kpos_c[sel]])
        for k in SERIES_FIELDS:
            o_vals[k][sel] = s.values[k]
    others = Series(0, np.ones(len(cand), bool), o_lane, o_vals)
    layout = SITES[spec.layout]
    road, end_source = road_geometry(layout, spec.origin_lane, spec.target_lane, observed_ends)
    scenes, n_starts = cut_scenes(spec.pair_id, frames, t_ns, roles['ego'].valid,
                                  roles['object'].valid, seed)
    if not scenes:
        rejects.add('rejected pair: no full 3 s scene (ego and object over 31 frames)', 1,
                    spec.pair_id)
        return None
    for s in roles.values():
        index.used[s.rows] = True
    index.used[cand] = True
    return BuiltPair(spec, frames, t_ns, roles, kpos_c.astype(np.int64), others, o_vid, road,
                    end_source, scenes, n_starts)


def road_geometry(layout: SiteLayout, origin: int, target: int,
                  observed_ends: dict[int, float] | None) -> tuple[dict[str, float], str]:
    """Lane geometry of a change origin -> target from the site table (sites.py)."""
    road = {
        'origin_center_y_m': layout.centre(origin),
        'target_center_y_m': layout.centre(target),
        'lane_width_m': layout.width(origin, target),
        'origin_lane_end_x_m': layout.lane_end(origin, observed_ends),
        'target_lane_end_x_m': layout.lane_end(target, observed_ends),
    }
    if origin in layout.lane_end_x_m or target in layout.lane_end_x_m:
        source = 'site table'
    elif (origin in layout.observed_end_lanes or target in layout.observed_end_lanes) and \
            observed_ends:
        source = 'observed (largest Local_Y seen in that lane in the period)'
    else:
        source = 'through lanes'
    return road, source


# ----------------------------------------------------------------------------- pair extract
def specs_from_extract(pairs: list[ExtractPair], tracks: Tracks, source_files: list[str],
                       rejects: Rejects) -> list[PairSpec]:
    """The given pairs of a pair-extract folder as PairSpecs (validated against the tracks)."""
    specs = []
    for p in pairs:
        if p.period not in tracks.periods:
            rejects.add('rejected pair: its period has no rows in tracks', 1, p.pair_id)
            continue
        layout = layout_for(p.site, p.period)
        for lane in (p.origin_lane, p.target_lane):
            if lane not in layout.centres_m:
                raise InputDataError(f'pair {p.pair_id} (pairs.csv line {p.line}): lane {lane} '
                                     f'is not in the {layout.name} layout.')
        specs.append(PairSpec(
            pair_id=p.pair_id, site=p.site, layout=layout.name, period=p.period, kind=p.kind,
            ego_id=p.ego_id, object_id=p.object_id, lead_target_id=p.lead_target_id,
            lead_origin_id=p.lead_origin_id, origin_lane=p.origin_lane,
            target_lane=p.target_lane, direction=p.direction, cross_frame=p.cross_frame,
            start_frame=p.start_frame, end_frame=p.end_frame, source_files=source_files,
            notes=p.notes, ambiguous=p.ambiguous, source_format='pair-extract'))
    return specs


# ----------------------------------------------------------------------------- official data
def lateral_lane(layout: SiteLayout, lane: np.ndarray) -> np.ndarray:
    """US-101 lanes 6/7/8 are one lateral lane (on-ramp -> auxiliary -> off-ramp chain)."""
    if layout.name == 'us-101':
        return np.where(lane >= 6, 6, lane)
    return lane


@dataclass
class PeriodCounts:
    """What pair finding saw in one period: lane changes and what became of them."""

    lane_changes: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    pairs: Counter[str] = field(default_factory=Counter)   # kind -> pairs found


def _counts(per_period: dict[int, PeriodCounts], code: int) -> PeriodCounts:
    pc = per_period.get(code)
    if pc is None:
        pc = per_period[code] = PeriodCounts()
    return pc


def group_order(tracks: Tracks) -> np.ndarray:
    """Row indices sorted by (period, vid, frame) (one int64 key where the values fit)."""
    c = tracks.cols
    key = ngsim.row_key(c['period'], c['vid'], c['frame'])
    if key is None:
        return np.lexsort((c['frame'], c['vid'], c['period']))
    return np.argsort(key, kind='stable')


def _runs(link: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last index of the run of each row; link[j] joins rows j and j + 1."""
    rid = np.r_[0, np.cumsum(~link)]
    starts = np.flatnonzero(np.r_[True, ~link])
    ends = np.flatnonzero(np.r_[~link, True])
    return starts[rid], ends[rid]


def find_pairs(tracks: Tracks, layout: SiteLayout, rejects: Rejects,
               source_files: list[str], order: np.ndarray | None = None,
               per_period: dict[int, PeriodCounts] | None = None) -> list[PairSpec]:
    """Lane-change interaction pairs in official NGSIM rows (Lane_ID, Preceding, Following).

    A change is a step of the lateral lane by one between consecutive frames with the lane held
    for HOLD_FRAMES (1.0 s) on both sides. Object = the ego's `Following` at the crossing frame
    f_c (the follower in the target lane); lead_target = `Preceding` at f_c; lead_origin =
    `Preceding` at f_c - 1. Kind: mandatory when the origin lane is one of the site's ending
    lanes (US-101: 6 aux, 7 on-ramp; I-80: 7 on-ramp).

    Vectorised over every vehicle of every period: rows sorted by (period, vid, frame), runs of
    consecutive frames and of a constant lateral lane found with array differences, the window
    [f_c - 10 s, f_c + 5 s] clipped to the consecutive run. `order` is group_order(tracks) when
    known; `per_period` (period code -> PeriodCounts) receives the counts of each period.
    """
    c = tracks.cols
    if order is None:
        order = group_order(tracks)
    n = len(order)
    if n < 2:
        return []
    p, vid, fr = c['period'][order], c['vid'][order], c['frame'][order]
    lane = c['lane'][order]
    lat = lateral_lane(layout, lane)
    same_v = (p[1:] == p[:-1]) & (vid[1:] == vid[:-1])          # row j+1 continues row j's vehicle
    consec = same_v & (fr[1:] - fr[:-1] == 1)                    # ... at the next frame
    same_lat = consec & (lat[1:] == lat[:-1])
    cstart, cend = _runs(consec)      # run of consecutive frames of one vehicle at each row
    lstart, lend = _runs(same_lat)    # ... that also keeps its lateral lane
    steps = np.flatnonzero(consec & (lat[1:] != lat[:-1])) + 1   # i: first row in the new lane
    prev = steps - 1
    jump = np.abs(lat[steps].astype(np.int64) - lat[prev]) != 1
    held = (prev - lstart[prev] >= HOLD_FRAMES - 1) & (lend[steps] - steps >= HOLD_FRAMES - 1)
    obj = c['following'][order[steps]]
    okey = ngsim.row_key(p[steps], obj, np.zeros(len(steps), np.int64))
    vkey = ngsim.row_key(p, vid, np.zeros(n, np.int64))
    if okey is None or vkey is None:
        have = set(zip(p.tolist(), vid.tolist()))
        obj_rows = np.fromiter(((a, b) in have for a, b in zip(p[steps].tolist(),
                                                               obj.tolist())), bool, len(steps))
    else:
        uk = np.unique(vkey)
        pos = np.minimum(np.searchsorted(uk, okey), len(uk) - 1)
        obj_rows = uk[pos] == okey
    reason = np.full(len(steps), '', object)
    reason[~obj_rows] = 'rejected pair: follower has no rows'
    reason[obj <= 0] = 'rejected pair: no follower in the target lane at the crossing'
    reason[~held] = 'rejected lane change: lane not held 1.0 s on both sides'
    reason[jump] = 'rejected lane change: lane jump of more than one lane'
    period_names = tracks.periods
    for r in np.unique(reason[reason != '']):
        sel = np.flatnonzero(reason == r)
        i = steps[sel[0]]
        rejects.add(str(r), len(sel), f'{period_names[p[i]]} vehicle {vid[i]} frame {fr[i]}')
        if per_period is not None:
            for code, k in zip(*np.unique(p[steps[sel]], return_counts=True)):
                _counts(per_period, int(code)).rejected[str(r)] += int(k)
    if per_period is not None:
        for code, k in zip(*np.unique(p[steps], return_counts=True)):
            _counts(per_period, int(code)).lane_changes += int(k)
    ok = np.flatnonzero(reason == '')
    st = steps[ok]
    seg_lo = np.maximum(cstart[st], st - PRE_FRAMES)
    seg_hi = np.minimum(cend[st], st + POST_FRAMES)
    ch = np.r_[0, np.cumsum(same_v & (lat[1:] != lat[:-1]))]   # lane changes up to each row
    again = ch[seg_hi] - ch[seg_lo] > 1
    specs: list[PairSpec] = []
    for i, lo, hi, amb, rc, rb in zip(st.tolist(), seg_lo.tolist(), seg_hi.tolist(),
                                      again.tolist(), order[st].tolist(), order[st - 1].tolist()):
        origin, target = int(lane[i - 1]), int(lane[i])
        kind = layout.kind_of(origin)
        period = period_names[p[i]]
        v = int(vid[i])
        specs.append(PairSpec(
            pair_id=_official_pair_id(tracks.site, period, v, int(fr[i])),
            site=tracks.site, layout=layout.name, period=period, kind=kind, ego_id=v,
            object_id=int(c['following'][rc]), lead_target_id=int(c['preceding'][rc]),
            lead_origin_id=int(c['preceding'][rb]), origin_lane=origin, target_lane=target,
            direction='left' if lat[i] < lat[i - 1] else 'right', cross_frame=int(fr[i]),
            start_frame=int(fr[lo]), end_frame=int(fr[hi]), source_files=source_files,
            notes='ego changes lane again inside the window' if amb else '',
            ambiguous=amb, source_format='ngsim-official'))
        if per_period is not None:
            _counts(per_period, int(p[i])).pairs[kind] += 1
    return specs


def _official_pair_id(site: str, period: str, vid: int, frame: int) -> str:
    clean = ''.join(ch if ch.isalnum() else '-' for ch in f'{site}_{period}')
    return f'{clean}_v{vid}_f{frame}'


def scan_x(x_m: np.ndarray) -> np.ndarray:
    """Local_Y as the pass-1 scan has always kept it (float32): lane ends and the neighbour
    margin are computed from these values, so the bags stay what they were."""
    return x_m.astype(np.float32).astype(np.float64)


def observed_lane_ends(tracks: Tracks, layout: SiteLayout) -> dict[int, dict[int, float]]:
    """period code -> {lane: largest Local_Y seen in that lane} for the layout's ending lanes."""
    c = tracks.cols
    out: dict[int, dict[int, float]] = {}
    for lane in layout.observed_end_lanes:
        sel = np.flatnonzero(c['lane'] == lane)
        if not len(sel):
            continue
        codes, inv = np.unique(c['period'][sel], return_inverse=True)
        top = np.full(len(codes), -np.inf)
        np.maximum.at(top, inv, scan_x(c['x_m'][sel]))
        for code, x in zip(codes.tolist(), top.tolist()):
            out.setdefault(int(code), {})[lane] = float(x)
    return out
