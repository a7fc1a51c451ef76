"""RViz / Foxglove markers of a plan (road, lattice, chosen path, vehicles) and of the planes.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    pass

from comm_planner.nodes.messages import stamped_header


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
    header = stamped_header(state, frame_id)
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
    header = stamped_header(c, frame_id)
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
