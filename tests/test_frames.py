"""NED/FRD <-> ENU/FLU (``auv_msgs_py.frames``; CONVENTIONS.md, REP-103, REP-105).

Hand-checked values: NED north is ENU y, NED down is ENU -z; FRD forward stays FLU forward, FRD
starboard is FLU -y; a level vehicle heading north in NED has ENU yaw +pi/2; a nose-up pitch is
positive in NED/FRD and negative in ENU/FLU.  The static transforms are checked against scipy's
``from_euler`` with the sequence CONVENTIONS.md states.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from auv_msgs_py import frames, se3

PI = np.pi
EXAMPLES = settings(max_examples=200, deadline=None)
FINITE = st.floats(-1e3, 1e3, allow_nan=False)
vec3 = st.lists(FINITE, min_size=3, max_size=3).map(np.array)
vec6 = st.lists(FINITE, min_size=6, max_size=6).map(np.array)


@st.composite
def poses(draw):
    xi = np.array(draw(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6)))
    xi[:3] *= 30.0
    return se3.exp(xi)


# ---------------------------------------------------------------------------------------------
# The static transforms

def test_map_to_map_ned_is_yaw_then_roll():
    # CONVENTIONS.md: map -> map_ned is yaw +pi/2 then roll pi (intrinsic Z then X).
    rot = Rotation.from_euler('ZYX', [PI / 2, 0.0, PI])
    np.testing.assert_allclose(frames.R_ENU_NED, rot.as_matrix(), atol=1e-15)
    q = rot.as_quat()
    np.testing.assert_allclose(frames.Q_MAP_MAP_NED, q * np.sign(q[0]), atol=1e-15)
    np.testing.assert_allclose(se3.quat_to_rotmat(frames.Q_MAP_MAP_NED), frames.R_ENU_NED, atol=1e-15)
    np.testing.assert_array_equal(frames.T_MAP_MAP_NED[:3, :3], frames.R_ENU_NED)
    np.testing.assert_array_equal(frames.T_MAP_MAP_NED[:3, 3], 0.0)


def test_base_link_to_base_link_frd_is_roll_pi():
    rot = Rotation.from_euler('X', PI)
    np.testing.assert_allclose(frames.R_FLU_FRD, rot.as_matrix(), atol=1e-15)
    np.testing.assert_allclose(se3.quat_to_rotmat(frames.Q_BASE_LINK_BASE_LINK_FRD), frames.R_FLU_FRD,
                               atol=1e-15)
    np.testing.assert_array_equal(frames.T_BASE_LINK_BASE_LINK_FRD[:3, :3], frames.R_FLU_FRD)


def test_default_frame_ids():
    assert frames.WORLD_FRAME_ID == 'map_ned'
    assert frames.BODY_FRAME_ID == 'base_link_frd'
    assert frames.ENU_WORLD_FRAME_ID == 'map'
    assert frames.FLU_BODY_FRAME_ID == 'base_link'


# ---------------------------------------------------------------------------------------------
# Hand-checked values

def test_world_vectors_by_hand():
    np.testing.assert_array_equal(frames.ned_to_enu_vector([1.0, 0, 0]), [0, 1, 0])   # north
    np.testing.assert_array_equal(frames.ned_to_enu_vector([0, 1.0, 0]), [1, 0, 0])   # east
    np.testing.assert_array_equal(frames.ned_to_enu_vector([0, 0, 1.0]), [0, 0, -1])  # down
    np.testing.assert_array_equal(frames.enu_to_ned_vector([0, 0, 5.0]), [0, 0, -5])  # 5 m up


def test_body_vectors_by_hand():
    np.testing.assert_array_equal(frames.frd_to_flu_vector([1.0, 0, 0]), [1, 0, 0])   # forward
    np.testing.assert_array_equal(frames.frd_to_flu_vector([0, 1.0, 0]), [0, -1, 0])  # starboard
    np.testing.assert_array_equal(frames.frd_to_flu_vector([0, 0, 1.0]), [0, 0, -1])  # down


def test_level_vehicle_heading_north():
    g = se3.make_pose(np.eye(3), [10.0, 20.0, 5.0])   # 10 m north, 20 m east, 5 m deep
    ge = frames.ned_to_enu_pose(g)
    np.testing.assert_array_equal(ge[:3, 3], [20.0, 10.0, -5.0])
    np.testing.assert_allclose(ge[:3, :3], Rotation.from_euler('z', PI / 2).as_matrix(), atol=1e-15)
    # The nose points north (ENU +y) in both descriptions.
    np.testing.assert_array_equal(ge[:3, :3] @ [1.0, 0, 0], [0, 1, 0])


@EXAMPLES
@given(st.floats(-PI, PI), st.floats(-1.5, 1.5), st.floats(-PI, PI))
def test_euler_angles_map_as_expected(phi, theta, psi):
    # NED (phi, theta, psi) -> ENU (phi, -theta, pi/2 - psi): heading is measured from east
    # anticlockwise, and nose-up pitch is negative about the FLU y (port) axis.
    R_ned = se3.rpy_to_rotmat([phi, theta, psi])
    R_enu = frames.ned_to_enu_pose(se3.make_pose(R_ned, np.zeros(3)))[:3, :3]
    ref = Rotation.from_euler('ZYX', [PI / 2 - psi, -theta, phi]).as_matrix()
    np.testing.assert_allclose(R_enu, ref, atol=1e-14)


def test_pitch_up_by_hand():
    # 0.3 rad nose up in NED/FRD: the nose rises (NED -z, ENU +z) in both descriptions.
    R_ned = se3.rpy_to_rotmat([0.0, 0.3, 0.0])
    nose_ned = R_ned @ [1.0, 0, 0]
    assert nose_ned[2] < 0.0
    R_enu = frames.ned_to_enu_pose(se3.make_pose(R_ned, np.zeros(3)))[:3, :3]
    nose_enu = R_enu @ [1.0, 0, 0]
    np.testing.assert_allclose(nose_enu, [0.0, np.cos(0.3), np.sin(0.3)], atol=1e-15)
    # The pitch rate that produces it: q > 0 in FRD, q < 0 in FLU.
    nu = np.array([0, 0, 0, 0, 0.3, 0])
    np.testing.assert_array_equal(frames.frd_to_flu_twist(nu), [0, 0, 0, 0, -0.3, 0])
    # Body rates act on the right: R_enu(t) = R_enu(0) exp(t skew(omega_flu)).
    np.testing.assert_allclose(frames.ned_to_enu_pose(se3.exp(nu))[:3, :3],
                               R_enu_level() @ se3.exp(frames.frd_to_flu_twist(nu))[:3, :3], atol=1e-15)


def R_enu_level():
    """Orientation of a level vehicle heading north, in ENU: yaw +pi/2."""
    return Rotation.from_euler('z', PI / 2).as_matrix()


def test_twist_and_wrench_by_hand():
    nu = np.array([1.5, 0.2, -0.1, 0.01, 0.02, -0.03])
    np.testing.assert_array_equal(frames.frd_to_flu_twist(nu), [1.5, -0.2, 0.1, 0.01, -0.02, 0.03])
    tau = np.array([10.0, 1.0, 2.0, 0.5, 3.0, -4.0])
    np.testing.assert_array_equal(frames.frd_to_flu_wrench(tau), [10.0, -1.0, -2.0, 0.5, -3.0, 4.0])


# ---------------------------------------------------------------------------------------------
# Consistency with the SE(3) maths

@EXAMPLES
@given(poses())
def test_pose_matches_the_static_transforms(g):
    ref = frames.T_MAP_MAP_NED @ g @ frames.T_BASE_LINK_BASE_LINK_FRD
    np.testing.assert_allclose(frames.ned_to_enu_pose(g), ref, rtol=0, atol=1e-15 * (1 + np.abs(g).max()))
    assert frames.ned_to_enu_pose(g)[3].tolist() == [0.0, 0.0, 0.0, 1.0]


@EXAMPLES
@given(poses(), vec6.map(lambda x: x / 300.0))
def test_twist_conversion_commutes_with_the_kinematics(g, xi):
    # g exp(xi) in NED/FRD is (A g B)(B exp(xi) B) = g_enu exp(Ad_B xi): the body twist map is Ad_B.
    lhs = frames.ned_to_enu_pose(g @ se3.exp(xi))
    rhs = frames.ned_to_enu_pose(g) @ se3.exp(frames.frd_to_flu_twist(xi))
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-12 * (1 + np.abs(lhs).max()))


@EXAMPLES
@given(vec6, vec6)
def test_power_is_frame_independent(nu, tau):
    lhs = frames.frd_to_flu_wrench(tau) @ frames.frd_to_flu_twist(nu)
    assert lhs == pytest.approx(tau @ nu, rel=1e-12, abs=1e-9)


@EXAMPLES
@given(poses())
def test_pq_form_agrees_with_matrix_form(g):
    p, q = frames.ned_to_enu_pose_pq(g[:3, 3], se3.rotmat_to_quat(g[:3, :3]))
    ge = frames.ned_to_enu_pose(g)
    np.testing.assert_array_equal(p, ge[:3, 3])
    np.testing.assert_allclose(se3.quat_to_rotmat(q), ge[:3, :3], rtol=0, atol=2e-15)
    assert abs(np.linalg.norm(q) - 1.0) <= 1e-15


# ---------------------------------------------------------------------------------------------
# Round trips (exact except the quaternion form)

@EXAMPLES
@given(poses())
def test_pose_round_trip_is_exact(g):
    np.testing.assert_array_equal(frames.enu_to_ned_pose(frames.ned_to_enu_pose(g)), g)
    np.testing.assert_array_equal(frames.ned_to_enu_pose(frames.enu_to_ned_pose(g)), g)


@EXAMPLES
@given(vec3, st.lists(st.floats(-1, 1), min_size=4, max_size=4).map(np.array))
def test_pq_round_trip(p, q):
    n = np.linalg.norm(q)
    q = q / n if n > 1e-3 else np.array([0.0, 0.0, 0.0, 1.0])
    p2, q2 = frames.enu_to_ned_pose_pq(*frames.ned_to_enu_pose_pq(p, q))
    np.testing.assert_array_equal(p2, p)
    np.testing.assert_allclose(q2, q, rtol=0, atol=1e-15)   # same hemisphere, a few ulp


@EXAMPLES
@given(vec3, vec6)
def test_vector_twist_wrench_round_trips_are_exact(v, nu):
    np.testing.assert_array_equal(frames.enu_to_ned_vector(frames.ned_to_enu_vector(v)), v)
    np.testing.assert_array_equal(frames.flu_to_frd_vector(frames.frd_to_flu_vector(v)), v)
    np.testing.assert_array_equal(frames.flu_to_frd_twist(frames.frd_to_flu_twist(nu)), nu)
    np.testing.assert_array_equal(frames.flu_to_frd_wrench(frames.frd_to_flu_wrench(nu)), nu)


def test_covariances():
    rng = np.random.default_rng(0)
    L = rng.normal(size=(6, 6))
    C = L @ L.T
    A6 = np.kron(np.eye(2), frames.R_ENU_NED)
    B6 = np.kron(np.eye(2), frames.R_FLU_FRD)
    np.testing.assert_array_equal(frames.ned_to_enu_covariance(C), A6 @ C @ A6.T)
    np.testing.assert_array_equal(frames.frd_to_flu_covariance(C), B6 @ C @ B6.T)
    np.testing.assert_array_equal(frames.enu_to_ned_covariance(frames.ned_to_enu_covariance(C)), C)
    np.testing.assert_array_equal(frames.flu_to_frd_covariance(frames.frd_to_flu_covariance(C)), C)
    # A variance of the north position becomes a variance of the ENU y position.
    D = np.diag([4.0, 1.0, 0.25, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(np.diag(frames.ned_to_enu_covariance(D)), [1.0, 4.0, 0.25, 0.2, 0.1, 0.3])


def test_batched_equals_looped():
    rng = np.random.default_rng(1)
    g = se3.exp(rng.normal(size=(2, 3, 6)))
    nu = rng.normal(size=(2, 3, 6))
    q = se3.rotmat_to_quat(g[..., :3, :3])
    ge = frames.ned_to_enu_pose(g)
    pe, qe = frames.ned_to_enu_pose_pq(g[..., :3, 3], q)
    for idx in np.ndindex(2, 3):
        np.testing.assert_array_equal(ge[idx], frames.ned_to_enu_pose(g[idx]))
        np.testing.assert_array_equal(frames.frd_to_flu_twist(nu)[idx], frames.frd_to_flu_twist(nu[idx]))
        p1, q1 = frames.ned_to_enu_pose_pq(g[idx][:3, 3], q[idx])
        np.testing.assert_array_equal(pe[idx], p1)
        np.testing.assert_array_equal(qe[idx], q1)


def test_inputs_are_not_modified():
    g = se3.exp([1.0, 2, 3, 0.1, 0.2, 0.3])
    copy = g.copy()
    frames.ned_to_enu_pose(g)
    np.testing.assert_array_equal(g, copy)


# ---------------------------------------------------------------------------------------------
# Errors and the "never convert twice" guard

def test_frame_ids_convert_once():
    assert frames.ned_to_enu_frame_id('map_ned') == 'map'
    assert frames.ned_to_enu_frame_id('base_link_frd') == 'base_link'
    assert frames.ned_to_enu_frame_id('remus/base_link_frd') == 'remus/base_link'
    assert frames.enu_to_ned_frame_id('map', 'world') == 'map_ned'
    assert frames.enu_to_ned_frame_id('base_link', 'body') == 'base_link_frd'
    with pytest.raises(frames.FrameConversionError, match="'map' is not a NED/FRD frame"):
        frames.ned_to_enu_frame_id(frames.ned_to_enu_frame_id('map_ned'))
    with pytest.raises(frames.FrameConversionError, match="'map_ned' is already a NED/FRD frame"):
        frames.enu_to_ned_frame_id('map_ned', 'world')
    with pytest.raises(frames.FrameConversionError, match="'base_link_frd' is already"):
        frames.enu_to_ned_frame_id('base_link_frd', 'body')
    with pytest.raises(frames.FrameConversionError, match="kind: expected 'world' or 'body'"):
        frames.enu_to_ned_frame_id('map', 'up')
    with pytest.raises(frames.FrameConversionError, match='non-empty'):
        frames.enu_to_ned_frame_id('', 'world')
    with pytest.raises(frames.FrameConversionError, match="'_ned' is not a NED/FRD frame"):
        frames.ned_to_enu_frame_id('_ned')


@pytest.mark.parametrize('func, arg, message', [
    (frames.ned_to_enu_vector, np.zeros(4), r'vector: expected shape \(\.\.\., 3\), got \(4,\)'),
    (frames.frd_to_flu_twist, np.zeros(3), r'twist: expected shape \(\.\.\., 6\), got \(3,\)'),
    (frames.frd_to_flu_wrench, np.zeros((2, 5)), r'wrench: expected shape \(\.\.\., 6\), got \(2, 5\)'),
    (frames.ned_to_enu_pose, np.eye(3), r'pose: expected shape \(\.\.\., 4, 4\), got \(3, 3\)'),
    (frames.ned_to_enu_covariance, np.eye(3), r'covariance: expected shape \(\.\.\., 6, 6\)'),
    (frames.ned_to_enu_vector, 1.0, r'vector: expected shape \(\.\.\., 3\), got \(\)'),
])
def test_bad_shapes_name_the_argument(func, arg, message):
    with pytest.raises(frames.FrameConversionError, match=message):
        func(arg)


def test_bad_quaternion_shape():
    with pytest.raises(frames.FrameConversionError, match='quaternion: expected shape'):
        frames.ned_to_enu_pose_pq(np.zeros(3), np.zeros(3))
    with pytest.raises(frames.FrameConversionError, match='position: expected shape'):
        frames.ned_to_enu_pose_pq(np.zeros(2), np.zeros(4))
