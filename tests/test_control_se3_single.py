"""The unbatched se3 logarithms (so3_log_single, log_single) agree with the batched ones."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_msgs_py import se3, se3_single

angles = st.floats(0.0, np.pi - 1e-6)
unit = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(lambda a: np.linalg.norm(a) > 1e-3)


@settings(max_examples=300, deadline=None)
@given(unit, angles, st.tuples(*[st.floats(-50, 50)] * 3))
def test_log_single_matches_batched(axis, theta, p):
    w = np.asarray(axis) / np.linalg.norm(axis) * theta
    T = se3.make_pose(se3.so3_exp(w), np.asarray(p))
    assert np.allclose(se3_single.so3_log_single(T[:3, :3]), se3.so3_log(T[:3, :3]), rtol=0, atol=1e-12)
    assert np.allclose(se3_single.log_single(T), se3.log(T), rtol=0, atol=1e-10)


def test_log_single_small_and_near_pi():
    for theta in (0.0, 1e-9, 1e-5, 0.3, 0.6, np.pi / 2, np.pi - 1e-6, np.pi):
        xi = np.array([1.0, -2.0, 0.5, 0.0, 0.0, 0.0])
        xi[3:] = theta * np.array([0.48, -0.6, 0.64])
        T = se3.exp(xi)
        assert np.allclose(se3_single.log_single(T), se3.log(T), atol=1e-10)
        if theta < np.pi - 1e-7:
            assert np.allclose(se3_single.log_single(T), xi, atol=1e-9)
