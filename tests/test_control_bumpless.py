"""A live settings change is bumpless (issue 21, item 5): ``ControllerCore.continue_from``.

Every ``ros2 param set`` on the controller used to build a new core whose observer started from zero:
holding at the goal of ``paper``, the pitch moment swung from one limit to the other at the change and the
yaw moment's spread grew five-fold for the next 20 s.  Keeping the running state is not enough either: a
gain multiplies a live error (``k3`` the hold's velocity error, ``station.k_x`` its position error), so new
settings moved the demand at once by that error times the change (52 % of ``X_max`` for ``k3`` x 1.5 at
``T_CHANGE``); ``transfer_time`` fades the old settings' demand into the new one's.

Here the closed loop of the batch runner (plant and core, lockstep, the paper's disturbances) holds the
goal; at ``T_CHANGE``, a moment where no axis is saturated (asserted: a saturated axis would hide any kick),
the core is rebuilt with a changed gain or guidance setting as the node does, and the wrenches are compared
with those of the same run without the change: over the first ``N_WATCH`` steps, what the change adds to
any one step (its difference to the unchanged run, step to step) must stay within 10 % of each actuated
axis's limit, demanded and applied.  The change applied at once (every state kept, ``transfer_time: 0``: the
code before the transfer) and a core started afresh are run too, so the check is seen to fail.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from auv_bringup.batch import PrecomputedTrajectory, make_models, make_plan
from auv_bringup.run_config import controller_config
from auv_bringup.scenarios import load_scenario
from auv_controller.core import ControllerCore
from auv_controller.settings import config_from_settings, settings_from_config
from auv_sim.disturbances import Disturbances
from auv_sim.plant import Plant

T_CHANGE = 55.6      # [s]: holding the goal (T_f = 41.5 s on paper; the hold blended in after 8 s); nothing saturated
T_AFTER = 20.0       # [s] watched after the change
N_WATCH = 10         # steps (0.5 s) in which each step's kick is checked


@pytest.fixture(scope='module')
def held():
    """``paper`` run in lockstep to ``T_CHANGE``: (scenario, its config, trajectory, models, plant, core)."""
    sc = load_scenario('paper')
    # the keeper without issue 19's roomy hover and sway trim: their hover is saturated nearly throughout, and
    # T_CHANGE is a moment of this one where nothing is (the transfer does not depend on the keeper's law)
    cfg = controller_config(sc).merged({'station_params': {'hover_pitch_margin': 0.0, 'k_y': 0.0}})
    plant_model, ctl_model, limits = make_models(sc)
    n = int(round((T_CHANGE + T_AFTER) / sc.control_dt))
    # the paper's plan, on which T_CHANGE was chosen (the transfer does not depend on the plan)
    traj = PrecomputedTrajectory(make_plan(sc, {'stage': 'kinematic'}).trajectory, sc.control_dt, n + 2)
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
    return out


def _go_on(held, change, how='bumpless', seconds=T_AFTER):
    """The control steps of ``seconds`` from ``T_CHANGE`` on, with ``change`` applied at ``T_CHANGE``:
    ``bumpless`` (``continue_from``, the configured ``transfer_time``), ``at once`` (``continue_from`` with
    ``transfer_time: 0``) or ``restart`` (a new core, started afresh)."""
    sc, cfg, traj, model, limits, plant, core = held
    shared = {id(x): x for x in (traj, model, limits, plant.model, core.trajectory)}    # not state: shared
    plant, core = copy.deepcopy(plant, dict(shared)), copy.deepcopy(core, dict(shared))
    if change:
        settings = dict(settings_from_config(cfg), **change)
        if how == 'at once':
            settings['transfer_time'] = 0.0
        new = ControllerCore(traj, model, limits, config_from_settings(settings), actuation=sc.actuation)
        if how != 'restart':
            assert new.continue_from(core) == []                 # nothing the change makes invalid here
        core = new
    k0 = int(round(T_CHANGE / sc.control_dt))
    return [_step(sc, plant, core, k) for k in range(k0, k0 + int(round(seconds / sc.control_dt)))]


def _kicks(changed, same, lim, act, field='tau'):
    """Per step, what the change adds to the wrench (``field``) of that step, relative to each actuated limit."""
    diff = np.array([getattr(a, field) - getattr(b, field) for a, b in zip(changed, same)])[:, act] / lim[act]
    return np.abs(np.diff(diff, axis=0, prepend=0.0)).max(axis=1)


@pytest.fixture(scope='module')
def same(held):
    return _go_on(held, None)


def _limits(held):
    limits = held[4]
    return np.asarray(limits.tau_max, dtype=float), np.asarray(limits.actuated, dtype=bool)


CHANGES = [{'k3': [90.0, 120.0, 120.0, 6.0, 60.0, 60.0]}, {'K0': [3.0] * 6}, {'observer_hold': 'zoh'},
           {'los.lookahead': 2.5}, {'station.k_i': 0.08}, {'station.k_x': 0.6}, {'station.omega_z': 0.45}]


@pytest.mark.parametrize('change', CHANGES, ids=lambda c: next(iter(c)))
def test_a_live_gain_or_guidance_change_while_holding_does_not_kick(held, same, change):
    lim, act = _limits(held)
    changed = _go_on(held, change)
    # the change happens where no axis is saturated: a limit cannot hide a kick (the demand is checked too)
    assert not same[0].saturated.any() and np.all(np.abs(same[0].tau_demand[act]) < lim[act])
    for field in ('tau_demand', 'tau'):
        kick = _kicks(changed[:N_WATCH], same[:N_WATCH], lim, act, field)
        assert np.all(kick <= 0.10), (field, kick)
    # the first command is the old settings' one
    np.testing.assert_allclose(changed[0].tau_demand, same[0].tau_demand, rtol=0, atol=1e-9)
    # and the hold goes on as before: the yaw moment's spread over the next 20 s is about unchanged
    spread, before = np.std([s.tau[5] for s in changed]), np.std([s.tau[5] for s in same])
    assert spread <= 1.5 * before + 0.05, (spread, before)
    # the old behaviour (a core started afresh) fails this check: the test can fail
    restarted = _go_on(held, change, 'restart', seconds=0.05)
    assert _kicks(restarted, same[:1], lim, act).max() > 0.5


@pytest.mark.parametrize('change', [c for c in CHANGES if next(iter(c)) in ('k3', 'station.k_x', 'station.omega_z')],
                         ids=lambda c: next(iter(c)))
def test_without_the_transfer_a_gain_change_kicks(held, same, change):
    """The same check on a change applied at once (every state kept, ``transfer_time: 0``) fails: a gain acts
    on a live error (``k3`` x 1.5: 52 % of ``X_max`` in the demand, ``station.k_x``, ``station.omega_z``
    about 25 %)."""
    lim, act = _limits(held)
    at_once = _go_on(held, change, 'at once', seconds=0.05)
    assert not same[0].saturated.any()
    assert _kicks(at_once, same[:1], lim, act, 'tau_demand').max() > 0.2


def test_the_transfer_ends_after_transfer_time_and_a_change_during_it_goes_on_from_it(held, same):
    sc, cfg, traj, model, limits, plant, core = held
    lim, act = _limits(held)
    shared = {id(x): x for x in (traj, model, limits, plant.model, core.trajectory)}
    plant, core = copy.deepcopy(plant, dict(shared)), copy.deepcopy(core, dict(shared))
    settings = dict(settings_from_config(cfg), k3=[90.0, 120.0, 120.0, 6.0, 60.0, 60.0], transfer_time=1.0)
    first = ControllerCore(traj, model, limits, config_from_settings(settings), actuation=sc.actuation)
    first.continue_from(core)
    k0 = int(round(T_CHANGE / sc.control_dt))
    k = k0
    for k in range(k0, k0 + 10):
        _step(sc, plant, first, k)
    assert first._bias is not None                               # half way through the transfer
    mid = (copy.deepcopy(plant, dict(shared)), copy.deepcopy(first, dict(shared)))
    second = ControllerCore(traj, model, limits, config_from_settings(dict(settings, **{'station.k_x': 0.6})),
                            actuation=sc.actuation)
    second.continue_from(first)
    ahead = _step(sc, mid[0], mid[1], k + 1)                        # the first change alone
    step = _step(sc, plant, second, k + 1)
    np.testing.assert_allclose(step.tau_demand, ahead.tau_demand, rtol=0, atol=1e-9)   # from where it was
    for j in range(k + 2, k0 + 21):
        _step(sc, plant, second, j)
    assert second._bias is not None                              # half way through the second transfer
    _step(sc, plant, second, k0 + 32)
    assert second._bias is None and second.transfer_from is None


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
    np.testing.assert_allclose(new.observer.q + new.observer.K0M @ new.observer._nu_prev, core.observer.d_hat,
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
