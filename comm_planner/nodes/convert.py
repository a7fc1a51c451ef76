"""Conversions between ROS messages and the core's objects, and generic message helpers.

The only place (with the node modules) that knows both the message classes and the core:
SceneState -> core Scene (via comm_planner.io.scenes' online builder), core ScenePlan -> Decision,
planes -> CommPlanes, beliefs -> Beliefs, and any message -> plain dict / YAML (for `echo`,
because rosidl_runtime_py is not on PyPI).

Symbols: theta_md (object's belief over the ego's mandatory-LC preference, 6 bins over [0, 9]),
theta_thwf (ego's belief over the object's headway preference, 4 bins over [-4, 0]).
"""
from __future__ import annotations

import array
import dataclasses
import hashlib
import importlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

if TYPE_CHECKING:
    from comm_planner.core.features import FeatureConfig, SceneFeatures
    from comm_planner.core.game import GameConfig, Weights
    from comm_planner.core.lattice import LatticeConfig
    from comm_planner.core.plan import CoreConfig, ScenePlan
    from comm_planner.core.scene import Road, Scene, VehicleState


# -- generic message helpers -------------------------------------------------------------------
def message_class(type_name: str) -> type:
    """'pkg/msg/Name' (or 'pkg/Name') -> the Python message class."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'not a message type name: {type_name!r} (want pkg/msg/Name).')
    try:
        module = importlib.import_module(f'{parts[0]}.{parts[1]}')
        return getattr(module, parts[2])
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'unknown message type {type_name!r}: {exc}') from exc


def msg_to_dict(msg: Any) -> Any:
    """A ROS message (nested) -> plain Python (dicts, lists, floats, ints, str)."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {name: msg_to_dict(getattr(msg, name))
                for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple, array.array)):
        return [msg_to_dict(v) for v in msg]
    if isinstance(msg, np.ndarray):
        return [msg_to_dict(v) for v in msg.tolist()]
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if isinstance(msg, np.generic):
        return msg.item()
    return msg


def msg_to_yaml(msg: Any) -> str:
    """YAML text of a message as `ros2 topic echo` prints it (nan/inf spelt .nan/.inf)."""
    return yaml.safe_dump(msg_to_dict(msg), sort_keys=False, default_flow_style=None,
                          width=99)


def finite_or_nan(x: float) -> float:
    return float(x) if math.isfinite(x) else math.nan


# -- input checks ------------------------------------------------------------------------------
# Plausibility limits of a scene state (beyond them the state is a sensor / log error).
SPEED_RANGE_MPS = (-1.0, 70.0)      # longitudinal speed [m/s]
LAT_SPEED_LIMIT_MPS = 10.0          # |vy| [m/s]
ACCEL_LIMIT_MPS2 = 20.0             # |ax|, |ay| [m/s^2]
POSITION_LIMIT_M = 1.0e6            # |x|, |y| [m]
LANE_WIDTH_RANGE_M = (2.0, 7.0)     # [m]
SIZE_RANGE_M = (0.5, 30.0)          # vehicle length / width [m]


def check_vehicle(v: Any, what: str) -> str:
    """Reason why vehicle state `v` (VehicleState msg) cannot be planned with ('' if fine)."""
    if not v.valid:
        return f'{what} missing (valid=false)'
    for name in ('x_m', 'y_m', 'vx_mps', 'vy_mps', 'ax_mps2', 'ay_mps2', 'length_m', 'width_m'):
        value = getattr(v, name)
        if not math.isfinite(value):
            return f'{what}.{name} is {value}'
    if abs(v.x_m) > POSITION_LIMIT_M or abs(v.y_m) > POSITION_LIMIT_M:
        return f'{what} position ({v.x_m:.1f}, {v.y_m:.1f}) m out of range'
    if not SPEED_RANGE_MPS[0] <= v.vx_mps <= SPEED_RANGE_MPS[1]:
        return f'{what}.vx_mps = {v.vx_mps:.2f} outside {SPEED_RANGE_MPS} m/s'
    if abs(v.vy_mps) > LAT_SPEED_LIMIT_MPS:
        return f'{what}.vy_mps = {v.vy_mps:.2f} beyond +-{LAT_SPEED_LIMIT_MPS} m/s'
    if max(abs(v.ax_mps2), abs(v.ay_mps2)) > ACCEL_LIMIT_MPS2:
        return f'{what} acceleration ({v.ax_mps2:.1f}, {v.ay_mps2:.1f}) m/s^2 beyond ' \
               f'+-{ACCEL_LIMIT_MPS2}'
    for name in ('length_m', 'width_m'):
        value = getattr(v, name)
        if not SIZE_RANGE_M[0] <= value <= SIZE_RANGE_M[1]:
            return f'{what}.{name} = {value:.2f} outside {SIZE_RANGE_M} m'
    return ''


