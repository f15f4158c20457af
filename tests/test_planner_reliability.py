"""Every goal gets an answer: deadlines, far goals, infeasible time laws, --out, the fully actuated
limits and the hard goals of the issue.  Timing assertions here are deadlines with generous slack
(a behaviour: the planner stops), never speed claims (those are in benchmarks/plan.py)."""

import errno
import json
import os
import threading
import time

import numpy as np
import pytest

from auv_msgs_py import se3
from auv_planner import cli
from auv_planner.planner import PlanningError, PlanningTimeout, TimeLawInfeasible, default_model, plan


def _pose(xyz, rpy_deg):
    return se3.make_pose(se3.rpy_to_rotmat(np.radians(rpy_deg)), np.asarray(xyz, dtype=float))


# ---- deadline and cancel ---------------------------------------------------------------------------

def test_far_goal_ends_at_the_deadline_with_a_named_error():
    t0 = time.perf_counter()
    with pytest.raises(PlanningTimeout) as e:
        plan(None, _pose([1e5, 300, 20], [0, 0, 40]), max_time=1.0)
    elapsed = time.perf_counter() - t0
    assert elapsed < 1.0 + 10.0                           # stops (checked once per iteration)
    msg = str(e.value)
    assert 'max_time=1 s' in msg and '100000.0' in msg and 'best residual' in msg
    assert e.value.elapsed_s >= 1.0 and isinstance(e.value, PlanningError)


def test_cancel_event_stops_a_plan_from_another_thread():
    ev = threading.Event()
    threading.Timer(0.5, ev.set).start()
    with pytest.raises(PlanningTimeout, match='cancelled'):
        plan(None, _pose([1e5, 300, 20], [0, 0, 40]), max_time=None, cancel=ev)


def test_max_time_is_validated():
    from auv_planner.planner import PlanInputError
    for bad in (0.0, -1.0, float('nan'), 'soon'):
        with pytest.raises(PlanInputError, match='max_time'):
            plan(None, _pose([10, 0, 0], [0, 0, 0]), max_time=bad)


@pytest.mark.slow
def test_far_straight_goal_converges_with_a_relative_tolerance():
    """100 km straight ahead: the residual's round-off floor (~2.5e-10) is above the 1e-10 tolerance,
    which is relative beyond 100 m; J = |dr|^2."""
    p = plan(None, _pose([1e5, 0, 0], [0, 0, 0]), time_law=None, max_time=180.0)   # 17 s CPU quiet: no timing test
    assert p.cost == pytest.approx(1e10, rel=1e-12) and p.residual_norm <= 1e-10 * 1e3


