"""Planner benchmark: prints one JSON object (medians measured side by side in this run).

* ``cases``: median wall and CPU solve time of ``plan()`` per case on a fixed case set, for each
  integrator (``paper``, ``rkmk4``) and actuation mode, with residual, cost and optima seen.
* ``convergence``: cost error and segment/end-point defect against step count for both schemes
  (observed order = log2 of successive error ratios), on an underactuated turning goal (graded
  mesh, 8 segments) and on the fully actuated closed-form optimum (single trajectory, h = 1/N).
* ``baseline``: the same multiple shooting with the same extremal ODE integrated by
  ``scipy.integrate.solve_ivp`` (DOP853, rtol = atol = 1e-10) instead of the Lie group schemes;
  median times and the speed ratio.
* ``aims``: the issue's targets, evaluated from the numbers above.

Run: ``.venv/bin/python benchmarks/plan.py [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.integrate import solve_ivp

from auv_msgs_py import se3
from auv_planner import integrators as I
from auv_planner import multiple_shooting as MS
from auv_planner.extremals import closed_form_full, inverse_weights
from auv_planner.planner import plan


def _pose(xyz, rpy_deg):
    return se3.make_pose(se3.rpy_to_rotmat(np.radians(rpy_deg)), np.asarray(xyz, dtype=float))


CASES = {
    'paper24_straight': _pose([20, 0, 0], [0, 0, 0]),
    'turn_120': _pose([6, 8, 3], [10, 15, 120]),
    'lateral': _pose([0, 15, -5], [0, 0, 0]),
    'dive_pitch30': _pose([15, 0, 10], [0, 30, 0]),
    'u_turn': _pose([-10, 5, 0], [0, 0, 180]),
    'roll40_offset': _pose([12, 4, -3], [40, 0, 20]),
    'far_corner': _pose([-28, 25, 20], [-30, -45, 135]),
}


def _time_plan(gd, repeats, **kw):
    wall, cpu, p = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        with np.errstate(all='ignore'):
            p = plan(None, gd, time_law=None, **kw)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return p, float(np.median(wall)), float(np.median(cpu))


def bench_cases(repeats):
    out = []
    for actuation in ('underactuated', 'full'):
        for integrator in ('paper', 'rkmk4'):
            for name, gd in CASES.items():
                p, wall, cpu = _time_plan(gd, repeats, actuation=actuation, integrator=integrator)
                out.append({'case': name, 'actuation': actuation, 'integrator': integrator, 'steps': p.steps,
                            'median_wall_s': wall, 'median_cpu_s': cpu, 'residual_norm': p.residual_norm,
                            'cost': p.cost, 'local_optima_seen': p.local_optima_seen, 'iterations': p.iterations,
                            'energy_drift': p.energy_drift, 'casimir_drift': p.casimir_drift,
                            'momentum_drift': p.momentum_drift})
    return out


def _orders(errs):
    e = np.asarray(errs, dtype=float)
    with np.errstate(divide='ignore', invalid='ignore'):
        return [float(x) for x in np.log2(e[:-1] / e[1:])]


def bench_convergence(quick):
    gd = CASES['turn_120']
    Ns = [32, 64, 128, 256] if quick else [32, 64, 128, 256, 512, 1024]
    ref = plan(None, gd, steps=2048 if quick else 4096, segments=8, integrator='rkmk4', time_law=None)
    out = {'underactuated_turn_120': {'reference': {'steps': ref.steps, 'cost': ref.cost}}}
    K = ref.segments
    s_j = np.unique(ref.extremal.s[::ref.steps // K])
    joints = se3.inverse(ref.g0) @ ref.extremal.g[::ref.steps // K]
    mu_j = ref.extremal.mu[::ref.steps // K][:K]
    cinv = ref.extremal.cinv
    for integ in ('paper', 'rkmk4'):
        rows = []
        for N in Ns:
            p = plan(None, gd, steps=N, segments=8, integrator=integ, time_law=None)
            # defect of the reference extremal's segments integrated with N steps in all
            n = N // K
            R, pp, _, _ = I.propagate(mu_j, cinv, n, integ, h=np.diff(s_j) / n)
            ends = joints[:K] @ se3.make_pose(R, pp)
            defect = float(np.max(np.linalg.norm(se3.log(se3.inverse(joints[1:]) @ ends), axis=1)))
            rows.append({'steps': N, 'cost': p.cost, 'cost_rel_error': abs(p.cost - ref.cost) / ref.cost,
                         'segment_defect': defect, 'residual_norm': p.residual_norm})
        out['underactuated_turn_120'][integ] = {
            'rows': rows, 'observed_order_cost': _orders([r['cost_rel_error'] for r in rows]),
            'observed_order_defect': _orders([r['segment_defect'] for r in rows])}
    # Fully actuated, equal weights: the closed-form optimum is the reference (no discretisation).
    g0 = _pose([1, -2, 0.5], [5, -10, 20])
    gdf = _pose([-12, 18, 6], [20, 30, -100])
    mu_cf, J_cf = closed_form_full(g0, gdf)
    cinv_f = inverse_weights(np.ones(6), 'full')
    full = {'closed_form_cost': J_cf}
    for integ in ('paper', 'rkmk4'):
        rows = []
        for N in Ns:
            ex = I.integrate(g0, mu_cf, cinv_f, N, integ)
            end_err = float(np.linalg.norm(se3.log(se3.inverse(gdf) @ ex.g[-1])))
            p = plan(g0, gdf, actuation='full', steps=N, segments=1, mesh='uniform', integrator=integ,
                     time_law=None)
            rows.append({'steps': N, 'endpoint_error_from_closed_form_costate': end_err, 'cost': p.cost,
                         'cost_rel_error': abs(p.cost - J_cf) / J_cf, 'energy_drift': ex.diagnostics()['energy_drift'],
                         'casimir_drift': ex.diagnostics()['casimir_drift'],
                         'momentum_drift': ex.diagnostics()['momentum_drift']})
        full[integ] = {'rows': rows, 'observed_order_endpoint': _orders(
            [r['endpoint_error_from_closed_form_costate'] for r in rows]),
            'observed_order_cost': _orders([r['cost_rel_error'] for r in rows])}
    out['full_closed_form'] = full
    return out


def _ivp_propagate(mu0, cinv, steps, integrator='ivp', record=False, h=None):
    """Drop-in for ``integrators.propagate`` using solve_ivp on the plain ODE (R, p, mu), all
    trajectories stacked into one system (time rescaled so each covers its own length)."""
    mu0 = np.asarray(mu0, dtype=float).reshape(-1, 6)
    B = mu0.shape[0]
    span = (steps * (1.0 / steps if h is None else np.asarray(h, dtype=float))) * np.ones(B)
    ci = np.broadcast_to(np.asarray(cinv, dtype=float), (B, 6))

    def f(_, yJ):
        Y = yJ[:-B].reshape(B, 18)
        R, mu = Y[:, :9].reshape(B, 3, 3), Y[:, 12:]
        xi = mu * ci
        v, w = xi[:, :3], xi[:, 3:]
        dR = R @ se3.skew(w)
        dp = np.einsum('bij,bj->bi', R, v)
        dmu = np.concatenate([np.cross(mu[:, :3], w), np.cross(mu[:, 3:], w) + np.cross(mu[:, :3], v)], axis=1)
        dJ = np.sum(xi * mu, axis=1)
        return np.concatenate([(np.concatenate([dR.reshape(B, 9), dp, dmu], axis=1) * span[:, None]).ravel(),
                               dJ * span])

    y0 = np.concatenate([np.broadcast_to(np.eye(3).ravel(), (B, 9)), np.zeros((B, 3)), mu0], axis=1).ravel()
    sol = solve_ivp(f, (0.0, 1.0), np.concatenate([y0, np.zeros(B)]), method='DOP853', rtol=1e-10, atol=1e-10)
    Y = sol.y[:-B, -1].reshape(B, 18)
    return Y[:, :9].reshape(B, 3, 3), Y[:, 9:12], Y[:, 12:], sol.y[-B:, -1]


def bench_baseline(repeats):
    rows = []
    orig = MS.propagate
    names = ['paper24_straight', 'turn_120', 'lateral', 'u_turn']
    for name in names:
        gd = CASES[name]
        p_lie, wall_lie, cpu_lie = _time_plan(gd, repeats, integrator='rkmk4')
        MS.propagate = _ivp_propagate
        try:
            p_ivp, wall_ivp, cpu_ivp = _time_plan(gd, 1, integrator='rkmk4')
        finally:
            MS.propagate = orig
        rows.append({'case': name, 'lie_rkmk4_median_wall_s': wall_lie, 'solve_ivp_wall_s': wall_ivp,
                     'lie_cpu_s': cpu_lie, 'solve_ivp_cpu_s': cpu_ivp, 'speedup_wall': wall_ivp / wall_lie,
                     'cost_lie': p_lie.cost, 'cost_solve_ivp_shooting': p_ivp.cost,
                     'residual_lie': p_lie.residual_norm, 'residual_solve_ivp': p_ivp.residual_norm})
    return {'note': 'same multiple shooting (32 segments, same starts); segment flows by solve_ivp DOP853 '
                    'rtol=atol=1e-10 on (R, p, mu) vs the fused RKMK4 kernels (128 steps)', 'rows': rows,
            'median_speedup_wall': float(np.median([r['speedup_wall'] for r in rows]))}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--quick', action='store_true', help='fewer repeats and step counts')
    args = ap.parse_args()
    repeats = 1 if args.quick else 3
    t0 = time.perf_counter()
    cases = bench_cases(repeats)
    conv = bench_convergence(args.quick)
    base = bench_baseline(repeats)
    under = [c for c in cases if c['actuation'] == 'underactuated' and c['integrator'] == 'rkmk4']
    uc = conv['underactuated_turn_120']
    aim_N = next((r['steps'] for r in uc['rkmk4']['rows'] if r['cost_rel_error'] <= 1e-6), None)
    paper_at = next((r['cost_rel_error'] for r in uc['paper']['rows'] if r['steps'] == aim_N), None)
    fc = conv['full_closed_form']
    aim_Nf = next((r['steps'] for r in fc['rkmk4']['rows'] if r['cost_rel_error'] <= 1e-6), None)
    paper_atf = next((r['cost_rel_error'] for r in fc['paper']['rows'] if r['steps'] == aim_Nf), None)
    aims = {
        'underactuated_rkmk4_median_wall_s_over_cases': float(np.median([c['median_wall_s'] for c in under])),
        'underactuated_rkmk4_median_cpu_s_over_cases': float(np.median([c['median_cpu_s'] for c in under])),
        'underactuated_plan_under_50ms': bool(np.median([c['median_wall_s'] for c in under]) < 0.05),
        'all_residuals_le_1e-9': bool(all(c['residual_norm'] <= 1e-9 for c in cases)),
        'turn_rkmk4_first_steps_within_1e-6_rel': aim_N, 'turn_paper_rel_error_at_those_steps': paper_at,
        'full_rkmk4_first_steps_within_1e-6_rel': aim_Nf, 'full_paper_rel_error_at_those_steps': paper_atf,
    }
    print(json.dumps({'aims': aims, 'cases': cases, 'convergence': conv, 'baseline': base,
                      'total_benchmark_s': time.perf_counter() - t0}, indent=1))


if __name__ == '__main__':
    main()