def check_state(msg: Any) -> str:
    """Reason why a SceneState cannot be planned with ('' if fine). Missing leaders are fine."""
    if msg.kind not in ('mandatory', 'discretionary'):
        return f'kind {msg.kind!r} is neither mandatory nor discretionary'
    for what in ('ego', 'object'):
        reason = check_vehicle(getattr(msg, what), what)
        if reason:
            return reason
    for what in ('lead_target', 'lead_origin'):
        v = getattr(msg, what)
        if v.valid:
            reason = check_vehicle(v, what)
            if reason:
                return reason
    for name in ('origin_center_y_m', 'target_center_y_m', 'lane_width_m'):
        if not math.isfinite(getattr(msg, name)):
            return f'{name} is {getattr(msg, name)}'
    if not LANE_WIDTH_RANGE_M[0] <= msg.lane_width_m <= LANE_WIDTH_RANGE_M[1]:
        return f'lane_width_m = {msg.lane_width_m:.2f} outside {LANE_WIDTH_RANGE_M} m'
    if msg.origin_center_y_m == msg.target_center_y_m:
        return 'origin and target lane centres coincide'
    for name in ('origin_lane_end_x_m', 'target_lane_end_x_m'):
        value = getattr(msg, name)
        if math.isnan(value) or value == -math.inf:
            return f'{name} is {value} (use +inf for a through lane)'
    return ''


NEW_TIMELINE_GRACE = 10   # at most this many states in a row go unjudged against the clock
CLOCK_NEAR_S = 2.0        # a state within this of its pair's previous one continues the pair


class Timeline:
    """Whether a node should compare a scene state's stamp with its (sim) clock.

    /clock and scene_state are separate topics with no ordering between them. When a replay
    moves on to the next pair (or loops back), it publishes that pair's /clock first; a node
    can process it before the last scene states of the previous pair, and the first state of
    the new pair can arrive while the clock still shows the previous pair's time. Either way
    the clock is minutes away from a stamp that is perfectly in sequence, and the state would be
    refused as 'from the future' or as stale although nothing is wrong (always the last state of
    a pair or the first of the next).

    So a state is not compared with the clock when it is the first of a pair, or when it
    continues its pair's own sequence (newer than the pair's previous state by at most
    CLOCK_NEAR_S) while the clock is farther than that from it: then the clock, not the stamp,
    is on another timeline, and the state's age is judged by the time since receipt. At most
    NEW_TIMELINE_GRACE states in a row go unjudged; after that (a clock that stays off the
    stamps) every state is judged. A stamp that jumps ahead of its own pair (10 s, say) is
    judged, and refused if it is ahead of the clock.
    """

    def __init__(self) -> None:
        self.pair_id: str | None = None
        self.last_ns = 0
        self.unjudged = 0

    def judge(self, msg: Any, now_ns: int, tolerance_s: float) -> bool:
        """True: compare msg's stamp with the clock (now_ns). Call once per received state."""
        t_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        near_ns = max(CLOCK_NEAR_S, tolerance_s) * 1e9
        if msg.pair_id != self.pair_id:
            self.pair_id, self.last_ns, self.unjudged = msg.pair_id, t_ns, 1
            return False
        continues = 0 < t_ns - self.last_ns <= CLOCK_NEAR_S * 1e9
        self.last_ns = max(self.last_ns, t_ns)
        if continues and abs(now_ns - t_ns) > near_ns and self.unjudged < NEW_TIMELINE_GRACE:
            self.unjudged += 1
            return False
        self.unjudged = 0
        return True


