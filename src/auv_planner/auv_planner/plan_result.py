"""What :func:`planner.plan` answers: a :class:`Plan` (the converged extremal, its time law and, for the
underactuated vehicle, the dynamic stage's trajectory; :meth:`Plan.to_dict` gives the ``auv-plan --json``
keys), or an error saying why not (:class:`PlanningError` and its kinds, :class:`PlanInputError` for bad
input), whose messages name the goal (:func:`goal_text`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from auv_msgs_py import se3

from .integrators import Extremal
from .time_law import Trajectory

__all__ = ['Plan', 'PlanningError', 'PlanningTimeout', 'TimeLawInfeasible', 'PlanInputError', 'PlanRefused',
           'goal_text']


class PlanningError(RuntimeError):
    """No start converged; the message names the goal and the residual reached."""


class PlanningTimeout(PlanningError):
    """The deadline (``max_time``) passed, or ``cancel`` asked to stop, before a plan converged; the
    message names the goal, the time limit and the best residual reached."""

    def __init__(self, message: str, elapsed_s: float, best_residual: float):
        super().__init__(message)
        self.elapsed_s = elapsed_s
        self.best_residual = best_residual


class TimeLawInfeasible(PlanningError):
    """The kinematic plan converged but no time law keeps the forces within the limits (no finite
    ``T_f``).  ``plan`` holds the converged :class:`Plan` (``trajectory = None``,
    ``time_law_error`` = the reason), so a caller can still report it."""

    def __init__(self, message: str, plan: Plan):
        super().__init__(message)
        self.plan = plan


class PlanInputError(ValueError):
    """Bad input to :func:`plan` (the message names the field and the value)."""


class PlanRefused(PlanningError):
    """The kinematic plan converged but no dynamically feasible plan exists within the limits (or none was
    found): the planner's third answer, a refusal naming the reason.  ``plan`` holds the kinematic plan."""

    def __init__(self, message: str, plan: Plan):
        super().__init__(message)
        self.plan = plan


@dataclass
class Plan:
    """Outcome of :func:`plan`.

    ``cost``: J = int_0^1 sum c_i u_i^2 ds of paper (9) on the discrete extremal (see
    :mod:`integrators`); ``residual_norm``: 2-norm of the stacked multiple-shooting residual
    (segment joins and end condition ``log(gd^-1 g(1))``); ``endpoint_error``: ``|log(gd^-1 g(1))|``;
    ``euler_error``: the paper's ``S(P0)`` (13); ``costate0``: ``mu(0)`` (6,), body frame, order
    ``u v w p q r``; ``local_optima_seen``: distinct converged extremals among the starts.
    """

    converged: bool
    cost: float
    residual_norm: float
    endpoint_error: float
    euler_error: float
    costate0: np.ndarray
    iterations: int
    local_optima_seen: int
    solve_time_s: float
    extremal: Extremal
    trajectory: Trajectory | None
    g0: np.ndarray
    gd: np.ndarray
    weights: np.ndarray
    actuation: str
    integrator: str
    steps: int
    segments: int
    start: str
    energy_drift: float
    casimir_drift: float
    momentum_drift: float
    candidates: list = field(default_factory=list)
    weights_mode: str = 'given'
    time_law_error: str | None = None
    # the second stage (dynamic.py): 'dynamic' or 'kinematic' (the paper's plan alone, or a fully actuated
    # vehicle, whose kinematic plan every axis can fly); the answer 'planned' | 'adjusted' (and what was
    # changed) | 'refused' | 'unchecked' (the underactuated vehicle's kinematic plan: not checked)
    stage: str = 'kinematic'
    terminal_pitch: float | None = None   # the dynamic plan's arrival pitch [rad] (None: free)
    answer: str = 'planned'
    changes: list = field(default_factory=list)
    kinematic_trajectory: object = None
    dynamic: object = None

    @property
    def feasibility_residual(self) -> float:
        """Max ``|Y|, |Z|, |K|`` of the plan's inverse dynamics (the force the vehicle cannot apply): the
        dynamic plan's between its collocation points, the kinematic plan's ``tau_unactuated_peak``."""
        if self.dynamic is not None:
            return float(self.dynamic.residual['max_unactuated'])
        tr = self.trajectory
        return None if tr is None else float(np.max(tr.tau_unactuated_peak))

    def to_dict(self) -> dict:
        """JSON-ready summary (the ``auv-plan --json`` keys)."""
        tr = self.trajectory
        d = {
            'converged': bool(self.converged), 'cost': self.cost, 'residual_norm': self.residual_norm,
            'endpoint_error': self.endpoint_error, 'euler_error': self.euler_error,
            'costate0': [float(x) for x in self.costate0], 'iterations': int(self.iterations),
            'local_optima_seen': int(self.local_optima_seen), 'solve_time_s': self.solve_time_s,
            'T_f': None if tr is None else tr.T_f, 'time_law': None if tr is None else tr.time_law,
            'tau_peak': None if tr is None else [float(x) for x in tr.tau_peak],
            'tau_limit': None if tr is None else [float(x) for x in tr.tau_limit],
            'tau_unactuated_peak': None if tr is None else [float(x) for x in tr.tau_unactuated_peak],
            'time_law_feasible': None if tr is None else bool(tr.feasible),
            'casimir_drift': self.casimir_drift, 'energy_drift': self.energy_drift,
            'momentum_drift': self.momentum_drift, 'actuation': self.actuation,
            'integrator': self.integrator, 'steps': int(self.steps), 'segments': int(self.segments),
            'weights': [float(x) for x in self.weights], 'start': self.start,
            'candidates': self.candidates, 'weights_mode': self.weights_mode,
            'time_law_reason': self.time_law_error,
        }
        if tr is None and self.time_law_error is not None:
            d['time_law_feasible'] = False
        dyn = self.dynamic
        kt = self.kinematic_trajectory
        d.update({
            'stage': self.stage, 'answer': self.answer, 'changes': list(self.changes),
            'feasibility_residual': self.feasibility_residual,
            'kinematic_T_f': None if kt is None else kt.T_f,
            'energy': None if dyn is None else dyn.energy_J,
            'dynamic_effort': None if dyn is None else dyn.effort,
            'dynamic_solve_time_s': None if dyn is None else dyn.solve_time_s,
            'dynamic_iterations': None if dyn is None else dyn.iterations,
            'dynamic_guess': None if dyn is None else dyn.guess,
            'dynamic_attempts': None if dyn is None else dyn.attempts,
            'dynamic_residual': None if dyn is None else dyn.residual,
            'reverse_fraction': None if dyn is None else dyn.reverse_fraction,
            # the body-frame force the dynamic plan was made for [N, N m]; None: no dynamic stage
            'steady_disturbance': None if dyn is None else dyn.trajectory.steady_disturbance.tolist(),
            'terminal_pitch_deg': None if self.terminal_pitch is None else math.degrees(self.terminal_pitch),
        })
        return d


def goal_text(gd) -> str:
    """The goal as messages name it: its position and roll, pitch, yaw [deg]."""
    return (f'goal xyz={np.round(gd[:3, 3], 6).tolist()} '
            f'rpy_deg={np.round(np.degrees(se3.rotmat_to_rpy(gd[:3, :3])), 4).tolist()}')
