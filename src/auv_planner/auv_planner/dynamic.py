"""The dynamic stage: the paper's extremal turned into a trajectory of the vehicle's own dynamics.

The kinematic plan (paper (8)-(9), Steps 1-4) chooses surge, pitch rate and yaw rate and never
looks at the forces; its time law only stretches time.  The underactuated REMUS (only X, M, N act)
cannot fly most such plans: a kinematic plan has no sideslip in a turn, no angle of attack to hold
depth against the 7 N of buoyancy, pitches as steeply as the path asks (beyond ~55 deg even the
hydrostatic moment exceeds M_max) and slows down where the vehicle needs speed for lift.

This stage solves the optimal control problem of the model itself (``auv_sim.remus100``, paper (5)
with the disturbance ``d`` replaced by its steady part ``d0``, zero by default): state
``x = (r, q, nu, tau_a)`` (position, unit quaternion body-to-NED in
``(x, y, z, w)``, body twist, the actuated forces ``tau_a = (X, M, N)``), control ``tau_a'``,

    ``r' = R(q) nu_v``,  ``q' = q (x) (omega, 0) / 2``,
    ``M nu' = tau + N(nu, eta) + d0``,  ``tau = (X, 0, 0, 0, M, N)``     (paper (5)-(7), Y = Z = K = 0),

minimising the actuator effort ``J = int sum_i (tau_i / tau_max_i)^2 + eps (tau_i' / tau_max_i)^2 dt``
over ``i in {X, M, N}`` (the energy measure of (9)-(11) carried from the twist to the force that
the actuators spend; each axis in units of its own limit, so surge and moments are commensurate;
the small ``eps`` keeps ``tau*`` smooth for the feed-forward), with ``|tau_i| <= margin tau_max_i``,
from rest at the start pose to the goal position with the goal heading, at rest in surge, sway,
roll, pitch and yaw rates (see :class:`Terminal` for why heave and the attitude's pitch and roll
are left free by default).  ``T_f`` is fixed per solve (the kinematic time law's, or the forward
path's); a solve that fails is retried with a longer horizon.

Transcription: direct collocation on Radau points (:mod:`collocation`); initial guesses: the
kinematic extremal and a forward Dubins path, each flown by the model first
(:mod:`dynamic_guesses`); the result: :mod:`dynamic_trajectory`.

The steady disturbance ``d0`` (body frame, ``(X, Y, Z, K, M, N)`` [N, N m]; ``steady_disturbance``) is
what a vehicle trimmed at the start knows of its environment: the paper's 5 N of heave disturbance takes
five sevenths of the buoyancy that a calm-water plan spends to climb and that its slow phases fight
nose down.  Planned for it, the unactuated rows balance with ``d0`` instead of zero, and the outer loop's
observer cancels only what differs from it (docs/DYNAMIC_STAGE.md, "Planned for the steady disturbance").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from auv_msgs_py import se3

from .collocation import ACTUATED, cached_nlp, guess_vector, mesh_intervals
from .dynamic_guesses import forward_path, forward_sampler, kinematic_sampler, rollout, stretched
from .dynamic_trajectory import DynamicResult, DynamicTrajectory, feasibility_residual

__all__ = ['DynamicStageError', 'Terminal', 'solve_dynamic', 'hold_pitch_bound', 'DEFAULTS']

DEFAULTS = {
    'interval_s': 2.5,        # target mesh width [s]: n_intervals = T / interval_s, rounded up to SIZES
    'force_share': 0.75,      # the plan's X, M, N within this share of the limits (the rest is the feedback's)
    'forward_only': True,     # surge u >= 0 throughout (README: reversing plans are what the LOS loop tracks worst)
    'smoothing': 0.1,         # eps of the cost [s^2]
    'abs_smoothing': 0.01,    # |x| ~ sqrt(x^2 + a^2) in the model's quadratic drag [m/s, rad/s]
    'solver': 'ipopt',        # 'ipopt' or 'fatrop'
    'max_iter': 300,
    'tol': 1e-7,
    'retries': 2,             # longer horizons tried after a failed solve (x 1.5 each)
    'max_guesses': 0,         # guesses tried (each with its retries) before giving up; 0: all of them
    'cruise_speed': 0.8,      # forward guess [m/s]
    'turn_radius': 4.0,       # forward guess [m]
    'glide_max_deg': 15.0,    # forward guess: steeper depth changes get helical turns
    'max_horizon_s': 1200.0,  # longer manoeuvres are refused (the guess's rollout and a 128-interval mesh of
                              # 9+ s: fly them with the kinematic stage or as waypoints)
    'loop_below_m': 5.0,      # a goal nearer than this along the forward path: the loop guess comes first
}


class DynamicStageError(RuntimeError):
    """No dynamically feasible plan was found; the message names the goal and the reason, ``tried`` what
    each attempt reached (the message's last parenthesis)."""

    def __init__(self, message: str, tried: str = ''):
        super().__init__(message)
        self.tried = tried


def hold_pitch_bound(model, limits, margin: float) -> float:
    """Largest ``|theta|`` whose hydrostatic pitch moment ``|W z_G - B z_B| sin(theta)`` the plan's
    share ``margin M_max`` of the pitch moment can hold at rest [rad] (pi/2 if any)."""
    p = model.params
    wz = abs(p.W * p.z_G - p.B * p.z_B)
    m = margin * float(limits.tau_max[4])
    return math.pi / 2 if wz <= m else math.asin(m / wz)


@dataclass(frozen=True)
class Terminal:
    """The end condition of the dynamic plan.

    Always: the goal position, the goal heading (the nose in the goal's vertical plane, pointing
    forward), surge, sway and all three body rates zero.  ``pitch``: None (free: the vehicle arrives
    with the attitude that costs least) or the pitch to arrive with [rad].  Heave is free: a 7 N
    positively buoyant vehicle without heave force cannot be at rest *and* at a depth (there is no
    static balance in calm water: ``W z_G > M_max`` at the nose-down tilt that would balance the
    buoyancy with thrust), so at the goal it rises at most at its terminal rate; what holds it there
    afterwards is the station keeper's steady state.  Roll is not actuated and is free.
    """

    pitch: float | None = None


def _flyable(traj, model, limits, margin) -> bool:
    """Is the kinematic plan a sensible guess: forward on nearly all of it, within the pitch the share of
    the pitch moment holds (plus 10 deg)?"""
    g, V, _ = traj.sample_many(np.linspace(0.0, traj.T_f, 101))
    forward = np.mean(V[:, 0] >= -1e-3) >= 0.9
    pitch = np.abs(np.arcsin(np.clip(-g[:, 2, 0], -1.0, 1.0)))
    return bool(forward and np.max(pitch) <= hold_pitch_bound(model, limits, margin) + math.radians(10.0))


def solve_dynamic(g0, gd, model, limits, margin: float, kinematic=None, terminal: Terminal | None = None,
                  options: dict | None = None, deadline: float | None = None,
                  steady_disturbance=None, cancel=None) -> DynamicResult:
    """The dynamic plan from ``g0`` (at rest) to ``gd`` (module docstring).

    ``kinematic``: the kinematic plan's trajectory (``time_law.Trajectory``), the first guess and the
    first horizon; ``terminal``: :class:`Terminal`; ``options``: over :data:`DEFAULTS`; ``deadline``: a
    ``time.perf_counter()`` value after which no further attempt starts and IPOPT stops the one in
    progress (an iteration callback; fatrop finishes its attempt); ``steady_disturbance``: ``d0`` (6,) in the
    body frame [N, N m] (module docstring), None for calm water; ``cancel``: None or a callable, True once the
    caller wants the stage to stop (a newer goal, the node shutting down): IPOPT stops at its next iteration
    and no further attempt starts.  Raises :class:`DynamicStageError` naming the goal and what each attempt
    reached.
    """
    opts = dict(DEFAULTS, **(options or {}))
    terminal = terminal or Terminal()
    t_start = time.perf_counter()
    # The dynamic plan's own share of the limits, not the time law's margin (which bounds the kinematic
    # plan): at 0.5 of the 7 N thruster the 7 N positively buoyant vehicle can hardly dive (README).
    share = float(opts['force_share'])
    d0 = np.zeros(6) if steady_disturbance is None else np.asarray(steady_disturbance, dtype=float).reshape(6)
    tmax = share * np.asarray(limits.tau_max, dtype=float)[list(ACTUATED)]
    psi_d = math.atan2(gd[1, 0], gd[0, 0])
    nose_z = 0.0 if terminal.pitch is None else -math.sin(terminal.pitch)
    q0 = se3.rotmat_to_quat(g0[:3, :3])
    fwd, T_fwd = forward_sampler(model, tmax, g0, gd, opts, d0)

    # Each guess is flown by the model first (rollout): the NLP then starts nearly feasible, which is what
    # makes it converge on goals whose paths the model cannot follow as drawn.
    def forward(T):
        return rollout(model, tmax, g0, fwd if T == T_fwd else stretched(fwd, T_fwd, T), T, d0)

    def looped(T):            # built only when tried
        loop, T_loop = forward_sampler(model, tmax, g0, gd, opts, d0, extra_loops=1)
        return rollout(model, tmax, g0, loop if T == T_loop else stretched(loop, T_loop, T), T, d0)

    guesses = [('forward', forward, T_fwd)]
    if kinematic is not None and kinematic.T_f > 0.0:
        kin = ('kinematic',
               lambda T: rollout(model, tmax, g0, kinematic_sampler(model, tmax, kinematic, T, d0), T, d0),
               kinematic.T_f)
        guesses = [kin] + guesses if _flyable(kinematic, model, limits, share) else guesses + [kin]
    # A near goal at rest: from rest the 7 N of buoyancy lifts the vehicle at once, and only speed (hull
    # lift, thrust along a pitched nose) brings it back down; a few metres give no room to build it, a
    # full turn first does (0.5-3 m ahead: every direct attempt infeasible, the loop planned; 4.5 m: two of three).
    _, _, _, L_h, dz, _ = forward_path(g0, gd, opts)
    loop_guess = ('loop', looped, forward_path(g0, gd, opts, extra_loops=1)[-1])
    guesses = [loop_guess] + guesses if math.hypot(L_h, dz) < float(opts['loop_below_m']) else guesses + [loop_guess]
    attempts = []
    if int(opts['max_guesses']) > 0:
        guesses = guesses[:int(opts['max_guesses'])]
    for name, make, T0 in guesses:
        T = T0
        for _ in range(int(opts['retries']) + 1):
            if (deadline is not None and time.perf_counter() > deadline) or (cancel is not None and cancel()):
                break
            if T > float(opts['max_horizon_s']):
                why = f"beyond max_horizon_s={float(opts['max_horizon_s']):g} s"
                attempts.append({'guess': name, 'T': T, 'intervals': 0, 'success': False, 'iterations': 0,
                                 'status': why, 'effort': math.nan})
                break
            n = mesh_intervals(T, float(opts['interval_s']))
            nlp = cached_nlp(model, tmax, n, opts, terminal.pitch is not None)
            z0 = guess_vector(nlp, make(T), T)
            p = np.concatenate([g0[:3, 3], q0, gd[:3, 3], [math.cos(psi_d), math.sin(psi_d), nose_z, T / n], d0])
            call = {'x0': z0, 'p': p, 'lbx': nlp.lbx, 'ubx': nlp.ubx, 'lbg': nlp.lbg, 'ubg': nlp.ubg}
            with nlp.lock:
                if nlp.stop is not None:
                    nlp.stop.deadline = deadline
                    nlp.stop.cancel = cancel
                sol = nlp.solver(**call)
                stats = nlp.solver.stats()
            ok = bool(stats.get('success'))
            status = str(stats.get('return_status'))
            attempts.append({'guess': name, 'T': T, 'intervals': n, 'success': ok,
                             'status': (('cancelled' if cancel is not None and cancel() else 'stopped at the deadline')
                                        if status == 'User_Requested_Stop' else status),
                             'iterations': int(stats.get('iter_count', -1)), 'effort': float(sol['f'])})
            if ok:
                nodes, coll, _ = nlp.unpack(sol['x'])
                traj = DynamicTrajectory(model, limits, share, T, nlp.tau_c, nodes, coll, d0)
                tt = np.linspace(0.0, T, 8 * n + 1)
                g, V, _ = traj.sample_many(tt)
                tau = traj.tau_star(tt)
                power = np.abs(tau[:, 0] * V[:, 0]) + np.abs(tau[:, 4] * V[:, 4]) + np.abs(tau[:, 5] * V[:, 5])
                energy = float(np.trapezoid(power, tt))
                return DynamicResult(traj, float(sol['f']), energy, name, attempts[-1]['iterations'],
                                     time.perf_counter() - t_start, attempts, feasibility_residual(traj),
                                     float(np.mean(V[:, 0] < -0.05)))
            T *= 1.5
    tried = '; '.join(f"{a['guess']} T={a['T']:.1f} s: {a['status']}" for a in attempts) or 'no attempt (deadline)'
    raise DynamicStageError(f'dynamic stage: no feasible plan to {np.round(gd[:3, 3], 3).tolist()} '
                            f'(heading {math.degrees(psi_d):.1f} deg) within the limits x {share:g} ({tried})', tried)