def check_stamp(t_ns: int, last_ns: int | None, same_pair: bool, now_ns: int | None,
                future_tolerance_s: float) -> str:
    """Reason to reject a message stamped `t_ns` ('' to accept).

    now_ns: the node clock (None: do not compare stamps with the clock). A stamp more than
    `future_tolerance_s` ahead of the clock is 'from the future'. A stamp not newer than the
    newest accepted one of the same pair is 'out of order', unless the clock itself went back
    behind that stamp (a replay that restarted or looped: accepted, history starts afresh).
    """
    if now_ns is not None and t_ns > now_ns + future_tolerance_s * 1e9:
        return (f'from the future: stamp {(t_ns - now_ns) * 1e-9:.2f} s ahead of the clock '
                f'(> future_tolerance_s {future_tolerance_s})')
    if last_ns is not None and t_ns <= last_ns:
        restarted = now_ns is not None and now_ns < last_ns
        if (same_pair or now_ns is not None) and not restarted:
            return (f'out of order: stamp {(last_ns - t_ns) * 1e-9:.2f} s older than the newest '
                    'accepted one')
    return ''


# -- beliefs -------------------------------------------------------------------------------------
def _log(p: np.ndarray) -> Any:
    import torch
    with np.errstate(divide='ignore'):
        return torch.as_tensor(np.log(np.asarray(p, dtype=np.float64)))


def entropy_nats(p: np.ndarray) -> float:
    """H(p) [nats] by the core's info.entropy (zero mass handled there)."""
    from comm_planner.core import info
    return float(info.entropy(_log(p)))


def kl_nats(p: np.ndarray, q: np.ndarray) -> float:
    """KL(p || q) [nats] by the core's info.kl."""
    from comm_planner.core import info
    return float(info.kl(_log(p), _log(q)))


def belief_msg(name: str, centers: np.ndarray, edges: np.ndarray, prior: np.ndarray,
               posterior: np.ndarray, kl: float | None = None) -> Any:
    """Belief message of one histogram; kl defaults to KL(posterior || prior)."""
    from comm_planner_msgs.msg import Belief
    b = Belief()
    b.name = name
    b.bin_centers = [float(x) for x in centers]
    b.bin_edges = [float(x) for x in edges]
    b.prior = [float(x) for x in prior]
    b.posterior = [float(x) for x in posterior]
    b.kl_nats = float(kl_nats(posterior, prior) if kl is None else kl)
    b.entropy_nats = entropy_nats(posterior)
    return b


def check_belief(b: Any, n_bins: int, what: str) -> str:
    """Reason why a Belief message is unusable ('' if fine)."""
    for name in ('prior', 'posterior'):
        p = np.asarray(getattr(b, name), dtype=float)
        if p.shape != (n_bins,):
            return f'{what}.{name} has {p.size} bins, the game has {n_bins}'
        if not np.isfinite(p).all() or (p < 0).any() or abs(p.sum() - 1.0) > 1e-6:
            return f'{what}.{name} is not a probability vector'
    return ''


# -- the model the planner and the belief updater play ---------------------------------------
@dataclass
class Model:
    """Weights file + core configuration, loaded once per node."""

    path: str
    name: str
    weights_id: str
    weights: Weights
    game: GameConfig
    lattice: LatticeConfig
    features: FeatureConfig
    scales: np.ndarray    # (9,)
    theta_sc: np.ndarray  # (4,) as used (after any override)
    core: CoreConfig      # its `safety`: the gate as used
    theta_sc_overridden: bool = False   # theta_pride / theta_inquiry set apart from the file

    @property
    def n_ego(self) -> int:
        return len(self.lattice.ego_lateral_fractions) * len(self.lattice.ego_speed_offsets_mps)

    @property
    def n_obj(self) -> int:
        return len(self.lattice.obj_lateral_offsets_m) * len(self.lattice.obj_speed_offsets_mps)

    @property
    def n_t(self) -> int:
        return int(round(self.lattice.horizon_s / self.lattice.dt_s)) + 1


