"""Closed-loop missions: metrics per named scenario for the full controller and its ablations,
side by side in one run, the observer gain trade-off, and the simulated-to-wall time ratio.

    .venv/bin/python benchmarks/mission.py [--scenarios paper calm ...] [--repeats 3] [--no-sweep]
        [--seeds N | --full-sweep] [--baseline] [--only hold|sensitivity|observer|fraction|timing]
        [--sensitivity-seeds N]

Prints one JSON object:

* ``scenarios.<name>.<variant>``: the ``auv-mission --json`` keys plus manoeuvre-phase velocity
  errors and per-axis RMS velocity errors, for ``full``, ``no-observer``, ``no-pose-feedback`` and
  ``paper-literal`` (see ``auv_bringup.run_config.VARIANTS``), same plan and seed within a scenario
  (a variant that changes the planner replans: ``paper-literal`` with the paper's plan under the uniform
  law at the full limits, ``kinematic-plan`` / ``dynamic-plan`` with that stage);
* ``scenarios.<name>.velocity_error_ratio_no_observer``: RMS velocity error without / with the observer;
* ``observer_gain_sweep``: on ``paper``, the smooth-part observer error ratio and the errors for a
  range of ``K0`` (the random part is white at the plant step: a larger K0 lags less and passes
  more noise);
* ``limit_fraction_sweep``: on ``paper``, the plan's limit fraction against ``T_f`` and the manoeuvre,
  final and hold errors (medians over the hold sweep's seeds);
* ``timing``: on ``paper`` (full controller), medians over ``--repeats`` of the wall and CPU time
  of the whole ``run_scenario`` call (set-up, loop, diagnostics, metrics), of the simulation loop
  alone (``realtime_factor_loop_only``, the ``realtime_factor`` of the metrics), and of the plant
  alone (same steps, the recorded commands replayed), measured in the same process, and the loop's
  wall time against the controller before issue 12 (``loop_wall_ratio_to_before_issue12``);
* ``aims``: the issue's aims for ``paper`` next to the values reached;
* ``hold``: issue 12's seed sweep, per underactuated scenario, the distribution (median, 90th
  percentile, worst) over ``--seeds`` seeds (default 5; ``--full-sweep``: seeds 0-19) of the final
  position error, the mean position error over ``[T_f + 20 s, end]``, over the last 60 s (issue 19) and
  over the last 10 s, the max position error over ``[5 s, T_f]`` and the achievable steady error, next to
  the aims;
  ``--baseline`` adds the same for the controller before issue 12 (LOS heave crab angle, 1 m loiter
  at 0.2 m/s), same plans and seeds;
* ``hold_bounds``: the numbers behind what the hold cannot reach: the hover balance per
  disturbance set, the static hover's band of heave force and the best steady state by disturbance
  scale (``auv_sim.steady_state``), the least horizontal speed that holds depth in calm (longitudinal
  states only) and the tightest circle it allows, the rise of a level vehicle at rest before its
  pitch reaches the hover tilt;
* ``hold_decomposition`` (with ``--only hold``): on ``paper`` (160 s, seeds 0-3) the mean hold error over
  the last 60 s with the constant part of the paper's disturbance alone and with each fluctuating part
  added, beside the achievable steady error: what keeps the hold above its steady bound;
* ``observer_ablation``: issue 12's section 4 on ``paper-full`` and ``paper``, same seeds as the hold
  sweep: the manoeuvre's RMS velocity error and the final and hold errors with and without the
  observer, their ratio, the share of the manoeuvre with X saturated, and for the underactuated
  vehicle the ratio the observer could reach at best (what it cannot reduce: the unactuated rows'
  velocity error, and with them the guidance's own attitude commands);
* ``sensitivity``: issue 12's fidelity table on ``paper``, one reading changed at a time (model,
  sinusoid axes, sign of the constant heave, hold time of the random part), medians over
  ``--sensitivity-seeds`` seeds (default 10) of the manoeuvre's max error, the final error, the
  hold's mean error and the observer's smooth-part ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np

from auv_bringup.batch import make_models, make_plan, run_scenario
from auv_bringup.metrics import SUMMARY_KEYS
from auv_bringup.run_config import VARIANTS
from auv_bringup.scenarios import list_scenarios, load_scenario


def _row(res) -> dict:
    m = res.metrics
    row = {k: m[k] for k in SUMMARY_KEYS if k != 'scenario'}
    for k in ('manoeuvre_rms_velocity_error', 'manoeuvre_max_velocity_error', 'rms_velocity_error_axes',
              'rms_position_error_m', 'max_attitude_error_rad', 'hold_rms_position_error_m', 'wall_time_s',
              'rms_reference_tracking_error'):
        row[k] = m[k]
    return row


def _scenario_block(name: str) -> dict:
    sc = load_scenario(name)
    plan = make_plan(sc)
    # a variant that changes the planner (paper-literal, kinematic-plan, dynamic-plan) flies its own plan
    plans = {v: make_plan(sc, VARIANTS[v]['planner']) for v in VARIANTS if VARIANTS[v]['planner']}
    block = {'description': sc.description, 'actuation': sc.actuation, 'T_f': plan.trajectory.T_f,
             'tau_unactuated_peak': np.asarray(plan.trajectory.tau_unactuated_peak).tolist()}
    for variant in VARIANTS:
        block[variant] = _row(run_scenario(sc, variant=variant, plan_result=plans.get(variant, plan)))
    on, off = block['full']['rms_velocity_error'], block['no-observer']['rms_velocity_error']
    block['velocity_error_ratio_no_observer'] = off / on if on else None
    on_m = block['full']['manoeuvre_rms_velocity_error']
    off_m = block['no-observer']['manoeuvre_rms_velocity_error']
    block['manoeuvre_velocity_error_ratio_no_observer'] = off_m / on_m if on_m else None
    on_r, off_r = block['full']['rms_reference_tracking_error'], block['no-observer']['rms_reference_tracking_error']
    block['reference_tracking_error_ratio_no_observer'] = off_r / on_r if on_r else None
    return block


def _sweep(gains) -> list[dict]:
    sc = load_scenario('paper')
    plan = make_plan(sc)
    out = []
    for k0 in gains:
        m = run_scenario(sc, plan_result=plan, controller={'K0': float(k0)}).metrics
        out.append({'K0': float(k0), 'observer_rms_error_smooth_ratio': m['observer_rms_error_smooth_ratio'],
                    'observer_rms_error': m['observer_rms_error'], 'rms_velocity_error': m['rms_velocity_error'],
                    'manoeuvre_rms_velocity_error': m['manoeuvre_rms_velocity_error'],
                    'max_position_error_m': m['max_position_error_m'],
                    'final_position_error_m': m['final_position_error_m']})
    return out


def _fraction_sweep(seeds, fractions=(0.3, 0.4, 0.45, 0.5, 0.7, 1.0)) -> list[dict]:
    """On ``paper``: the limit fraction of the plan against T_f and the errors (medians over ``seeds``)."""
    sc = load_scenario('paper')
    out = []
    for fr in fractions:
        plan = make_plan(sc, {'limit_fraction': fr})
        ms = [run_scenario(sc, plan_result=plan, seed=seed).metrics for seed in seeds]
        row = {'limit_fraction': fr, 'T_f': plan.trajectory.T_f}
        for key in ('max_position_error_m', 'final_position_error_m', 'hold_mean_position_error_m'):
            vals = [m[key] for m in ms if m[key] is not None]
            row[key] = float(np.median(vals)) if vals else None
        out.append(row)
    return out


def _timing(repeats: int) -> dict:
    from auv_sim.disturbances import DisturbanceConfig, Disturbances
    from auv_sim.plant import Plant
    sc = load_scenario('paper')
    plan = make_plan(sc)
    walls, cpus, plant_walls, plant_cpus, loops, loops_before = [], [], [], [], [], []
    for _ in range(repeats):
        loops_before.append(run_scenario(sc, plan_result=plan, controller=BASELINE).metrics['wall_time_s'])
        w0, c0 = time.perf_counter(), time.process_time()
        res = run_scenario(sc, plan_result=plan)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
        loops.append(res.metrics['wall_time_s'])
        # The plant alone, same number of steps, replaying the recorded commands.
        pm, _, lim = make_models(sc)
        plant = Plant(pm, lim, Disturbances(DisturbanceConfig.preset('paper'), seed=sc.seed, dt=sc.plant_dt),
                      dt=sc.plant_dt, g0=sc.g0)
        taus = res.series['tau'].tolist()
        ratio = sc.control_ratio
        w0, c0 = time.perf_counter(), time.process_time()
        for tau in taus:
            for _ in range(ratio):
                plant.step(tau)
        plant_walls.append(time.perf_counter() - w0)
        plant_cpus.append(time.process_time() - c0)
    wall, cpu = statistics.median(walls), statistics.median(cpus)
    pw, pc = statistics.median(plant_walls), statistics.median(plant_cpus)
    return {'duration_s': sc.duration, 'repeats': repeats, 'control_dt': sc.control_dt, 'plant_dt': sc.plant_dt,
            'closed_loop_wall_s': wall, 'closed_loop_cpu_s': cpu,
            'loop_only_wall_s': statistics.median(loops),
            'realtime_factor_loop_only': sc.duration / statistics.median(loops),
            'realtime_factor_wall': sc.duration / wall, 'realtime_factor_cpu': sc.duration / cpu,
            'plant_alone_wall_s': pw, 'plant_alone_cpu_s': pc,
            'plant_alone_realtime_factor_cpu': sc.duration / pc,
            'controller_share_of_cpu': (cpu - pc) / cpu,
            'loop_wall_ratio_to_before_issue12': statistics.median(loops) / statistics.median(loops_before),
            'load_average': list(os.getloadavg()),
            'cpu_count': os.cpu_count(), 'python': platform.python_version()}


HOLD_SCENARIOS = ('paper', 'calm', 'turn-dive', 'reversal', 'paper-model', 'paper-energy')
HOLD_AIMS = {'final_position_error_m': 0.3, 'hold_mean_position_error_m': 0.3, 'max_position_error_m': 0.4,
             'worst_final_position_error_m': 0.6}
# The controller before issue 12: the LOS law's heave crab angle and its 1 m loiter at 0.2 m/s.
BASELINE = {'hold': 'guidance', 'guidance_params': {'los': {'trim': 'crab', 'hold_mode': 'loiter',
                                                            'loiter_radius': 1.0, 'loiter_speed': 0.2}}}


def _dist(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {'median': float(np.median(v)), 'p90': float(np.percentile(v, 90)), 'worst': float(v.max())}


def _hold_runs(sc, plan, seeds, controller=None) -> dict:
    fin, mean_hold, last60, last10, man, modes = [], [], [], [], [], {}
    ach = None
    for seed in seeds:
        res = run_scenario(sc, plan_result=plan, seed=seed, controller=controller)
        fin.append(res.metrics['final_position_error_m'])
        mean_hold.append(res.metrics['hold_mean_position_error_m'])
        last60.append(res.metrics['hold_mean_position_error_last_60s_m'])
        S = res.series          # the mean over the last 10 s: the final sample's neighbourhood
        e = np.linalg.norm(S['g'][:, :3, 3] - sc.gd[:3, 3], axis=1)
        last10.append(float(e[S['t'] >= S['t'][-1] - 10.0 + 1e-9].mean()))
        man.append(res.metrics['max_position_error_m'])
        ach = res.metrics['achievable_hold_error_m']
        mode = res.hold_mode
        modes[mode] = modes.get(mode, 0) + 1
    return {'final_position_error_m': _dist(fin), 'hold_mean_position_error_m': _dist(mean_hold),
            'hold_mean_position_error_last_60s_m': _dist(last60), 'mean_position_error_last_10s_m': _dist(last10),
            'achievable_hold_error_m': ach,
            'max_position_error_m': _dist(man), 'hold_modes': modes,
            'per_seed': {'final_position_error_m': fin, 'hold_mean_position_error_m': mean_hold,
                         'hold_mean_position_error_last_60s_m': last60, 'max_position_error_m': man}}


def _hold_sweep(names, seeds, baseline: bool) -> dict:
    out = {'seeds': list(seeds), 'aims': dict(HOLD_AIMS, statistic='median over the seeds (worst for worst_*)')}
    for name in names:
        sc = load_scenario(name)
        plan = make_plan(sc)
        block = {'T_f': plan.trajectory.T_f, 'after': _hold_runs(sc, plan, seeds)}
        a = block['after']
        block['aims_met'] = {
            'final_position_error_m': a['final_position_error_m']['median'] <= HOLD_AIMS['final_position_error_m'],
            'hold_mean_position_error_m':
                a['hold_mean_position_error_m']['median'] <= HOLD_AIMS['hold_mean_position_error_m'],
            'max_position_error_m': a['max_position_error_m']['median'] <= HOLD_AIMS['max_position_error_m'],
            'worst_final_position_error_m':
                a['final_position_error_m']['worst'] <= HOLD_AIMS['worst_final_position_error_m']}
        if baseline:
            block['before'] = _hold_runs(sc, plan, seeds, BASELINE)
        out[name] = block
    return out


def _hold_decomposition(seeds) -> dict:
    """What keeps the hold above its steady bound on ``paper`` (issue 19): the mean error over the last 60 s
    of 160 s runs with the constant part of the paper's disturbance alone, then with each fluctuating
    part added (medians over ``seeds``), beside the achievable steady error (the same for all)."""
    sc = load_scenario('paper').with_changes(duration=160.0)
    plan = make_plan(sc)
    const = {'constant': {'value': [1.0, 1.0, 5.0, 0.0, 0.0, 0.0]}}
    sin = {'frequency_hz': 0.13}
    sets = {'constant': const,
            'constant + surge sinusoid': dict(const, sinusoid=dict(sin, amplitude=[6.0, 0, 0, 0, 0, 0])),
            'constant + sway sinusoid': dict(const, sinusoid=dict(sin, amplitude=[0, 6.0, 0, 0, 0, 0])),
            'constant + both sinusoids': dict(const, sinusoid=dict(sin, amplitude=[6.0, 6.0, 0, 0, 0, 0])),
            'constant + random': dict(const, random={'amplitude': [8.0, 8.0, 8.0, 0, 0, 0]}),
            'paper (all)': 'paper'}
    out = {'seeds': list(seeds)}
    for name, dist in sets.items():
        vals = []
        for seed in seeds:
            res = run_scenario(sc.with_changes(disturbances=dist), plan_result=plan, seed=seed)
            vals.append(res.metrics['hold_mean_position_error_last_60s_m'])
            out['achievable_hold_error_m'] = res.metrics['achievable_hold_error_m']
        out[name] = {'median': float(np.median(vals)), 'per_seed': vals}
    return out


def _manoeuvre_rms(S, T_f, vec) -> float:
    man = (S['t'] >= 5.0) & (S['t'] <= T_f)
    return float(np.sqrt(np.mean(np.sum(vec[man] ** 2, axis=1))))


def _observer_ablation(seeds) -> dict:
    """Issue 12 section 4: RMS velocity error over the manoeuvre and final error, with and without the
    observer, same seeds; for the underactuated vehicle also what the observer cannot reduce."""
    out = {'seeds': list(seeds), 'aims': {'paper-full': '>= 3', 'paper': '>= 1.5'}}
    # paper-full as shipped (limit_fraction 0.4) and at the underactuated 0.5, where X saturates more.
    for name, planner in (('paper-full', None), ('paper-full@limit_fraction=0.5', {'limit_fraction': 0.5}),
                          ('paper', None)):
        sc = load_scenario(name.split('@')[0])
        plan = make_plan(sc, planner)
        rows = []
        for seed in seeds:
            on = run_scenario(sc, plan_result=plan, seed=seed)
            off = run_scenario(sc, plan_result=plan, seed=seed, variant='no-observer')
            S, T_f = on.series, on.metrics['T_f']
            e = S['nu'] - S['V_star']
            # The observer acts through X, M, N only: the unactuated rows' velocity error (v, w, p) and
            # the guidance's own attitude commands (q, r of V_ref - V*) are left to it either way.
            unact = _manoeuvre_rms(S, T_f, e[:, [1, 2, 3]])
            e_off = off.series['nu'] - off.series['V_star']
            unact_off = _manoeuvre_rms(off.series, T_f, e_off[:, [1, 2, 3]])
            floor = _manoeuvre_rms(S, T_f, np.concatenate([e[:, [1, 2, 3]],
                                                           (S['V_ref'] - S['V_star'])[:, [4, 5]]], axis=1))
            rows.append({'seed': seed, 'rms_on': on.metrics['manoeuvre_rms_velocity_error'],
                         'rms_off': off.metrics['manoeuvre_rms_velocity_error'],
                         'final_on': on.metrics['final_position_error_m'],
                         'final_off': off.metrics['final_position_error_m'],
                         'hold_mean_on': on.metrics['hold_mean_position_error_m'],
                         'hold_mean_off': off.metrics['hold_mean_position_error_m'],
                         'unactuated_rms_on': unact, 'unactuated_rms_off': unact_off, 'floor_rms_on': floor,
                         'x_saturated_share_on': float(np.mean(S['saturated'][(S['t'] >= 5.0) & (S['t'] <= T_f), 0]))})
        ratio = [r['rms_off'] / r['rms_on'] for r in rows]
        block = {'T_f': plan.trajectory.T_f, 'ratio_no_observer_over_observer': _dist(ratio),
                 'rms_velocity_error_manoeuvre_on': _dist([r['rms_on'] for r in rows]),
                 'rms_velocity_error_manoeuvre_off': _dist([r['rms_off'] for r in rows]),
                 'final_position_error_on': _dist([r['final_on'] for r in rows]),
                 'final_position_error_off': _dist([r['final_off'] for r in rows]),
                 'hold_mean_position_error_on': _dist([r['hold_mean_on'] for r in rows]),
                 'hold_mean_position_error_off': _dist([r['hold_mean_off'] for r in rows]),
                 'x_saturated_share_of_manoeuvre_on': _dist([r['x_saturated_share_on'] for r in rows]),
                 'per_seed': rows}
        if sc.actuation == 'underactuated':
            block['unactuated_rows_rms_on'] = _dist([r['unactuated_rms_on'] for r in rows])
            block['unactuated_rows_rms_off'] = _dist([r['unactuated_rms_off'] for r in rows])
            block['floor_rms_on'] = _dist([r['floor_rms_on'] for r in rows])
            block['ratio_bound_unactuated_rows'] = _dist([r['rms_off'] / r['unactuated_rms_on'] for r in rows])
            block['ratio_bound_unactuated_rows_and_guidance_attitude'] = _dist(
                [r['rms_off'] / r['floor_rms_on'] for r in rows])
        out[name] = block
    return out


def _paper_disturbances() -> dict:
    import yaml

    from auv_msgs_py.paths import config_file
    return yaml.safe_load(config_file('auv_sim', 'disturbances_paper.yaml').read_text())['disturbances']


def _sensitivity(seeds) -> dict:
    """Issue 12's fidelity table on ``paper``: one choice changed at a time from the default reading."""
    import copy
    base = _paper_disturbances()

    def changed(section, key, value):
        d = copy.deepcopy(base)
        d[section][key] = value
        return d

    rows = [
        ('default: Prestero model, sinusoid on surge+sway, heave +5 N, random held per plant step', {}),
        ("model: the paper's (remus100_paper.yaml)", {'vehicle': 'remus100_paper.yaml'}),
        ('sinusoid on surge+sway+heave', {'disturbances': changed('sinusoid', 'amplitude', [6.0, 6.0, 6.0, 0, 0, 0])}),
        ('constant heave -5 N (up)', {'disturbances': changed('constant', 'value', [1.0, 1.0, -5.0, 0, 0, 0])}),
        ('random part held per 1 s', {'disturbances': changed('random', 'hold_time', 1.0)}),
    ]
    sc0 = load_scenario('paper')
    out = {'scenario': 'paper', 'seeds': list(seeds), 'statistic': 'median over the seeds', 'rows': []}
    for label, change in rows:
        sc = sc0.with_changes(**change) if change else sc0
        plan = make_plan(sc)
        ms = [run_scenario(sc, plan_result=plan, seed=seed).metrics for seed in seeds]

        def med(key, ms=ms):
            return float(np.median([m[key] for m in ms]))
        out['rows'].append({'reading': label, 'T_f': plan.trajectory.T_f,
                            'max_position_error_m': med('max_position_error_m'),
                            'final_position_error_m': med('final_position_error_m'),
                            'hold_mean_position_error_m': med('hold_mean_position_error_m'),
                            'observer_rms_error_smooth_ratio': med('observer_rms_error_smooth_ratio')})
    return out


