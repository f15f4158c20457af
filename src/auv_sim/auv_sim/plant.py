"""The simulated plant: REMUS 100 on SE(3), fixed step, Lie group Runge-Kutta (RKMK4).

State: pose ``g = [[R, r], [0, 1]]`` (body-to-NED) and body twist ``nu`` (paper (2), (5)):
``g' = g hat(nu)``, ``M nu' = tau + d + N(nu, eta)``.

Integrator: the Runge-Kutta-Munthe-Kaas method built on the classical RK4 tableau (Munthe-Kaas
1998; Hairer, Lubich, Wanner, *Geometric Numerical Integration*, IV.8).  Over a step the pose is
``g_n exp(Theta)`` and ``(Theta, nu)`` obey ``Theta' = dexp^-1_{-Theta}(nu) = nu + [Theta, nu]/2 +
[Theta, [Theta, nu]]/12 + O(Theta^4)`` (``[a, b] = ad_a b``; the next Bernoulli term vanishes, so the
truncation keeps order 4), ``nu' = M^-1 (tau + d + N(nu, g_n exp(Theta)))``.  RK4 is applied to
``(Theta, nu)`` from ``Theta = 0``, and ``g_{n+1} = g_n exp(Theta_{n+1})`` by the closed-form
exponential (``auv_msgs_py.se3``): the pose stays on SE(3) to round-off, with no Euler angles and
no re-orthonormalisation.  Measured order of convergence: 4 (``tests/test_sim_plant.py``).

Inputs over a step (zero-order hold): the commanded ``tau`` is saturated (per-axis limits,
reported), the disturbance ``d(t_n)`` and the NED current ``v_c(t_n)`` are evaluated at the step
start and held.  Time is ``t_n = t0 + n dt`` (not accumulated), so a batch loop and a ROS lockstep
loop that step the same times see the same disturbance samples.
"""

from __future__ import annotations

import math
from operator import add as _add

import numpy as np

from auv_msgs_py import se3, se3_single

from .actuators import ActuatorLimits, SaturationMonitor
from .disturbances import Disturbances
from .remus100 import Remus100
from .rkmk import dexpinv, rkmk4_increment

# The plant step every entry point accepts (sim_node's dt, auv-simulate --dt, a scenario's plant_dt) [s]:
# below 0.1 ms a run is billions of steps, above 1 s the RK4 stages of the fast roll mode are unstable.
DT_MIN, DT_MAX = 1e-4, 1.0
# |nu| beyond this [m/s, rad/s] is a numerical blow-up, not motion: REMUS 100 reaches about 2.5 m/s and a
# fraction of a rad/s; a run that gets there has diverged even while the numbers are still finite.
NU_DIVERGED = 1e3


def divergence(g, nu) -> str | None:
    """Why the state ``(g, nu)`` counts as diverged (non-finite, or ``|nu|`` > :data:`NU_DIVERGED`), or ``None``."""
    g = np.asarray(g, dtype=float)
    nu = np.asarray(nu, dtype=float)
    if not (np.all(np.isfinite(g)) and np.all(np.isfinite(nu))):
        return 'non-finite state'
    peak = float(np.max(np.abs(nu)))
    if peak > NU_DIVERGED:
        return f'|nu| = {peak:.3g} beyond {NU_DIVERGED:g} (a numerical blow-up)'
    return None

__all__ = ['Plant', 'StepResult']

_ZERO6 = (0.0,) * 6


class StepResult:
    """What one :meth:`Plant.step` applied over ``[t, t + dt]`` (arrays built on access).

    ``t`` (s, the step start); ``tau_command``, ``tau_applied`` (6,) N and N m; ``d`` (6,) the
    disturbance (body frame); ``saturated`` (6,) bool, axes clipped; ``dropped`` (6,) bool, nonzero
    commands on unactuated axes (applied as 0); ``nu_c`` (6,) the body-frame current at the end of
    the step (zeros without current).
    """

    __slots__ = ('t', '_cmd', '_applied', '_d', '_sat', '_dropped', '_nu_c')

    def __init__(self, t, cmd, applied, d, sat, dropped, nu_c):
        self.t = t
        self._cmd, self._applied, self._d = cmd, applied, d
        self._sat, self._dropped, self._nu_c = sat, dropped, nu_c

    @property
    def tau_command(self) -> np.ndarray:
        return np.array(self._cmd)

    @property
    def tau_applied(self) -> np.ndarray:
        return np.array(self._applied)

    @property
    def d(self) -> np.ndarray:
        return np.array(self._d)

    @property
    def saturated(self) -> np.ndarray:
        return np.array(self._sat, dtype=bool)

    @property
    def dropped(self) -> np.ndarray:
        return np.array(self._dropped, dtype=bool)

    @property
    def nu_c(self) -> np.ndarray:
        return np.array(self._nu_c)

    def __repr__(self) -> str:
        return (f'StepResult(t={self.t!r}, tau_applied={self._applied!r}, d={self._d!r}, '
                f'saturated={self._sat!r})')