def load_planner_model(path: str | Path | None, theta_pride: float | None = None,
               theta_inquiry: float | None = None, safety_gate: bool = True) -> Model:
    """Load and validate a weights file (WeightsError with the reason when it is unusable).

    theta_pride / theta_inquiry: planner settings that replace the file's values (None or NaN:
    the file's); safety_gate: the safety gate (core.safety) on or off.
    """
    from comm_planner.core.plan import override_theta_sc
    from comm_planner.io.model import load_model
    m = load_model(path)
    p, wf, weights, core_cfg, scales = m.path, m.file, m.weights, m.core, m.scales
    given = {k: float(v) for k, v in (('pride', theta_pride), ('inquiry', theta_inquiry))
             if v is not None and not math.isnan(float(v))}
    if given:
        weights = override_theta_sc(weights, **given)
    if core_cfg.safety.enabled != bool(safety_gate):
        core_cfg = dataclasses.replace(
            core_cfg, safety=dataclasses.replace(core_cfg.safety, enabled=bool(safety_gate)))
    digest = hashlib.sha256(p.read_bytes()).hexdigest()[:12]
    return Model(str(p), wf.model, digest, weights, core_cfg.game, core_cfg.lattice,
                 core_cfg.features, np.asarray(scales, dtype=np.float64),
                 weights.theta_sc.detach().numpy().copy(), core_cfg, bool(given))


def game_with_priors(game: GameConfig, prior_md: np.ndarray | None,
                     prior_thwf: np.ndarray | None) -> GameConfig:
    """GameConfig with explicit (custom) priors, e.g. carried forward by the belief updater."""
    from comm_planner.core.priors import PriorConfig
    changes: dict[str, Any] = {}
    if prior_md is not None:
        changes['prior_md'] = PriorConfig('custom', probs=tuple(float(x) for x in prior_md))
    if prior_thwf is not None:
        changes['prior_thwf'] = PriorConfig('custom', probs=tuple(float(x) for x in prior_thwf))
    return dataclasses.replace(game, **changes) if changes else game


def priors_from_beliefs(b: Any) -> tuple[np.ndarray, np.ndarray]:
    return (np.asarray(b.theta_md.prior, dtype=np.float64),
            np.asarray(b.theta_thwf.prior, dtype=np.float64))


# -- SceneState -> core Scene --------------------------------------------------------------------
def vehicle_state(v: Any) -> VehicleState:
    """VehicleState msg -> core VehicleState (SceneError on NaN)."""
    from comm_planner.core.scene import VehicleState
    return VehicleState(x_m=float(v.x_m), y_m=float(v.y_m), vx_mps=float(v.vx_mps),
                        vy_mps=float(v.vy_mps), ax_mps2=float(v.ax_mps2),
                        ay_mps2=float(v.ay_mps2), length_m=float(v.length_m),
                        width_m=float(v.width_m))


def road(msg: Any) -> Road:
    from comm_planner.core.scene import Road
    return Road(origin_center_y_m=float(msg.origin_center_y_m),
                target_center_y_m=float(msg.target_center_y_m),
                lane_width_m=float(msg.lane_width_m),
                origin_lane_end_x_m=float(msg.origin_lane_end_x_m),
                target_lane_end_x_m=float(msg.target_lane_end_x_m))


def _leader(v: Any) -> tuple[float, float, float, float] | None:
    return (float(v.x_m), float(v.y_m), float(v.vx_mps), float(v.length_m)) if v.valid else None


def _others(vs: Any) -> np.ndarray | None:
    """(n, 5) x, y, vx, length, width of the valid `others` of a SceneState (None: none)."""
    rows = [(float(v.x_m), float(v.y_m), float(v.vx_mps), float(v.length_m), float(v.width_m))
            for v in vs if v.valid]
    return np.asarray(rows, dtype=np.float64) if rows else None


def scene_from_msg(msg: Any, model: Model) -> tuple[Scene | None, str]:
    """(core Scene, '') for a plannable SceneState, else (None, reason).

    Online scene: the state at the message's stamp, leaders extrapolated at constant speed
    (io.scenes.scene_from_snapshot). Missing leaders are allowed (planned without them).
    """
    from comm_planner.errors import SceneError
    from comm_planner.io.scenes import scene_from_snapshot
    reason = check_state(msg)
    if reason:
        return None, reason
    try:
        scene = scene_from_snapshot(
            pair_id=msg.pair_id, index=int(msg.frame),
            t0_s=(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9), kind=msg.kind,
            ego=vehicle_state(msg.ego), obj=vehicle_state(msg.object), road=road(msg),
            lead_target=_leader(msg.lead_target), lead_origin=_leader(msg.lead_origin),
            n_t=model.n_t, dt_s=model.lattice.dt_s, others=_others(msg.others))
    except SceneError as exc:
        return None, str(exc)
    return scene, ''


