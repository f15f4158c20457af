"""``visualization_msgs/MarkerArray`` of a mission for RViz and Foxglove (topic ``planner/markers``).

Everything is published as it is, in the NED world frame (``map_ned``): no conversion to ENU, so the
numbers on the wire are the suite's.  RViz draws a frame's +z upwards on screen; the shipped
``auv_bringup/rviz/mission.rviz`` turns its camera over ("Invert Z Axis"), so depth (+z in NED) is
drawn downwards and the manoeuvre appears the right way up.

Markers (namespace, id 0 each; a part that is not known yet, e.g. the vehicle before any odometry,
is left out):

* ``vehicle``: an arrow of the hull's length and diameter (``hull``: the vehicle file's ``L``, ``d``) at
  the vehicle pose (the arrow points along body x, so its pose *is* the odometry pose);
* ``goal``: an arrow at the goal pose;
* ``path``: a line strip through the planned positions (the poses of ``planner/path``);
* ``disturbance``, ``disturbance_estimate``: arrows from the vehicle along the world-frame force
  ``R [X, Y, Z]`` of the true disturbance (``sim/disturbance``) and of the observer's estimate,
  ``force_scale`` metres per newton.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from auv_msgs_py import conversions

__all__ = ['mission_markers', 'COLORS']

COLORS = {'vehicle': (1.0, 0.85, 0.0, 1.0), 'goal': (0.1, 0.9, 0.2, 0.8), 'path': (0.0, 0.8, 1.0, 1.0),
          'disturbance': (1.0, 0.15, 0.1, 1.0), 'disturbance_estimate': (1.0, 0.55, 0.0, 0.9)}
_IDENTITY = Pose(orientation=Quaternion(w=1.0))


def _marker(ns: str, kind: int, header, **fields) -> Marker:
    r, g, b, a = COLORS[ns]
    m = Marker(header=header, ns=ns, id=0, type=kind, action=Marker.ADD, color=ColorRGBA(r=r, g=g, b=b, a=a),
               lifetime=Duration(), frame_locked=False)
    for key, value in fields.items():
        setattr(m, key, value)
    return m


def _point(p) -> Point:
    x, y, z = (float(v) for v in p)
    return Point(x=x, y=y, z=z)


def mission_markers(stamp, frame_id: str, *, vehicle=None, goal=None, path=None, disturbance=None,
                    disturbance_estimate=None, force_scale: float = 0.1, hull=(1.33, 0.191)) -> MarkerArray:
    """The mission's markers in ``frame_id`` (NED world).

    ``vehicle``, ``goal``: 4x4 poses; ``path``: (n, 3) positions; ``disturbance``,
    ``disturbance_estimate``: world-frame forces (3,) [N] drawn from the vehicle position; ``hull``:
    length and diameter [m] of the vehicle arrow (default REMUS 100, Prestero 2001).  Values are
    checked as :mod:`auv_msgs_py.conversions` checks them (finite, orthonormal rotations).
    """
    header = conversions.header_msg(stamp, frame_id)
    out = []
    if vehicle is not None:
        out.append(_marker('vehicle', Marker.ARROW, header, pose=conversions.pose_msg(vehicle, 'vehicle'),
                           scale=Vector3(x=float(hull[0]), y=float(hull[1]), z=float(hull[1]))))
    if goal is not None:
        out.append(_marker('goal', Marker.ARROW, header, pose=conversions.pose_msg(goal, 'goal'),
                           scale=Vector3(x=1.0, y=0.15, z=0.15)))
    if path is not None and len(path) >= 2:
        pts = np.asarray(path, dtype=float).reshape(-1, 3)
        if not np.isfinite(pts).all():
            raise conversions.ConversionError('path: positions must be finite')
        out.append(_marker('path', Marker.LINE_STRIP, header, pose=_IDENTITY, scale=Vector3(x=0.05),
                           points=[_point(p) for p in pts]))
    if vehicle is not None:
        origin = np.asarray(vehicle, dtype=float)[:3, 3]
        for ns, force in (('disturbance', disturbance), ('disturbance_estimate', disturbance_estimate)):
            if force is None:
                continue
            f = np.asarray(force, dtype=float).reshape(3)
            if not np.isfinite(f).all():
                raise conversions.ConversionError(f'{ns}: force must be finite, got {f.tolist()}')
            out.append(_marker(ns, Marker.ARROW, header, pose=_IDENTITY, scale=Vector3(x=0.06, y=0.15, z=0.2),
                               points=[_point(origin), _point(origin + force_scale * f)]))
    return MarkerArray(markers=out)
