"""A live settings change is bumpless (issue 21, item 5): ``ControllerCore.continue_from``.

Every ``ros2 param set`` on the controller used to build a new core whose observer started from zero:
holding at the goal of ``paper``, the pitch moment swung from one limit to the other at the change and the
yaw moment's spread grew five-fold for the next 20 s.  Here the closed loop of the batch runner (plant and
core, lockstep, the paper's disturbances) holds the goal; at ``T_CHANGE`` the core is rebuilt with a changed
gain or guidance setting as the node does, and the wrench of that step is compared with the one of the
same run without the change: the kick of the change itself must stay within 10 % of each actuated axis's
limit.  The old behaviour (a core without ``continue_from``) is run too, so the check is seen to fail.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from auv_bringup.batch import PrecomputedTrajectory, controller_config, make_models, make_plan
from auv_bringup.scenarios import load_scenario
from auv_controller.core import ControllerCore
from auv_controller.settings import config_from_settings, settings_from_config
from auv_sim.disturbances import Disturbances
from auv_sim.plant import Plant

T_CHANGE = 70.0      # [s]: holding the goal (T_f = 41.5 s on paper; the hold has blended in after 8 s)
T_AFTER = 20.0       # [s] watched after the change


@pytest.fixture(scope='module')
def held():
    """``paper`` run in lockstep to ``T_CHANGE``: (scenario, its config, trajectory, models, plant, core)."""
    sc = load_scenario('paper')
    cfg = controller_config(sc)
    plant_model, ctl_model, limits = make_models(sc)
    n = int(round((T_CHANGE + T_AFTER) / sc.control_dt))
    traj = PrecomputedTrajectory(make_plan(sc).trajectory, sc.control_dt, n + 1)
    plant = Plant(plant_model, limits, Disturbances(sc.disturbance_config(), seed=sc.seed, dt=sc.plant_dt),
                  dt=sc.plant_dt, g0=sc.g0)
    core = ControllerCore(traj, ctl_model, limits, cfg, actuation=sc.actuation)
    for k in range(int(round(T_CHANGE / sc.control_dt))):
        _step(sc, plant, core, k)
    assert core.station is not None and core.station.active and core.station.blend(T_CHANGE) == 1.0
    return sc, cfg, traj, ctl_model, limits, plant, core


def _step(sc, plant, core, k):
    out = core.step(k * sc.control_dt, plant.g, plant.nu)
    for _ in range(sc.control_ratio):
        plant.step(out.tau.tolist())
    return out.tau


def _go_on(held, change, bumpless=True):
    """The wrenches of ``T_AFTER`` seconds from ``T_CHANGE`` on, with ``change`` applied at ``T_CHANGE``."""
    sc, cfg, traj, model, limits, plant, core = held
    shared = {id(x): x for x in (traj, model, limits, plant.model, core.trajectory)}    # not state: shared
    plant, core = copy.deepcopy(plant, dict(shared)), copy.deepcopy(core, dict(shared))
    if change:
        new = ControllerCore(traj, model, limits, config_from_settings(dict(settings_from_config(cfg), **change)),
                             actuation=sc.actuation)
        if bumpless:
            assert new.continue_from(core) == []                 # nothing the change makes invalid here
        core = new
    k0 = int(round(T_CHANGE / sc.control_dt))
    return np.array([_step(sc, plant, core, k) for k in range(k0, k0 + int(round(T_AFTER / sc.control_dt)))])


CHANGES = [{'k3': [90.0, 120.0, 120.0, 6.0, 60.0, 60.0]}, {'K0': [3.0] * 6}, {'observer_hold': 'zoh'},
           {'los.lookahead': 2.5}, {'station.k_i': 0.08}]


@pytest.mark.parametrize('change', CHANGES, ids=lambda c: next(iter(c)))
def test_a_live_gain_or_guidance_change_while_holding_does_not_kick(held, change):
    limits = held[4]
    act, lim = np.asarray(limits.actuated, dtype=bool), np.asarray(limits.tau_max, dtype=float)
    same = _go_on(held, None)
    changed = _go_on(held, change)
    kick = np.abs(changed[0] - same[0])[act] / lim[act]         # what the change adds to the step it happens at
    assert np.all(kick <= 0.10), kick
    # and the hold goes on as before: the yaw moment's spread over the next 20 s is about unchanged
    assert changed[:, 5].std() <= 1.5 * same[:, 5].std() + 0.05, (changed[:, 5].std(), same[:, 5].std())
    # the old behaviour (a core started afresh) fails this check: the test can fail
    restarted = _go_on(held, change, bumpless=False)
    assert np.max(np.abs(restarted[0] - same[0])[act] / lim[act]) > 0.5


def test_what_a_change_makes_invalid_starts_afresh(held):
    sc, cfg, traj, model, limits, plant, core = held
    settings = settings_from_config(cfg)

    def rebuilt(**change):
        new = ControllerCore(traj, model, limits, config_from_settings(dict(settings, **change)),
                             actuation=sc.actuation)
        return new, new.continue_from(core)

    new, restarted = rebuilt(K0=[2.0] * 6)
    assert restarted == [] and np.array_equal(new.observer.d_hat, core.observer.d_hat)
    # q re-derived for the new gain: d_hat = q + K0 M nu (16) holds at the last sample
    np.testing.assert_allclose(new.observer.q + new.observer._K0M @ new.observer._nu_prev, core.observer.d_hat,
                               rtol=0, atol=1e-12)
    assert new.station.state == core.station.state and new.station.state is not core.station.state
    assert new.guidance._delta == core.guidance._delta
    new, restarted = rebuilt(**{'station.mode': 'loiter'})
    assert restarted == ['hold'] and not new.station.active                   # re-entered: blends in again
    # the slow estimate the hold's decisions are made from (issue 19's keeper: d_hat averaged since the start)
    assert core.station.state.d_slow is not None and core.station.state.n_obs > 0
    assert new.station.state.d_slow == core.station.state.d_slow and new.station.state.n_obs == core.station.state.n_obs
    new, restarted = rebuilt(guidance='paper')
    assert restarted == ['guidance (paper)']
    off = ControllerCore(traj, model, limits, config_from_settings(dict(settings, observer=False)),
                         actuation=sc.actuation)
    off.continue_from(core)
    new = ControllerCore(traj, model, limits, cfg, actuation=sc.actuation)
    assert new.continue_from(off) == ['observer (switched on)'] and new.observer.q is None