def observed_scene(window: list[Any], model: Model) -> Scene:
    """Core Scene that starts at window[0] with the observed motion of the window as the
    humans' futures and the leaders' observed tracks (gaps extrapolated, io.scenes.fill_track).
    """
    from comm_planner.core.scene import Scene
    from comm_planner.io.scenes import fill_track
    m0 = window[0]
    n = len(window)
    frames = np.arange(n)

    def track(role: str) -> np.ndarray | None:
        vs = [getattr(m, role) for m in window]
        x, y, vx, length = (np.array([getattr(v, f) for v in vs], dtype=np.float64)
                            for f in ('x_m', 'y_m', 'vx_mps', 'length_m'))
        return fill_track(frames, np.array([v.valid for v in vs]), x, y, vx, length, 0, n)

    def xy(role: str) -> np.ndarray:
        return np.array([[getattr(m, role).x_m, getattr(m, role).y_m] for m in window])

    return Scene(pair_id=m0.pair_id, index=int(m0.frame),
                 t0_s=m0.header.stamp.sec + m0.header.stamp.nanosec * 1e-9, kind=m0.kind,
                 ego=vehicle_state(m0.ego), obj=vehicle_state(m0.object), road=road(m0),
                 lead_target=track('lead_target'), lead_origin=track('lead_origin'),
                 ego_future=xy('ego'), obj_future=xy('object'))


def observed_beliefs(window: list[Any], model: Model, prior_md: np.ndarray,
                     prior_thwf: np.ndarray) -> dict[str, Any]:
    """core.plan.observed_beliefs for the motion of `window` (n_t states of one pair,
    t - T .. t) with the given priors."""
    from comm_planner.core.plan import observed_beliefs as core_observed_beliefs
    return core_observed_beliefs(observed_scene(window, model), model.weights, model.core,
                                 model.scales, game_with_priors(model.game, prior_md, prior_thwf))


def synthetic_state(k: int = 0) -> Any:
    """A plausible SceneState (two lanes, object behind in the target lane, leader ahead) at
    frame k, 10 Hz; for warming up and self-checks."""
    from comm_planner_msgs.msg import SceneState

    from comm_planner.nodes.common import ns_to_stamp
    m = SceneState()
    m.header.stamp = ns_to_stamp(1_000_000_000 + k * 100_000_000)
    m.header.frame_id = 'road'
    m.pair_id, m.frame, m.kind = 'warm-up', k, 'discretionary'
    t = 0.1 * k
    for v, (vid, x, y, vx) in ((m.ego, (1, 100.0, 5.4, 15.0)), (m.object, (2, 90.0, 9.0, 16.0)),
                               (m.lead_target, (3, 130.0, 9.0, 16.0))):
        v.id, v.valid, v.x_m, v.y_m, v.vx_mps = vid, True, x + vx * t, y, vx
        v.x_raw_m, v.y_raw_m, v.v_raw_mps, v.length_m, v.width_m = v.x_m, y, vx, 4.8, 1.9
    m.lead_origin.valid = False
    m.origin_center_y_m, m.target_center_y_m, m.lane_width_m = 5.4, 9.0, 3.6
    m.origin_lane_end_x_m = m.target_lane_end_x_m = math.inf
    return m


def warm_up(model: Model, beliefs: bool = False) -> None:
    """Run the node's whole cycle once on synthetic states, so that the first real frames are
    not slowed by lazy imports and initialisation (torch kernels, caches): a stall of a second
    at the first frame makes the following ones stale."""
    import torch
    torch.set_num_threads(1)   # small tensors: intra-op threads only add overhead (core.plan)
    if beliefs:
        window = [synthetic_state(k) for k in range(model.n_t)]
        observed_beliefs(window, model, np.asarray(model.game.p0_md),
                         np.asarray(model.game.p0_thwf))
        return
    msg = synthetic_state()
    scene, reason = scene_from_msg(msg, model)
    if scene is None:
        raise AssertionError(f'warm-up state refused: {reason}')
    p, kl_o, feats = plan(scene, model, None, 3)
    d = decision_msg(msg, p, kl_o, model, 'road', 0.0)
    plan_markers(msg, p, feats, 'road')
    planes_markers(planes_msg(d, planes_from_decision(d)), 'comm_planes')


