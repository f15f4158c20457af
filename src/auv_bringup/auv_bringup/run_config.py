"""A run's configuration beyond its scenario: the ablation variants and the controller settings of a run.

:func:`controller_config` is the one mapping from a scenario (its ``controller`` entries and control step),
a variant and overrides to the ``ControllerConfig`` a run uses: the batch loop (``batch.run_scenario``), the
vectorised campaign path (``fleet``) and the ROS mission (``graph.scenario_parameters``, as the controller
node's typed parameters) all take it from here.

Ablations (``variant=``): ``'full'`` (the defaults), ``'no-observer'`` (``d_hat = 0``; the guidance's
crab compensation falls back to the measured sway/heave velocities), ``'no-pose-feedback'``
(guidance ``'paper'``: ``V_ref = V*``, observer on, no station keeping after ``T_f`` either),
``'paper-literal'`` (the paper read literally: ``V_ref = V*`` throughout, the observer with the
literal zero-order hold, the uniform time law at the full limits).  Without the observer the
station keeper has no heave estimate to decide with: it hovers, its tilt set by its position loop
alone.
"""

from __future__ import annotations

from auv_controller.core import ControllerConfig
from auv_controller.settings import as_config_overrides, default_config
from auv_msgs_py.inputs import excerpt

from .scenario_fields import ScenarioError

__all__ = ['VARIANTS', 'controller_config']


VARIANTS = {
    'full': {'controller': {}, 'planner': {}},
    'no-observer': {'controller': {'observer': False}, 'planner': {}},
    'no-pose-feedback': {'controller': {'guidance': 'paper', 'hold': 'guidance'}, 'planner': {}},
    'paper-literal': {'controller': {'guidance': 'paper', 'observer_hold': 'zoh', 'hold': 'guidance'},
                      'planner': {'time_law': 'uniform', 'limit_fraction': 1.0, 'stage': 'kinematic'}},
    # the plan's second stage (auv_planner.dynamic) on or off, whatever the scenario says
    'dynamic-plan': {'controller': {}, 'planner': {'stage': 'dynamic'}},
    # the dynamic stage as first shipped: planned for calm water, arriving with the cheapest pitch
    'dynamic-calm-plan': {'controller': {}, 'planner': {'stage': 'dynamic', 'steady_disturbance': 'none',
                                                        'terminal_pitch': 'free'}},
    'kinematic-plan': {'controller': {}, 'planner': {'stage': 'kinematic'}},
}


def controller_config(scenario, variant: str = 'full', overrides: dict | None = None) -> ControllerConfig:
    """The controller settings of a run: ``controller_node.yaml``'s defaults, the scenario's (a
    ``scenarios.Scenario``) ``controller`` entries, the variant's, ``dt = control_dt``, then ``overrides``
    (either vocabulary of ``auv_controller.settings.as_config_overrides``).  The batch loop runs with it; the
    ROS mission gives it to ``controller_node`` as typed parameters (``graph.node_parameters``)."""
    if variant not in VARIANTS:
        raise ScenarioError(f'unknown variant {excerpt(variant)}; expected one of {", ".join(VARIANTS)}')
    cfg = default_config()
    origin = f'{scenario.source or scenario.name}: controller'
    cfg = cfg.merged(as_config_overrides(scenario.controller, origin), origin=origin)
    cfg = cfg.merged(dict(VARIANTS[variant]['controller'], dt=scenario.control_dt), origin=f'variant {variant}')
    if overrides:
        cfg = cfg.merged(as_config_overrides(overrides, 'controller overrides'), origin='controller overrides')
    return cfg
