"""auv_planner.reference: the one Trajectory protocol and the sampled reference the controller consumes."""

import math

import numpy as np
import pytest
from control_helpers import straight_reference

from auv_planner.reference import LatestSample, PrecomputedTrajectory, ReferenceOnClock, SampledReference, Trajectory

DT = 10_000_000


def test_sampled_reference_exact_at_samples_and_held_outside():
    t, g, V, V_dot = straight_reference(T=2.0)
    ref = SampledReference(np.round(t * 1e9).astype(np.int64), g, V, V_dot)
    gs, Vs, Vds = ref.sample_ns(37 * DT)
    assert np.array_equal(gs, g[37]) and np.array_equal(Vs, V[37]) and np.array_equal(Vds, V_dot[37])
    gs, Vs, _ = ref.sample_ns(37 * DT + DT // 2)                 # between samples: halfway
    assert np.allclose(gs[:3, 3], 0.5 * (g[37, :3, 3] + g[38, :3, 3]), atol=1e-12)
    assert np.allclose(Vs, 0.5 * (V[37] + V[38]))
    gs, Vs, Vds = ref.sample_ns(-5)                               # before the start: start pose at rest
    assert np.array_equal(gs, g[0]) and not Vs.any() and not Vds.any()
    gs, Vs, Vds = ref.sample_ns(10 ** 10)                         # after the end: last pose at rest
    assert np.array_equal(gs, g[-1]) and not Vs.any() and not Vds.any()
    with pytest.raises(ValueError, match='increase'):
        SampledReference([0, 0], g[:2], V[:2], V_dot[:2])
    # the protocol in seconds: the same samples
    assert isinstance(ref, Trajectory) and ref.T_f == pytest.approx(2.0)
    gs, Vs, Vds = ref.sample(37 * DT * 1e-9)
    assert np.array_equal(gs, g[37]) and np.array_equal(Vs, V[37])
    G, Vm, Vdm = ref.sample_many([0.0, 37 * DT * 1e-9, 5.0])
    assert G.shape == (3, 4, 4) and Vm.shape == (3, 6) and Vdm.shape == (3, 6)
    assert np.array_equal(G[1], g[37]) and np.array_equal(G[2], g[-1]) and not Vm[2].any()


def test_reference_on_a_later_clock():
    t, g, V, V_dot = straight_reference(T=2.0)
    ref = SampledReference(np.round(t * 1e9).astype(np.int64), g, V, V_dot)
    on = ref.on_clock(3 * DT)                                     # the plan starts 30 ms after the epoch
    assert isinstance(on, ReferenceOnClock) and isinstance(on, Trajectory)
    assert on.T_f == pytest.approx(0.03 + 2.0, abs=1e-12)
    gs, Vs, _ = on.sample(0.03 + 37 * DT * 1e-9)
    assert np.array_equal(gs, g[37]) and np.array_equal(Vs, V[37])
    gs, Vs, _ = on.sample(0.0)                                    # before the plan starts: at rest
    assert np.array_equal(gs, g[0]) and not Vs.any()


def test_precomputed_grid_is_the_wrapped_trajectory_on_and_off_the_grid():
    t, g, V, V_dot = straight_reference(T=2.0, dt=0.01)
    ref = SampledReference(np.round(t * 1e9).astype(np.int64), g, V, V_dot)
    grid = PrecomputedTrajectory(ref, 0.05, 30)
    assert isinstance(grid, Trajectory) and grid.T_f == ref.T_f and grid.t_ns is ref.t_ns
    for tk in (0.0, 0.05, 7 * 0.05, 29 * 0.05, 0.05 + 0.05):     # t + dt rounds differently: still the grid
        for a, b in zip(grid.sample(tk), ref.sample(tk)):
            assert np.array_equal(a, b)
    for a, b in zip(grid.sample(0.033), ref.sample(0.033)):       # off the grid: deferred
        assert np.array_equal(a, b)


def test_latest_sample_holds_the_stream_and_refuses_old_stamps():
    s = LatestSample()
    assert isinstance(s, Trajectory) and math.isinf(s.T_f) and not s.complete()
    assert s.update('pose', np.eye(4), 100) is None
    assert s.update('twist', np.ones(6), 120) is None
    assert not s.complete()
    assert s.update('accel', np.zeros(6), 90) is None
    assert s.complete() and s.oldest_ns() == 90
    assert 'backwards' in s.update('twist', np.zeros(6), 110)
    g, V, Vd = s.sample(123.0)
    assert np.array_equal(V, np.ones(6)) and np.array_equal(g, np.eye(4))


def test_the_planned_trajectory_satisfies_the_protocol():
    from auv_msgs_py import se3
    from auv_planner.planner import plan
    result = plan(np.eye(4), se3.make_pose(np.eye(3), np.array([5.0, 0.0, 0.0])))
    assert isinstance(result.trajectory, Trajectory)