# -- planning ----------------------------------------------------------------------------------
def plan(scene: Scene, model: Model, priors: tuple[np.ndarray, np.ndarray] | None,
         top_k: int) -> tuple[ScenePlan, np.ndarray, SceneFeatures]:
    """core.plan.plan_prepared on `scene`; the beliefs' priors replace the weights file's when
    given. Returns (ScenePlan, the chosen action's prejudice after every object candidate (O,),
    which the planes' bounds come from and the Decision carries to comm_monitor,
    SceneFeatures (lattices, for the markers))."""
    from comm_planner.core.plan import plan_prepared, prepare_scene
    game_cfg = model.game if priors is None else game_with_priors(model.game, *priors)
    prep = prepare_scene(scene, model.core, model.scales)
    p = plan_prepared(prep, model.weights, game_cfg, None, top_k, model.core.safety)
    return p, np.asarray(p.obj_prejudice_nats), prep.features


def _stamped_header(msg: Any, frame_id: str) -> Any:
    from std_msgs.msg import Header
    return Header(stamp=msg.header.stamp, frame_id=frame_id)


def path_msg(state: Any, p: Any, frame_id: str) -> Any:
    """nav_msgs/Path of the chosen trajectory; pose stamps = state stamp + t [s]."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg
    from comm_planner.nodes.common import ns_to_stamp, stamp_ns
    path = PathMsg(header=_stamped_header(state, frame_id))
    t0 = stamp_ns(state.header.stamp)
    x, y = np.asarray(p.path_x_m), np.asarray(p.path_y_m)
    yaw = np.arctan2(np.gradient(y), np.gradient(x)) if len(x) > 1 else np.zeros_like(x)
    for k in range(len(x)):
        ps = PoseStamped()
        ps.header.stamp = ns_to_stamp(t0 + int(round(float(p.t_s[k]) * 1e9)))
        ps.header.frame_id = frame_id
        ps.pose.position.x, ps.pose.position.y = float(x[k]), float(y[k])
        ps.pose.orientation.z = math.sin(0.5 * float(yaw[k]))
        ps.pose.orientation.w = math.cos(0.5 * float(yaw[k]))
        path.poses.append(ps)
    return path


def decision_msg(state: Any, p: Any, obj_prejudice: np.ndarray, model: Model, frame_id: str,
                 compute_s: float) -> Any:
    """Decision of a plan (core.plan.ScenePlan) for scene state `state`."""
    from comm_planner_msgs.msg import Decision, Utilities
    d = Decision()
    d.header = _stamped_header(state, frame_id)
    d.pair_id = state.pair_id
    d.valid = True
    d.status = 'ok'
    d.path = path_msg(state, p, frame_id)
    d.path_speed_mps = [float(v) for v in p.path_vx_mps]
    d.n_candidates = int(len(p.probs))
    d.chosen_index = int(p.chosen)
    d.chosen_probability = float(p.probs[p.chosen])
    d.top_indices = [int(i) for i in p.top_indices]
    d.top_probabilities = [float(v) for v in p.top_probs]
    d.top_lateral_fraction = [float(p.lateral_target[i]) for i in p.top_indices]
    d.top_terminal_speed_mps = [float(p.terminal_speed_mps[i]) for i in p.top_indices]
    d.entropy_nats = float(p.entropy_nats)
    u = p.chosen_utilities
    d.chosen = Utilities(r_si=float(u['si']), r_pride=float(u['pride']),
                         r_inquiry=float(u['inquiry']), r_benef=float(u['benef']))
    d.theta_sc = [float(v) for v in p.theta_sc]
    d.feature_names = list(p.feature_names)
    d.functional_rewards = [float(v) for v in p.functional]
    d.compute_time_s = float(compute_s)
    d.weights_id = model.weights_id
    sc = list(p.sc_names)
    d.candidate_pride = [float(v) for v in p.utilities[:, sc.index('pride')]]
    d.candidate_inquiry = [float(v) for v in p.utilities[:, sc.index('inquiry')]]
    d.obj_prejudice_nats = [float(v) for v in obj_prejudice]
    d.prejudice_nats = float(p.prejudice_nats)
    d.prejudice_source = p.prejudice_source
    fill_gate(d, p.gate)
    d.theta_sc_overridden = bool(model.theta_sc_overridden)
    return d


def fill_gate(d: Any, g: Any) -> None:
    """The safety gate's fields of a Decision from a core.safety.GateResult (None: gate off)."""
    from comm_planner.core.safety import GATE_RULES
    d.gate_rules = list(GATE_RULES)
    if g is None:
        d.gate_enabled, d.n_pruned, d.pruned_by_rule = False, 0, [0] * len(GATE_RULES)
        d.fallback_used, d.fallback, d.fallback_decel_mps2 = False, '', 0.0
        return
    by_rule = g.pruned_by_rule
    d.gate_enabled = True
    d.n_pruned = int(g.n_pruned)
    d.pruned_by_rule = [int(by_rule[r]) for r in GATE_RULES]
    d.fallback_used = bool(g.fallback_used)
    d.fallback = str(g.fallback)
    d.fallback_decel_mps2 = float(g.stop_decel_mps2)


