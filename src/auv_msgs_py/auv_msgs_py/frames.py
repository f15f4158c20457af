"""NED/FRD <-> ENU/FLU, for users who work in REP-103/REP-105 frames (``CONVENTIONS.md``).

The suite computes and publishes in Fossen's frames: world NED (frame id ``map_ned``), body FRD
(``base_link_frd``).  A REP-105 user relates them to ``map`` (ENU) and ``base_link`` (FLU) by two
static transforms:

* ``map -> map_ned``: yaw +pi/2 then roll pi, the rotation ``A = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]``
  (quaternion ``(sqrt(1/2), sqrt(1/2), 0, 0)``), so that ENU coordinates are ``(y, x, -z)`` of NED;
* ``base_link -> base_link_frd``: roll pi, ``B = diag(1, -1, -1)`` (quaternion ``(1, 0, 0, 0)``),
  so that FLU coordinates are ``(x, -y, -z)`` of FRD.

Hence a pose ``g`` of ``base_link_frd`` in ``map_ned`` becomes ``A g B`` (``base_link`` in
``map``), body twists and wrenches become ``blockdiag(B, B) nu`` (``Ad_B``; both frames share their
origin), world vectors become ``A v``.  Both maps are involutions, yet each direction has its own
name so that call sites say which way they go.

Every function on arrays is an exact signed permutation (bit-for-bit reversible), except the
quaternion form of a pose, which costs a few ulp (a product with ``sqrt(1/2)``).  Convert once,
at the boundary: the ``*_frame_id`` helpers refuse to convert a frame id that is already in the
target convention, so a message converted twice is an error, not a silent mirror image.
All functions accept leading batch axes.
"""

from __future__ import annotations

import numpy as np

from auv_msgs_py.inputs import excerpt

__all__ = [
    'WORLD_FRAME_ID', 'BODY_FRAME_ID', 'ENU_WORLD_FRAME_ID', 'FLU_BODY_FRAME_ID',
    'R_ENU_NED', 'R_FLU_FRD', 'T_MAP_MAP_NED', 'T_BASE_LINK_BASE_LINK_FRD',
    'Q_MAP_MAP_NED', 'Q_BASE_LINK_BASE_LINK_FRD', 'FrameConversionError',
    'ned_to_enu_vector', 'enu_to_ned_vector', 'frd_to_flu_vector', 'flu_to_frd_vector',
    'ned_to_enu_pose', 'enu_to_ned_pose', 'ned_to_enu_pose_pq', 'enu_to_ned_pose_pq',
    'frd_to_flu_twist', 'flu_to_frd_twist', 'frd_to_flu_wrench', 'flu_to_frd_wrench',
    'ned_to_enu_covariance', 'enu_to_ned_covariance', 'frd_to_flu_covariance', 'flu_to_frd_covariance',
    'ned_to_enu_frame_id', 'enu_to_ned_frame_id',
]

# Default frame ids on the wire (CONVENTIONS.md); nodes take them as parameters (see ``topics``).
WORLD_FRAME_ID = 'map_ned'
BODY_FRAME_ID = 'base_link_frd'
ENU_WORLD_FRAME_ID = 'map'
FLU_BODY_FRAME_ID = 'base_link'

_NED_SUFFIX = '_ned'
_FRD_SUFFIX = '_frd'

#: Rotation of ``map_ned`` in ``map`` (yaw +pi/2 then roll pi): NED coordinates -> ENU coordinates.
R_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: Rotation of ``base_link_frd`` in ``base_link`` (roll pi): FRD coordinates -> FLU coordinates.
R_FLU_FRD = np.diag([1.0, -1.0, -1.0])
#: The two static transforms as poses (4x4) and as ROS quaternions (x, y, z, w).
T_MAP_MAP_NED = np.block([[R_ENU_NED, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]])
T_BASE_LINK_BASE_LINK_FRD = np.block([[R_FLU_FRD, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]])
Q_MAP_MAP_NED = np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0])
Q_BASE_LINK_BASE_LINK_FRD = np.array([1.0, 0.0, 0.0, 0.0])

# The rotations as signed permutations, applied by indexing (exact, no rounding).
_A_ROWS, _A_SIGNS = [1, 0, 2], np.array([1.0, 1.0, -1.0])
_B_SIGNS = np.array([1.0, -1.0, -1.0])
_B6_SIGNS = np.concatenate([_B_SIGNS, _B_SIGNS])


