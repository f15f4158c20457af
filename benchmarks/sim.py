"""Simulator speed: model evaluations per second, and simulated seconds per wall second for a
100 s run at dt = 0.01 s with the paper's disturbances, beside scipy's solve_ivp on the same model.

Prints one JSON object (medians over repeats, all measured side by side in this process):

    .venv/bin/python benchmarks/sim.py [--repeats 5] [--accuracy]

``plant_paths``: the same run with the plant's RKMK4 step compiled (``run_kernels.advance_runs`` on a fleet of
one, the default with numba) and as the pure-Python stages (``rkmk.rkmk4_increment``), alternated, with the
microseconds per ``Plant.step`` of each, their ratio and whether the two end in the same bits.

The plain solve_ivp run (default tolerances) ends ~0.2 m from the plant after 100 s; that is
solve_ivp's error: ``--accuracy`` compares the plant with a tight reference (measured 1.5e-6 m).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from auv_msgs_py import se3
from auv_sim import run_kernels
from auv_sim.actuators import ActuatorLimits
from auv_sim.disturbances import DisturbanceConfig, Disturbances
from auv_sim.plant import Plant
from auv_sim.remus100 import Remus100

DT = 0.01
T_RUN = 100.0
TAU = [5.0, 0.0, 0.0, 0.0, 0.3, -0.2]     # open loop: thrust plus small pitch and yaw moments


def _median_time(fn, repeats):
    walls, cpus = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus)


def bench_model(model, repeats):
    rng = np.random.default_rng(0)
    nu = rng.uniform(-1, 1, 6)
    R = se3.so3_exp(rng.normal(size=3))
    tau = rng.uniform(-5, 5, 6)
    nu_t, k_t, tau_t = tuple(nu.tolist()), tuple(R[2].tolist()), tuple(tau.tolist())
    n_single = 20000
    w_single, _ = _median_time(lambda: [model.nu_dot_single(nu_t, k_t, tau_t) for _ in range(n_single)], repeats)
    n_api = 2000
    w_api, _ = _median_time(lambda: [model.nu_dot(nu, R, tau) for _ in range(n_api)], repeats)
    batch = 500
    nub = rng.uniform(-1, 1, (batch, 6))
    Rb = se3.so3_exp(rng.normal(size=(batch, 3)))
    n_batch = 200
    w_batch, _ = _median_time(lambda: [model.tau_required(nub, nub, Rb) for _ in range(n_batch)], repeats)
    return {'nu_dot_single_per_s': n_single / w_single,
            'nu_dot_numpy_single_per_s': n_api / w_api,
            'tau_required_batched_states_per_s': n_batch * batch / w_batch,
            'batch_size': batch}


def bench_plant(model, repeats):
    limits = ActuatorLimits.for_mode('underactuated', model.params)
    steps = int(round(T_RUN / DT))
    final = {}

    def run():
        plant = Plant(model, limits, Disturbances(DisturbanceConfig.preset('paper'), seed=0, dt=DT), dt=DT)
        for _ in range(steps):
            plant.step(TAU)
        final['g'] = plant.g
        final['nu'] = plant.nu

    wall, cpu = _median_time(run, repeats)
    return {'steps': steps, 'wall_s': wall, 'cpu_s': cpu, 'realtime_factor': T_RUN / wall,
            'realtime_factor_cpu': T_RUN / cpu, 'model_evals_per_s': 4 * steps / wall}, final


def bench_plant_paths(model, repeats):
    """The compiled step against the pure-Python one, alternated in this process (the same run)."""
    limits = ActuatorLimits.for_mode('underactuated', model.params)
    steps = int(round(T_RUN / DT))
    walls = {'compiled': [], 'python': []}
    final = {}
    saved = run_kernels.AVAILABLE
    try:
        for _ in range(repeats):
            for path in ('compiled', 'python'):
                run_kernels.AVAILABLE = saved and path == 'compiled'
                plant = Plant(model, limits, Disturbances(DisturbanceConfig.preset('paper'), seed=0, dt=DT), dt=DT)
                w0 = time.perf_counter()
                for _ in range(steps):
                    plant.step(TAU)
                walls[path].append(time.perf_counter() - w0)
                final[path] = (plant.g.copy(), plant.nu)
    finally:
        run_kernels.AVAILABLE = saved
    us = {k: statistics.median(v) / steps * 1e6 for k, v in walls.items()}
    return {'numba': bool(saved), 'step_us_compiled': us['compiled'], 'step_us_python': us['python'],
            'ratio_python_to_compiled': us['python'] / us['compiled'],
            'same_bits': bool(np.array_equal(final['compiled'][0], final['python'][0])
                              and np.array_equal(final['compiled'][1], final['python'][1]))}


def bench_solve_ivp(model, repeats):
    """The same model with quaternion kinematics, RK45 (default tolerances), max_step = dt so that
    the held disturbance and the saturation are seen step by step."""
    limits = ActuatorLimits.for_mode('underactuated', model.params)
    applied, _, _ = limits.saturate_single(TAU)
    dist = Disturbances(DisturbanceConfig.preset('paper'), seed=0, dt=DT)
    rhs_nu = model.nu_dot_single
    stats = {}

    def f(t, y):
        # y = [x, y, z, qx, qy, qz, qw, u, v, w, p, q, r]; d held over each step of the plant's grid.
        k = int(np.floor(t / DT + 1e-9))
        d = dist.force_tuple(k * DT)
        force = [applied[i] + d[i] for i in range(6)]
        qx, qy, qz, qw = y[3], y[4], y[5], y[6]
        R = se3.quat_to_rotmat(np.array([qx, qy, qz, qw]))
        u, v, w, p, q, r = y[7:13]
        acc = rhs_nu(tuple(y[7:13]), tuple(R[2]), force)
        pos_dot = R @ y[7:10]
        quat_dot = 0.5 * np.array([qw * p + qy * r - qz * q, qw * q + qz * p - qx * r, qw * r + qx * q - qy * p,
                                   -qx * p - qy * q - qz * r])
        return np.concatenate([pos_dot, quat_dot, acc])

    def run():
        y0 = np.zeros(13)
        y0[6] = 1.0
        sol = solve_ivp(f, (0.0, T_RUN), y0, method='RK45', max_step=DT)
        stats['nfev'] = int(sol.nfev)
        stats['y'] = sol.y[:, -1]

    wall, cpu = _median_time(run, repeats)
    return {'method': 'RK45, max_step = dt', 'wall_s': wall, 'cpu_s': cpu, 'realtime_factor': T_RUN / wall,
            'nfev': stats['nfev'], 'model_evals_per_s': stats['nfev'] / wall}, stats['y']


def accuracy_reference(model, final, t_end):
    """Tight reference: DOP853 (rtol 1e-11) restarted on every held-input interval (slow: ~3.5 s per
    simulated second); returns the plant's final-state difference from it."""
    limits = ActuatorLimits.for_mode('underactuated', model.params)
    applied, _, _ = limits.saturate_single(TAU)
    dist = Disturbances(DisturbanceConfig.preset('paper'), seed=0, dt=DT)

    def f(t, y, force):
        qx, qy, qz, qw = y[3], y[4], y[5], y[6]
        R = se3.quat_to_rotmat(np.array([qx, qy, qz, qw]))
        p, q, r = y[10:13]
        acc = model.nu_dot_single(tuple(y[7:13]), tuple(R[2]), force)
        quat_dot = 0.5 * np.array([qw * p + qy * r - qz * q, qw * q + qz * p - qx * r, qw * r + qx * q - qy * p,
                                   -qx * p - qy * q - qz * r])
        return np.concatenate([R @ y[7:10], quat_dot, acc])

    y = np.zeros(13)
    y[6] = 1.0
    for n in range(int(round(t_end / DT))):
        d = dist.force_tuple(n * DT)
        force = [applied[i] + d[i] for i in range(6)]
        y = solve_ivp(f, (n * DT, (n + 1) * DT), y, method='DOP853', rtol=1e-11, atol=1e-12, args=(force,)).y[:, -1]
    return {'reference': 'DOP853 rtol 1e-11 per held interval', 't_end_s': t_end,
            'position_m': float(np.max(np.abs(final['g'][:3, 3] - y[:3]))),
            'nu': float(np.max(np.abs(final['nu'] - y[7:13])))}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=5)
    ap.add_argument('--accuracy', action='store_true',
                    help='also compare the plant with a tight DOP853 reference over the 100 s run (~6 min)')
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    model = Remus100()
    model_res = bench_model(model, args.repeats)
    plant_res, final = bench_plant(model, args.repeats)
    paths_res = bench_plant_paths(model, args.repeats)
    ivp_res, y_ivp = bench_solve_ivp(model, max(1, args.repeats // 2))
    R_ivp = se3.quat_to_rotmat(y_ivp[3:7] / np.linalg.norm(y_ivp[3:7]))
    agreement = {'position_m': float(np.max(np.abs(final['g'][:3, 3] - y_ivp[:3]))),
                 'attitude_rad': float(np.linalg.norm(se3.so3_log(R_ivp.T @ final['g'][:3, :3]))),
                 'nu': float(np.max(np.abs(final['nu'] - y_ivp[7:13])))}
    out = {'benchmark': 'auv_sim', 'python': platform.python_version(), 'machine': platform.machine(),
           'run': {'duration_s': T_RUN, 'dt_s': DT, 'disturbance': 'paper', 'actuation': 'underactuated',
                   'tau': TAU},
           'model': model_res, 'plant_rkmk4': plant_res, 'plant_paths': paths_res, 'solve_ivp': ivp_res,
           'speedup_plant_vs_solve_ivp': ivp_res['wall_s'] / plant_res['wall_s'],
           'target_realtime_factor': 200.0,
           # Wall time suffers when other processes share the 2 cores; CPU time is the plant's own cost.
           'meets_target_wall': plant_res['realtime_factor'] >= 200.0,
           'meets_target_cpu': plant_res['realtime_factor_cpu'] >= 200.0,
           'load_average_1min_at_start': load0, 'cpu_count': os.cpu_count(),
           'final_state_difference_plant_vs_solve_ivp': agreement}
    if args.accuracy:
        out['final_state_difference_plant_vs_tight_reference'] = accuracy_reference(model, final, T_RUN)
    print(json.dumps(out, indent=2))


if __name__ == '__main__':
    main()
