"""SUMO as the closed loop's world (Eclipse SUMO through libsumo, in-process): an I/O edge.

`SumoWorld` implements core.sim.World. Per episode (docs/closed_loop.md, "The SUMO world"):

- **Network.** A straight multilane road, built with `netconvert` from plain XML in a temporary
  folder. Lane j (an integer) spans our y in [b + j w, b + (j + 1) w]: w = road.lane_width_m,
  b = the midpoint of the origin and target lane centres (their common boundary), so the lanes
  the pair changes between are lanes -1 and 0. The network holds every lane any logged vehicle
  of the episode is in (ego, object, leaders, others), at most MAX_LANES. SUMO's lane index 0
  is the rightmost and SUMO's y points left: the edge's geometry line is the road's left edge
  at SUMO y = -(b + j_min w), lanes spread to its right (spreadType right), so SUMO
  (x, y) = (x, -y) of our road frame and SUMO lane index = j_max - j. An origin or target lane
  that ends (road.origin_lane_end_x_m / target_lane_end_x_m) ends there: the road is split into
  edges at the lane end, the lane has no successor (its vehicles must change lanes), and the
  junction is a zero-length custom shape so that positions stay exact. After loading, every
  lane's centre line is checked against this geometry (1e-6 m).
- **Vehicles.** Every vehicle of the episode at t0 (ego, object, leaders, others) is added at
  its logged state (vehicle.add, then moveToXY to the exact x, y, and its speed) in one
  insertion step; SUMO time t0 + dt is our t = 0. With SUMO traffic, a vehicle whose log starts
  later is inserted at its first logged state when that spot is free (`inflow`), else skipped;
  both recorded. A vehicle SUMO refuses (or one outside the
  network) is named in the episode record and the episode is flagged 'sumo_refused_vehicle';
  without the ego or the object the episode stops at once.
- **Driving.** The ego is ours: every step moveToXY(keepRoute=2) to its planned state and
  setSpeed(v_x), speed mode 0, lane-change mode 0; with ego driver 'sumo' (a baseline) SUMO
  drives the ego itself, with the traffic's models (IDM car-following, the world's lane-change
  model: SL2015 with SUMO's defaults in the sublane world, LC2013 needing the world without
  sublanes, lane_change_model 'LC2013') and the episode reads its state back every step. The
  object is SUMO's own driver (object model 'sumo') or ours ('log', 'idm', 'level1'), placed like
  the ego. `traffic='sumo'`: SUMO drives every other vehicle (IDM car-following with
  core.sim.IdmParams, the same parameters as our `idm` object; SL2015 sublane lane changing with
  SUMO's default parameters); `traffic='log'`: every other vehicle is placed on its log as in the
  pure world (present and absent as there), which is how the worlds-agree test runs.
- **Leaders.** `leaders='log'`: the logged lead_target / lead_origin keep their role;
  `'nearest'`: each step the nearest vehicle ahead of the ego (front bumper ahead of the ego's)
  whose centre is in the target (origin) lane, the object excepted; everything else is in
  `others`.
- **Collisions and SSM.** `--collision.action warn --collision.mingap-factor 0` (physical
  overlap only), `simulation.getCollisions()` every step into the episode; SUMO's SSM device on
  the ego (TTC, DRAC, PET; SUMO's default thresholds 3 s, 3 m/s^2, 2 s), summarised per foe at
  the end.

One libsumo simulation per process (a second reset closes the first). SUMO options:
`--step-length dt --step-method.ballistic true` (the integration of our IDM object),
`--lateral-resolution`, `--time-to-teleport -1`, no warnings on stderr.
"""
from __future__ import annotations

import logging
import math
import os
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from comm_planner.closed_loop import LEADER_MODES, TRAFFIC_MODES
from comm_planner.core.names import OBJECT_MODELS
from comm_planner.core.sim import Episode, IdmParams, WorldState
from comm_planner.errors import CommPlannerError, ConfigError

log = logging.getLogger('comm_planner.sumo')

SETUP_HINT = ('run `bash scripts/setup.sh` (it installs eclipse-sumo and libsumo from '
              'requirements.lock)')
LC_MODELS = ('SL2015', 'LC2013')
MAX_LANES = 10
MAX_SPEED_MPS = 50.0          # vehicle types' physical top speed; desired speed = lane limit v0
PLACE_TOL_M = 1e-6            # a placed vehicle must be where we put it, and lanes where we built


class SumoError(CommPlannerError):
    """SUMO cannot run an episode: the network, a vehicle, or libsumo itself."""