def refusal_msg(state: Any, reason: str, model: Model | None) -> Any:
    """Decision with valid=false: no plan for this state, and why."""
    from comm_planner_msgs.msg import Decision
    d = Decision()
    d.header = state.header
    d.pair_id = state.pair_id
    d.valid = False
    d.status = reason
    d.path.header = state.header
    d.weights_id = model.weights_id if model is not None else ''
    return d


def planes_from_decision(d: Any) -> Any:
    """core.planes.Planes of a valid Decision (the planner's utilities of every candidate)."""
    from comm_planner.core.planes import compute_planes
    return compute_planes(np.asarray(d.candidate_pride), np.asarray(d.candidate_inquiry),
                          int(d.chosen_index), np.asarray(d.obj_prejudice_nats),
                          float(d.prejudice_nats))


def planes_msg(d: Any, planes: Any | None, status_text: str = '') -> Any:
    """CommPlanes for decision `d`; planes None -> valid=false with NaN values."""
    from comm_planner_msgs.msg import CommPlanes
    c = CommPlanes()
    c.header = d.header
    c.pair_id = d.pair_id
    c.valid = planes is not None
    values = planes.as_dict() if planes is not None else {}
    for name in ('pride', 'inquiry', 'prejudice', 'pride_min', 'pride_max', 'inquiry_min',
                 'inquiry_max', 'prejudice_min', 'prejudice_max', 'pi_tendency', 'pi_intensity',
                 'pp_tendency', 'pp_intensity'):
        setattr(c, name, float(values.get(name, math.nan)))
    return c


# -- markers (RViz / Foxglove) -------------------------------------------------------------------
def _color(r: float, g: float, b: float, a: float = 1.0) -> Any:
    from std_msgs.msg import ColorRGBA
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


def _strip(header: Any, ns: str, mid: int, x: np.ndarray, y: np.ndarray, width_m: float,
           color: Any) -> Any:
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker
    m = Marker(header=header, ns=ns, id=mid, type=Marker.LINE_STRIP, action=Marker.ADD)
    m.pose.orientation.w = 1.0
    m.scale.x = float(width_m)
    m.color = color
    m.points = [Point(x=float(a), y=float(b), z=0.0) for a, b in zip(x, y)]
    return m


def _box(header: Any, ns: str, mid: int, v: Any, color: Any) -> Any:
    from visualization_msgs.msg import Marker
    m = Marker(header=header, ns=ns, id=mid, type=Marker.CUBE, action=Marker.ADD)
    m.pose.position.x = float(v.x_m - 0.5 * v.length_m)   # x is the front bumper
    m.pose.position.y = float(v.y_m)
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = float(v.length_m), float(v.width_m), 1.5
    m.color = color
    return m