class FrameConversionError(ValueError):
    """A conversion that does not apply (wrong shape, or a frame already in the target convention)."""


def _last_axis(x, n: int, what: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim < 1 or x.shape[-1] != n:
        raise FrameConversionError(f'{what}: expected shape (..., {n}), got {x.shape}')
    return x


def _square(x, n: int, what: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim < 2 or x.shape[-2:] != (n, n):
        raise FrameConversionError(f'{what}: expected shape (..., {n}, {n}), got {x.shape}')
    return x


def _apply_A(v: np.ndarray) -> np.ndarray:
    """``A v`` over the last axis (length 3)."""
    return v[..., _A_ROWS] * _A_SIGNS


# ---------------------------------------------------------------------------------------------
# Vectors

def ned_to_enu_vector(v) -> np.ndarray:
    """World vector (position, velocity, force) NED -> ENU: ``(n, e, d) -> (e, n, -d)``; ``(..., 3)``."""
    return _apply_A(_last_axis(v, 3, 'vector'))


def enu_to_ned_vector(v) -> np.ndarray:
    """World vector ENU -> NED: ``(e, n, u) -> (n, e, -u)``; ``(..., 3)``."""
    return _apply_A(_last_axis(v, 3, 'vector'))


def frd_to_flu_vector(v) -> np.ndarray:
    """Body vector FRD -> FLU: ``(f, r, d) -> (f, -r, -d)``; ``(..., 3)``."""
    return _last_axis(v, 3, 'vector') * _B_SIGNS


def flu_to_frd_vector(v) -> np.ndarray:
    """Body vector FLU -> FRD: ``(f, l, u) -> (f, -l, -u)``; ``(..., 3)``."""
    return _last_axis(v, 3, 'vector') * _B_SIGNS


# ---------------------------------------------------------------------------------------------
# Poses

def _pose_AgB(g) -> np.ndarray:
    g = _square(g, 4, 'pose')
    out = np.array(g, dtype=float, copy=True)
    # A R B: permute/sign the rows (A), then sign the columns (B).
    out[..., :3, :3] = g[..., _A_ROWS, :3] * _A_SIGNS[:, None] * _B_SIGNS
    out[..., :3, 3] = _apply_A(g[..., :3, 3])
    return out


def ned_to_enu_pose(g) -> np.ndarray:
    """Pose of ``base_link_frd`` in ``map_ned`` -> pose of ``base_link`` in ``map``: ``A g B``.

    ``g``: ``(..., 4, 4)``.  Exact (a signed permutation of the entries).
    """
    return _pose_AgB(g)


def enu_to_ned_pose(g) -> np.ndarray:
    """Pose of ``base_link`` in ``map`` -> pose of ``base_link_frd`` in ``map_ned``: ``A^T g B^T``."""
    return _pose_AgB(g)


def _quat_AqB(q) -> np.ndarray:
    # q_A (x) q (x) q_B with q_A = (i + j)/sqrt 2 and q_B = i, written out (sign flipped overall,
    # which is the same rotation): (x + y, x - y, w - z, w + z) / sqrt 2.  Applying it twice
    # returns q itself (not -q), so the round trip keeps the quaternion's hemisphere.
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([x + y, x - y, w - z, w + z], axis=-1) * np.sqrt(0.5)


def ned_to_enu_pose_pq(position, quaternion) -> tuple[np.ndarray, np.ndarray]:
    """Position ``(..., 3)`` and quaternion ``(..., 4)`` (x, y, z, w) from NED/FRD to ENU/FLU.

    The position is exact; the quaternion costs a few ulp.  The quaternion is used as given
    (validate it first, e.g. with ``conversions``); its norm is preserved.
    """
    return (_apply_A(_last_axis(position, 3, 'position')),
            _quat_AqB(_last_axis(quaternion, 4, 'quaternion')))


def enu_to_ned_pose_pq(position, quaternion) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`ned_to_enu_pose_pq` (ENU/FLU -> NED/FRD)."""
    return (_apply_A(_last_axis(position, 3, 'position')),
            _quat_AqB(_last_axis(quaternion, 4, 'quaternion')))


# ---------------------------------------------------------------------------------------------
# Body twists and wrenches (nu = [u, v, w, p, q, r], tau = [X, Y, Z, K, M, N])

def frd_to_flu_twist(nu) -> np.ndarray:
    """Body twist FRD -> FLU: ``Ad_B nu = (u, -v, -w, p, -q, -r)``; ``(..., 6)``.

    A nose-up pitch rate is ``q > 0`` in FRD and ``q < 0`` in FLU (rotation about the port axis).
    """
    return _last_axis(nu, 6, 'twist') * _B6_SIGNS


def flu_to_frd_twist(nu) -> np.ndarray:
    """Body twist FLU -> FRD; ``(..., 6)``."""
    return _last_axis(nu, 6, 'twist') * _B6_SIGNS


def frd_to_flu_wrench(tau) -> np.ndarray:
    """Body wrench FRD -> FLU: ``(X, -Y, -Z, K, -M, -N)``; ``(..., 6)`` (same origin, so no lever arm)."""
    return _last_axis(tau, 6, 'wrench') * _B6_SIGNS


def flu_to_frd_wrench(tau) -> np.ndarray:
    """Body wrench FLU -> FRD; ``(..., 6)``."""
    return _last_axis(tau, 6, 'wrench') * _B6_SIGNS


# ---------------------------------------------------------------------------------------------
# Covariances (6x6, ROS order: x, y, z, then rotation about x, y, z)

def _congruence(C, signs: np.ndarray, rows) -> np.ndarray:
    C = _square(C, 6, 'covariance')
    return C[..., rows, :][..., :, rows] * signs[:, None] * signs


_A6_ROWS = [1, 0, 2, 4, 3, 5]
_A6_SIGNS = np.concatenate([_A_SIGNS, _A_SIGNS])


def ned_to_enu_covariance(C) -> np.ndarray:
    """World-frame 6x6 covariance (position, small rotation about world axes) NED -> ENU.

    ``blockdiag(A, A) C blockdiag(A, A)^T``, exact; ``(..., 6, 6)``.
    """
    return _congruence(C, _A6_SIGNS, _A6_ROWS)


def enu_to_ned_covariance(C) -> np.ndarray:
    """World-frame 6x6 covariance ENU -> NED; ``(..., 6, 6)``."""
    return _congruence(C, _A6_SIGNS, _A6_ROWS)


def frd_to_flu_covariance(C) -> np.ndarray:
    """Body-frame 6x6 covariance (e.g. of ``nu``) FRD -> FLU: ``Ad_B C Ad_B^T``, exact; ``(..., 6, 6)``."""
    return _congruence(C, _B6_SIGNS, list(range(6)))


def flu_to_frd_covariance(C) -> np.ndarray:
    """Body-frame 6x6 covariance FLU -> FRD; ``(..., 6, 6)``."""
    return _congruence(C, _B6_SIGNS, list(range(6)))


# ---------------------------------------------------------------------------------------------
# Frame ids: the guard against converting twice

def ned_to_enu_frame_id(frame_id: str) -> str:
    """``'map_ned' -> 'map'``, ``'base_link_frd' -> 'base_link'`` (any ``*_ned`` / ``*_frd``).

    Raises :class:`FrameConversionError` for a frame id without the suffix: the data is not in
    NED/FRD (converting it would convert twice).
    """
    if not isinstance(frame_id, str):
        raise FrameConversionError(f'frame_id: expected a string, got {type(frame_id).__name__}')
    for suffix in (_NED_SUFFIX, _FRD_SUFFIX):
        if frame_id.endswith(suffix) and len(frame_id) > len(suffix):
            return frame_id[:-len(suffix)]
    raise FrameConversionError(
        f"frame_id: {excerpt(frame_id)} is not a NED/FRD frame (no '{_NED_SUFFIX}' or '{_FRD_SUFFIX}' suffix); "
        'refusing to convert it to ENU/FLU (it would be converted twice)')


def enu_to_ned_frame_id(frame_id: str, kind: str) -> str:
    """``('map', 'world') -> 'map_ned'``, ``('base_link', 'body') -> 'base_link_frd'``.

    Raises :class:`FrameConversionError` for a frame id that is already NED/FRD.
    """
    if kind not in ('world', 'body'):
        raise FrameConversionError(f"kind: expected 'world' or 'body', got {excerpt(kind)}")
    if not isinstance(frame_id, str) or not frame_id:
        raise FrameConversionError(f'frame_id: expected a non-empty string, got {excerpt(frame_id)}')
    if frame_id.endswith(_NED_SUFFIX) or frame_id.endswith(_FRD_SUFFIX):
        raise FrameConversionError(
            f'frame_id: {excerpt(frame_id)} is already a NED/FRD frame; refusing to convert it again')
    return frame_id + (_NED_SUFFIX if kind == 'world' else _FRD_SUFFIX)