@dataclass(frozen=True)
class SumoSettings:
    """Settings of the SUMO world (recorded in the episode)."""

    traffic: str = 'sumo'             # 'sumo': SUMO drives them; 'log': placed on their logs
    leaders: str = 'nearest'          # 'nearest' re-found every step, or the logged 'log' roles
    lane_change_model: str = 'SL2015'
    lateral_resolution_m: float = 0.8  # SL2015 sublane width [m]
    ssm_range_m: float = 50.0         # SSM device: foes within this distance [m]
    inflow: bool = True               # traffic 'sumo': insert vehicles that enter the log later
    idm: IdmParams = IdmParams()

    def __post_init__(self) -> None:
        for name, val, ok in (('traffic', self.traffic, TRAFFIC_MODES),
                              ('leaders', self.leaders, LEADER_MODES),
                              ('lane_change_model', self.lane_change_model, LC_MODELS)):
            if val not in ok:
                raise ConfigError(f'SUMO world: {name} must be one of {", ".join(ok)}, '
                                  f'got {val!r}.')
        if not self.lateral_resolution_m > 0:
            raise ConfigError('SUMO world: lateral_resolution_m must be > 0.')


def load_libsumo() -> Any:
    """The libsumo module, or ConfigError naming the set-up step."""
    try:
        import libsumo  # type: ignore[import-untyped]
    except ImportError as exc:
        raise ConfigError(f'the SUMO world needs libsumo, which this Python cannot import '
                          f'({exc}); {SETUP_HINT}.') from None
    return libsumo


def netconvert_path() -> str:
    """netconvert of the venv (eclipse-sumo puts it beside python) or of PATH."""
    here = Path(sys.executable).parent / 'netconvert'
    if here.is_file() and os.access(here, os.X_OK):
        return str(here)
    found = shutil.which('netconvert')
    if found:
        return found
    raise ConfigError(f"the SUMO world needs netconvert (Eclipse SUMO), found neither in the "
                      f"venv's bin/ nor on PATH; {SETUP_HINT}.")


def check_available() -> None:
    """ConfigError unless libsumo imports and netconvert is there (before any episode)."""
    load_libsumo()
    netconvert_path()


# --------------------------------------------------------------------------------------------
# the network

@dataclass(frozen=True)
class Network:
    """A straight road: lane j spans our y [b + j w, b + (j + 1) w]; lanes j_min .. j_max."""

    boundary_y_m: float
    lane_width_m: float
    j_min: int
    j_max: int
    x_start_m: float
    x_end_m: float
    lane_end_x_m: tuple[tuple[int, float], ...] = ()   # (lane j, x where it ends)
    speed_limit_mps: float = IdmParams().v0_mps

    def lane_of(self, y_m: float) -> int:
        return int(math.floor((y_m - self.boundary_y_m) / self.lane_width_m))

    def centre_y(self, j: int) -> float:
        return self.boundary_y_m + (j + 0.5) * self.lane_width_m

    def cuts(self) -> list[float]:
        """x of the segment boundaries: start, every lane end inside, end."""
        inner = sorted({x for _, x in self.lane_end_x_m if self.x_start_m < x < self.x_end_m})
        return [self.x_start_m, *inner, self.x_end_m]

    def alive(self, seg: int) -> list[int]:
        """Lanes j of segment seg, rightmost first (SUMO index order)."""
        x0 = self.cuts()[seg]
        ends = dict(self.lane_end_x_m)
        return [j for j in range(self.j_max, self.j_min - 1, -1) if ends.get(j, math.inf) > x0]

    def segment(self, x_m: float) -> int:
        c = self.cuts()
        return int(np.clip(np.searchsorted(c, x_m, side='right') - 1, 0, len(c) - 2))

    def xml(self) -> tuple[str, str, str]:
        """(nodes, edges, connections) plain XML for netconvert."""
        c = self.cuts()
        y0 = -(self.boundary_y_m + self.j_min * self.lane_width_m)   # SUMO y of the left edge
        y1 = y0 - (self.j_max - self.j_min + 1) * self.lane_width_m - 1.0
        nodes = ['<nodes>']
        for i, x in enumerate(c):
            shape = ''
            if 0 < i < len(c) - 1:   # zero-length junction: lanes end and start exactly at x
                shape = (f' shape="{x:.6f},{y0 + 1.0:.6f} {x:.6f},{y1:.6f} '
                         f'{x + 0.01:.6f},{y1:.6f} {x + 0.01:.6f},{y0 + 1.0:.6f}"')
            nodes.append(f'  <node id="n{i}" x="{x:.6f}" y="{y0:.6f}"{shape}/>')
        nodes.append('</nodes>')
        edges = ['<edges>']
        cons = ['<connections>']
        for s in range(len(c) - 1):
            lanes = self.alive(s)
            # the geometry line is the left edge of the segment's leftmost lane
            ye = -(self.boundary_y_m + min(lanes) * self.lane_width_m)
            edges.append(f'  <edge id="e{s}" from="n{s}" to="n{s + 1}" numLanes="{len(lanes)}" '
                         f'speed="{self.speed_limit_mps:.6f}" width="{self.lane_width_m:.6f}" '
                         f'spreadType="right" shape="{c[s]:.6f},{ye:.6f} '
                         f'{c[s + 1]:.6f},{ye:.6f}"/>')
            if s + 1 < len(c) - 1:
                nxt = self.alive(s + 1)
                for i, j in enumerate(lanes):
                    if j in nxt:
                        cons.append(f'  <connection from="e{s}" to="e{s + 1}" fromLane="{i}" '
                                    f'toLane="{nxt.index(j)}"/>')
                    else:   # the lane ends: no successor (netconvert would add a merge)
                        cons += [f'  <delete from="e{s}" to="e{s + 1}" fromLane="{i}" '
                                 f'toLane="{k}"/>' for k in range(len(nxt))]
        edges.append('</edges>')
        cons.append('</connections>')
        return '\n'.join(nodes) + '\n', '\n'.join(edges) + '\n', '\n'.join(cons) + '\n'