def _check_pose(g) -> np.ndarray:
    g = np.array(g, dtype=float)
    if g.shape != (4, 4) or not np.all(np.isfinite(g)):
        raise ValueError(f'g0 must be a finite (4, 4) pose, got shape {g.shape}')
    R = g[:3, :3]
    err = np.max(np.abs(R.T @ R - np.eye(3)))
    if err > 1e-9 or np.linalg.det(R) < 0 or np.any(g[3] != [0, 0, 0, 1]):
        raise ValueError(f'g0 is not a rigid-body pose (|R^T R - I| = {err:.2g}, det R = {np.linalg.det(R):.3g})')
    return g


_KERNELS: list = []      # [run_kernels or None], resolved once per process


def _run_kernels():
    """:mod:`auv_sim.run_kernels` when the compiled step is usable here (numba, and its pose product numpy's bit
    for bit), else None; imported on first use (numba's import costs ~0.3 s of a node's start-up)."""
    if not _KERNELS:
        from auv_msgs_py import se3_kernels

        from . import run_kernels
        _KERNELS.append(run_kernels if se3_kernels.matmul_matches_numpy() else None)
    run_kernels = _KERNELS[0]
    return run_kernels if run_kernels is not None and run_kernels.AVAILABLE else None


class Plant:
    """REMUS 100 plant stepped at a fixed ``dt`` (s).

    ``model``: :class:`~auv_sim.remus100.Remus100` (the plant's own parameters); ``limits``:
    :class:`~auv_sim.actuators.ActuatorLimits`; ``disturbances``: :class:`~auv_sim.disturbances.
    Disturbances` or None (none); ``g0`` (4, 4) initial pose (default identity); ``nu0`` (6,)
    initial twist (default rest); ``t0`` initial time (s).

    Attributes: ``t`` (s), ``g`` (4, 4), ``nu`` (6,), ``steps`` (int), ``saturation``
    (:class:`~auv_sim.actuators.SaturationMonitor`: per-axis saturated time).
    """

    def __init__(self, model: Remus100 | None = None, limits: ActuatorLimits | None = None,
                 disturbances: Disturbances | None = None, dt: float = 0.01, g0=None, nu0=None, t0: float = 0.0):
        if model is None:
            model = Remus100()
        if not isinstance(model, Remus100):
            raise TypeError(f'model must be a Remus100, got {type(model).__name__}')
        if limits is None:
            limits = ActuatorLimits.for_mode('underactuated', model.params)
        if not isinstance(limits, ActuatorLimits):
            raise TypeError(f'limits must be an ActuatorLimits, got {type(limits).__name__}')
        if disturbances is not None and not isinstance(disturbances, Disturbances):
            raise TypeError(f'disturbances must be a Disturbances or None, got {type(disturbances).__name__}')
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0:
            raise ValueError(f'dt must be a positive number of seconds, got {dt!r}')
        if not (isinstance(t0, (int, float)) and math.isfinite(t0) and t0 >= 0):
            raise ValueError(f't0 must be a finite time >= 0, got {t0!r}')
        if (disturbances is not None and disturbances.dt != float(dt)
                and ((disturbances._random_on and disturbances.config.random_hold_time is None)
                     or (disturbances.config.current_gm_enabled and disturbances.config.current_gm_hold_time is None))):
            # "Held for one step" would silently mean another step than the plant's.
            raise ValueError(f'disturbances were built for dt = {disturbances.dt} s but the plant steps '
                             f'dt = {dt} s: build Disturbances(..., dt={dt}) or set the hold_time explicitly')
        self.model = model
        self.limits = limits
        self.disturbances = disturbances
        self.dt = float(dt)
        self.t0 = float(t0)
        self.g = np.eye(4) if g0 is None else _check_pose(g0)
        if nu0 is None:
            nu = [0.0] * 6
        else:
            arr = np.asarray(nu0, dtype=float)
            if arr.shape != (6,) or not np.all(np.isfinite(arr)):
                raise ValueError(f'nu0 must be 6 finite numbers, got {nu0!r}')
            nu = arr.tolist()
        self._nu = nu
        self.steps = 0
        self.saturation = SaturationMonitor(limits)
        self._has_current = disturbances is not None and disturbances.has_current
        self._kernel_model = None        # the model whose coefficients _kernel_rows holds (run_kernels)
        self._kernel_rows = None
        self._kernels = None

    # -- state ---------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Current time (s): ``t0 + steps * dt``."""
        return self.t0 + self.steps * self.dt

    @property
    def nu(self) -> np.ndarray:
        """Body twist ``[u, v, w, p, q, r]`` (6,), m/s and rad/s (a copy)."""
        return np.array(self._nu)

    @nu.setter
    def nu(self, value) -> None:
        arr = np.asarray(value, dtype=float)
        if arr.shape != (6,) or not np.all(np.isfinite(arr)):
            raise ValueError(f'nu must be 6 finite numbers, got {value!r}')
        self._nu = arr.tolist()

    @property
    def R(self) -> np.ndarray:
        return self.g[:3, :3].copy()

    @property
    def position(self) -> np.ndarray:
        return self.g[:3, 3].copy()

    def quaternion(self) -> np.ndarray:
        """Body-to-NED attitude as a unit quaternion ``(x, y, z, w)``."""
        return se3.rotmat_to_quat(self.g[:3, :3])

    def saturation_report(self) -> str:
        return self.saturation.report()

    def load_kernels(self) -> bool:
        """Import numba and load the compiled step from its on-disk cache now (~0.7 s, once per process) rather
        than in the first :meth:`step`: a node calls it while starting up, before it answers anyone.  True when
        the compiled step is in use (numba there and its pose product numpy's bit for bit)."""
        if self._kernels is None:
            run_kernels = _run_kernels()
            ok = run_kernels is not None
            if ok:                         # one step from rest into the buffers: the kernel loaded, no state changed
                P, Mi, nu0, force, E, nu = self._kernel_buffers(run_kernels)
                run_kernels.advance_runs(nu0, np.eye(4)[None], force, P, Mi, self.dt, 0.5, nu, E,
                                         np.empty((1, 4, 4)), True)
            self._kernels = ok             # a flag, not the module: a plant stays deep-copyable
        return self._kernels

    def _kernel_buffers(self, run_kernels) -> tuple:
        """The compiled step's inputs and outputs for this plant's model (rebuilt when the model changes)."""
        if self._kernel_model is not self.model:
            P, Mi = run_kernels.model_rows(self.model)
            self._kernel_rows = (P[None], Mi[None], np.zeros((1, 6)), np.zeros((1, 6)), np.empty((1, 4, 4)),
                                 np.empty((1, 6)))
            self._kernel_model = self.model
        return self._kernel_rows

    # -- one step --------------------------------------------------------------------------------------
    def disturbance_at(self, t: float) -> list[float]:
        return self.disturbances.force_tuple(t) if self.disturbances is not None else [0.0] * 6

    def step(self, tau_command) -> StepResult:
        """Advance by ``dt`` under ``tau_command`` (6,) [N, N m], held over the step.

        Saturates the command (recorded in :attr:`saturation`), adds ``d(t)`` and integrates one
        RKMK4 step.  Returns the :class:`StepResult` of the step that started at the old ``t``.
        """
        try:
            cmd = list(map(float, tau_command))
        except (TypeError, ValueError):
            raise ValueError(f'tau_command must be 6 numbers, got {tau_command!r}') from None
        if len(cmd) != 6:
            raise ValueError(f'tau_command must be 6 numbers, got {len(cmd)}')
        applied, sat, dropped = self.limits.saturate_single(cmd)
        t = self.t0 + self.steps * self.dt             # self.t, inlined
        d = self.disturbances.force_tuple(t) if self.disturbances is not None else [0.0] * 6
        force = list(map(_add, applied, d))
        v_c_ned = self.disturbances.current_ned(t).tolist() if self._has_current else None
        self._advance(force, v_c_ned)
        self.saturation.record(cmd, sat, dropped, self.dt)
        if v_c_ned is None:
            nu_c = _ZERO6
        else:
            nu_c = np.concatenate([self.g[:3, :3].T @ np.asarray(v_c_ned), np.zeros(3)])
        return StepResult(t, cmd, applied, d, sat, dropped, nu_c)

    def _advance(self, f, v_c_ned) -> None:
        """One RKMK4 step with the generalised force ``f = tau + d`` (6 floats) held."""
        model = self.model
        fast = model._nu_dot_fast
        if v_c_ned is None and fast is not None and 'nu_dot_single' not in model.__dict__:
            # (an instance whose nu_dot_single was replaced keeps being integrated through it)
            self._advance_fast(fast, f)
            return
        h = self.dt
        rhs = self.model.nu_dot_single
        g = self.g
        R = g[:3, :3].tolist()
        k_row = R[2]                                    # R^T e3 = row 2 of R
        if v_c_ned is not None:
            # Body-frame current at the step start, c = R_n^T v_c; at a stage R_n E: E^T c.
            c = [R[0][j] * v_c_ned[0] + R[1][j] * v_c_ned[1] + R[2][j] * v_c_ned[2] for j in range(3)]
        nu0 = self._nu

        rotate = se3_single.so3_rotate_single

        def stage(theta, nu):
            # The attitude R_n exp(theta_w) enters only through k = R^T e3 = exp(-theta_w) k_n
            # (and the body-frame current exp(-theta_w) c).
            mw = (-theta[3], -theta[4], -theta[5])
            if v_c_ned is None:
                return rhs(nu, rotate(mw, k_row), f)
            return rhs(nu, rotate(mw, k_row), f, rotate(mw, c))

        h2 = 0.5 * h
        a1 = rhs(nu0, k_row, f, c) if v_c_ned is not None else rhs(nu0, k_row, f)
        K1 = nu0
        th2 = [h2 * x for x in K1]
        nu2 = [x + h2 * y for x, y in zip(nu0, a1)]
        a2 = stage(th2, nu2)
        K2 = dexpinv(th2, nu2)
        th3 = [h2 * x for x in K2]
        nu3 = [x + h2 * y for x, y in zip(nu0, a2)]
        a3 = stage(th3, nu3)
        K3 = dexpinv(th3, nu3)
        th4 = [h * x for x in K3]
        nu4 = [x + h * y for x, y in zip(nu0, a3)]
        a4 = stage(th4, nu4)
        K4 = dexpinv(th4, nu4)
        h6 = h / 6.0
        theta = [h6 * (k1 + 2.0 * (k2 + k3) + k4) for k1, k2, k3, k4 in zip(K1, K2, K3, K4)]
        self._nu = [x + h6 * (b1 + 2.0 * (b2 + b3) + b4) for x, b1, b2, b3, b4 in zip(nu0, a1, a2, a3, a4)]
        self.g = g @ se3_single.exp_single(theta)
        self.steps += 1

    def _advance_fast(self, acc, f) -> None:
        """:meth:`_advance` without current for a Prestero-form model: the same RKMK4 stages, the same
        operations in the same order (so the same bits, tested).  With numba, the compiled step of
        ``run_kernels`` on a fleet of one (the campaigns' kernel); else :func:`~auv_sim.rkmk.rkmk4_increment`
        on floats with ``acc``, the model's fused ``nu'`` (``Remus100._nu_dot_fast``)."""
        h = self.dt
        g = self.g
        if self._kernels is None:
            self.load_kernels()
        if self._kernels:
            run_kernels = _run_kernels()
            P, Mi, nu0, force, E, nu = self._kernel_buffers(run_kernels)
            nu0[0] = self._nu
            force[0] = f
            g_new = np.empty((1, 4, 4))
            run_kernels.advance_runs(nu0, g[None], force, P, Mi, h, 0.5, nu, E, g_new, True)
            self._nu = nu[0].tolist()
            self.g = g_new[0]
        else:
            theta, nu = rkmk4_increment(acc, se3_single.so3_rotate_single, self._nu, g[2, :3].tolist(), f,
                                        h, 0.5 * h, h / 6.0, 2.0)
            self._nu = list(nu)
            self.g = g @ se3_single.exp_single(theta)
        self.steps += 1

    # -- convenience -----------------------------------------------------------------------------------
    def run(self, tau, steps: int, record: bool = True):
        """Step ``steps`` times under ``tau``: a (6,) constant, a (steps, 6) array, or ``f(t, plant)``.

        Returns a dict of arrays (``t`` (steps + 1,), ``g`` (steps + 1, 4, 4), ``nu``, ``tau_applied``,
        ``d`` (steps, 6)) when ``record``; else None.
        """
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
            raise ValueError(f'steps must be an integer >= 0, got {steps!r}')
        if callable(tau):
            get = tau
        else:
            arr = np.asarray(tau, dtype=float)
            if arr.shape == (6,):
                const = arr.tolist()

                def get(t, plant):
                    return const
            elif arr.shape == (steps, 6):
                rows = arr.tolist()
                start = self.steps

                def get(t, plant):
                    return rows[plant.steps - start]
            else:
                raise ValueError(f'tau must have shape (6,) or ({steps}, 6), got {arr.shape}')
        if not record:
            for _ in range(steps):
                self.step(get(self.t, self))
            return None
        ts, gs, nus, taus, ds = [self.t], [self.g], [self.nu], [], []
        for _ in range(steps):
            res = self.step(get(self.t, self))
            ts.append(self.t)
            gs.append(self.g)
            nus.append(self.nu)
            taus.append(res.tau_applied)
            ds.append(res.d)
        return {'t': np.array(ts), 'g': np.array(gs), 'nu': np.array(nus),
                'tau_applied': np.array(taus).reshape(-1, 6), 'd': np.array(ds).reshape(-1, 6)}
