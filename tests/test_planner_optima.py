"""The multistart reaches the cheapest known local optimum on goals where the segmentation or the mesh
decides which family a start converges to (issue 18: "on goals with large attitude changes the
multistart returns the costlier of two local optima").  Each reference cost names where it comes from."""

import numpy as np
import pytest

from auv_msgs_py import se3
from auv_planner.planner import plan


def _pose(xyz, rpy_deg):
    return se3.make_pose(se3.rpy_to_rotmat(np.radians(rpy_deg)), np.asarray(xyz, dtype=float))


def test_large_attitude_change_reaches_the_ipopt_baselines_family():
    # benchmarks/plan_sweep.py's unit_3 (seed 2027, rounded to 1e-4): a 154 deg attitude change.  The
    # IPOPT baseline (benchmarks/plan_ipopt.py, N = 200, from the straight line) ends at 960.3106; our
    # discretisation of that family is 960.137 (its transcription is ~2e-4 above), and the planner
    # used to return 'backward' at 975.3996 (the 'forward' start failed on 32 segments)
    p = plan(None, _pose([5.2284, 12.9815, 24.5447], [-41.2935, -47.7778, 169.1316]), time_law=None)
    assert p.residual_norm <= 1e-9
    assert p.cost <= 960.3106
    assert p.cost == pytest.approx(960.1371, rel=1e-6)


@pytest.mark.parametrize('roll_deg', [45.0, -45.0])
def test_run_with_roll_reaches_the_earlier_versions_family(roll_deg):
    # 10 m along x with 45 deg of roll (benchmarks/plan_degenerate.py's one-axis goals): the planner at
    # fbf46d4 (before the symmetric-goal path) found 133.21758 ('forward-loop-roll', split4, 32 x 8 steps);
    # the symmetric path then returned 137.3283 (its starts reach the other family on the uniform mesh)
    p = plan(None, _pose([10.0, 0.0, 0.0], [roll_deg, 0.0, 0.0]), time_law=None)
    assert p.residual_norm <= 1e-9
    assert p.cost == pytest.approx(133.21758, rel=1e-6)