def episode_network(ep: Episode) -> Network:
    """The network of an episode (SumoError when it cannot be built)."""
    inp = ep.inp
    r = inp.road
    pid = inp.pair_id
    w = float(r.lane_width_m)
    gap = abs(r.origin_center_y_m - r.target_center_y_m)
    if not 0.5 * w <= gap <= 1.5 * w:
        raise SumoError(f'{pid}: the origin and target lane centres are {gap:.2f} m apart, not '
                        f'one lane width ({w:.2f} m); the SUMO network cannot be built for '
                        'this pair.')
    b = 0.5 * (r.origin_center_y_m + r.target_center_y_m)
    net0 = Network(b, w, -1, 0, 0.0, 1.0)
    ys: list[tuple[float, str]] = [(float(inp.ego.y_m), 'ego')]
    xs_all: list[float] = [float(inp.ego.x_m) - inp.ego.length_m]
    x0s: list[float] = [float(inp.ego.x_m)]
    ys += [(float(y), 'object') for y in ep.obj_log[:, 1]]
    xs_all += list(ep.obj_log[:, 0] - inp.obj_size[0])
    x0s.append(float(ep.obj_log[0, 0]))
    for name in ('lead_target', 'lead_origin'):
        t = getattr(ep, name)
        if t is not None:
            ys += [(float(y), name) for y in t[:, 1]]
            xs_all += list(t[:, 0] - t[:, 3])
            x0s.append(float(t[0, 0]))
    for j, name in enumerate(ep.others_names):
        k = np.flatnonzero(ep.others_present[:, j])
        if len(k):
            ys += [(float(y), name) for y in ep.others[k, j, 1]]
            xs_all += list(ep.others[k, j, 0] - ep.others[k, j, 6])
            x0s.append(float(ep.others[k[0], j, 0]))
    lanes = [(net0.lane_of(y), name) for y, name in ys]
    j_min = min(-1, *(j for j, _ in lanes))
    j_max = max(0, *(j for j, _ in lanes))
    if j_max - j_min + 1 > MAX_LANES:
        far = max(lanes, key=lambda t: max(t[0] - 0, -1 - t[0]))
        raise SumoError(f'{pid}: the vehicles span {j_max - j_min + 1} lanes of {w:.2f} m '
                        f'(more than {MAX_LANES}; {far[1]} is in lane {far[0]} from the target); '
                        'the SUMO network cannot be built for this pair.')
    x_start = min(xs_all) - 50.0
    x_end = max(max(x0s) + 45.0 * ep.cfg.duration_s, max(xs_all)) + 300.0
    ends = []
    for role, yc, xe in (('origin', r.origin_center_y_m, r.origin_lane_end_x_m),
                         ('target', r.target_center_y_m, r.target_lane_end_x_m)):
        if math.isfinite(xe):
            if xe <= x_start + 1.0:
                raise SumoError(f'{pid}: the {role} lane ends at x = {xe:.1f} m, before the '
                                f'network starts (x = {x_start:.1f} m, behind every vehicle); '
                                'the SUMO network cannot be built for this pair.')
            if xe < x_end:
                ends.append((net0.lane_of(yc), float(xe)))
    return Network(b, w, j_min, j_max, float(x_start), float(x_end), tuple(ends))