def _hold_bounds() -> dict:
    """What the vehicle can and cannot do at rest and at low speed (no controller involved)."""
    from scipy.optimize import minimize

    from auv_sim.actuators import ActuatorLimits
    from auv_sim.remus100 import Remus100, Remus100Params
    p = Remus100Params.from_yaml()
    model = Remus100(p)
    lim = ActuatorLimits.for_mode('underactuated', p)
    X_max, M_max, N_max = (float(lim.tau_max[i]) for i in (0, 4, 5))
    net = p.B - p.W
    out = {'net_buoyancy_N': net, 'X_max_N': X_max, 'M_max_Nm': M_max, 'N_max_Nm': N_max,
           'righting_moment_Nm': p.W * p.z_G}
    # Hover balance: (W - B) cos(theta) + d_Z = 0, X = (W - B) sin(theta) - d_X, M = W z_G sin(theta).
    hover = {}
    for label, d_x, d_z in (('paper (+5 N heave)', 1.0, 5.0), ('calm (no disturbance)', 0.0, 0.0),
                            ('paper, heave -5 N', 1.0, -5.0)):
        c = d_z / net
        if not 0.0 <= c <= 1.0:
            hover[label] = {'feasible': False, 'cos_theta': c, 'reason': 'the balance needs the vehicle past vertical'
                            if c < 0.0 else 'the heave force exceeds the net buoyancy'}
            continue
        th = -np.arccos(c)
        X = -net * np.sin(th) - d_x
        M = p.W * p.z_G * np.sin(th)
        hover[label] = {'theta_deg': float(np.degrees(th)), 'X_N': float(X), 'M_Nm': float(M),
                        'feasible': bool(abs(X) <= X_max and abs(M) <= M_max)}
    out['hover_balance'] = hover
    # issue 19: the steady states (auv_sim.steady_state): the static hover's band of heave force and the
    # least steady error (the best hover or circle) by the scale of the paper's constant disturbance
    from auv_sim.steady_state import best_hold, static_hover
    edge = net * np.cos(np.arcsin(min(1.0, M_max / (p.W * p.z_G))))
    out['static_hover_heave_band_N'] = [float(edge), float(net)]
    assert static_hover(model, lim, [0, 0, edge + 1e-9, 0, 0, 0])['exists']
    best = {}
    for scale in (0.0, 0.5, 0.55, 0.62, 0.65, 0.8, 1.0, 1.3, 1.4, 1.42, 1.6, 2.0):
        sol = best_hold(model, lim, [scale, scale, 5.0 * scale, 0.0, 0.0, 0.0])
        best[f'{scale:g}'] = {'mode': sol.mode, 'error_m': sol.error_m, 'yaw_rate_rad_s': sol.yaw_rate,
                              'speed_m_s': sol.speed, 'pitch_deg': float(np.degrees(sol.pitch)),
                              'X_N': sol.tau[0], 'M_Nm': sol.tau[4], 'N_Nm': sol.tau[5]}
    out['best_steady_state_by_scale'] = best
    # Calm: the largest downward force at rest is X_max sin(theta) with W z_G sin(theta) <= M_max.
    s_max = min(1.0, M_max / (p.W * p.z_G))
    out['calm_rest_net_upward_force_N'] = float(net - X_max * s_max)
    out['calm_rest_pitch_bound_deg'] = float(np.degrees(np.arcsin(s_max)))

    # Depth-keeping while moving in calm: the least horizontal speed over steady longitudinal states
    # (theta, u, w) with the heave row balanced, no vertical speed, |X| <= X_max, |M| <= M_max.
    def rows(x):
        th, u, w = x
        return model.N_single((u, 0.0, w, 0.0, 0.0, 0.0), (-np.sin(th), 0.0, np.cos(th)))

    def h_speed(x):
        return np.cos(x[0]) * x[1] + np.sin(x[0]) * x[2]

    cons = [{'type': 'eq', 'fun': lambda x: rows(x)[2]},
            {'type': 'eq', 'fun': lambda x: -np.sin(x[0]) * x[1] + np.cos(x[0]) * x[2]},
            {'type': 'ineq', 'fun': lambda x: X_max - abs(rows(x)[0])},
            {'type': 'ineq', 'fun': lambda x: M_max - abs(rows(x)[4])}]
    best = None
    for th0 in np.radians(np.arange(-85.0, 0.0, 5.0)):
        for u0 in (0.05, 0.2, 0.5):
            for w0 in (-0.2, 0.0, 0.2):
                r = minimize(lambda x: h_speed(x) ** 2, [th0, u0, w0], constraints=cons, method='SLSQP')
                ok = r.success and abs(rows(r.x)[2]) < 1e-6 and all(c['fun'](r.x) > -1e-6 for c in cons[2:])
                if ok and (best is None or abs(h_speed(r.x)) < best[0]):
                    best = (abs(h_speed(r.x)), r.x)
    v_min, (th, u, w) = best
    # Turning about the vertical at psi' needs body r = cos(theta) psi'; yaw damping N_rr r|r| <= N_max.
    psi_dot_max = float(np.sqrt(N_max / abs(p.Nrr)) / np.cos(th))
    out['calm_depth_keeping'] = {'min_horizontal_speed_m_s': float(v_min), 'at_pitch_deg': float(np.degrees(th)),
                                 'u_m_s': float(u), 'w_m_s': float(w), 'max_turn_rate_rad_s': psi_dot_max,
                                 'min_circle_radius_m': float(v_min / psi_dot_max)}
    out['start_from_rest'] = _rise_from_rest(model, lim)
    return out


