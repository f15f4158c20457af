"""Issue 11, item 13: late and irregular samples (outside lockstep they are normal: a paced sim, a real
vehicle's navigation).  No test stepped the observer or the controller core with a step other than
the nominal one, so using the nominal ``M / h`` or ``expm(-K0 h)`` on a late sample passed everything.

Each test below fails for one of those two mistakes (checked by mutating the observer's
``_transition``, see the comments): the estimate after a late sample is compared with what the
sampled first-order filter ``d_hat' = K0 (d - d_hat)`` gives over the *real* elapsed time.
"""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from ros_helpers import spin_until
from test_control_observer import M_TOY, n_toy

from auv_controller.core import ControllerCore
from auv_controller.observer import DisturbanceObserver
from auv_controller.settings import default_config
from auv_sim.disturbances import DisturbanceConfig, Disturbances
from auv_sim.plant import Plant
from auv_sim.vehicle import load_vehicle

D = np.array([2.0, 1.0, 3.0, 0.0, 0.0, 0.0])


def _toy_run(times, d, K0, sub=20):
    """Toy plant M nu' = N + d (RK4, ``sub`` sub-steps per interval) sampled at ``times``; d_hat at each."""
    obs = DisturbanceObserver(M_TOY, n_toy, K0, times[1] - times[0])
    Minv = np.linalg.inv(M_TOY)
    R = np.eye(3)
    nu = np.zeros(6)
    out = [obs.update(nu, R, np.zeros(6))]
    for t0, t1 in zip(times[:-1], times[1:]):
        hs = (t1 - t0) / sub
        for _ in range(sub):
            def f(x):
                return Minv @ (n_toy(x, R) + d)
            k1 = f(nu)
            k2 = f(nu + hs / 2 * k1)
            k3 = f(nu + hs / 2 * k2)
            k4 = f(nu + hs * k3)
            nu = nu + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(obs.update(nu, R, np.zeros(6), dt=t1 - t0))
    return np.array(out)


def test_observer_transient_over_irregular_steps_follows_the_real_elapsed_time():
    # nominal 0.05 s, then late (0.1, 0.15), early (0.02) samples: d_hat(t) = d (1 - exp(-K0 t)) at the samples
    # (a nominal expm(-K0 h) on the irregular steps is off by up to 0.4 N here)
    steps = [0.05, 0.05, 0.1, 0.05, 0.15, 0.02, 0.05, 0.1]
    times = np.concatenate([[0.0], np.cumsum(steps)])
    K0 = 5.0
    d = np.array([1.0, -2.0, 5.0, 0.1, -0.5, 0.3])
    dh = _toy_run(times, d, K0)
    expected = d[None, :] * (1.0 - np.exp(-K0 * times))[:, None]
    assert np.abs(dh - expected).max() < 0.02, np.abs(dh - expected).max(axis=1)


def _closed_loop(late_at: int, n: int = 140):
    """Controller core + REMUS 100 plant, a constant disturbance, an accelerating surge reference; the sample
    ``late_at`` comes one control step late (the command held twice as long).  Returns |d_hat - d| per sample."""
    veh = load_vehicle(None, 'underactuated')
    cfg = DisturbanceConfig.from_dict({'constant': {'enabled': True, 'value': D.tolist()}})
    h, ratio = 0.01, 5
    H = h * ratio
    plant = Plant(veh.model, veh.limits, Disturbances(cfg, seed=0, dt=h), dt=h)

    class Accelerating:
        T_f = 0.0

        def sample(self, t):
            g = np.eye(4)
            g[0, 3] = 0.05 * t * t
            return g, np.array([0.1 * t, 0, 0, 0, 0, 0.0]), np.array([0.1, 0, 0, 0, 0, 0.0])

    core = ControllerCore(Accelerating(), veh.model, veh.limits, default_config().merged({'dt': H}))
    t, errs = 0.0, []
    for k in range(n):
        out = core.step(t, plant.g, plant.nu)
        errs.append(np.abs(out.d_hat - D).max())
        m = 2 if k == late_at - 1 else 1
        for _ in range(ratio * m):
            plant.step(out.tau)
        t += H * m
    return np.array(errs)


def test_core_estimate_stays_on_a_constant_disturbance_across_a_late_sample():
    # converged (5.95 s at K0 = 5), then one sample twice the step: the estimate stays within 2 mN of d
    # (with the nominal M / h on that sample it jumps by 1.19 N: the momentum change of two steps read as one)
    errs = _closed_loop(late_at=120)
    assert errs[115] < 2e-3 and errs[120:].max() < 3e-3, errs[115:125]


def test_late_odometry_through_the_controller_node(ctx):
    """The node runs the core on the odometry's own stamps: a late sample outside lockstep gets the real step."""
    from test_ros_controller import BODY, FakeWorld

    from auv_controller.node import ControllerNode
    from auv_msgs_py import conversions
    ctl = ControllerNode(context=ctx, parameter_overrides=[Parameter('watchdog_timeout', value=1.0)])
    world = FakeWorld(ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(ctl)
    ex.add_node(world)
    veh = load_vehicle(None, 'underactuated')
    cfg = DisturbanceConfig.from_dict({'constant': {'enabled': True, 'value': D.tolist()}})
    h, ratio = 0.01, 5
    plant = Plant(veh.model, veh.limits, Disturbances(cfg, seed=0, dt=h), dt=h)
    try:
        assert spin_until(ex, lambda: world.odom.get_subscription_count() > 0 and world.ref.get_subscription_count())
        world.publish_reference()
        assert spin_until(ex, lambda: ctl._reference is not None)
        t0 = 1_000_000_000
        stamp, errs = t0, {}
        for k in range(130):
            world.tick(stamp, plant.g, plant.nu)
            assert spin_until(ex, lambda s=stamp: world.answers(s), 5.0), f'no answer at sample {k}'
            tau = conversions.wrench_to_array(world.answers(stamp)[-1], BODY)
            assert spin_until(ex, lambda s=stamp: any(conversions.stamp_to_ns(e.header.stamp) == s
                                                      for e in world.estimates), 5.0)
            est = [e for e in world.estimates if conversions.stamp_to_ns(e.header.stamp) == stamp][-1]
            errs[k] = np.abs(conversions.wrench_to_array(est, BODY) - D).max()
            m = 2 if k == 119 else 1                    # sample 120 arrives one step late
            for _ in range(ratio * m):
                plant.step(tau)
            stamp += m * ratio * 10_000_000
        # (with the nominal M / h on the late sample: 0.30 N off)
        assert errs[118] < 5e-3 and max(errs[k] for k in range(120, 130)) < 5e-3, [errs[k] for k in range(116, 126)]
    finally:
        ex.shutdown()
        ctl.destroy_node()
        world.destroy_node()


@pytest.mark.parametrize('mutation', ['nominal Phi', 'nominal M/h'])
def test_these_tests_catch_the_nominal_step_on_a_late_sample(monkeypatch, mutation):
    """The mutations that survived the mutation run: each makes one of the tests above fail."""
    orig = DisturbanceObserver._transition

    def mutated(self, dt):
        phi, i_phi, m_h = orig(self, dt)
        nominal = orig(self, None)
        return (nominal[0], nominal[1], m_h) if mutation == 'nominal Phi' else (phi, i_phi, nominal[2])
    monkeypatch.setattr(DisturbanceObserver, '_transition', mutated)
    with pytest.raises(AssertionError):
        test_observer_transient_over_irregular_steps_follows_the_real_elapsed_time()
        test_core_estimate_stays_on_a_constant_disturbance_across_a_late_sample()