def build_network(net: Network, folder: Path, pair_id: str) -> Path:
    """netconvert the plain XML into folder/net.net.xml (SumoError with its message)."""
    nod, edg, con = net.xml()
    (folder / 'road.nod.xml').write_text(nod)
    (folder / 'road.edg.xml').write_text(edg)
    (folder / 'road.con.xml').write_text(con)
    out = folder / 'net.net.xml'
    cmd = [netconvert_path(), '-n', str(folder / 'road.nod.xml'), '-e',
           str(folder / 'road.edg.xml'), '-x', str(folder / 'road.con.xml'), '-o', str(out),
           '--offset.disable-normalization', 'true', '--precision', '6',
           '--no-turnarounds', 'true', '--no-warnings', 'true']
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise SumoError(f'{pair_id}: netconvert could not run ({exc}); {SETUP_HINT}.') from None
    if res.returncode != 0 or not out.is_file():
        msg = (res.stderr or res.stdout).strip().splitlines()[-3:]
        raise SumoError(f'{pair_id}: netconvert could not build the network: '
                        f'{" / ".join(msg) or "no output"}.')
    return out


def routes_xml(net: Network, types: dict[str, tuple[float, float]], s: SumoSettings) -> str:
    """Vehicle types (one per vehicle: its length and width) and a route per start segment."""
    p = s.idm
    lines = ['<routes>']
    for tid, (length, width) in types.items():
        lines.append(
            f'  <vType id="{tid}" length="{length:.6f}" width="{width:.6f}" '
            f'carFollowModel="IDM" accel="{p.a_max_mps2}" decel="{p.b_comf_mps2}" '
            f'emergencyDecel="{p.b_max_mps2}" tau="{p.t_headway_s}" minGap="{p.s0_m}" '
            f'delta="{p.delta}" maxSpeed="{MAX_SPEED_MPS}" speedFactor="1" speedDev="0" '
            f'laneChangeModel="{s.lane_change_model}" collisionMinGapFactor="0"/>')
    segs = len(net.cuts()) - 1
    for i in range(segs):
        lines.append(f'  <route id="r{i}" edges="{" ".join(f"e{j}" for j in range(i, segs))}"/>')
    lines.append('</routes>')
    return '\n'.join(lines) + '\n'


def parse_ssm(path: Path) -> dict[str, Any]:
    """Per foe: the minimum TTC, maximum DRAC and minimum PET SUMO's SSM device logged for the
    ego's conflicts; and their extremes over all foes (None where none was logged)."""
    by: dict[str, dict[str, float]] = {}
    if path.is_file() and path.stat().st_size:  # written when the simulation closes
        try:
            root = ET.parse(path).getroot()
        except ET.ParseError:
            root = None
        for c in (root.iter('conflict') if root is not None else []):
            foe = c.get('foe') if c.get('ego') == 'ego' else c.get('ego')
            d = by.setdefault(str(foe), {})
            for tag, key, better in (('minTTC', 'min_ttc_s', min),
                                     ('maxDRAC', 'max_drac_mps2', max),
                                     ('PET', 'min_pet_s', min)):
                e = c.find(tag)
                v = e.get('value') if e is not None else None
                try:
                    x = float(v) if v not in (None, 'NA') else math.nan
                except ValueError:
                    x = math.nan
                if math.isfinite(x):
                    d[key] = better(d.get(key, x), x)

    def ext(key: str, f: Any) -> float | None:
        vals = [d[key] for d in by.values() if key in d]
        return float(f(vals)) if vals else None
    return {'ssm_min_ttc_s': ext('min_ttc_s', min), 'ssm_max_drac_mps2': ext('max_drac_mps2', max),
            'ssm_min_pet_s': ext('min_pet_s', min), 'ssm_by_vehicle': by}


# --------------------------------------------------------------------------------------------
# the world

_ACTIVE: list[SumoWorld] = []   # the one libsumo simulation of this process


def _angle_deg(vx: float, vy: float) -> float:
    """SUMO heading (degrees clockwise from north) of motion (vx, vy) in our frame."""
    if math.hypot(vx, vy) < 0.1:
        return 90.0
    return 90.0 + math.degrees(math.atan2(vy, vx))