def _rise_from_rest(model, lim) -> dict:
    """A level vehicle at rest under the paper's constant d = (1, 1, 5) N: full nose-down moment until
    the hover tilt, then held there; the thrust cancels the axial force.  The rise is the floor of
    any controller that starts at rest (it cannot tilt faster)."""
    from auv_sim.disturbances import DisturbanceConfig, Disturbances
    from auv_sim.plant import Plant
    d = DisturbanceConfig.from_dict({'constant': {'value': [1.0, 1.0, 5.0, 0.0, 0.0, 0.0]}})
    dt = 0.01
    dist = Disturbances(d, seed=0, dt=dt)
    plant = Plant(model, lim, dist, dt=dt, g0=np.eye(4))
    M_max = float(lim.tau_max[4])
    th_h = -np.arccos(5.0 / (model.params.B - model.params.W))
    z, t_reach = {}, None
    for k in range(int(round(15.0 / dt)) + 1):
        t = k * dt
        g, nu = plant.g, plant.nu
        R = g[:3, :3]
        th = -np.arcsin(R[2, 0])
        for mark in (5.0, 10.0, 15.0):
            if abs(t - mark) < dt / 2:
                z[mark] = float(-g[2, 3])
        if t_reach is None and th <= th_h:
            t_reach = t
        N = model.N(nu, R)
        X = -(N[0] + 1.0) - 60.0 * nu[0]
        M = -M_max if t_reach is None else -N[4] - 40.0 * (nu[4] - (th_h - th))
        plant.step([X, 0.0, 0.0, 0.0, M, 0.0])
    return {'hover_tilt_deg': float(np.degrees(th_h)), 'time_to_tilt_s': t_reach,
            'rise_m_at_5s': z[5.0], 'rise_m_at_10s': z[10.0], 'rise_m_at_15s': z[15.0]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenarios', nargs='*', default=None, help='default: every shipped scenario')
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--no-sweep', action='store_true')
    ap.add_argument('--seeds', type=int, default=5, help='seeds 0..N-1 of the hold sweep (default 5)')
    ap.add_argument('--full-sweep', action='store_true', help='the hold sweep over seeds 0-19 (about a minute)')
    ap.add_argument('--baseline', action='store_true', help='the hold sweep for the controller before issue 12 too')
    ap.add_argument('--only', choices=('hold', 'sensitivity', 'observer', 'fraction', 'timing'), help='only the hold '
                    'sweep and its bounds, the fidelity table, the observer ablation, the limit fraction sweep, or '
                    'the timing')
    ap.add_argument('--sensitivity-seeds', type=int, default=10, help='seeds 0..N-1 of the fidelity table')
    args = ap.parse_args(argv)
    names = args.scenarios or list_scenarios()
    t0 = time.perf_counter()
    seeds = range(20 if args.full_sweep else args.seeds)
    hold_names = [n for n in (args.scenarios or HOLD_SCENARIOS) if load_scenario(n).actuation == 'underactuated']
    sens_seeds = range(args.sensitivity_seeds)
    if args.only:
        if args.only == 'hold':
            out = {'hold': _hold_sweep(hold_names, seeds, args.baseline), 'hold_bounds': _hold_bounds(),
                   'hold_decomposition': _hold_decomposition(range(4))}
        elif args.only == 'sensitivity':
            out = {'sensitivity': _sensitivity(sens_seeds)}
        elif args.only == 'fraction':
            out = {'limit_fraction_sweep': _fraction_sweep(seeds)}
        elif args.only == 'timing':
            out = {'timing': _timing(args.repeats)}
        else:
            out = {'observer_ablation': _observer_ablation(seeds)}
        out['benchmark_wall_s'] = time.perf_counter() - t0
        print(json.dumps(out, indent=1))
        return 0
    out = {'scenarios': {n: _scenario_block(n) for n in names}}
    out['hold'] = _hold_sweep(hold_names, seeds, args.baseline)
    out['hold_bounds'] = _hold_bounds()
    out['sensitivity'] = _sensitivity(sens_seeds)
    out['observer_ablation'] = _observer_ablation(seeds)
    if not args.no_sweep:
        out['observer_gain_sweep'] = _sweep([0.5, 1.0, 2.0, 4.0, 8.0, 16.0])
        out['limit_fraction_sweep'] = _fraction_sweep(seeds)
    out['timing'] = _timing(args.repeats)
    if 'paper' in out['scenarios']:
        p = out['scenarios']['paper']
        f = p['full']
        out['aims'] = {
            'paper': {
                'max_position_error_m': {'aim': '<= 0.5', 'reached': f['max_position_error_m']},
                'final_position_error_m': {'aim': '<= 0.3', 'reached': f['final_position_error_m']},
                'observer_rms_error_smooth_ratio': {'aim': '<= 0.3', 'reached': f['observer_rms_error_smooth_ratio']},
                'velocity_error_ratio_no_observer': {
                    'aim': '>= 3', 'reached': p['velocity_error_ratio_no_observer'],
                    'manoeuvre_phase': p['manoeuvre_velocity_error_ratio_no_observer'],
                    'outer_loop_tracking_of_V_ref': p['reference_tracking_error_ratio_no_observer']},
                'realtime_factor': {'aim': '>= 200', 'reached_loop_only': out['timing']['realtime_factor_loop_only'],
                                    'reached_whole_call_wall': out['timing']['realtime_factor_wall'],
                                    'reached_whole_call_cpu': out['timing']['realtime_factor_cpu']},
            }
        }
    out['benchmark_wall_s'] = time.perf_counter() - t0
    print(json.dumps(out, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