def plan_markers(state: Any, p: Any, feats: Any, frame_id: str) -> Any:
    """MarkerArray: ego lattice coloured by P(zeta_E | x0) (blue = unlikely, red = likely),
    the chosen trajectory (green, thick), the object's predicted responses P(zeta_O | zeta_E*)
    (orange, alpha = probability), and the vehicles at t0 (boxes)."""
    from visualization_msgs.msg import Marker, MarkerArray
    header = _stamped_header(state, frame_id)
    out = MarkerArray()
    out.markers.append(Marker(header=header, action=Marker.DELETEALL))
    probs = np.asarray(p.probs)
    rel = probs / probs.max() if probs.max() > 0 else probs
    ego = feats.ego
    every = slice(None, None, 3)   # every 3rd sample (0.3 s) is enough to draw the lattices
    for i in range(ego.n):
        out.markers.append(_strip(header, 'lattice', i, ego.x_m[i, every], ego.y_m[i, every], 0.08,
                                  _color(rel[i], 0.2, 1.0 - rel[i], 0.25 + 0.75 * rel[i])))
    out.markers.append(_strip(header, 'chosen', 0, p.path_x_m, p.path_y_m, 0.35,
                              _color(0.1, 0.9, 0.2)))
    po = np.asarray(p.obj_probs)
    rel_o = po / po.max() if po.max() > 0 else po
    obj = feats.obj
    for j in range(obj.n):
        out.markers.append(_strip(header, 'object_responses', j, obj.x_m[j, every],
                                  obj.y_m[j, every], 0.08,
                                  _color(1.0, 0.55, 0.0, 0.1 + 0.9 * rel_o[j])))
    for k, (role, col) in enumerate((('ego', _color(0.1, 0.9, 0.2, 0.8)),
                                     ('object', _color(1.0, 0.55, 0.0, 0.8)),
                                     ('lead_target', _color(0.6, 0.6, 0.6, 0.8)),
                                     ('lead_origin', _color(0.6, 0.6, 0.6, 0.8)))):
        v = getattr(state, role)
        if v.valid:
            out.markers.append(_box(header, 'vehicles', k, v, col))
    return out


def planes_markers(c: Any, frame_id: str) -> Any:
    """MarkerArray of the plane points: the P-I and P-P unit squares (normalised by the bounds)
    side by side at the origin of `frame_id`, a sphere at (pride_n, inquiry_n) and at
    (pride_n, prejudice_n), and a text with the values."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    from comm_planner.core.planes import normalise
    header = _stamped_header(c, frame_id)
    out = MarkerArray()
    if not c.valid:
        out.markers.append(Marker(header=header, action=Marker.DELETEALL))
        return out
    p_n = normalise(c.pride, c.pride_min, c.pride_max)
    pts = ((0.0, normalise(c.inquiry, c.inquiry_min, c.inquiry_max), 'P-I'),
           (1.5, normalise(c.prejudice, c.prejudice_min, c.prejudice_max), 'P-P'))
    for k, (x0, b_n, label) in enumerate(pts):
        sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], dtype=float)
        out.markers.append(_strip(header, 'planes_frame', k, x0 + sq[:, 0], sq[:, 1], 0.01,
                                  _color(0.8, 0.8, 0.8)))
        m = Marker(header=header, ns='planes_point', id=k, type=Marker.SPHERE, action=Marker.ADD)
        m.pose.position = Point(x=x0 + p_n, y=b_n, z=0.0)
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = 0.06
        m.color = _color(0.9, 0.1, 0.1)
        out.markers.append(m)
        t = Marker(header=header, ns='planes_text', id=k, type=Marker.TEXT_VIEW_FACING,
                   action=Marker.ADD)
        t.pose.position = Point(x=x0 + 0.5, y=1.15, z=0.0)
        t.pose.orientation.w = 1.0
        t.scale.z = 0.08
        t.color = _color(1.0, 1.0, 1.0)
        t.text = (f'P-I  tendency {c.pi_tendency:+.2f}  intensity {c.pi_intensity:.2f}'
                  if label == 'P-I' else
                  f'P-P  tendency {c.pp_tendency:+.2f}  intensity {c.pp_intensity:.2f}')
        out.markers.append(t)
    return out