class SumoWorld:
    """core.sim.World with SUMO (see the module docstring)."""

    name: str = 'sumo'
    object_models: tuple[str, ...] = OBJECT_MODELS

    def __init__(self, settings: SumoSettings | None = None) -> None:
        self.s = settings or SumoSettings()
        self.ls: Any = None
        self.folder: Path | None = None
        self.net: Network | None = None
        self.closed = False
        self.in_sumo: set[str] = set()
        self.refused: dict[str, str] = {}
        self.vanished: dict[str, float] = {}
        self.max_residual_m = 0.0
        self.prev_vy: dict[str, float] = {}
        self.summary: dict[str, Any] = {}
        self.steps = 0
        self.ssm_file: Path | None = None
        self.first_seen: dict[str, int] = {}    # traffic 'sumo': later entries -> their step
        self.inflow: dict[str, str] = {}        # name -> 'inserted at t' | 'skipped: why'
        self.pair_id = ''
        self._object_is_sumos = False

    # -- who is driven by whom -------------------------------------------------------------
    def _ours(self, name: str, ep: Episode) -> bool:
        """Placed by moveToXY (ego, our object, everything in traffic 'log')."""
        if name == 'ego':
            return ep.cfg.ego != 'sumo'
        if name == 'object':
            return ep.cfg.object_model != 'sumo'
        return self.s.traffic == 'log'

    def _logged(self, ep: Episode, k: int) -> dict[str, np.ndarray]:
        """name -> (x, y, vx, vy, length, width) of every other vehicle's log at step k."""
        out: dict[str, np.ndarray] = {}
        for name in ('lead_target', 'lead_origin'):
            t = getattr(ep, name)
            if t is not None:
                out[name] = np.array([t[k, 0], t[k, 1], t[k, 2], 0.0, t[k, 3],
                                      ep.model.core.features.leader_width_m])
        for j in np.flatnonzero(ep.others_present[k]):
            o = ep.others[k, j]
            out[ep.others_names[j]] = np.array([o[0], o[1], o[2], o[3], o[6], o[7]])
        return out

    # -- World -----------------------------------------------------------------------------
    def reset(self, ep: Episode) -> WorldState:
        ls = load_libsumo()
        while _ACTIVE:   # one simulation per process
            log.warning('closing the previous SUMO simulation of this process')
            _ACTIVE.pop().close()
        self._object_is_sumos = ep.cfg.object_model == 'sumo'
        self.pair_id = ep.inp.pair_id
        self.net = episode_network(ep)
        self.folder = Path(tempfile.mkdtemp(prefix=f'comm_planner_sumo_{self.pair_id}_'))
        try:
            return self._start(ls, ep)
        except BaseException:
            self.close()
            raise

    def _start(self, ls: Any, ep: Episode) -> WorldState:
        assert self.net is not None and self.folder is not None
        net_file = build_network(self.net, self.folder, self.pair_id)
        inp = ep.inp
        vehicles: dict[str, np.ndarray] = {
            'ego': np.array([*ep.ego[:4], *ep.ego_size]),
            'object': np.array([*ep.obj_log[0, :4], *inp.obj_size])}
        vehicles.update(self._logged(ep, 0))
        if self.s.traffic == 'sumo' and self.s.inflow:
            for j, name in enumerate(ep.others_names):
                k = np.flatnonzero(ep.others_present[:, j])
                if len(k) and k[0] > 0:
                    self.first_seen[name] = int(k[0])
        # every vehicle type that may be needed (traffic 'log' adds others later)
        types = {f't_{n}': (float(v[4]), float(v[5])) for n, v in vehicles.items()}
        for j, name in enumerate(ep.others_names):
            k = np.flatnonzero(ep.others_present[:, j])
            if len(k):
                types.setdefault(f't_{name}', (float(ep.others[k[0], j, 6]),
                                               float(ep.others[k[0], j, 7])))
        (self.folder / 'routes.rou.xml').write_text(routes_xml(self.net, types, self.s))
        self.ssm_file = self.folder / 'ssm.xml'
        args = ['sumo', '-n', str(net_file), '-r', str(self.folder / 'routes.rou.xml'),
                '--step-length', f'{ep.dt:g}', '--step-method.ballistic', 'true',
                '--begin', '0', '--no-step-log', 'true', '--no-warnings', 'true',
                '--duration-log.disable', 'true', '--time-to-teleport', '-1',
                '--collision.action', 'warn', '--collision.mingap-factor', '0',
                '--collision.check-junctions', 'true',
                '--device.ssm.explicit', 'ego', '--device.ssm.measures', 'TTC DRAC PET',
                '--device.ssm.range', f'{self.s.ssm_range_m:g}',
                '--device.ssm.file', str(self.ssm_file), '--seed', str(ep.cfg.seed)]
        if self.s.lane_change_model == 'SL2015':
            args += ['--lateral-resolution', f'{self.s.lateral_resolution_m:g}']
        try:
            ls.start(args)
        except Exception as exc:   # noqa: BLE001 - libsumo raises its own types on a bad load
            raise SumoError(f'{self.pair_id}: SUMO could not load the network ({exc}).') from None
        self.ls = ls
        _ACTIVE.append(self)
        self._check_lanes()
        for name, v in vehicles.items():
            self._add(ep, name, v)
        ls.simulationStep()
        here = set(ls.vehicle.getIDList())
        for name in list(self.in_sumo):
            if name not in here:
                self.in_sumo.discard(name)
                self.refused[name] = 'not inserted by SUMO'
        for name in self.in_sumo:
            # the logged speed exactly (departSpeed is capped at the lane's limit)
            ls.vehicle.setPreviousSpeed(name, max(float(vehicles[name][2]), 0.0))
            if self._ours(name, ep):
                ls.vehicle.setSpeedMode(name, 0)
                ls.vehicle.setLaneChangeMode(name, 0)
            else:
                ls.vehicle.setSpeed(name, -1.0)   # from now on SUMO's driver
        state = self._state(ep, 0, vehicles, ep.obj_log[0].copy(), ())
        return state

    def _check_lanes(self) -> None:
        """Every lane's centre line where Network says (SumoError otherwise)."""
        assert self.net is not None
        net = self.net
        for s in range(len(net.cuts()) - 1):
            for i, j in enumerate(net.alive(s)):
                shape = self.ls.lane.getShape(f'e{s}_{i}')
                want = -net.centre_y(j)
                if any(abs(y - want) > PLACE_TOL_M for _, y in shape):
                    raise SumoError(f'{self.pair_id}: SUMO built lane e{s}_{i} at y = '
                                    f'{shape[0][1]:.6f}, not {want:.6f}; the network does not '
                                    'match the road geometry.')

    def _add(self, ep: Episode, name: str, v: np.ndarray) -> None:
        """Insert a vehicle at (x, y, vx, vy) (refused ones are named)."""
        assert self.net is not None
        net = self.net
        x, y, vx, vy = (float(a) for a in v[:4])
        seg = net.segment(x)
        j = net.lane_of(y)
        lanes = net.alive(seg)
        if not net.x_start_m <= x <= net.x_end_m or j not in lanes:
            self.refused[name] = (f'outside the network at x = {x:.1f} m, y = {y:.2f} m '
                                  f'(lane {j}; lanes there {sorted(lanes)})')
            return
        try:
            self.ls.vehicle.add(name, f'r{seg}', typeID=f't_{name}', depart='now',
                                departLane=str(lanes.index(j)),
                                departPos=f'{x - net.cuts()[seg]:.6f}',
                                departSpeed=f'{min(max(vx, 0.0), net.speed_limit_mps):.6f}')
            self._place(name, x, y, vx, vy)
        except self.ls.TraCIException as exc:
            self.refused[name] = str(exc)
            try:
                self.ls.vehicle.remove(name)
            except self.ls.TraCIException:
                pass
            return
        self.in_sumo.add(name)

    def _place(self, name: str, x: float, y: float, vx: float, vy: float) -> None:
        self.ls.vehicle.moveToXY(name, '', -1, x, -y, _angle_deg(vx, vy), keepRoute=2)
        self.ls.vehicle.setSpeed(name, max(vx, 0.0))

    def step(self, ep: Episode, ego_next: np.ndarray | None, obj_next: np.ndarray | None
             ) -> WorldState:
        ls = self.ls
        k1 = ep.k + 1
        placed: dict[str, np.ndarray] = ({} if ego_next is None else
                                         {'ego': np.array([*ego_next[:4], *ep.ego_size])})
        if obj_next is not None:
            placed['object'] = np.array([*obj_next[:4], *ep.inp.obj_size])
        entering = self._entering(ep, k1) if self.first_seen else {}
        if self.s.traffic == 'log':
            logged = self._logged(ep, k1)
            for name in [n for n in self.in_sumo if n not in ('ego', 'object')]:
                if name not in logged:
                    ls.vehicle.remove(name)
                    self.in_sumo.discard(name)
            placed.update(logged)
        new = []
        try:
            for name, v in placed.items():
                if name in self.in_sumo:
                    self._place(name, float(v[0]), float(v[1]), float(v[2]), float(v[3]))
                elif name not in self.refused and name not in ('ego', 'object'):
                    self._add(ep, name, v)   # traffic 'log': a vehicle that appears
                    new.append(name)
            for name, v in entering.items():   # traffic 'sumo': SUMO drives it after this step
                self._add(ep, name, v)
            ls.simulationStep()
        except ls.TraCIException as exc:
            return WorldState(obj=ep.obj.copy(), lead_target=None, lead_origin=None,
                              flags=('sumo_error',),
                              stop=f'SUMO failed at t = {k1 * ep.dt:.1f} s: {exc}')
        self.steps += 1
        hits = tuple((c.collider, c.victim, str(c.type)) for c in ls.simulation.getCollisions())
        here = set(ls.vehicle.getIDList())
        for name, v in entering.items():
            if name in here:
                ls.vehicle.setPreviousSpeed(name, max(float(v[2]), 0.0))
                ls.vehicle.setSpeed(name, -1.0)
                self.inflow[name] = f'inserted at t = {k1 * ep.dt:.1f} s'
            elif name in self.in_sumo:
                self.in_sumo.discard(name)
                self.inflow[name] = f'not inserted by SUMO at t = {k1 * ep.dt:.1f} s'
            else:
                why = self.refused.pop(name, '')   # optional traffic: not a refused vehicle
                self.inflow[name] = f'refused at t = {k1 * ep.dt:.1f} s: {why}'
        for name in new:   # vehicles that appeared in this step: placed from now on
            if name in here:
                ls.vehicle.setPreviousSpeed(name, max(float(placed[name][2]), 0.0))
                ls.vehicle.setSpeedMode(name, 0)
                ls.vehicle.setLaneChangeMode(name, 0)
            elif name in self.in_sumo:
                self.in_sumo.discard(name)
                self.refused[name] = f'not inserted by SUMO at t = {k1 * ep.dt:.1f} s'

        ego = None
        if ego_next is None:                      # SUMO drives the ego (ego driver 'sumo')
            ego = self._read('ego', ep)
            if ego is None:
                return self._left(ep, 'ego', k1)
        if obj_next is None:
            obj = self._read('object', ep)
            if obj is None:
                return self._left(ep, 'object', k1)
        else:
            obj = np.asarray(obj_next, dtype=float).copy()
        ws = self._state(ep, k1, placed, obj, hits)
        ws.ego = ego
        return ws

    @staticmethod
    def _left(ep: Episode, who: str, k1: int) -> WorldState:
        """The stopping state when a vehicle SUMO drives (the ego, the object) has left."""
        return WorldState(obj=ep.obj.copy(), lead_target=None, lead_origin=None,
                          flags=('sumo_error',),
                          stop=f'the {who} left the SUMO simulation at t = {k1 * ep.dt:.1f} s')

    def _entering(self, ep: Episode, k1: int) -> dict[str, np.ndarray]:
        """Vehicles whose log starts at step k1, where their spot is free: no vehicle of the
        current step laterally overlapping and within s0 of its footprint (else skipped)."""
        j_of = {n: j for j, n in enumerate(ep.others_names)}
        cur = ep.current
        boxes = [(cur.ego[0], cur.ego[1], ep.ego_size[0], ep.ego_size[1]),
                 (cur.obj[0], cur.obj[1], ep.inp.obj_size[0], ep.inp.obj_size[1])]
        lw = ep.model.core.features.leader_width_m
        boxes += [(v[0], v[1], v[3], lw) for v in (cur.lead_target, cur.lead_origin)
                  if v is not None]
        if cur.others is not None:
            boxes += [(o[0], o[1], o[3], o[4]) for o in cur.others]
        s0 = self.s.idm.s0_m
        out = {}
        for name, k in self.first_seen.items():
            if k != k1:
                continue
            o = ep.others[k1, j_of[name]]
            x, y, length, width = o[0], o[1], o[6], o[7]
            block = [b for b in boxes if abs(b[1] - y) < 0.5 * (b[3] + width)
                     and x - length - s0 < b[0] and b[0] - b[2] < x + s0]
            if block:
                self.inflow[name] = (f'skipped at t = {k1 * ep.dt:.1f} s: its logged spot is '
                                     'taken')
                continue
            out[name] = np.array([o[0], o[1], o[2], o[3], o[6], o[7]])
        return out

    def _read(self, name: str, ep: Episode) -> np.ndarray | None:
        """(6,) x, y, vx, vy, ax, ay of a SUMO-driven vehicle (None when it has left)."""
        ls = self.ls
        if name not in self.in_sumo:
            return None
        try:
            x, ys = ls.vehicle.getPosition(name)
        except ls.TraCIException:
            self.in_sumo.discard(name)
            self.vanished[name] = self.steps * ep.dt
            return None
        if not math.isfinite(x) or x < -1e300:   # SUMO's INVALID position: it has left
            self.in_sumo.discard(name)
            self.vanished[name] = self.steps * ep.dt
            return None
        vy = -float(ls.vehicle.getLateralSpeed(name))
        ay = (vy - self.prev_vy.get(name, vy)) / ep.dt
        self.prev_vy[name] = vy
        return np.array([x, -ys, ls.vehicle.getSpeed(name), vy,
                         ls.vehicle.getAcceleration(name), ay])

    def _state(self, ep: Episode, k: int, placed: dict[str, np.ndarray], obj: np.ndarray,
               hits: tuple[tuple[str, str, str], ...]) -> WorldState:
        """The WorldState of step k: placed vehicles as commanded (their SUMO position checked),
        the others as SUMO moved them; roles assigned."""
        ls = self.ls
        here = set(ls.vehicle.getIDList())
        for name in list(self.in_sumo):
            if name not in here:
                self.in_sumo.discard(name)
                self.vanished[name] = k * ep.dt
        rows: dict[str, np.ndarray] = {}   # name -> x, y, vx, length, width
        for name, v in placed.items():
            if name in self.in_sumo:
                x, ys = ls.vehicle.getPosition(name)
                self.max_residual_m = max(self.max_residual_m, abs(x - v[0]), abs(-ys - v[1]))
            if name not in ('ego', 'object') and name in self.in_sumo:
                rows[name] = np.array([v[0], v[1], v[2], v[4], v[5]])
        if self.s.traffic == 'sumo' and k > 0:
            for name in sorted(self.in_sumo - {'ego', 'object'}):
                st = self._read(name, ep)
                if st is not None:
                    length = ls.vehicle.getLength(name)
                    rows[name] = np.array([st[0], st[1], st[2], length, ls.vehicle.getWidth(name)])
        lt, lo = self._roles(ep, rows)
        names = sorted(n for n in rows if n not in (lt[0] if lt else None, lo[0] if lo else None))
        others = np.array([rows[n] for n in names]) if names else None
        flags = ('sumo_refused_vehicle',) if self.refused else ()
        stop = ''
        for must in ('ego', 'object'):
            if must in self.refused:
                stop = f'SUMO refused the {must}: {self.refused[must]}'
        return WorldState(obj=obj, lead_target=None if lt is None else lt[1],
                          lead_origin=None if lo is None else lo[1], others=others,
                          others_ids=tuple(names), collisions=hits, flags=flags, stop=stop)

    def _roles(self, ep: Episode, rows: dict[str, np.ndarray]
               ) -> tuple[tuple[str, np.ndarray] | None, tuple[str, np.ndarray] | None]:
        """(name, (4,) x, y, vx, length) of lead_target and lead_origin."""
        def row4(name: str) -> tuple[str, np.ndarray]:
            r = rows[name]
            return name, np.array([r[0], r[1], r[2], r[3]])

        if self.s.leaders == 'log':
            return (row4('lead_target') if 'lead_target' in rows else None,
                    row4('lead_origin') if 'lead_origin' in rows else None)
        road = ep.inp.road
        ego_x = float(ep.ego[0])
        out: list[tuple[str, np.ndarray] | None] = []
        for yc in (road.target_center_y_m, road.origin_center_y_m):
            ahead = [(r[0], n) for n, r in rows.items()
                     if r[0] > ego_x and abs(r[1] - yc) < 0.5 * road.lane_width_m]
            out.append(row4(min(ahead)[1]) if ahead else None)
        return out[0], out[1]

    def reacts(self, name: str) -> bool:
        """SUMO's drivers react to the ego: the object 'sumo' and, with traffic 'sumo', all."""
        if name == 'ego':
            return False
        if name == 'object':
            return self._object_is_sumos
        return self.s.traffic == 'sumo'

    def close(self) -> dict[str, Any]:
        if self.closed:
            return self.summary
        self.closed = True
        if self.ls is not None:
            try:
                self.ls.close()
            except Exception:   # noqa: BLE001 - closing a simulation that failed to start
                pass
            if self in _ACTIVE:
                _ACTIVE.remove(self)
        ssm = parse_ssm(self.ssm_file) if self.ssm_file is not None else parse_ssm(Path())
        net = self.net
        self.summary = {
            'name': self.name, 'settings': asdict(self.s),
            'network': None if net is None else {
                'lanes': net.j_max - net.j_min + 1, 'lane_width_m': net.lane_width_m,
                'x_start_m': net.x_start_m, 'x_end_m': net.x_end_m,
                'lane_ends': [{'lane_from_boundary': j, 'x_m': x} for j, x in net.lane_end_x_m]},
            'refused': dict(self.refused), 'left_simulation': dict(self.vanished),
            'inflow': dict(self.inflow),
            'max_placement_residual_m': self.max_residual_m,
            'metrics': dict(ssm),
        }
        if self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)
        return self.summary


__all__ = ['LEADER_MODES', 'Network', 'SumoError', 'SumoSettings', 'SumoWorld', 'TRAFFIC_MODES',
           'check_available', 'episode_network', 'load_libsumo', 'netconvert_path', 'parse_ssm']