def test_auv_plan_max_time_exits_3_on_one_line(capfd):
    assert cli.main(['--goal-xyz', '1e5', '300', '20', '--goal-rpy-deg', '0', '0', '40', '--max-time', '1']) == 3
    err = capfd.readouterr().err
    assert err.count('\n') == 1 and 'max_time=1 s' in err and 'auv-plan: no plan' in err
    assert cli.main(['--goal-xyz', '1', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--max-time', '0']) == 2
    assert '--max-time' in capfd.readouterr().err


# ---- time law infeasible: the plan is still printed ------------------------------------------------

def test_steep_pitch_prints_the_plan_with_exit_4(capfd):
    rc = cli.main(['--goal-xyz', '10', '0', '0', '--goal-rpy-deg', '0', '70', '0', '--stage', 'kinematic', '--json'])
    out, err = capfd.readouterr()
    assert rc == cli.EXIT_TIME_LAW == 4
    d = json.loads(out)
    assert d['converged'] is True and d['time_law_feasible'] is False
    assert 'hydrostatic' in d['time_law_reason'] and 'M ' in d['time_law_reason']
    assert err.count('\n') == 1 and 'time law infeasible' in err
    # the dynamic stage (the default) answers the same goal with the pitch it can hold at rest, saying so
    rc = cli.main(['--goal-xyz', '10', '0', '0', '--goal-rpy-deg', '0', '70', '0', '--time-law', 'rest-to-rest',
                   '--margin', '0.5', '--json'])
    out, err = capfd.readouterr()
    d = json.loads(out)
    assert rc == 0 and d['stage'] == 'dynamic' and d['answer'] == 'adjusted'
    assert any(c.startswith('pitch:') for c in d['changes'])


def test_no_finite_T_f_raises_with_the_plan_and_the_cli_prints_it(capfd, monkeypatch):
    """The former fully actuated heave limit (7 N = the net buoyancy): no depth change has a finite T_f."""
    from auv_sim.actuators import ActuatorLimits
    p = default_model().params
    old = ActuatorLimits(tau_max=[p.X_max, 7.0, 7.0, 1.0, p.M_max, p.N_max], actuated=[True] * 6, mode='full')
    with pytest.raises(TimeLawInfeasible) as e:
        plan(None, _pose([10, 0, 3], [0, 0, 0]), actuation='full', limits=old)
    assert e.value.plan.converged and e.value.plan.cost == pytest.approx(109.0, rel=1e-9)
    assert e.value.plan.trajectory is None and 'no finite T_f' in e.value.plan.time_law_error
    d = e.value.plan.to_dict()
    assert d['time_law_feasible'] is False and d['T_f'] is None and 'no finite T_f' in d['time_law_reason']
    # through the CLI (same limits injected): the plan printed, exit 4
    import auv_planner.planner as P
    monkeypatch.setattr(P, 'default_limits', lambda actuation: old)
    rc = cli.main(['--goal-xyz', '10', '0', '3', '--goal-rpy-deg', '0', '0', '0', '--actuation', 'full', '--json'])
    out, err = capfd.readouterr()
    assert rc == 4 and json.loads(out)['time_law_feasible'] is False and err.count('\n') == 1


# ---- the fully actuated limits ---------------------------------------------------------------------

def test_full_mode_depth_change_is_feasible(capfd):
    """Issue: ``auv-plan --goal-xyz 10 0 3 --goal-rpy-deg 0 0 0 --actuation full`` exited 3."""
    rc = cli.main(['--goal-xyz', '10', '0', '3', '--goal-rpy-deg', '0', '0', '0', '--actuation', 'full', '--json'])
    d = json.loads(capfd.readouterr().out)
    assert rc == 0 and d['time_law_feasible'] is True and 0.0 < d['T_f'] < 60.0
    assert all(pk <= lim * (1 + 1e-9) for pk, lim in zip(d['tau_peak'], d['tau_limit']))


def test_full_mode_limits_are_twice_the_largest_hydrostatic_load():
    from auv_sim.actuators import ActuatorLimits
    p = default_model().params
    lim = ActuatorLimits.for_mode('full', p)
    assert lim.tau_max[1] == pytest.approx(2 * abs(p.W - p.B)) and lim.tau_max[2] == pytest.approx(2 * abs(p.W - p.B))
    assert lim.tau_max[3] == pytest.approx(2 * p.z_G * p.W, rel=2e-3)


def test_every_goal_of_the_envelope_has_a_finite_time_law_in_full_mode():
    """Envelope (README): within 30 m, any yaw, |pitch| <= 50 deg, |roll| <= 45 deg."""
    rng = np.random.default_rng(5)
    for _ in range(25):
        rpy = [rng.uniform(-45, 45), rng.uniform(-50, 50), rng.uniform(-180, 180)]
        p = plan(None, _pose(rng.uniform(-30, 30, 3), rpy), actuation='full')
        tr = p.trajectory
        assert tr.feasible and np.isfinite(tr.T_f) and tr.T_f > 0.0, rpy
        assert np.all(tr.tau_peak <= tr.tau_limit * (1 + 1e-9) + 1e-12)


# ---- --out ------------------------------------------------------------------------------------------

def test_out_refuses_an_existing_directory(tmp_path, capfd):
    d = tmp_path / 'run'
    d.mkdir()
    rc = cli.main(['--goal-xyz', '5', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--out', str(d)])
    err = capfd.readouterr().err
    assert rc == 2 and err.count('\n') == 1 and str(d) in err and 'directory' in err
    assert sorted(os.listdir(tmp_path)) == ['run'] and os.listdir(d) == []


def test_out_on_a_full_disk_leaves_nothing(tmp_path, capfd, monkeypatch):
    target = tmp_path / 'plan.npz'

    def full_disk(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(cli.np, 'savez', full_disk)
    rc = cli.main(['--goal-xyz', '5', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--out', str(target)])
    out, err = capfd.readouterr()
    assert rc == cli.EXIT_WRITE == 5 and err.count('\n') == 1 and 'No space left' in err and str(target) in err
    assert os.listdir(tmp_path) == []                        # no partial file, no temporary left
    assert out == ''


def test_out_replaces_an_old_file_only_when_complete(tmp_path, capfd, monkeypatch):
    target = tmp_path / 'plan.npz'
    target.write_bytes(b'old plan')

    def fail_midway(f, **data):
        f.write(b'partial')
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(cli.np, 'savez', fail_midway)
    assert cli.main(['--goal-xyz', '5', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--out', str(target)]) == 5
    capfd.readouterr()
    assert target.read_bytes() == b'old plan' and os.listdir(tmp_path) == ['plan.npz']


def test_out_without_suffix_writes_npz(tmp_path, capfd):
    assert cli.main(['--goal-xyz', '5', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--out', str(tmp_path / 'p')]) == 0
    capfd.readouterr()
    assert os.listdir(tmp_path) == ['p.npz'] and np.load(tmp_path / 'p.npz')['g_star'].shape == (501, 4, 4)


# ---- the hard goals of the issue ----------------------------------------------------------------------

def test_near_symmetric_goal_converges():
    """10 m + 30 deg roll with 1 cm of sway (issue 13: 337.56 after ~2 s): the symmetric goal's family
    (122.14), from its extremal rotated about x (test_planner_symmetric)."""
    p = plan(None, _pose([10, 0.01, 0], [30, 0, 0]), time_law=None)
    assert p.converged and p.residual_norm <= 1e-9 and p.endpoint_error <= 1e-9
    assert p.cost == pytest.approx(122.1347, abs=2e-3)


def test_a_goal_that_cannot_be_solved_in_time_ends_at_the_deadline_with_one_line():
    """20 m + 179 deg roll with 0.1 deg of pitch (the nearly symmetric two-half-turn family, ~1 s): with
    a 0.2 s deadline the answer is one PlanningTimeout line at it, naming the goal and the residual."""
    t0 = time.perf_counter()
    with pytest.raises(PlanningTimeout) as e:
        plan(None, _pose([20, 0, 0], [179, 0.1, 0]), time_law=None, max_time=0.2)
    assert 0.2 <= time.perf_counter() - t0 < 0.2 + 10.0
    msg = str(e.value)
    assert 'max_time=0.2 s' in msg and 'best residual' in msg and '179.0' in msg and '\n' not in msg


def test_twenty_metres_with_179_deg_roll_honours_a_tight_deadline():
    """It converges in ~0.4 s now (test_planner_symmetric); a deadline shorter than that still ends
    it with one PlanningTimeout line."""
    t0 = time.perf_counter()
    with pytest.raises(PlanningTimeout) as e:
        plan(None, _pose([20, 0, 0], [179, 0, 0]), time_law=None, max_time=0.02)
    assert time.perf_counter() - t0 < 0.02 + 10.0
    assert '20.0' in str(e.value) and '\n' not in str(e.value)


# ---- warm start (replanning from a moving vehicle) --------------------------------------------------

def test_warm_start_from_the_previous_plan_converges_to_the_same_family():
    """On the plan at s = 0.3 (plus 0.2 m / 2 deg off it), replanning with the previous plan as the
    warm start: one start, few iterations, the cold replan's cost (Bellman: the rest of an optimal
    extremal is optimal)."""
    gd = _pose([5, 15, 2], [0, 10, 150])
    prev = plan(None, gd, time_law=None)
    g, _, _, _ = prev.extremal.evaluate(np.array([0.3]))
    g0 = g[0] @ se3.exp(np.array([0.1, -0.1, 0.1, 0.02, -0.02, 0.02]))
    warm = plan(g0, gd, time_law=None, warm_start=prev)
    cold = plan(g0, gd, time_law=None)
    assert warm.start == 'warm-start' and warm.residual_norm <= 1e-9 and warm.iterations <= 12
    assert warm.cost == pytest.approx(cold.cost, rel=1e-8)
    assert np.linalg.norm(se3.log(se3.inverse(gd) @ warm.extremal.g[-1])) <= 1e-9
    # a plan to another goal is no help but no harm: the usual starts run
    other = plan(g0, _pose([-5, 3, 0], [0, 0, 30]), time_law=None, warm_start=prev)
    assert other.residual_norm <= 1e-9
