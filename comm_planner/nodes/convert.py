"""Conversions between ROS messages and the core's objects.

The only place (with the node modules) that knows both the message classes and the core:
SceneState -> core Scene (via comm_planner.io.scenes' online builder), core ScenePlan -> Decision,
planes -> CommPlanes, beliefs -> Beliefs, the observed window -> the observed scene, and the
warm-up plan of a synthetic state. Beside it: nodes/messages.py (generic message helpers),
nodes/checks.py (input checks, the stamp timeline), nodes/planner_model.py (the model the nodes
play), nodes/markers.py (markers).

Symbols: theta_md (object's belief over the ego's mandatory-LC preference, 6 bins over [0, 9]),
theta_thwf (ego's belief over the object's headway preference, 4 bins over [-4, 0]).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from comm_planner.core.features import SceneFeatures
    from comm_planner.core.plan import ScenePlan
    from comm_planner.core.scene import Road, Scene, VehicleState


from comm_planner.nodes.checks import check_state
from comm_planner.nodes.markers import plan_markers, planes_markers
from comm_planner.nodes.messages import finite_or_nan, stamped_header  # noqa: F401
from comm_planner.nodes.planner_model import Model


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
                                 model.scales, model.game.with_priors(prior_md, prior_thwf))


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
         top_k: int, tactical: Any = None) -> tuple[ScenePlan, np.ndarray, SceneFeatures]:
    """core.plan.plan_prepared on `scene`; the beliefs' priors replace the weights file's when
    given; tactical: the node's core.plan.TacticalState (choice rule 'hazard'). Returns
    (ScenePlan, the chosen action's prejudice after every object candidate (O,), which the
    planes' bounds come from and the Decision carries to comm_monitor, SceneFeatures
    (lattices, for the markers))."""
    from comm_planner.core.plan import plan_prepared, prepare_scene
    game_cfg = model.game if priors is None else model.game.with_priors(*priors)
    prep = prepare_scene(scene, model.core, model.scales)
    p = plan_prepared(prep, model.weights, game_cfg, None, top_k, model.core.safety,
                      model.core.planner.choice, tactical)
    return p, np.asarray(p.obj_prejudice_nats), prep.features


def path_msg(state: Any, p: Any, frame_id: str) -> Any:
    """nav_msgs/Path of the chosen trajectory; pose stamps = state stamp + t [s]."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg
    from comm_planner.nodes.common import ns_to_stamp, stamp_ns
    path = PathMsg(header=stamped_header(state, frame_id))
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
                 compute_s: float, tactical: Any = None) -> Any:
    """Decision of a plan (core.plan.ScenePlan) for scene state `state`; tactical: the node's
    core.plan.TacticalState after this cycle (choice rule 'hazard'), else None."""
    from comm_planner.core.plan import change_probability
    from comm_planner_msgs.msg import Decision, Utilities
    d = Decision()
    d.header = stamped_header(state, frame_id)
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
    d.choice_rule = model.core.planner.choice
    if tactical is None:     # a rule without memory: this cycle's P(change) alone
        d.p_change = change_probability(p.probs, p.lateral_target)
        d.change_survival, d.change_decided = 1.0, bool(d.p_change >= 0.5)
    else:
        d.p_change = float(tactical.p_change)
        d.change_survival, d.change_decided = float(tactical.survival), bool(tactical.decided)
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
