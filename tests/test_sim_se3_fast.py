"""The unbatched se3 fast paths used by the simulator agree with the batched reference."""

from __future__ import annotations

import numpy as np
import pytest

from auv_msgs_py import se3, se3_single


@pytest.mark.parametrize('scale', [0.0, 1e-9, 1e-3, 0.03, 0.06, 0.1, 0.45, 0.55, 1.0, 2.0, 3.1])
def test_exp_single_matches_exp(scale):
    rng = np.random.default_rng(int(scale * 1000))
    for xi in rng.normal(size=(200, 6)) * scale:
        # se3.exp of a single twist dispatches to exp_single: compare with the batched kernel.
        batched = se3.exp(xi[None])[0]
        tol = 2e-15 * max(1.0, float(np.max(np.abs(xi))))   # rounding grows with |xi|
        assert np.max(np.abs(se3_single.exp_single(xi) - batched)) <= tol
        assert np.max(np.abs(se3_single.exp_single(xi.tolist()) - batched)) <= tol
        R = np.array(se3_single.so3_exp_single(xi[3:])).reshape(3, 3)
        assert np.max(np.abs(R - se3.so3_exp(xi[None, 3:])[0])) <= 2e-15
        assert np.max(np.abs(R.T @ R - np.eye(3))) <= 2e-15
        a = xi[:3] * 10.0
        rot = np.array(se3_single.so3_rotate_single(xi[3:], a))
        assert np.max(np.abs(rot - se3.so3_exp(xi[None, 3:])[0] @ a)) <= 2e-15 * max(1.0, np.max(np.abs(a)))
