"""The bumpless transfer (``ControllerCore.continue_from``) and a new plan: a goal that arrives between a
settings change and the next step (the node's ``set_trajectory`` on a core whose transfer is pending) reaches
the old settings' core too, so the first command is what the old settings command on the new plan.  The
closed loop and fixtures of tests/test_control_bumpless.py (``paper`` holding its goal at ``T_CHANGE``)."""

from __future__ import annotations

import copy

import numpy as np
from test_control_bumpless import T_CHANGE, held  # noqa: F401 - the module-scoped fixture

from auv_controller.core import ControllerCore
from auv_controller.settings import config_from_settings, settings_from_config


class _Shifted:
    """A plan ``dx`` metres north of ``traj`` (a new goal)."""

    def __init__(self, traj, dx):
        self._traj, self._dx = traj, dx

    def __getattr__(self, name):
        return getattr(self._traj, name)

    def sample(self, t):
        g, V, V_dot = self._traj.sample(t)
        g = np.array(g, dtype=float)
        g[0, 3] += self._dx
        return g, V, V_dot


def test_a_new_plan_while_a_transfer_is_pending_reaches_the_old_settings_core_too(held):  # noqa: F811
    sc, cfg, traj, model, limits, plant, core = held
    shared = {id(x): x for x in (traj, model, limits, plant.model, core.trajectory)}
    plant, core = copy.deepcopy(plant, dict(shared)), copy.deepcopy(core, dict(shared))
    shifted = _Shifted(traj, 1.0)
    t = int(round(T_CHANGE / sc.control_dt)) * sc.control_dt
    unchanged = copy.deepcopy(core, dict(shared)).step(t, plant.g, plant.nu)
    old_on_new_plan = copy.deepcopy(core, dict(shared))
    old_on_new_plan.set_trajectory(shifted)
    expected = old_on_new_plan.step(t, plant.g, plant.nu)
    assert np.abs(expected.tau_demand - unchanged.tau_demand).max() > 1e-3      # the new plan matters here
    settings = dict(settings_from_config(cfg), k3=[90.0, 120.0, 120.0, 6.0, 60.0, 60.0])
    new = ControllerCore(traj, model, limits, config_from_settings(settings), actuation=sc.actuation)
    assert new.continue_from(core) == []
    new.set_trajectory(shifted)                                  # a goal before the change's first step
    first = new.step(t, plant.g, plant.nu)
    np.testing.assert_allclose(first.tau_demand, expected.tau_demand, rtol=0, atol=1e-9)


def test_a_gain_change_leaves_the_observers_next_estimate_as_the_unchanged_runs(held):  # noqa: F811
    """``continue_from`` carries the command held over the current step: the observer's next update (16)-(17)
    integrates it, so after a ``k3`` change (the observer's own settings unchanged) the next estimate is the
    one the unchanged core makes, to round-off; without it the update takes a zero command for that step."""
    sc, cfg, traj, model, limits, plant, core = held
    shared = {id(x): x for x in (traj, model, limits, plant.model, core.trajectory)}
    plant, core = copy.deepcopy(plant, dict(shared)), copy.deepcopy(core, dict(shared))
    t = int(round(T_CHANGE / sc.control_dt)) * sc.control_dt
    assert np.abs(core._tau_prev).max() > 1.0                    # a command is held: its absence would show
    unchanged = copy.deepcopy(core, dict(shared)).step(t, plant.g, plant.nu)
    settings = dict(settings_from_config(cfg), k3=[90.0, 120.0, 120.0, 6.0, 60.0, 60.0])
    new = ControllerCore(traj, model, limits, config_from_settings(settings), actuation=sc.actuation)
    assert new.continue_from(core) == []
    first = new.step(t, plant.g, plant.nu)
    np.testing.assert_allclose(first.d_hat, unchanged.d_hat, rtol=0, atol=1e-12)
